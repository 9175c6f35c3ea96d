"""Scalar adaptive estimation platform (appendix B): analytic steady states at rest, drift
estimation, outage behaviour, and a real maneuvering flight against truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed import earth
from testbed.nav.alignment import ImuPrior
from testbed.nav.navigator import Compensation, Context, NavConfig, navigate
from testbed.nav.platforms.base import Block, Fix, InitState
from testbed.nav.platforms.scalar import ScalarPlatform
from testbed.rotations import euler_from_quat, quat_conj, quat_from_euler, quat_mult, quat_to_rotvec

from helpers import stationary_increments

DPH = math.radians(1.0) / 3600.0            # 1 deg/h in rad/s


# ---------------------------------------------------------------------------------------
# synthetic: a stationary IMU at 45 deg latitude, perfect GNSS at rest
# ---------------------------------------------------------------------------------------

LAT, LON, H = math.radians(45.0), math.radians(8.0), 500.0
RATE = 50.0
YAW = math.radians(30.0)
B_X = 0.02                                   # accelerometer bias on body x [m/s^2]
W_STEP = 20.0 * DPH                          # gyro drift step on body y from T_STEP
T_STEP, T_END = 600.0, 1800.0


def _drive(t, dth, dv, outage=(np.inf, np.inf)):
    """Run a ScalarPlatform over the streams the way the navigator does: 1 s blocks, a fix
    at the end of each (valid 0.11 s earlier, at rest, sigmas as a receiver reports them),
    none in [outage).  Returns (platform, per-block records)."""
    prior = ImuPrior(accel_bias_mps2=0.02, gyro_bias_radps=50.0 * DPH,
                     gyro_bias_instability_radps=5.0 * DPH)
    ctx = Context(t, dth, dv, Compensation(), NavConfig(prior=prior), np.zeros(3), "j2",
                  np.full(3, 0.05), prior)
    q = quat_from_euler(0.0, 0.0, YAW)
    init = InitState(0, LAT, LON, H, np.zeros(3), q, np.radians([0.3, 0.3, 1.0]),
                     np.full(3, 0.1), np.full(3, 3.0))
    p = ScalarPlatform(init, t, ctx)
    rec = []
    a, step = 0, int(RATE)
    for b in range(step, len(t), step):
        blk = Block(a, b, t[a:b + 1], dth[a:b + 1], dv[a:b + 1], np.full(b - a + 1, H))
        p.advance(blk)
        if not outage[0] <= t[b] < outage[1]:
            p.aid([Fix(t[b] - 0.11, t[b], LAT, LON, H, np.zeros(3), np.full(3, 3.0),
                       np.full(3, 0.05))], blk)
        p.report(blk)
        rec.append((t[b], p.d_b[1], p.sd.corr.copy(), p.info["fixes"]))
        a = b
    return p, rec


@pytest.fixture(scope="module")
def at_rest():
    """Accelerometer bias B_X from the start, a body-y gyro drift step W_STEP at T_STEP."""
    n = int(T_END * RATE) + 1
    t = np.arange(n) / RATE
    q = quat_from_euler(0.0, 0.0, YAW)
    dth, dv = stationary_increments(LAT, H, q, n, 1.0 / RATE)
    dv[1:, 0] += B_X / RATE
    dth[int(T_STEP * RATE) + 1:, 1] += W_STEP / RATE
    p, rec = _drive(t, dth, dv)
    roll, pitch, _ = euler_from_quat(p.sol.q_nb[1:])
    return t[1:], roll, pitch, p, rec


def test_tilt_settles_at_B_over_g(at_rest):
    """With a perfect GNSS at rest the velocity-error rate is -g Phi + B: the platform zeroes
    it, so the level settles at the analytic B/g (pitch, for a body-x bias, whatever the
    heading), here 420.7 arcsec.  Tolerance 1 % of B/g (4 arcsec); measured 1 arcsec after
    600 s.  The roll stays below 1 % of it."""
    t, roll, pitch, _, _ = at_rest
    g = float(earth.gravity_j2_n(LAT, H)[2])
    k = np.searchsorted(t, T_STEP - 1.0)
    assert abs(pitch[k] - B_X / g) < 0.01 * B_X / g
    assert abs(roll[k]) < 0.01 * B_X / g


def test_gyro_drift_step_is_estimated(at_rest):
    """A 20 deg/h body-y drift step at 600 s: the tilt leaves B/g (the drift turns the
    platform at 20 arcsec/s before the tilt-rate filter sees it), peaks below 0.06 deg
    (measured 0.044) and returns: 1200 s after the step it is back within 1 % of B/g
    (measured 0.03 %), the drift estimate within 2 % of the step (measured 0.2 %), where
    without the drift filter the tilt filter alone would hold a lag of w dt / K."""
    t, roll, pitch, p, rec = at_rest
    g = float(earth.gravity_j2_n(LAT, H)[2])
    after = t > T_STEP
    dev = np.abs(pitch[after] - B_X / g)
    assert math.radians(0.01) < dev.max() < math.radians(0.06)
    assert abs(pitch[-1] - B_X / g) < 0.01 * B_X / g
    assert abs(p.d_b[1] - W_STEP) < 0.02 * W_STEP
    # before the step the drift estimate stayed near zero (< 1 deg/h)
    d_before = np.array([r[1] for r in rec if r[0] < T_STEP and r[0] > 300.0])
    assert np.max(np.abs(d_before)) < 1.0 * DPH


def test_outage_holds_drift_and_stops_corrections():
    """In a GNSS outage only the drift compensation runs: corr[3:6] (velocity) is zero and
    corr[0:3] is the held drift estimate rotated to n (-C_nb d_b, constant at rest); the
    drift estimate does not change; after the outage the fixes are used again."""
    T = 500.0
    n = int(T * RATE) + 1
    t = np.arange(n) / RATE
    q = quat_from_euler(0.0, 0.0, YAW)
    dth, dv = stationary_increments(LAT, H, q, n, 1.0 / RATE)
    dth[1:, 0] += 30.0 * DPH / RATE              # a body-x drift the platform learns first
    p, rec = _drive(t, dth, dv, outage=(300.0, 400.0))
    inside = [r for r in rec if 302.0 <= r[0] < 400.0]
    d_in = np.array([r[1] for r in inside])
    corr_in = np.array([r[2] for r in inside])
    assert np.all(corr_in[:, 3:] == 0.0)
    assert np.ptp(d_in) == 0.0
    assert np.linalg.norm(corr_in[0, :3]) > 20.0 * DPH     # it is the ~30 deg/h drift
    # constant up to the slow attitude drift of the free platform (1e-6 relative)
    assert np.ptp(corr_in[:, :3], axis=0).max() < 1e-4 * np.linalg.norm(corr_in[0, :3])
    fixes = [r[3] for r in rec]
    assert fixes[-1] - fixes[int(400 - 1)] >= 95         # aided again after the outage


# ---------------------------------------------------------------------------------------
# synthetic: the shared compensation (the EKF's bias feedback) changed under the platform
# ---------------------------------------------------------------------------------------

def _drive_comp(t, dth_raw, dv_raw, prior, steps, **params):
    """Like :func:`_drive`, with the navigator's shared compensation: each block's increments
    are compensated with ``ctx.comp``, and at the tick covering each step time ts of
    ``steps`` [(ts, d_b_g, d_b_a)] the compensation changes after the block's increments
    were formed (where the EKF's feedback comes in a run).  Returns the platform."""
    dth = np.zeros_like(dth_raw)
    dv = np.zeros_like(dv_raw)
    comp = Compensation()
    ctx = Context(t, dth, dv, comp, NavConfig(prior=prior), np.zeros(3), "j2",
                  np.full(3, 0.05), prior)
    q = quat_from_euler(0.0, 0.0, YAW)
    init = InitState(0, LAT, LON, H, np.zeros(3), q, np.radians([0.3, 0.3, 1.0]),
                     np.full(3, 0.1), np.full(3, 3.0))
    p = ScalarPlatform(init, t, ctx, **params)
    a, step = 0, int(RATE)
    for b in range(step, len(t), step):
        comp.apply(np.full(b - a, 1.0 / RATE), dth_raw[a + 1:b + 1], dv_raw[a + 1:b + 1],
                   dth[a + 1:b + 1], dv[a + 1:b + 1])
        for ts, d_bg, d_ba in steps:
            if t[a] < ts <= t[b]:
                comp.add(t[b], np.asarray(d_bg, float), np.asarray(d_ba, float))
        blk = Block(a, b, t[a:b + 1], dth[a:b + 1], dv[a:b + 1], np.full(b - a + 1, H))
        p.advance(blk)
        p.aid([Fix(t[b] - 0.11, t[b], LAT, LON, H, np.zeros(3), np.full(3, 3.0),
                   np.full(3, 0.05))], blk)
        p.report(blk)
        a = b
    return p


@pytest.mark.parametrize("k_gate", [0.0, 2.0])
def test_shared_gyro_compensation_step_leaves_solution_unchanged(k_gate):
    """A static IMU with an uncalibrated MEMS gyro bias (2, -1, 1 deg/s body) and the shared
    compensation stepped by 90 % of it at 5 s and the rest at 60 s, as the EKF does on
    book-mems: this platform's drift estimate is its own (d_b + b_g unchanged), so its
    solution is the one without the steps to first order.  Roll and pitch within 0.1 deg
    of it over 300 s (measured 0.06; the transients themselves reach 5 deg), heading, which
    nothing observes at rest, within 0.5 deg (0.21), the same number of drift updates.  Before the fix the manoeuvre
    gate read the 5 s step as a rotation of about twice the bias (it compared the
    old-compensation block with the new d_b), held the drift learning off for 10 s, and the
    roll differed by 1.4-4.4 deg (on book-mems flights with the EKF the platform diverged to
    50-100 deg RMS).  The bare rate gate (k_gate = 0) shows it; the default gate, raised by
    the drift's sigma, hides such a step early in a run, not the bookkeeping."""
    T = 300.0
    n = int(T * RATE) + 1
    t = np.arange(n) / RATE
    q = quat_from_euler(0.0, 0.0, YAW)
    dth, dv = stationary_increments(LAT, H, q, n, 1.0 / RATE)
    bg = np.radians([2.0, -1.0, 1.0])
    dth[1:] += bg / RATE
    prior = ImuPrior(accel_bias_mps2=0.1, gyro_bias_radps=math.radians(1.1),
                     gyro_bias_instability_radps=math.radians(0.03))
    pa = _drive_comp(t, dth, dv, prior, [], k_gate=k_gate)
    pb = _drive_comp(t, dth, dv, prior, [(5.0, 0.9 * bg, np.zeros(3)),
                                         (60.0, 0.1 * bg, np.zeros(3))], k_gate=k_gate)
    ea = np.array(euler_from_quat(pa.sol.q_nb[1:]))
    eb = np.array(euler_from_quat(pb.sol.q_nb[1:]))
    d = np.abs(np.remainder(ea - eb + math.pi, 2.0 * math.pi) - math.pi)
    assert np.max(np.abs(ea[:2])) > math.radians(1.0)      # a real transient, not a no-op
    assert d[0].max() < math.radians(0.1) and d[1].max() < math.radians(0.1)
    assert d[2].max() < math.radians(0.5)
    assert pa.info["drift_updates"] == pb.info["drift_updates"]
    np.testing.assert_allclose(np.array(pb.d_b) + pb.ctx.comp.b_g, pa.d_b,
                               atol=math.radians(0.05))


def test_shared_accel_compensation_step_moves_level_to_the_new_floor():
    """The accelerometer part moves the apparent tilt: with the body-x bias B_X and the
    shared compensation stepped by B_X at 600 s, the pitch leaves B/g for the new floor 0
    without overshoot (between -2 % and 100 % of B/g after the step; measured -1.2 %, the
    wrong sign of the bookkeeping gives 198 %) and ends within 1 % of B/g of it; the
    velocity error stays below 0.03 m/s (0.012; no bookkeeping 0.07, wrong sign 0.14)."""
    T = 1200.0
    n = int(T * RATE) + 1
    t = np.arange(n) / RATE
    q = quat_from_euler(0.0, 0.0, YAW)
    dth, dv = stationary_increments(LAT, H, q, n, 1.0 / RATE)
    dv[1:, 0] += B_X / RATE
    prior = ImuPrior(accel_bias_mps2=0.02, gyro_bias_radps=50.0 * DPH,
                     gyro_bias_instability_radps=5.0 * DPH)
    p = _drive_comp(t, dth, dv, prior, [(600.0, np.zeros(3), np.array([B_X, 0.0, 0.0]))])
    _, pitch, _ = euler_from_quat(p.sol.q_nb[1:])
    g = float(earth.gravity_j2_n(LAT, H)[2])
    tt = t[1:]
    assert abs(pitch[np.searchsorted(tt, 599.0)] - B_X / g) < 0.01 * B_X / g
    after = tt > 600.0
    assert -0.02 * B_X / g < pitch[after].min() and pitch[after].max() < B_X / g
    assert abs(pitch[-1]) < 0.01 * B_X / g
    assert np.abs(p.sol.v_n_mps[1:][after]).max() < 0.03


# ---------------------------------------------------------------------------------------
# a real flight: maneuvering on c172x, industrial MEMS, single-point GNSS
# ---------------------------------------------------------------------------------------

SEED = 1


def _scalar_run(truth, streams, grade, **params):
    cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade, platforms=("scalar",),
                    master=False, params={"scalar": params} if params else {})
    run = navigate(streams["imu"], streams["gnss"], streams["baro"], cfg)
    from testbed.scoring import nav_errors
    sol = run.solutions["scalar"]
    r0 = run.row0 + 1
    e = nav_errors(truth.iloc[r0:], sol.lat_rad[r0:], sol.lon_rad[r0:], sol.alt_m[r0:],
                   sol.v_n_mps[r0:], sol.q_nb[r0:])
    return run, r0, e


