"""Shared fixtures: each test mission is flown once per test session (and kept in the truth cache).

The cache is ``$TESTBED_CACHE_DIR`` when set, else ``<repo>/.testbed-cache`` (git-ignored), so
a developer's second run reuses truth and a clean CI clone flies each mission once.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"
os.environ.setdefault("TESTBED_CACHE_DIR", str(REPO / ".testbed-cache"))


class Flights:
    """Lazy, memoized flights: flights.get("maneuvering", "c172x") -> (truth, meta)."""

    def __init__(self):
        self._memo = {}

    def get(self, mission: str, aircraft: str | None = None, imu_rate_hz: float | None = None,
            seed: int = 0, path: Path | None = None):
        from testbed.flight.cache import fly_cached
        from testbed.flight.missions import load_mission

        key = (str(path or mission), aircraft, imu_rate_hz, seed)
        if key not in self._memo:
            m = load_mission(path or MISSIONS / f"{mission}.toml", aircraft)
            truth, meta, _ = fly_cached(m, imu_rate_hz, seed)
            self._memo[key] = (truth, meta)
        return self._memo[key]


@pytest.fixture(scope="session")
def flights() -> Flights:
    return Flights()


#: set by .ci/run: a test that needs a client tool (MAVSDK, a headless browser) fails there
#: instead of skipping, so CI cannot pass without running it
IN_CI = os.environ.get("TESTBED_CI", "") not in ("", "0")


def need(what: str, reason: str):
    """Skip the test locally for want of ``what`` (``reason`` says why); fail it in CI."""
    if IN_CI:
        pytest.fail(f"{what} is required in CI (TESTBED_CI is set): {reason}")
    pytest.skip(f"{what}: {reason}")


def import_or_need(module: str, minversion: str | None = None):
    """``pytest.importorskip`` locally; in CI a missing module fails the test."""
    try:
        return pytest.importorskip(module, minversion=minversion)
    except pytest.skip.Exception as e:
        need(module, str(e))


class RegressionRun:
    """``testbed regress`` of the committed regression campaign, run once per session."""

    def __init__(self, rc: int, stdout: str, out: Path):
        self.rc, self.stdout, self.out = rc, stdout, out


@pytest.fixture(scope="session")
def regression_run(tmp_path_factory, flights) -> RegressionRun:
    """``testbed regress --out DIR`` through the CLI (campaigns/regression.toml, 32 runs: 2
    missions x 2 grades, a 60 s outage, 8 draws per cell; about 2 minutes on 2 cores): its exit
    code and stdout for the regression guard, and its store DIR, a real campaign that the
    summary and report tests read (copy it before writing into it).  One run serves both, so
    the report's tests on a real campaign cost the suite nothing more."""
    import contextlib
    import io

    from testbed import cli
    flights.get("maneuvering")
    flights.get("smooth-cruise")
    out = tmp_path_factory.mktemp("regression") / "out"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["regress", "--out", str(out)])
    return RegressionRun(rc, buf.getvalue(), out)
