"""The master filter on real flights: continuity of its output, its mode decisions against
the truth labels, and its combination against the single platforms.

One navigator run per (mission, grade) here (sensor seed 1, 1 Hz standalone GNSS), shared
with the score's reference test through conftest's ``navigated`` (the runs are not to be
changed in place: copy them); the flights come from the session's truth cache.  Bounds and why:

* continuity: the issue's 0.05 deg between consecutive samples, measured on the master's
  *error* (q_master q_truth^-1), so the aircraft's own motion does not count;
* mode detection >= 90 % of the flight time through MASTER_MODE_MAPPING;
* in every truth mode, the master's roll and pitch RMS <= 1.2 x the best single
  platform's, means over the scoring seeds 1-5 (industrial-mems maneuvering);
* in a 120 s outage on a straight smooth leg, the master's level RMS is no worse than
  1.1 x the better of its two sources there (P1 and the coasting ekf): it picks by sigma.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import CRUISE_OUTAGE_RUN, MANEUVERING_RUN, navigate_flight
from testbed.rotations import quat_conj, quat_mult, quat_to_rotvec
from testbed.scoring import nav_errors

SINGLE = ("schuler", "self_damped", "gnss_damped", "ekf", "scalar")


@pytest.fixture(scope="module")
def maneuvering(navigated):
    return navigated.get(*MANEUVERING_RUN)


@pytest.fixture(scope="module")
def cruise_outage(navigated):
    return navigated.get(*CRUISE_OUTAGE_RUN)


@pytest.mark.parametrize("case", ["maneuvering", "cruise_outage"])
def test_master_output_has_no_steps(case, request):
    truth, run, _ = request.getfixturevalue(case)
    r0 = run.row0
    qm = run.solutions["master"].q_nb[r0:]
    qt = truth[["qw", "qx", "qy", "qz"]].to_numpy()[r0:]
    err = quat_mult(qm, quat_conj(qt))
    step = np.degrees(np.linalg.norm(quat_to_rotvec(quat_mult(err[1:], quat_conj(err[:-1]))), axis=1))
    assert np.max(step) <= 0.05


@pytest.mark.parametrize("case", ["maneuvering", "cruise_outage"])
def test_mode_detection_accuracy(case, request):
    _, _, score = request.getfixturevalue(case)
    assert score["mode_detection"]["accuracy"] >= 0.90


def test_master_level_within_1p2_of_best_per_mode(flights, maneuvering):
    """The multiplatform claim, per truth mode: the mean over the scoring seeds 1-5 of the
    master's roll and pitch RMS against the best single platform's mean (one seed alone can
    favour a platform the master cannot know is better), within 1.2x: the robustness
    issue's bound.  (The issue-4 master claimed 1.1x on a different platform set; with the
    recovering, sideslip-aided ekf the best platform in a climb or descent is now ekf,
    scalar or gnss_damped by a few percent, whom the predicted sigmas do not rank: measured
    1.02-1.11x.  The per-component master is issue 13's.)"""
    scores = [maneuvering[2]] + [navigate_flight(flights, "maneuvering", "industrial-mems", seed=s)[2]
                                 for s in (2, 3, 4, 5)]
    ratios = {}
    for mode in scores[0]["modes"]:
        for axis in ("roll", "pitch"):
            mean = {p: np.mean([sc["modes"][mode][p][f"{axis}_rms_deg"] for sc in scores])
                    for p in SINGLE + ("master",)}
            ratios[(mode, axis)] = mean["master"] / min(mean[p] for p in SINGLE)
    print("master / best platform, 5-seed means:", {f"{m}/{a}": round(r, 3) for (m, a), r in ratios.items()})
    assert max(ratios.values()) <= 1.2, ratios


def test_outage_level_source(cruise_outage):
    truth, run, _ = cruise_outage
    r0 = run.row0
    t = truth["t_s"].to_numpy()[r0:]
    k = (t >= 1000.0) & (t < 1120.0)
    rms = {}
    for p in ("self_damped", "ekf", "master"):
        s = run.solutions[p]
        e = nav_errors(truth.iloc[r0:].reset_index(drop=True), s.lat_rad[r0:], s.lon_rad[r0:],
                       s.alt_m[r0:], s.v_n_mps[r0:], s.q_nb[r0:])
        rms[p] = float(np.sqrt(np.mean(e.rpy_rad[k, 0] ** 2 + e.rpy_rad[k, 1] ** 2)))
    assert run.mode[r0:][k].tolist().count("smooth") > 0.9 * k.sum()
    assert rms["master"] <= 1.1 * min(rms["self_damped"], rms["ekf"])