@pytest.fixture(scope="module")
def flight(flights):
    from testbed.sensors.gnss import GNSS_SPECS
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import SensorSuite, sense
    truth, _ = flights.get("maneuvering", "c172x")
    grade = load_grade("industrial-mems")
    streams, errors = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=SEED)
    run, r0, e = _scalar_run(truth, streams, grade)
    return truth, streams, errors, grade, run, r0, e


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _level_floor(errors, g=9.81):
    """The level error no GNSS-velocity scheme removes: the accelerometer error at level
    flight (bias + the z-column of the error matrix times f_z = -g) over g: roll -b_y/g,
    pitch +b_x/g."""
    a = errors["imu"]["accel"]
    b = np.array(a["bias_fixed"]) + np.array(a["bias_rtr"]) + np.array(a["bias_in_run_initial"])
    m = np.array(a["error_matrix"])
    return -(b[1] - g * m[1, 2]) / g, (b[0] - g * m[0, 2]) / g


def test_flight_level_is_the_accelerometer_floor(flight):
    """In the cruise rows after the manoeuvres (t > 300 s) the mean roll and pitch errors are
    the analytic -b_y/g and b_x/g of the realized accelerometer errors (seed 1: -0.099 and
    0.105 deg) within 0.04 deg (measured 0.015 and 0.001; over seeds 1-10 at most 0.016)."""
    truth, _, errors, _, run, r0, e = flight
    roll0, pitch0 = _level_floor(errors)
    t = truth["t_s"].to_numpy()[r0:]
    sel = (t > 300.0) & (truth["mode"].to_numpy()[r0:] == "cruise")
    assert sel.sum() > 10000
    assert abs(e.rpy_rad[sel, 0].mean() - roll0) < math.radians(0.04)
    assert abs(e.rpy_rad[sel, 1].mean() - pitch0) < math.radians(0.04)


