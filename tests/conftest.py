"""Shared fixtures: each test mission is flown once per test session (and kept in the truth cache).

The cache is ``$TESTBED_CACHE_DIR`` when set, else ``<repo>/.testbed-cache`` (git-ignored), so
a developer's second run reuses truth and a clean CI clone flies each mission once.

Beside the fixtures: the session's navigator runs (``navigated``), the measured truth closure
the closure tests bound (``CLOSURE_MEASURED``); plain helpers shared by several modules live in
tests/helpers.py (no test module imports another).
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


def navigate_flight(flights: Flights, mission: str, grade_name: str, seed: int = 1, outages=(),
                    air_data: bool = False):
    """(truth, NavRun, score_run object) of the default navigator (every platform and the
    master) on a session flight: sensed with ``grade_name`` and standalone GNSS ("single")
    at sensor seed ``seed``, GNSS outages ``outages`` ((start_s, duration_s) pairs); with
    ``air_data`` the navigator also gets the sensed airspeed stream (as ``testbed run``)."""
    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig, navigate
    from testbed.scoring import score_run
    from testbed.sensors.gnss import GNSS_SPECS
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import SensorSuite, sense

    truth, _ = flights.get(mission)
    grade = load_grade(grade_name)
    streams, _ = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=seed,
                       outages=list(outages))
    run = navigate(streams["imu"], streams["gnss"], streams["baro"],
                   NavConfig(prior=ImuPrior.from_grade(grade), grade=grade),
                   airspeed=streams.get("airspeed") if air_data else None)
    applied = [(float(s), float(d)) for s, d in streams["gnss"].attrs.get("outages", [])]
    score = score_run(truth, run, applied, mission=mission, aircraft="c172x", imu=grade_name,
                      seed=seed)
    return truth, run, score


class Navigated:
    """Lazy, memoized navigator runs: navigated.get("maneuvering", "industrial-mems") ->
    :func:`navigate_flight`'s (truth, run, score), computed once per session for every test
    module that scores the same run (the master's tests, the score's reference test)."""

    def __init__(self, flights: Flights):
        self._flights = flights
        self._memo = {}

    def get(self, mission: str, grade_name: str, seed: int = 1, outages=(), air_data: bool = False):
        key = (mission, grade_name, seed, tuple((float(s), float(d)) for s, d in outages),
               bool(air_data))
        if key not in self._memo:
            self._memo[key] = navigate_flight(self._flights, mission, grade_name, seed, outages,
                                              air_data)
        return self._memo[key]


@pytest.fixture(scope="session")
def navigated(flights) -> Navigated:
    return Navigated(flights)


#: truth closure (testbed.closure.closure_summary: the perfect IMU through the strapdown,
#: started on truth) measured on the session's flights, per (mission, aircraft): attitude
#: [deg], velocity [m/s], horizontal and vertical position [m] at the worst point (horizontal:
#: smooth-cruise 0.2-0.8 mm, full-flight 0.5-2.6 mm, maneuvering and aerobatic 2.7-23 mm); the
#: closure tests bound each at CLOSURE_MARGIN times these (``python -m testbed closure MISSION
#: --aircraft AIRCRAFT --json`` prints them)
CLOSURE_MEASURED = {
    ("maneuvering", "c172x"): dict(att_err_deg=2.48e-7, vel_err_mps=1.10e-5, pos_err_h_m=2.91e-3,
                                   pos_err_v_m=1.78e-4),
    ("maneuvering", "tb-uav"): dict(att_err_deg=9.56e-7, vel_err_mps=1.33e-5, pos_err_h_m=2.69e-3,
                                    pos_err_v_m=3.36e-4),
    ("aerobatic", "tb-aero"): dict(att_err_deg=2.31e-5, vel_err_mps=1.19e-4, pos_err_h_m=1.46e-2,
                                   pos_err_v_m=1.06e-3),
    ("full-flight", "c172x"): dict(att_err_deg=3.02e-8, vel_err_mps=2.28e-6, pos_err_h_m=7.50e-4,
                                   pos_err_v_m=4.35e-4),
    # the slow test's (test_flight.py::test_every_mission_every_airframe)
    ("smooth-cruise", "c172x"): dict(att_err_deg=2.74e-8, vel_err_mps=7.50e-7, pos_err_h_m=7.95e-4,
                                     pos_err_v_m=1.10e-4),
    ("smooth-cruise", "tb-uav"): dict(att_err_deg=2.39e-8, vel_err_mps=6.03e-7, pos_err_h_m=2.14e-4,
                                      pos_err_v_m=1.26e-4),
    ("full-flight", "tb-uav"): dict(att_err_deg=8.78e-8, vel_err_mps=2.29e-6, pos_err_h_m=5.21e-4,
                                    pos_err_v_m=7.34e-5),
    ("maneuvering", "tb-aero"): dict(att_err_deg=4.73e-6, vel_err_mps=1.08e-4, pos_err_h_m=2.26e-2,
                                     pos_err_v_m=3.13e-4),
    ("full-flight", "tb-aero"): dict(att_err_deg=2.95e-7, vel_err_mps=8.31e-6, pos_err_h_m=2.61e-3,
                                     pos_err_v_m=2.79e-4),
}
#: the closure is deterministic (same flight, same strapdown): the margin is for a change of
#: JSBSim, numba or the strapdown's rounding, not for noise
CLOSURE_MARGIN = 1.5


def closure_bound(mission: str, aircraft: str) -> dict:
    """CLOSURE_MARGIN times the measured closure of (mission, aircraft)."""
    return {k: CLOSURE_MARGIN * v for k, v in CLOSURE_MEASURED[(mission, aircraft)].items()}


#: the session's navigator runs shared by several test modules (``navigated.get(*RUN)``)
MANEUVERING_RUN = ("maneuvering", "industrial-mems")
CRUISE_OUTAGE_RUN = ("smooth-cruise", "book-mems", 1, ((1000.0, 120.0),))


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