def _rerun_master(run):
    """The run with its master recomputed (platform solutions as they are now)."""
    from testbed.nav.master import run_master
    run.solutions.pop("master", None)
    run.sigmas.pop("master", None)
    run_master(run)
    return run


def test_master_leaves_a_failed_ekf(maneuvering):
    """The EKF is a platform like the others: made to fail (its position 500 m north, its
    heading 30 deg off from t = 200 s, its own health saying nothing), the master leaves it
    on the other platforms' disagreement within 5 s, stays within 15 m of the truth and
    2 deg of its heading, and its output moves by no more than the rate limits beyond the
    motion (no step) when it switches."""
    import copy

    from testbed import earth
    from testbed.rotations import quat_from_euler, euler_from_quat
    truth, run0, _ = maneuvering
    run = copy.deepcopy(run0)
    r0 = run.row0
    t = run.t_s
    k = t >= 200.0
    ekf = run.solutions["ekf"]
    R_N, _ = earth.radii(ekf.lat_rad[k])
    ekf.lat_rad[k] += 500.0 / (R_N + ekf.alt_m[k])
    r, p, y = euler_from_quat(ekf.q_nb[k])
    ekf.q_nb[k] = quat_from_euler(r, p, y + np.radians(30.0))
    _rerun_master(run)
    s = run.solutions["master"]
    e = nav_errors(truth.iloc[r0:].reset_index(drop=True), s.lat_rad[r0:], s.lon_rad[r0:],
                   s.alt_m[r0:], s.v_n_mps[r0:], s.q_nb[r0:])
    after = t[r0:] >= 205.0
    print(f"failed ekf: master horizontal max {e.pos_h_m[after].max():.1f} m, heading max "
          f"{np.degrees(np.abs(e.rpy_rad[after, 2])).max():.2f} deg, ekf excluded "
          f"{run.info['master']['excluded_share']['ekf']:.2f} of the run")
    assert e.pos_h_m[after].max() < 15.0
    assert np.degrees(np.abs(e.rpy_rad[after, 2])).max() < 2.0
    assert run.info["master"]["excluded_share"]["ekf"] > 0.5
    # no step: consecutive master positions differ from the truth's by <= the limit + margin
    d = np.diff(e.pos_ned_m, axis=0)
    assert np.abs(d).max() <= 0.2 + 0.05


def test_master_leaves_a_platform_that_reports_a_reset(maneuvering):
    """A platform whose own monitor says it reset itself (health 2) gets no weight while it
    says so."""
    import copy
    truth, run0, _ = maneuvering
    run = copy.deepcopy(run0)
    t = run.t_s
    run.health["scalar"][(t >= 300.0) & (t < 400.0)] = 2
    _rerun_master(run)
    base = copy.deepcopy(run0)
    base.health["scalar"][:] = 0
    _rerun_master(base)
    w_flag = run.info["master"]["weights_position"]["scalar"]
    w_free = base.info["master"]["weights_position"]["scalar"]
    span = ((t >= 300.0) & (t < 400.0)).sum() / (len(t) - run.row0)
    print(f"scalar position weight: {w_flag:.3f} flagged, {w_free:.3f} free; flagged share {span:.2f}")
    assert w_flag < w_free * (1.0 - 0.8 * span)


def test_fault_exclusion_needs_accusers_that_know_better():
    """The platform fault detector convicts a platform only on better knowledge than its
    own: the figures of tuning seed 100 (tb-aero, book-mems; heading, deg), where the
    GNSS-velocity heading reference (18 deg sigma, 80 deg off) and ``scalar`` reset onto it
    (27 deg sigma, 100 deg off) outvoted an ``ekf`` 3 deg off with a 3.6 deg sigma.  The
    same vague witnesses still convict a precise platform that is off beyond any honest pair
    of sigmas (8 combined), and two precise witnesses convict a precise one 30 deg off."""
    from testbed.nav.master import _fault_exclusion
    d = np.radians

    def convicts(vals, sigs, **kw):
        x = d(np.array(vals, float))[:, None, None]
        s = d(np.array(sigs, float))[:, None]
        return _fault_exclusion(x, s, np.ones_like(s, bool), 4.0, d(5.0), **kw)[:, 0]

    liars = ([0.0, 27.9, 27.1, -15.7, -95.3, -73.3], [3.6, 37.5, 78.1, 19.8, 26.1, 18.3])
    assert convicts(*liars)[0]                                       # the old rule convicted it
    assert not convicts(*liars, precision_ratio=2.0, sure_gate=8.0).any()
    far = ([0.0, 500.0, 500.0, 470.0, 400.0, 420.0], liars[1])
    assert convicts(*far, precision_ratio=2.0, sure_gate=8.0)[0]
    precise = ([30.0, 0.0, 0.5, -1.0], [0.3, 2.0, 3.0, 4.0])
    assert convicts(*precise, precision_ratio=2.0, sure_gate=8.0).tolist() == [True, False, False, False]