def test_flight_accuracy(flight):
    """Whole run (air start at 7 s, uncalibrated 0.2 deg/s-class gyro biases, 45-60 deg
    turns, pull-ups).  Bounds, with the measured seed-1 figures and the worst of seeds 1-10:
    roll/pitch RMS about the accelerometer floor < 0.25 deg (0.13/0.17; worst 0.20/0.23: turn
    transients of the scalar filters, which keep no cross covariances); roll/pitch RMS
    < 0.35 deg (0.19/0.16; the floor itself is |B|/g ~ 0.17 deg 1-sigma for this grade, and
    seed 6 draws 0.6 deg of it); heading RMS < 1.2 deg (0.60; worst 0.67: it is observable
    only in horizontal acceleration and from the track rate in straight flight); horizontal
    position RMS < 3.5 m (1.41; worst 3.2: the receiver's 1.5 m / 600 s Gauss-Markov error
    passes any GNSS-following filter); velocity RMS per axis < 0.12 m/s (0.06/0.06)."""
    _, _, errors, _, run, r0, e = flight
    roll0, pitch0 = _level_floor(errors)
    assert _rms(e.rpy_rad[:, 0] - roll0) < math.radians(0.25)
    assert _rms(e.rpy_rad[:, 1] - pitch0) < math.radians(0.25)
    assert _rms(e.rpy_rad[:, 0]) < math.radians(0.35)
    assert _rms(e.rpy_rad[:, 1]) < math.radians(0.35)
    assert _rms(e.rpy_rad[:, 2]) < math.radians(1.2)
    assert _rms(e.pos_h_m) < 3.5
    assert _rms(e.vel_ned_mps[:, 0]) < 0.12 and _rms(e.vel_ned_mps[:, 1]) < 0.12


