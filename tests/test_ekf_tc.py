"""The tightly coupled platform ``ekf_tc`` (issue 15 point 5): pseudorange + Doppler updates of
the EKF's error state with receiver clock states, on the first 620 s of smooth-cruise (c172x,
its roof antenna, book-mems, seed 1) with a scripted partial outage on the second straight
(only the 3 highest satellites tracked for 60 s from t = 500 s)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from testbed.nav.alignment import ImuPrior
from testbed.nav.navigator import NavConfig, navigate
from testbed.pipeline import _tight_platform
from testbed.scoring import run_errors
from testbed.sensors.gnss_sat import SAT_SPECS
from testbed.sensors.grades import load_grade
from testbed.sensors.sense import SensorSuite, sense

OUTAGE = (500.0, 60.0, 3)            # start [s], duration [s], satellites kept
T_END_S = 620.0


@pytest.fixture(scope="module")
def tc_run(flights):
    from testbed.flight.missions import load_mission
    from testbed.sensors.gnss_sat.spec import load_antenna
    truth, _ = flights.get("smooth-cruise")
    truth = truth[truth["t_s"] <= T_END_S].reset_index(drop=True)
    mission = load_mission("missions/smooth-cruise.toml")
    grade = load_grade("book-mems")
    spec = dataclasses.replace(SAT_SPECS["satellites"], partial_outages=(OUTAGE,))
    suite = SensorSuite(imu=grade, gnss=spec, gnss_antenna=load_antenna("c172x"),
                        gps_week=mission.start.gps_week, gps_sow_s=mission.start.gps_sow_s)
    streams, _ = sense(truth, suite, seed=1)
    g = streams["gnss"]

    def nav(platforms, master=False):
        cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade,
                        gnss_lever_arm_b_m=tuple(g.attrs["lever_arm_b_m"]), platforms=platforms,
                        master=master, params=_tight_platform(spec, streams))
        return navigate(streams["imu"], g, streams["baro"], cfg)
    run = nav(("ekf", "ekf_tc"))
    return truth, streams, run, run_errors(truth, run)[1], nav(("ekf",)), nav


def _window(e, a, b):
    return (e.t_s >= a) & (e.t_s <= b)


def test_ekf_tc_open_sky_position_and_velocity(tc_run):
    truth, streams, run, err, *_ = tc_run
    e = err["ekf_tc"]
    ok = e.t_s < OUTAGE[0]
    h_rms = float(np.sqrt(np.mean(e.pos_h_m[ok] ** 2)))
    v_rms = float(np.sqrt(np.mean(e.vel_mps[ok] ** 2)))
    # measured 0.63 m and 0.065 m/s: single-frequency pseudoranges (signal in space 0.6 m,
    # the atmosphere's residuals, multipath), most of their common part taken by the clock
    assert h_rms < 1.5 and v_rms < 0.2
    info = run.info["filters"]["ekf_tc"]
    assert info["gnss_pos_used"] > 5000 and info["gnss_pos_rejected"] < 0.01 * info["gnss_pos_used"]


def test_ekf_tc_keeps_navigating_on_three_satellites(tc_run):
    truth, streams, run, err, *_ = tc_run
    a, d, k = OUTAGE
    per = streams["gnss_obs"].groupby("t_s")["tracked"].sum()
    assert (per.loc[a:a + d - 1] == k).all()
    pv = streams["gnss"].set_index("t_s")
    # the receiver holds its height for a 2D fix for 30 s, then has none
    assert (pv.loc[a + 31:a + d - 1, "fix_type"] == 0).all()
    assert run.info["filters"]["ekf_tc"]["sats_min"] == k
    w = _window(err["ekf_tc"], a, a + d)
    tc = float(np.max(err["ekf_tc"].pos_h_m[w]))
    lc = float(np.max(err["ekf"].pos_h_m[w]))
    # measured: ekf_tc 1.5 m at most, the loosely coupled ekf 33 m (coasting once the 2D
    # fix's height hold ran out)
    assert tc < 5.0 and tc < lc / 5.0


def test_master_follows_ekf_tc_through_the_partial_outage(tc_run):
    """ekf_tc is in the master's policy (issue 15 point 5): when the receiver has no fix and
    the loosely coupled platforms coast, the master leans on the one platform still aided,
    and the coasting platforms, agreeing in their shared drift, cannot outvote it."""
    from testbed.nav.platforms import PLATFORM_NAMES
    truth, *_, nav = tc_run
    run = nav(PLATFORM_NAMES + ("ekf_tc",), master=True)
    err = run_errors(truth, run)[1]
    a, d, _ = OUTAGE
    w = _window(err["master"], a, a + d)
    m = {p: float(np.max(err[p].pos_h_m[w])) for p in ("master", "ekf_tc", "ekf")}
    v = {p: float(np.max(err[p].vel_mps[w])) for p in ("master", "ekf_tc", "ekf")}
    print("partial outage, max horizontal [m]:", m, "max velocity [m/s]:", v)
    # measured: master 1.65 m and 0.33 m/s, ekf_tc 1.50 m and 0.28 m/s, the coasting ekf
    # 32.7 m and 1.7 m/s (before ekf_tc joined the policy the master was the ekf's)
    assert m["master"] < 1.5 * m["ekf_tc"] + 0.5 and m["master"] < m["ekf"] / 5.0
    assert v["master"] < 1.5 * v["ekf_tc"] + 0.1
    assert run.info["master"]["weights_position"]["ekf_tc"] > 0.1


def test_ekf_tc_clock_follows_the_drawn_receiver_clock(tc_run):
    truth, streams, run, err, *_ = tc_run
    info = run.info["filters"]["ekf_tc"]
    t = np.asarray(info["clock_t_s"])
    cb = np.asarray(info["clock_bias_m"])
    cd = np.asarray(info["clock_drift_mps"])
    sig = np.asarray(info["clock_sigma_m"])
    clk = streams["gnss_obs"].drop_duplicates("t_s")
    tb = np.interp(t, clk["t_s"], clk["true_rx_clock_m"])
    td = np.interp(t, clk["t_s"], clk["true_rx_drift_mps"])
    # the drawn clock starts up to 1 ms (300 km) off and drifts at c * 1e-7 (30 m/s) scale
    # (8.6 km over the run); the estimate sits within metres of it (the atmosphere's common
    # part goes there too): measured 1.10 m and 0.033 m/s RMS, its sigma 2.9-3.1 m (the
    # Klobuchar scale's uncertainty, which the clock shares)
    assert np.ptp(tb) > 1000.0
    late = t > 60.0
    assert np.sqrt(np.mean((cb - tb)[late] ** 2)) < 2.0
    assert np.sqrt(np.mean((cd - td)[late] ** 2)) < 0.1
    assert np.all(sig[late] < 5.0) and np.all(sig[late] > 0.2)
    assert np.mean(np.abs(cb - tb)[late] <= 3.0 * sig[late]) > 0.95


def test_adding_ekf_tc_changes_no_other_platform(tc_run):
    """ekf_tc keeps its bias estimates to itself: the loosely coupled ekf (and through the shared
    compensation every other platform) is bit-identical with and without it."""
    _, _, run, _, alone, _ = tc_run
    for f in ("lat_rad", "lon_rad", "alt_m", "v_n_mps", "q_nb"):
        np.testing.assert_array_equal(getattr(run.solutions["ekf"], f), getattr(alone.solutions["ekf"], f))
    assert not np.array_equal(run.solutions["ekf_tc"].lat_rad[run.row0 + 1:],
                              run.solutions["ekf"].lat_rad[run.row0 + 1:])


def test_ekf_tc_without_observations_is_refused():
    from testbed.nav.platforms import platform_class
    with pytest.raises(ValueError, match="ekf_tc: needs the satellite observations"):
        platform_class("ekf_tc")(None, np.zeros(3), None)



def test_ekf_tc_recovers_from_a_position_it_rejects_everywhere(tc_run, monkeypatch):
    """Fault injection: at 200 s the filter's strapdown is moved 300 m north and its velocity
    3 m/s east while its covariance still says metres, so every pseudorange fails the gate
    (before, with no fix to reset to, that lasted for the rest of the flight).  After the
    EKF's reset_after_s (5 s) of total rejection it solves the epoch's own single-point fix
    and resets onto it: one reset, within 10 s of the fault (measured 6 s, 13 satellites),
    and the horizontal error under 5 m from 20 s after it to the outage (measured 1.0 m at
    most; with the reset switched off: 315 m, 4374 pseudoranges rejected)."""
    from testbed.nav.platforms import ekf_tc as T
    truth, _, _, _, _, nav = tc_run
    hit = {}
    orig = T.EkfTcPlatform.aid

    def aid(self, fixes, blk):
        if not hit and float(blk.t_s[-1]) > 200.0:
            hit["t"] = float(blk.t_s[-1])
            self.sd.shift_position_ned(np.array([300.0, 0.0, 0.0]))
            self.sd.shift_velocity(np.array([0.0, 3.0, 0.0]))
        return orig(self, fixes, blk)

    monkeypatch.setattr(T.EkfTcPlatform, "aid", aid)
    run = nav(("ekf", "ekf_tc"))
    ev = [(t, m) for t, m in run.info["events"].get("ekf_tc", []) if "pseudoranges" in m]
    assert len(ev) == 1 and hit["t"] < ev[0][0] < hit["t"] + 10.0, (hit, ev)
    assert run.info["filters"]["ekf_tc"]["pr_resets"] == 1
    e = run_errors(truth, run)[1]["ekf_tc"]
    w = _window(e, ev[0][0] + 20.0, OUTAGE[0])
    assert float(np.max(e.pos_h_m[w])) < 5.0