def test_sources_that_share_one_error_are_one_witness():
    """Heading figures of tuning seed 100 (c172x, book-mems, random-2049873757, 67 s into a
    wobbly cruise; deg, offsets from the ekf): the three free-inertial platforms integrate one
    gyro (30 deg off together, sigma 44), scalar and the GNSS-velocity reference see the
    heading through the same GNSS velocity (89 and 107 deg off, sigmas 6.4 and 14.7).
    Counted as six witnesses they convict the ekf (0 at a 2.4 deg sigma, truly 5 deg off);
    as the three witnesses they are, the ekf stands.  A convicted group convicts each
    member."""
    from testbed.nav.master import WITNESS_GROUPS, _collapse, _expand, _fault_exclusion, _witnesses
    d = np.radians
    names = ["ekf", "schuler", "self_damped", "gnss_damped", "scalar", "gnss_velocity_heading"]
    vals, sigs = [0.0, -29.8, -30.1, -30.1, -89.3, -107.1], [2.4, 43.9, 43.9, 43.9, 6.4, 14.7]
    x = d(np.array(vals))[:, None, None]
    s = d(np.array(sigs))[:, None]
    v = np.ones_like(s, bool)
    args = (4.0, d(5.0), 2.0, 8.0, 2.5)
    assert _fault_exclusion(x, s, v, *args)[0, 0]                   # counted apart: convicted
    wit = _witnesses(names, WITNESS_GROUPS["heading"])
    assert sorted(map(len, wit)) == [1, 2, 3]
    assert not _expand(_fault_exclusion(*_collapse(x, s, v, wit), *args), wit, v).any()
    # the members speak through the most precise one, and share its conviction
    xw, sw, vw = _collapse(x, s, v, wit)
    k = next(i for i, m in enumerate(wit) if names.index("scalar") in m)
    assert sw[k, 0] == pytest.approx(d(6.4)) and xw[k, 0, 0] == pytest.approx(d(-89.3))
    out_w = np.zeros((len(wit), 1), bool)
    out_w[k] = True
    assert _expand(out_w, wit, v)[:, 0].tolist() == [False, False, False, False, True, True]


def test_one_precise_accuser_beside_vague_ones_convicts_nobody():
    """The fault detectors need two sources that each, on their own, see the accused off:
    an ekf at a 0.8 deg sigma, scalar 13 deg from it at 1.1 deg, the free-inertial platforms
    28 deg from it at 63 deg (tuning seed 100, c172x, book-mems, 1220 s).  It is scalar's word
    against the ekf's: neither the instantaneous test (with ``accuse_gate``) nor the drift
    detector (with 2 accusers) convicts, where before the drift detector did within 25 s; a
    second precise source beside scalar convicts it in both."""
    from testbed.nav.master import _drift_exclusion, _fault_exclusion
    d = np.radians
    t = np.arange(0.0, 120.0, 0.05)
    m = len(t)
    vals, sigs = [0.0, -13.0, -28.0], [0.8, 1.1, 63.0]
    x = np.repeat(d(np.array(vals))[:, None, None], m, axis=1)
    s = np.repeat(d(np.array(sigs))[:, None], m, axis=1)
    v = np.ones_like(s, bool)
    inst = dict(gate=4.0, floor=d(5.0), precision_ratio=2.0, sure_gate=8.0)
    assert _fault_exclusion(x[:, :1], s[:, :1], v[:, :1], **inst)[:, 0].any()
    assert not _fault_exclusion(x[:, :1], s[:, :1], v[:, :1], accuse_gate=2.5, **inst).any()
    assert _drift_exclusion(x, s, v, t, 2.5, 25.0, d(5.0), 2.0)[0, -1]
    assert not _drift_exclusion(x, s, v, t, 2.5, 25.0, d(5.0), 2.0, accusers=2).any()
    x2 = np.concatenate([x, x[1:2] + d(1.0)], axis=0)              # a second precise witness
    s2 = np.concatenate([s, s[1:2]], axis=0)
    v2 = np.ones_like(s2, bool)
    assert _fault_exclusion(x2[:, :1], s2[:, :1], v2[:, :1], accuse_gate=2.5, **inst)[0, 0]
    assert _drift_exclusion(x2, s2, v2, t, 2.5, 25.0, d(5.0), 2.0, accusers=2)[0, -1]