def test_flight_attitude_is_continuous(flight):
    """Corrections enter through the kernel's rate input, rate-limited: the attitude output's
    per-sample change exceeds the truth's by less than 0.01 deg (measured 0.006; the limit
    is 1 deg/s = 0.005 deg per 200 Hz sample)."""
    truth, _, _, _, run, r0, _ = flight
    q = run.solutions["scalar"].q_nb[r0:]
    qt = truth[["qw", "qx", "qy", "qz"]].to_numpy()[r0:]
    dq = np.linalg.norm(quat_to_rotvec(quat_mult(q[1:], quat_conj(q[:-1]))), axis=1)
    dqt = np.linalg.norm(quat_to_rotvec(quat_mult(qt[1:], quat_conj(qt[:-1]))), axis=1)
    assert np.max(dq - dqt) < math.radians(0.01)


def test_flight_predicted_sigma(flight):
    """The reported 1-sigma holds the errors: roll, pitch inside 3 sigma >= 99 % of the time
    (measured 100 %), heading >= 97 % (100 %; 91 % before its sigma kept the heading error
    the drift left and the floor of the turns), horizontal position >= 99 % (100 %).

    And it is not inflated: the RMS of error / sigma (1 for a consistent filter, 0.01 for a
    sigma 100x too large) measured roll 0.68, pitch 0.64, heading 0.90, north 0.36, east
    0.35 (the position sigma is the conservative one), bounded at 1/1.5 of that: a sigma
    1.5x larger than today's fails."""
    _, _, _, _, run, r0, e = flight
    sig = run.sigmas["scalar"][r0:]
    assert np.all(np.isfinite(sig))
    err, s = np.c_[e.rpy_rad, e.pos_ned_m[:, :2]], sig[:, [0, 1, 2, 6, 7]]
    inside = np.abs(err) < 3.0 * s
    share = inside.mean(axis=0)
    assert share[0] >= 0.99 and share[1] >= 0.99
    assert share[2] >= 0.97
    assert share[3] >= 0.99 and share[4] >= 0.99
    z_rms = np.sqrt(np.mean((err / s) ** 2, axis=0))
    assert np.all(z_rms >= np.array([0.68, 0.64, 0.90, 0.357, 0.349]) / 1.5), z_rms


