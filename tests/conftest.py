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