def test_drift_detector_sums_a_persistent_disagreement():
    """The CUSUM of the squared normalized disagreement (k = 2, h = 25 s sigma^2, cap 2h) on
    four platforms at 20 Hz, sigma 1 deg each: one sits 3 combined sigma off the others from
    t = 10 s to 40 s, then 1 combined sigma.  Analytic: convicted from 10 + h / (9 - k^2) =
    15 s, readmitted (2h - h) / (k^2 - 1) = 8.33 s after it comes back within k (at once when
    within the floor); the others (z well under k) never; one 1.9 combined sigma off for
    ever, never."""
    from testbed.nav.master import _drift_exclusion
    t = np.arange(0.0, 60.0, 0.05)
    m = len(t)
    s = np.radians(np.ones((4, m)))
    # combined sigma of one against the other three: hypot(1, 1/sqrt(3)) deg
    sc = np.hypot(1.0, 1.0 / np.sqrt(3.0))
    x = np.zeros((4, m, 1))
    on = (t >= 10.0) & (t < 40.0)
    x[0, on, 0] = np.radians(3.0 * sc)
    x[0, t >= 40.0, 0] = np.radians(1.0 * sc)
    out = _drift_exclusion(x, s, np.ones((4, m), bool), t, 2.0, 25.0, 0.0)
    first = t[np.argmax(out[0])]
    last = t[np.flatnonzero(out[0])[-1]]
    assert first == pytest.approx(15.0, abs=0.1)
    assert last == pytest.approx(40.0 + 25.0 / 3.0, abs=0.1)       # to a row of the grid
    assert not out[1:].any()
    # back within the floor: readmitted at once, whatever the sum
    assert not _drift_exclusion(x, s, np.ones((4, m), bool), t, 2.0, 25.0, np.radians(2.0 * sc))[0, t >= 40.0].any()
    x[0, :, 0] = np.radians(1.9 * sc)
    assert not _drift_exclusion(x, s, np.ones((4, m), bool), t, 2.0, 25.0, 0.0).any()

@pytest.mark.parametrize("vehicle", ["multirotor", "fixed-wing"])
def test_a_hovering_multirotor_is_hover_not_ground(vehicle):
    """issue 14 point 6: the master called a hovering copter ``ground`` for 90 % of a flight.
    A multirotor slower than ground_speed_mps is ``hover`` once it is hover_height_m above
    the lowest height it has been at (20 s on the ground, a climb to 6 m, 55 s of hover, a
    descent back); a fixed wing never hovers (a landing on a higher field is ground)."""
    import types

    from testbed.nav.master import CLASSES, MasterConfig, detect_modes
    from testbed.nav.strapdown import NavSolution
    rate, dur = 200.0, 100.0
    t = np.arange(0.0, dur, 1.0 / rate)
    n = len(t)
    dv = np.zeros((n, 3))
    dv[:, 2] = -9.81 / rate                            # at rest or hovering: f = -g along z
    run = types.SimpleNamespace(t_s=t, row0=10, dtheta_rad=np.zeros((n, 3)), dv_mps=dv,
                                gnss_avail_t_s=np.arange(0.0, dur, 1.0), info={"vehicle": vehicle})
    alt = np.interp(t, [0.0, 20.0, 25.0, 80.0, 85.0, dur], [400.0, 400.0, 406.0, 406.0, 400.0, 400.0])
    ref = NavSolution(t, np.full(n, np.radians(47.0)), np.full(n, np.radians(8.0)), alt, np.zeros((n, 3)),
                      np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)))
    code, feat = detect_modes(run, ref, MasterConfig())
    name = np.array(CLASSES + ("none",))[np.where(code >= 0, code, len(CLASSES))]
    want_air = "hover" if vehicle == "multirotor" else "ground"
    assert (name[(t > 1.0) & (t < 20.0)] == "ground").all()
    assert (name[(t > 25.0) & (t < 80.0)] == want_air).all()
    assert (name[t > 86.0] == "ground").all()