def test_flight_low_sensitivity_to_the_model(flight):
    """The book's claim for scalar adaptive filters: low sensitivity to the model's noise
    statistics, thanks to the innovation-adapted gains.  Every process noise Q scaled by
    1/16 and by 16 (a factor 256 between the two): roll and pitch RMS change by less than
    10 % (measured 3.3 % at most), horizontal position RMS by less than 30 % (17 %)."""
    truth, streams, _, grade, _, _, e = flight
    base = [_rms(e.rpy_rad[:, 0]), _rms(e.rpy_rad[:, 1]), _rms(e.pos_h_m)]
    for qs in (1.0 / 16.0, 16.0):
        _, _, e2 = _scalar_run(truth, streams, grade, q_scale=qs)
        alt = [_rms(e2.rpy_rad[:, 0]), _rms(e2.rpy_rad[:, 1]), _rms(e2.pos_h_m)]
        assert abs(alt[0] / base[0] - 1.0) < 0.10
        assert abs(alt[1] / base[1] - 1.0) < 0.10
        assert abs(alt[2] / base[2] - 1.0) < 0.30


# ---------------------------------------------------------------------------------------
# a real flight with the EKF's bias feedback: maneuvering on c172x, book-mems (uncalibrated:
# gyro biases 1.1 deg/s per axis, 14 mg, 1 % scale factors, 10 mrad misalignment), seed 100
# ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def book_flight(flights):
    from testbed.scoring import nav_errors
    from testbed.sensors.gnss import GNSS_SPECS
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import SensorSuite, sense
    truth, _ = flights.get("maneuvering", "c172x")
    grade = load_grade("book-mems")
    streams, _ = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=100)
    cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade, platforms=("ekf", "scalar"),
                    master=False)
    run = navigate(streams["imu"], streams["gnss"], streams["baro"], cfg)
    sol = run.solutions["scalar"]
    r0 = run.row0 + 1
    e = nav_errors(truth.iloc[r0:], sol.lat_rad[r0:], sol.lon_rad[r0:], sol.alt_m[r0:],
                   sol.v_n_mps[r0:], sol.q_nb[r0:])
    return e, run.sigmas["scalar"][r0:]


