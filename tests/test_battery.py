"""The random-mission battery: its metrics on synthetic series, and a 20-run slice.

The slice (5 generated missions of 2-4 min x c172x, tb-uav x book-mems, industrial-mems, seed 1;
its flights shared through the truth cache) checks that generated missions fly and navigate
end to end, and asserts the lock-out goal on them (and a sane EKF ANEES); the full battery,
``bench/battery.py``, measures and reports all three goals.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from testbed.campaign import battery as B


# ------------------------------------------------------------------ metrics
def _series(excursions, rate_hz=10.0, t_end_s=600.0):
    """t, horizontal error: 5 m, with 80 m for each (start_s, duration_s) excursion."""
    t = np.arange(0.0, t_end_s, 1.0 / rate_hz)
    e = np.full(t.size, 5.0)
    for s, d in excursions:
        e[(t >= s) & (t < s + d)] = 80.0
    return t, e


def test_longest_excursion_counts_40_s_not_25_s():
    t, e = _series([(100.0, 40.0), (300.0, 25.0)])
    avail = np.ones(t.size, bool)
    assert B.longest_excursion_s(t, e, avail) == pytest.approx(40.0, abs=1e-6)
    t, e = _series([(300.0, 25.0)])
    longest = B.longest_excursion_s(t, e, avail)
    assert longest == pytest.approx(25.0, abs=1e-6) and longest <= B.LOCKOUT_S
    assert B.longest_excursion_s(t, np.full(t.size, 5.0), avail) == 0.0
    # a lost solution (NaN) is an excursion too
    e2 = np.full(t.size, 5.0)
    e2[1000:1400] = np.nan
    assert B.longest_excursion_s(t, e2, avail) == pytest.approx(40.0, abs=1e-6)


def test_outage_excursion_does_not_count():
    t, e = _series([(200.0, 120.0)])               # drift through a 100 s outage ...
    fixes = np.arange(0.0, 600.0, 1.0)
    avail = B.gnss_available(t, fixes[(fixes < 200.0) | (fixes >= 300.0)], [(200.0, 100.0)])
    assert not avail[(t > 201.0) & (t < 299.0)].any() and avail[t < 199.0].all()
    # ... counts only for the 20 s after the fixes return (within 2.5 fix intervals)
    assert B.longest_excursion_s(t, e, avail) == pytest.approx(20.0, abs=0.11)
    # the outage alone (no missing fixes) masks as well
    avail2 = B.gnss_available(t, fixes, [(200.0, 100.0)])
    assert B.longest_excursion_s(t, e, avail2) == pytest.approx(20.0, abs=0.11)
    # fixes that stop without an outage being scheduled: no GNSS, no lock-out
    assert not B.gnss_available(t, fixes[fixes < 100.0])[t > 103.0].any()


def test_attitude_badness_flags_a_confident_wrong_heading_not_an_honest_one():
    n = 600
    rpy = np.zeros((n, 3))
    rpy[:, 2] = np.radians(24.0)                  # 24 deg heading error throughout
    sig = np.zeros((n, 9))
    sig[:, 2] = np.radians(2.8)                   # ... while claiming 2.8 deg: a failure
    assert (B.attitude_badness(rpy, sig) > 1.0).all()
    sig[:, 2] = np.radians(10.0)                  # ... honest (24 < 3 x 10): no failure
    assert (B.attitude_badness(rpy, sig) <= 1.0).all()
    assert (B.attitude_badness(rpy) > 1.0).all()  # no sigma: the 10 deg threshold alone
    rpy[:, 2] = 0.0
    rpy[:, 1] = np.radians(-15.0)                 # a level error fails whatever the sigma
    sig[:, 1] = np.radians(20.0)
    assert (B.attitude_badness(rpy, sig) == pytest.approx(3.0))
    rpy[:, 1] = np.radians(4.9)
    assert (B.attitude_badness(rpy, sig) < 1.0).all()
    rpy[10, 0] = np.nan
    assert B.attitude_badness(rpy, sig)[10] == math.inf
    t = np.arange(n) * 0.1
    assert B.longest_excursion_s(t, B.attitude_badness(rpy, sig), np.ones(n, bool), threshold=1.0) \
        == pytest.approx(0.1)


def _score(modes):
    """A score object with {mode: {platform: (duration, roll, vel)}}."""
    keys = ("roll_rms_deg", "pitch_rms_deg", "heading_rms_deg", "vel_rms_mps", "pos_h_rms_m")
    return {"modes": {m: {p: {"duration_s": d, **{k: v for k in keys}} | {"roll_rms_deg": r}
                          for p, (d, r, v) in per.items()} for m, per in modes.items()}}


def test_master_ratios():
    s = _score({"cruise": {"ekf": (100.0, 0.5, 1.0), "scalar": (100.0, -0.4, 2.0),
                           "master": (100.0, 0.6, 1.1)},
                "turn": {"ekf": (15.0, 0.1, 1.0), "master": (15.0, 9.0, 9.0)}})   # < 20 s
    r = {x["metric"]: x for x in B.master_ratios(s)}
    assert {x["mode"] for x in B.master_ratios(s)} == {"cruise"}
    assert r["roll"]["ratio"] == pytest.approx(0.6 / 0.4) and r["roll"]["best_platform"] == "scalar"
    assert not r["roll"]["ok"]
    assert r["vel"]["ratio"] == pytest.approx(1.1) and r["vel"]["ok"]
    zero = _score({"cruise": {"ekf": (30.0, 0.0, 0.0), "master": (30.0, 0.1, 0.0)}})
    z = {x["metric"]: x for x in B.master_ratios(zero)}
    assert z["roll"]["ratio"] == math.inf and not z["roll"]["ok"] and z["vel"]["ratio"] == 1.0


def test_summarize_counts():
    ok = dict(status="ok", lockout_s={"ekf": 40.0, "master": 0.0}, lockout=True,
              anees={"anees": 9.1, "inside": True}, ratio_failures=[{"mode": "turn", "metric": "roll"}])
    good = dict(status="ok", lockout_s={"ekf": 0.0}, lockout=False,
                anees={"anees": 30.0, "lo": 5.0, "hi": 14.0, "inside": False}, ratio_failures=[])
    cautious = dict(good, anees={"anees": 3.0, "lo": 5.0, "hi": 14.0, "inside": False})
    bad = dict(status="failed", mission="m", aircraft="a", imu="g", seed=1, error="FlightError: x")
    s = B.summarize([ok, good, cautious, bad])
    assert (s["runs"], s["ok"], s["failed"], s["lockout_runs"]) == (4, 3, 1, 1)
    assert s["lockout_runs_per_platform"]["ekf"] == 1 and s["anees_in_band_share"] == pytest.approx(1 / 3)
    assert (s["anees_above_band_runs"], s["anees_below_band_runs"]) == (1, 1)
    assert s["ratio_failure_runs"] == 1 and s["ratio_failures_by_mode_metric"] == {"turn/roll": 1}
    assert s["failed_runs"][0]["error"] == "FlightError: x"


# -------------------------------------------------------------------- slice
SLICE = dict(n_missions=5, minutes=(2.0, 4.0), aircraft=["c172x", "tb-uav"],
             imus=["book-mems", "industrial-mems"], seeds=[1], committed=False, base_seed=2026)


@pytest.fixture(scope="module")
def slice_rows():
    groups = B.battery_groups(**SLICE)
    assert len(groups) == 10 and sum(len(g[2]) for g in groups) == 20
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        return [row for rows in pool.map(B.run_group, *zip(*groups)) for row in rows]


def test_battery_slice_runs(slice_rows):
    """Every generated mission flies and navigates; the metrics are measured on each run."""
    assert len(slice_rows) == 20
    failed = [(r["mission"], r["aircraft"], r["imu"], r.get("error")) for r in slice_rows
              if r["status"] != "ok"]
    assert not failed
    for r in slice_rows:
        assert set(r["lockout_s"]) == set(B.AIDED)
        assert r["gnss_available_share"] > 0.9            # no outages scheduled
        assert r["anees"] is not None and r["anees"]["n"] > 100
        assert r["ratios"]                                # some mode lasts >= 20 s


def test_battery_slice_goals(slice_rows):
    """The robustness goal held in every run of the slice: no aided platform and not the
    master more than 50 m off for more than 30 s with GNSS available.  The EKF is neither
    lost nor overconfident: its ANEES median over the runs within [5, 13] (9 when
    consistent; a 2-4 min air start spends much of its time on the alignment's conservative
    heading).  The other two goals (ANEES inside the per-run band in >= 95 % of runs, the
    master within 1.2x of the best platform in every mode of every run) are measured by
    ``bench/battery.py`` and reported, not met yet: see the README."""
    s = B.summarize(slice_rows)
    print({k: s[k] for k in ("lockout_runs", "anees_in_band_share", "ratio_failure_runs")})
    assert s["lockout_runs"] == 0, s["lockout_runs_per_platform"]
    med = float(np.median([r["anees"]["anees"] for r in slice_rows]))
    assert 5.0 <= med <= 13.0, med


# ------------------------------------------------- a failure the battery found
@pytest.fixture(scope="module")
def lost_heading_into_a_spiral():
    """A generated mission of the unseen battery (base seed 7) on tb-uav (30 min plan, 9 min
    flown): two straights (200 s, the book-mems z-gyro bias turning the ekf's unobserved
    heading 130 deg off, honestly: sigma 140 deg), then a 29 deg-bank climbing spiral of 250 s."""
    from testbed.pipeline import run_mission
    from testbed.scoring import run_errors
    r = run_mission("random-3008401835-8-30min", aircraft="tb-uav", imu="book-mems", seed=2,
                    flight_seed=0)
    T, errs = run_errors(r.truth, r.run)
    return r, T, errs


def test_lost_heading_entering_a_steady_turn_does_not_tilt_the_ekf(lost_heading_into_a_spiral):
    """The ekf takes the GNSS-velocity yaw reference as soon as that is confident and its own
    heading is not (sigma > 3x the reference's and > 15 deg), and a reset raises only the
    vertical gyro bias's variance.  Before: the reset came 20 s into the turn, after the
    filter had written its 90-130 deg heading error into the level and ~1 deg/s into the x
    gyro; the steady turn then held a rotation about the specific force that the velocity
    does not see (pitch -15 deg, heading -24 deg, claimed 0.9 / 2.8 deg) for 250 s, and the
    master followed it (longest hidden attitude failure: ekf 236 s, master 198 s; level
    15.6 deg).  Now: none longer than the battery's 30 s for the ekf or the master
    (measured 2.5 s / 0 s), and the ekf's level within 2 deg from 25 s after the turn's
    entry to the end of the spiral (measured 1.4 deg)."""
    r, T, errs = lost_heading_into_a_spiral
    t = T["t_s"].to_numpy(float)
    avail = B.gnss_available(t, r.run.gnss_valid_t_s)
    for p in ("ekf", "master"):
        bad = B.attitude_badness(errs[p].rpy_rad, np.asarray(r.run.sigmas[p])[r.run.row0:])
        assert B.longest_excursion_s(t, bad, avail, threshold=1.0) <= B.LOCKOUT_S, p
    spiral = (t >= 230.0) & (t <= 450.0)
    level = np.degrees(np.abs(errs["ekf"].rpy_rad[spiral, :2])).max()
    assert level < 2.0, level


def test_magnetometer_holds_the_heading_on_the_long_straight(lost_heading_into_a_spiral):
    """The same flight with a magnetometer (`run_mission(mag=True)`: hard iron ~5 uT per
    axis, soft iron ~3 %, the sensor model's defaults): the ekf's heading updates with the
    hard iron as states keep the straight's heading within 20 deg (measured 8.0 deg at
    most) and the whole flight's heading RMS under 8 deg (measured 2.0), so no heading reset
    is needed (measured: none).  Without the magnetometer the straight's heading was 131 deg
    off (RMS 41) until the crab row learned the vertical gyro drift on the straights; it is
    now 11.7 deg at most (RMS 1.15): both runs are bounded, the comparison is no longer what
    the magnetometer adds here."""
    from testbed.pipeline import run_mission
    from testbed.scoring import run_errors
    r0, _, errs0 = lost_heading_into_a_spiral
    r = run_mission("random-3008401835-8-30min", aircraft="tb-uav", imu="book-mems", seed=2,
                    flight_seed=0, mag=True)
    T, errs = run_errors(r.truth, r.run)
    t = T["t_s"].to_numpy(float)
    h = np.degrees(np.abs(errs["ekf"].rpy_rad[:, 2]))
    h0 = np.degrees(np.abs(errs0["ekf"].rpy_rad[:, 2]))
    straight = t < 200.0
    assert h[straight].max() < 20.0 and h0[straight].max() < 20.0
    assert math.sqrt(np.mean(h ** 2)) < 8.0 and math.sqrt(np.mean(h0 ** 2)) < 8.0
    assert r.run.info["filters"]["ekf"]["mag_used"] > 400
    assert not [e for e in r.run.info["events"].get("ekf", []) if "heading" in e[1]]


def test_a_speed_change_on_a_straight_does_not_overshoot_the_ekf_heading():
    """Found by the unseen battery (base seed 7; tb-aero, industrial-mems, seed 2, flight
    seed 0): on a straight the ekf's heading is 15 deg off with an honest 12.7 deg sigma when
    a 1 m/s^2 speed change at 78 s makes it observable.  The GNSS acceleration gate sees the
    acceleration one fix late, so the block was propagated with the steady flight's
    near-zero heading coupling and the next update moved the heading by +34 deg; a wrong
    crosswind then held it 16 deg off at a 3 deg sigma for 120 s, and the master with it.
    With the coupling also taken from the INS's own acceleration: from 90 s to the first
    turn (200 s) the ekf's heading within 5 deg (measured 3.3) and no hidden attitude
    failure of the ekf or the master over 30 s (measured 0 / 0 s; before: 126 / 120 s)."""
    from testbed.pipeline import run_mission
    from testbed.scoring import run_errors
    r = run_mission("random-3008401835", aircraft="tb-aero", imu="industrial-mems", seed=2,
                    flight_seed=0)
    T, errs = run_errors(r.truth, r.run)
    t = T["t_s"].to_numpy(float)
    leg = (t > 90.0) & (t < 200.0)
    assert np.degrees(np.abs(errs["ekf"].rpy_rad[leg, 2])).max() < 5.0
    avail = B.gnss_available(t, r.run.gnss_valid_t_s)
    for p in ("ekf", "master"):
        bad = B.attitude_badness(errs[p].rpy_rad, np.asarray(r.run.sigmas[p])[r.run.row0:])
        assert B.longest_excursion_s(t, bad, avail, threshold=1.0) <= B.LOCKOUT_S, p


def test_an_air_start_straight_holds_the_ekf_heading_and_learns_the_drift():
    """Found by the tuning battery (base seed 100; tb-aero, industrial-mems, seed 101, flight
    seed 0): an air start in still air, heading 0.04 deg off, 100 s straight before the first
    turn.  Neither the wind nor the heading is observable there, and the ekf, its sideslip
    row tying the two together and its first block propagated with the full heading
    coupling, went 11 deg off within 15 s and stayed 9 deg off until the turn (cruise
    heading RMS 4.1 deg, the master's with it; scalar 1.0) while the shared compensation
    left a 0.03 deg/s drift.  With the crab row (the heading drift from heading minus track)
    in place of the sideslip row there, and no coupling before a measured acceleration: the
    ekf's heading on the straight within 2 deg (measured 1.2 at most, RMS 0.9) and the
    free-inertial platform's (the shared compensation's drift) moving by less than 0.5 deg
    over it (measured 0.16; before: 3.3)."""
    from testbed.pipeline import run_mission
    from testbed.scoring import run_errors
    r = run_mission("random-3512661567", aircraft="tb-aero", imu="industrial-mems", seed=101,
                    flight_seed=0)
    T, errs = run_errors(r.truth, r.run)
    t = T["t_s"].to_numpy(float)
    mode = T["mode"].astype(str).to_numpy()
    first_turn = t[np.flatnonzero(np.isin(mode, ("turn", "maneuver")))[0]]
    assert 95.0 < first_turn < 105.0
    leg = t < first_turn
    assert np.degrees(np.abs(errs["ekf"].rpy_rad[leg, 2])).max() < 2.0
    h = np.degrees(errs["schuler"].rpy_rad[leg, 2])
    assert abs(h[-1] - h[0]) < 0.5
    assert r.run.info["filters"]["ekf"]["crab_used"] > 60


def test_summarize_pools_ekf_ratios_and_sigma_honesty():
    """The summary's master-vs-ekf count, the median worst ratio and the pooled sigma
    honesty (sums of samples, z^2 and within-3-sigma counts added over runs)."""
    def row(ekf_ratio, max_ratio, n, z2, n3):
        return dict(status="ok", lockout_s={}, lockout=False, anees=None, ratio_failures=[],
                    ratios=[{"mode": "cruise", "metric": "heading", "ratio": max_ratio, "ekf_ratio": ekf_ratio}],
                    max_ratio=max_ratio, sigma_honesty={"ekf": {"smooth/gnss": {"heading": [n, z2, n3]}}})
    s = B.summarize([row(1.3, 1.5, 10, 40.0, 9), row(1.0, 1.1, 30, 20.0, 30), row(float("nan"), 2.0, 0, 0.0, 0)])
    assert s["ekf_ratio_failure_runs"] == 1 and s["median_max_ratio"] == pytest.approx(1.5)
    h = s["sigma_honesty"]["ekf"]["smooth/gnss"]["heading"]
    assert h["samples"] == 40 and h["inside_3sigma"] == pytest.approx(39 / 40)
    assert h["rms_z"] == pytest.approx(math.sqrt(60.0 / 40.0))


def test_turbulent_gusts_do_not_make_the_ekf_sure_of_its_heading():
    """Found by the per-run ANEES band (tuning seed 100; c172x, book-mems, random-2049873757,
    light turbulence, a cruise with +-3 deg of roll): the sideslip row took the gusts' lateral
    air velocity (the wind states hold its mean) for white noise at 1 Hz, while heading and
    crosswind are told apart only by a few degrees of heading change.  The ekf's heading was
    beyond 3 of its sigma in 19.7 % of the run (ANEES 14.2 above its band).  Counting the
    gusts' variance as correlated over L / V (sideslip_gust_length_m, MIL-F-8785C's 533 m):
    9.2 % (bound 12 %), heading RMS in the turns 1.84 -> 1.32 deg (bound 1.5) and in the
    maneuvers 1.43 -> 0.82 (bound 1.0); with the old rule (length 0) the share was back above
    15 %.  Since the filter learns the receiver's velocity noise (testbed/nav/receiver_noise.py)
    the rule gave 5.5 %, 1.15 and 0.60 deg, the old rule 13.3 %, 1.65 and 1.16 deg; and since
    the generator draws no climbing spiral in turbulence the mission is another one (same
    seed, light turbulence): the rule 8.7 %, 0.85 and 0.95 deg, the old rule 16.1 %, 1.25 and
    1.08 deg.  The old rule's share fails the claim's bound.  Only the ekf navigates (its
    figures do not depend on the other platforms)."""
    import dataclasses

    from testbed.nav.navigator import navigate
    from testbed.pipeline import run_mission
    from testbed.scoring import nav_errors, truth_at
    r = run_mission("random-2049873757", aircraft="c172x", imu="book-mems", seed=100,
                    flight_seed=0)
    st = r.streams
    out = {}
    for length in (533.0, 0.0):
        cfg = dataclasses.replace(r.config, platforms=("ekf",), master=False,
                                  params={"ekf": {"sideslip_gust_length_m": length}})
        run = navigate(st["imu"], st["gnss"], st["baro"], cfg, airspeed=st.get("airspeed"),
                       mag=st.get("mag"))
        k0 = run.row0
        tr = truth_at(r.truth, run.t_s[k0:])
        sol = run.solutions["ekf"]
        e = np.abs(nav_errors(tr, sol.lat_rad[k0:], sol.lon_rad[k0:], sol.alt_m[k0:],
                              sol.v_n_mps[k0:], sol.q_nb[k0:]).rpy_rad[:, 2])
        s = np.asarray(run.sigmas["ekf"][k0:, 2], float)
        mode = tr["mode"].astype(str).to_numpy()
        rms = {m: math.degrees(math.sqrt(np.mean(e[mode == m] ** 2))) for m in ("turn", "maneuver")}
        out[length] = (float(np.mean(e > 3.0 * s)), rms)
    print({k: (round(v[0], 3), {m: round(x, 2) for m, x in v[1].items()}) for k, v in out.items()})
    share, rms = out[533.0]
    assert share < 0.12 and rms["turn"] < 1.5 and rms["maneuver"] < 1.0
    assert out[0.0][0] > 0.12


def test_independent_draws_give_every_run_its_own_sensor_seed():
    """``battery_groups(..., independent=True)``: each (seed, mission, airframe) its own sensor
    seed, the same on every call (a fixed SeedSequence of CRC-32 keys: 676545364 for seed 3,
    random-2717633725, c172x), none shared between two runs of the battery; without it the
    given seeds, shared by every mission."""
    kw = dict(n_missions=3, minutes=(8.0, 30.0), aircraft=["c172x", "tb-uav"],
              imus=["book-mems", "industrial-mems"], seeds=[3, 4], committed=False, base_seed=43)
    g = B.battery_groups(**kw, independent=True)
    again = B.battery_groups(**kw, independent=True)
    assert g == again
    assert B.run_seed(3, "random-2717633725", "c172x") == 676545364
    per_run = {(m, ac, s) for m, ac, cells in g for _, s in cells}
    assert len(per_run) == 3 * 2 * 2                    # missions x airframes x seeds
    assert len({s for _, _, s in per_run}) == len(per_run)
    shared = B.battery_groups(**kw)
    assert {s for _, _, cells in shared for _, s in cells} == {3, 4}