def test_book_mems_with_ekf_feedback_holds_the_attitude(book_flight):
    """With the EKF moving the shared gyro compensation by 2.3 deg/s at its first fix, the
    platform is as good as alone (roll/pitch/heading RMS 0.99/0.96/1.9 deg; alone
    1.3/0.87/1.6): bounds 1.5 deg level, 5 deg heading.  Before it diverged, 37/57/100 deg
    (and, since the air alignment starts at 7 s, alone as well: its 3.2 deg/s drift read as
    a manoeuvre and was never learned)."""
    e, _ = book_flight
    assert _rms(e.rpy_rad[:, 0]) < math.radians(1.5)
    assert _rms(e.rpy_rad[:, 1]) < math.radians(1.5)
    assert _rms(e.rpy_rad[:, 2]) < math.radians(5.0)


def test_book_mems_predicted_sigma_is_honest(book_flight):
    """The master weights by the predicted sigma: roll, pitch and heading inside 3 sigma
    >= 97 % of the rows (measured 99.9/100/100 %; before 14/9/6 %), and not uselessly
    large: RMS error / RMS sigma between 0.3 and 1.5 (0.87/0.88/0.60)."""
    e, sig = book_flight
    assert np.all(np.isfinite(sig[:, :3]))
    share = np.mean(np.abs(e.rpy_rad) <= 3.0 * sig[:, :3], axis=0)
    assert np.all(share >= 0.97), share
    ratio = np.sqrt(np.mean(e.rpy_rad ** 2, axis=0) / np.mean(sig[:, :3] ** 2, axis=0))
    assert np.all((ratio > 0.3) & (ratio < 1.5)), ratio


def test_a_heading_knocked_60_deg_off_is_reset_onto_the_reference(flight, monkeypatch):
    """Fault injection: at the first fix after 200 s (maneuvering, c172x, industrial-mems,
    seed 1: turns follow) the platform's strapdown is turned 60 deg about the vertical while
    its heading filter still claims its sigma.  The GNSS-velocity heading reference, once
    confident while the platform's own heading sigma says it is lost, resets it: one reset,
    within 60 s of the fault (measured 10 s, by -52.6 deg: a maneuver follows), health 2 for
    the 30 s after it, and the heading within 5 deg of the truth from 30 s after the reset
    to the end (before: the scalar filter converged on its own over 60 s and stayed ~10 deg
    off, claiming 2 deg, for the rest of the flight)."""
    from testbed.nav.platforms import scalar as S
    truth, streams, _, grade, _, _, _ = flight
    hit = {}
    orig = S.ScalarPlatform.aid

    def aid(self, fixes, blk):
        if not hit and fixes and float(blk.t_s[-1]) > 200.0:
            hit["t"] = float(blk.t_s[-1])
            self.sd.rotate_n(np.array([0.0, 0.0, math.radians(60.0)]))
        return orig(self, fixes, blk)

    monkeypatch.setattr(S.ScalarPlatform, "aid", aid)
    cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade, platforms=("scalar",), master=False)
    run = navigate(streams["imu"], streams["gnss"], streams["baro"], cfg)
    ev = [(t, m) for t, m in run.info["events"].get("scalar", []) if "heading reset" in m]
    assert len(ev) == 1 and hit["t"] < ev[0][0] < hit["t"] + 60.0, (hit, ev)
    t_reset = ev[0][0]
    t = run.t_s
    h = np.asarray(run.health["scalar"])
    assert (h[(t > t_reset + 1.0) & (t < t_reset + 29.0)] == 2).all()
    assert (h[t > t_reset + 31.0] == 0).all()
    from testbed.scoring import nav_errors
    sol = run.solutions["scalar"]
    k = int(np.searchsorted(t, t_reset + 30.0))
    e = nav_errors(truth.iloc[k:], sol.lat_rad[k:], sol.lon_rad[k:], sol.alt_m[k:],
                   sol.v_n_mps[k:], sol.q_nb[k:])
    assert np.degrees(np.abs(e.rpy_rad[:, 2])).max() < 5.0
