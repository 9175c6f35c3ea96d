"""The ``ekf`` platform: loosely coupled closed-loop error-state Kalman filter.

End to end on the maneuvering mission (c172x, ~11 min, 45-60 deg turns, climbs, pull-ups)
with an industrial-MEMS IMU (ADIS16470 class, *uncalibrated*: 0.2 deg/s turn-on gyro bias,
0.25 % scale factors, 1.7 mrad misalignment) and a standalone 1 Hz GNSS (2.5 m white +
1.5 m / 600 s Gauss-Markov per horizontal axis, receiver sigma 2.9 m): the streams, the
navigator and the scoring are the real ones, only the ``ekf`` platform runs.  Plus a
synthetic check of the covariance propagation against the analytic Schuler solution.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed import earth
from testbed.kernels import ekf as KE
from testbed.kernels import strapdown as KS
from testbed.nav.alignment import ImuPrior
from testbed.nav.navigator import NavConfig, navigate
from testbed.nav.platforms import ekf as ekf_mod
from testbed.rotations import quat_conj, quat_mult, quat_to_rotvec
from testbed.scoring import nav_errors, nees, share_inside_3sigma
from testbed.sensors.gnss import GNSS_SPECS
from testbed.sensors.grades import load_grade
from testbed.sensors.sense import SensorSuite, sense

DEG = math.pi / 180.0
DPH = DEG / 3600.0
SETTLE_S = 120.0          # scored after the filter's convergence (heading needs the first turns)
GLITCH_T_S = 300.0        # valid time of the injected GNSS glitch
ACCEL_BIAS_COLS = ["accel_bias_x_mps2", "accel_bias_y_mps2", "accel_bias_z_mps2"]
GYRO_BIAS_COLS = ["gyro_bias_x_radps", "gyro_bias_y_radps", "gyro_bias_z_radps"]


class _Recording(ekf_mod.EkfPlatform):
    """The EKF, keeping its instances (the run exposes solutions, not platforms)."""
    made: list = []

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        _Recording.made.append(self)


def _navigate(streams, grade, gnss=None, **params):
    cfg = NavConfig(prior=ImuPrior.from_grade(grade), grade=grade, platforms=("ekf",),
                    master=False, params={"ekf": params})
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ekf_mod, "EkfPlatform", _Recording)
        run = navigate(streams["imu"], streams["gnss"] if gnss is None else gnss,
                       streams["baro"], cfg)
    return run, _Recording.made[-1]


class Scored:
    """One run and its errors against the truth, from the first navigated row on."""

    def __init__(self, truth, streams, run, plat):
        self.run, self.plat = run, plat
        r0 = run.row0
        s = run.solutions["ekf"]
        assert len(truth) == len(s.lat_rad)
        sl = slice(r0, None)
        self.err = nav_errors(truth.iloc[sl], s.lat_rad[sl], s.lon_rad[sl], s.alt_m[sl],
                              s.v_n_mps[sl], s.q_nb[sl])
        self.t = self.err.t_s - self.err.t_s[0]
        self.sigma = run.sigmas["ekf"][sl]
        self.q = s.q_nb[sl]
        self.q_true = truth[["qw", "qx", "qy", "qz"]].to_numpy()[sl]
        self.conv = self.t > SETTLE_S
        self.t_abs = truth["t_s"].to_numpy()
        self.r0 = r0

    def rms(self, a):
        return np.sqrt(np.mean(np.asarray(a)[self.conv] ** 2, axis=0))

    def max_step_deg(self, after_s=0.0):
        """Largest per-sample attitude increment of the solution beyond the truth's [deg]."""
        dq = quat_mult(self.q[1:], quat_conj(self.q[:-1]))
        dq_t = quat_mult(self.q_true[1:], quat_conj(self.q_true[:-1]))
        step = np.degrees(np.linalg.norm(quat_to_rotvec(quat_mult(dq, quat_conj(dq_t))), axis=1))
        return float(step[self.t[1:] > after_s].max())

    def comp6(self):
        """(n, 9) errors in the sigma columns' order: roll, pitch, yaw, v NED, r NED."""
        e = self.err
        return np.hstack([e.rpy_rad, e.vel_ned_mps, e.pos_ned_m])


@pytest.fixture(scope="module")
def mission(flights):
    truth, _ = flights.get("maneuvering", "c172x")
    grade = load_grade("industrial-mems")
    streams, errors = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=1)
    return truth, streams, errors, grade


@pytest.fixture(scope="module")
def base(mission):
    truth, streams, _, grade = mission
    run, plat = _navigate(streams, grade)
    return Scored(truth, streams, run, plat)


# --- accuracy -------------------------------------------------------------------------------

def test_position_velocity_attitude_accuracy(base):
    """After the first two minutes (RMS): horizontal position < 3.5 m: the filter averages
    the 2.5 m white GNSS noise, not its 1.5 m / 600 s correlated part (sqrt(2) 1.5 = 2.1 m
    horizontal); velocity < 0.08 m/s per axis (GNSS velocity 0.05 m/s white at 1 Hz);
    roll / pitch < 0.15 deg: the level is observed through the GNSS velocity down to the
    accelerometer bias left over (~1 mg = 0.06 deg, inseparable from tilt in straight flight)
    plus the unmodeled 0.25 % scale factors and 1.7 mrad misalignment in the 60 deg turns;
    heading < 0.4 deg (observable in turns only; drifts with the residual z gyro bias between)."""
    e = base.err
    pos_h = float(np.sqrt(np.mean(e.pos_h_m[base.conv] ** 2)))
    vel = base.rms(e.vel_ned_mps)
    rpy = np.degrees(base.rms(e.rpy_rad))
    print(f"EKF RMS after {SETTLE_S:.0f} s: pos_h {pos_h:.2f} m, vel {np.round(vel, 3)} m/s, "
          f"roll/pitch/yaw {np.round(rpy, 3)} deg")
    assert pos_h < 3.5
    assert np.all(vel < 0.08)
    assert rpy[0] < 0.15 and rpy[1] < 0.15
    assert rpy[2] < 0.4


def test_gyro_bias_estimate_converges(base, mission):
    """The shared compensation the EKF feeds (air start: no static bias) ends within 20 deg/h
    per axis of the realized gyro bias, from a turn-on bias of ~0.3 deg/s (>1000 deg/h on x);
    at least a 40x reduction of the worst axis."""
    _, streams, _, _ = mission
    b_true = streams["imu_bias"][GYRO_BIAS_COLS].to_numpy()
    t_last, b_est, _ = base.run.compensation.history[-1]
    k = int(np.searchsorted(base.t_abs, t_last))
    err = (b_est - b_true[k]) / DPH
    initial = b_true[base.r0 + 1] / DPH
    print(f"gyro bias: initial {np.round(initial, 0)} deg/h, final error {np.round(err, 1)} deg/h")
    assert np.all(np.abs(err) < 20.0)
    assert np.abs(initial).max() / np.abs(err).max() > 40.0


def test_bias_sigma_shared(base, mission):
    """ctx.bias_sigma after the last update: the mean gyro / accelerometer bias 1-sigma,
    below the turn-on figures (0.2 deg/s, 3 mg) it started from (the gyro's 10x; the
    accelerometer's horizontal axes stay tied to the tilt in straight flight), and honest:
    the per-axis sigmas cover the final estimates' errors within 3 sigma on every axis.  (The stabilizing noise, the bias allowed to drift by its
    prior over an hour, keeps the sigma from collapsing on the spurious information an
    EKF linearized about its own noisy attitude gains: tens of deg/h, not single digits.)
    Measured gyro 30.4 deg/h, accelerometer 1.64 mg; bounded within 1.5x of those (the
    accelerometer's top at 0.7 x its 3 mg turn-on figure, 1.3x)."""
    _, streams, _, _ = mission
    sg, sa = base.plat.ctx.bias_sigma
    print(f"ctx.bias_sigma: gyro {sg / DPH:.1f} deg/h, accel {sa / 9.80665e-3:.3f} mg")
    assert 20.0 * DPH < sg < 45.0 * DPH
    assert 1.1e-3 * 9.80665 < sa < 0.7 * 3e-3 * 9.80665
    bias = streams["imu_bias"]
    t_last, bg_est, ba_est = base.run.compensation.history[-1]
    k = int(np.searchsorted(base.t_abs, t_last))
    P = np.diag(base.plat.P)
    for est, cols, i0 in ((bg_est, GYRO_BIAS_COLS, ekf_mod.K.I_BG), (ba_est, ACCEL_BIAS_COLS, ekf_mod.K.I_BA)):
        err = np.abs(est - bias[cols].to_numpy()[k])
        assert np.all(err <= 3.0 * np.sqrt(P[i0:i0 + 3])), (err, np.sqrt(P[i0:i0 + 3]))


# --- consistency ----------------------------------------------------------------------------

def test_predicted_sigma_consistent(base):
    """Share of samples inside the predicted +-3 sigma >= 97 % for roll, pitch, yaw and the
    three velocities (a consistent Gaussian filter: 99.7 %), and the sigmas not inflated past
    use: RMS error / RMS sigma per component (1 if consistent, below if conservative) measured
    roll 0.54, pitch 0.67, yaw 0.37, velocity N/E/D 0.86/0.82/0.64 (0.66/0.69/0.52 before the
    filter learned the receiver's velocity noise: tests/test_receiver_noise.py), bounded from
    below at 1/1.25 of those and from above at 1 (beyond, the sigma is optimistic)."""
    c = base.comp6()[:, :6]
    s = base.sigma[:, :6]
    ok = base.conv & np.isfinite(s).all(axis=1)
    share = share_inside_3sigma(c[ok], s[ok])
    ratio = np.sqrt(np.mean(c[ok] ** 2, axis=0)) / np.sqrt(np.mean(s[ok] ** 2, axis=0))
    print(f"inside 3 sigma {np.round(share, 4)}; RMS err / RMS sigma {np.round(ratio, 2)}")
    assert np.all(share >= 0.97)
    assert np.all(ratio > np.array([0.54, 0.67, 0.37, 0.86, 0.82, 0.64]) / 1.25), ratio
    assert np.all(ratio < 1.0), ratio


def test_covariance_record_nees(base):
    """covariance_record(): one symmetric positive definite 9 x 9 per tick; the NEES of the
    velocity + attitude block (6 dof) averages below 6, its consistent value, after
    convergence (the unmodeled scale-factor/misalignment noise is conservative on average):
    measured 3.37, bounded 2.25..6 (1.5x below); the position block's (3 dof) measured 4.26
    (the GNSS correlated error: one slow realization per run), bounded 2.84..6.39 (1.5x)."""
    assert ekf_mod.EkfPlatform.has_covariance
    rec = base.run.covariances["ekf"]
    P = rec["P"]
    assert P.shape == (len(rec["t_s"]), 9, 9) and len(rec["t_s"]) > 600
    assert np.allclose(P, np.transpose(P, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(P) > 0.0)
    k = np.searchsorted(base.t_abs, rec["t_s"]) - base.r0
    keep = base.t[k] > SETTLE_S
    e = base.err
    ev = np.hstack([e.pos_ned_m[k], e.vel_ned_mps[k], e.att_rad[k]])[keep]
    a6 = float(nees(ev[:, 3:], P[keep][:, 3:, 3:]).mean())
    a3 = float(nees(ev[:, :3], P[keep][:, :3, :3]).mean())
    print(f"ANEES: velocity+attitude {a6:.2f} (6 dof), position {a3:.2f} (3 dof)")
    assert 3.37 / 1.5 < a6 < 6.0
    assert 4.26 / 1.5 < a3 < 4.26 * 1.5


def test_covariance_record_nees_correlation(base, mission):
    """covariance_record()'s "nees_cov": one finite, non-negative value per tick (a sum of
    squared norms tr(W C W C^T)); the ANEES band is the filter's model's (covariance_nees),
    worth far fewer independent epochs than the run's own autocorrelation says (measured
    3.0 against 22.1: the receiver's 600 s error is as slow as the run), and this run's
    ANEES lies inside it (measured 7.21 in [4.84, 14.43]; the run's own count's band,
    [7.32, 10.85], would call this filter pessimistic)."""
    from testbed.scoring import covariance_nees, effective_sample_count, nees_stats
    truth = mission[0]
    rec = base.run.covariances["ekf"]
    c = rec["nees_cov"]
    assert c.shape == rec["t_s"].shape and np.all(np.isfinite(c)) and np.all(c >= 0.0)
    r = covariance_nees(truth, base.run, "ekf")
    assert r["n_eff_source"] == "model"
    k = np.searchsorted(base.t_abs, rec["t_s"]) - base.r0
    e = base.err
    x = nees(np.hstack([e.pos_ned_m[k], e.vel_ned_mps[k], e.att_rad[k]]), rec["P"])
    own = nees_stats(x, 9, n_eff=effective_sample_count(x))
    print(f"ANEES {r['anees']:.2f}: model band [{r['lo']:.2f}, {r['hi']:.2f}] n_eff {r['n_eff']:.1f}; "
          f"own band [{own['lo']:.2f}, {own['hi']:.2f}] n_eff {own['n_eff']:.1f}")
    assert r["inside"]
    assert r["n_eff"] < own["n_eff"] / 2


def test_solution_continuous(base):
    """Closed-loop corrections spread over the next block: no per-sample attitude step beyond
    the truth's above 0.05 deg (the master's limit), including the first minute's convergence
    from a 5 deg heading and 0.2 deg/s bias."""
    step = base.max_step_deg()
    print(f"largest attitude step beyond the truth: {step:.4f} deg/sample")
    assert step < 0.05


def test_instant_resets_step(mission):
    """spread_corrections=False resets every state at the tick: as accurate, but the
    convergence shows as attitude steps far beyond the 0.05 deg/sample limit."""
    truth, streams, _, grade = mission
    sc = Scored(truth, streams, *_navigate(streams, grade, spread_corrections=False))
    rpy = np.degrees(sc.rms(sc.err.rpy_rad))
    print(f"instant resets: roll/pitch/yaw RMS {np.round(rpy, 3)} deg, step {sc.max_step_deg():.3f} deg")
    assert rpy[0] < 0.15 and rpy[1] < 0.15
    assert sc.max_step_deg() > 0.2


def test_scale_factor_states(mission):
    """scale_factors=True (22 states; with the GNSS error and wind states: 27): the 0.25 %
    gyro and accelerometer scale factors estimated; roll/pitch RMS < 0.12 deg, heading
    < 0.5 deg, still >= 97 % inside 3 sigma."""
    truth, streams, _, grade = mission
    sc = Scored(truth, streams, *_navigate(streams, grade, scale_factors=True))
    assert sc.plat.n == 27
    rpy = np.degrees(sc.rms(sc.err.rpy_rad))
    ok = sc.conv & np.isfinite(sc.sigma).all(axis=1)
    share = share_inside_3sigma(sc.comp6()[ok, :6], sc.sigma[ok, :6])
    print(f"scale factors: roll/pitch/yaw RMS {np.round(rpy, 3)} deg; inside 3 sigma {np.round(share, 4)}; "
          f"gyro sf {np.round(sc.plat.sf_g * 1e6, 0)} ppm")
    assert rpy[0] < 0.12 and rpy[1] < 0.12 and rpy[2] < 0.5
    assert np.all(share >= 0.97)


@pytest.fixture(scope="module")
def long_climb(flights):
    """full-flight (c172x): a 372 s straight climb after take-off and a 282 s descent after
    the turns, book-mems (uncalibrated: 1 deg/s run-to-run gyro bias), seed 1."""
    truth, _ = flights.get("full-flight", "c172x")
    grade = load_grade("book-mems")
    streams, _ = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=1)
    return truth, streams, grade


@pytest.mark.parametrize("crab_in_climb", [True, False])
def test_the_crab_row_holds_the_heading_through_a_climb_and_a_descent(long_climb, crab_in_climb):
    """A climb or a descent turns the zero-sideslip row off (a propeller's P-factor
    sideslip), and on a straight nothing else observes the heading: the ekf's heading
    drifted at the vertical-gyro-bias error its turns had left (up to 5.5 deg in the climb,
    19.2 deg in the descent, the master following; the tuning battery's worst, tb-uav: 27 deg
    in a 280 s climb).  The crab row (the heading drift from the INS heading less the GNSS
    track) runs there too now, from 30 s into the segment (``crab_climb_settle_s``: the
    power change's sideslip transient): from 10 s after that, within 1.5 deg through both
    (measured 1.11 / 1.02 deg; over the whole descent 1.9, the settle window's drift), and
    the error inside 3 sigma throughout.  Without it (``crab_in_climb=False``) the drift is
    back, so the row is what holds it."""
    truth, streams, grade = long_climb
    run, plat = _navigate(streams, grade, crab_in_climb=crab_in_climb)
    sc = Scored(truth, streams, run, plat)
    mode = truth["mode"].astype(str).to_numpy()[sc.r0:]
    h = np.degrees(np.abs(sc.err.rpy_rad[:, 2]))
    s = np.degrees(sc.sigma[:, 2].astype(float))
    t = sc.t_abs[sc.r0:]
    for seg in ("climb", "descent"):
        rows = mode == seg
        assert rows.sum() > 200 * 250, seg               # the segments are there: minutes long
        # the row's working range: from the settle time (30 s) on, plus 10 s to take hold
        held = rows & (t >= t[rows][0] + plat.crab_climb_settle_s + 10.0)
        worst, worst_all = float(h[held].max()), float(h[rows].max())
        print(seg, crab_in_climb, round(worst, 2), round(worst_all, 2))
        if crab_in_climb:
            assert worst < 1.5, (seg, worst)
            assert np.all(h[rows] < 3.0 * s[rows]), seg
        else:
            assert worst > 3.0, (seg, worst)
    if crab_in_climb:
        assert plat.info["crab_used"] > 300


# --- gating ---------------------------------------------------------------------------------

def test_gate_rejects_position_glitch(mission, base):
    """A 100 m north jump held for 5 fixes (the receiver model's glitch): the 5 sigma gate
    rejects the north component of each (and nothing in the clean run), so the solution stays
    within 5 m; without the gate the fixes pull it > 8 m off (13.7 m in this run: the GNSS
    error states absorb part of the jump)."""
    truth, streams, _, grade = mission
    gnss = streams["gnss"].copy()
    j = int(np.argmin(np.abs(gnss["t_s"].to_numpy() - GLITCH_T_S)))
    rows = gnss.index[j:j + 5]
    R_N, _ = earth.radii(gnss.loc[rows, "lat_rad"].to_numpy())
    gnss.loc[rows, "lat_rad"] += 100.0 / (R_N + gnss.loc[rows, "alt_m"].to_numpy())
    t_avail = float(gnss["t_avail_s"].iloc[j])

    def worst_after(sc):
        k = (sc.err.t_s >= t_avail) & (sc.err.t_s < t_avail + 15.0)
        return float(sc.err.pos_h_m[k].max())

    gated = Scored(truth, streams, *_navigate(streams, grade, gnss=gnss))
    open_ = Scored(truth, streams, *_navigate(streams, grade, gnss=gnss, gate_sigma=1e9))
    print(f"glitch: rejected {gated.plat.info['gnss_pos_rejected']} (clean run "
          f"{base.plat.info['gnss_pos_rejected']}); worst horizontal error gated "
          f"{worst_after(gated):.1f} m, ungated {worst_after(open_):.1f} m")
    assert base.plat.info["gnss_pos_rejected"] == 0
    assert 5 <= gated.plat.info["gnss_pos_rejected"] <= 7
    assert open_.plat.info["gnss_pos_rejected"] == 0
    assert worst_after(gated) < 5.0
    assert worst_after(open_) > 8.0


# --- covariance propagation (synthetic) -------------------------------------------------------

def test_static_propagation_schuler_and_vertical():
    """At rest (level, north-aligned, 45 deg N), no process noise: a 1 mrad east tilt alone
    grows the north velocity sigma as g eps0 |sin(nu t)| / nu and the north position sigma
    as g eps0 (1 - cos nu t) / nu^2 (Schuler, nu^2 = g / (R_N + h)); a 1 m height sigma
    grows as cosh(sqrt(2 g / R) t) (the open vertical channel).  Within 2 % at 600 s."""
    lat, h, rate, T = math.radians(45.0), 0.0, 10.0, 600.0
    n = int(T * rate) + 1
    t = np.arange(n) / rate
    gn, gd = KS.gravity_ned(lat, h, KS.GRAVITY_J2)
    g = math.hypot(gn, gd)
    dv = np.zeros((n, 3))
    dv[1:, 2] = -g / rate                          # specific force -g along body z = down
    dth = np.zeros((n, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))

    def propagate(P):
        KE.propagate(t, dth, dv, q, np.full(n, lat), np.full(n, h), np.zeros((n, 3)),
                     np.zeros(KE.NX), P, np.zeros(KE.NX), np.full(KE.NX, np.inf), np.zeros(2),
                     np.zeros(KE.NX), 0.1, KS.GRAVITY_J2, -1, 0, -1, 1.0, np.zeros((0, 0)))
        return P

    # separately: the tilt's Schuler velocity couples into the vertical through Coriolis
    P = propagate(np.diag(np.where(np.arange(KE.NX) == KE.I_E + 1, 1e-3 ** 2, 0.0)))
    P_d = propagate(np.diag(np.where(np.arange(KE.NX) == KE.I_R + 2, 1.0, 0.0)))
    R_N, R_E = (float(r) for r in earth.radii(lat))
    nu = math.sqrt(g / (R_N + h))
    sv = g * 1e-3 * abs(math.sin(nu * T)) / nu
    sr = g * 1e-3 * (1.0 - math.cos(nu * T)) / nu ** 2
    sd = math.cosh(math.sqrt(2.0 * gd / (math.sqrt(R_N * R_E) + h)) * T)
    got = np.sqrt(np.diag(P))
    got[KE.I_R + 2] = math.sqrt(P_d[KE.I_R + 2, KE.I_R + 2])
    print(f"sigma vN {got[KE.I_V]:.4f} (analytic {sv:.4f}) m/s, N {got[KE.I_R]:.2f} ({sr:.2f}) m, "
          f"D {got[KE.I_R + 2]:.3f} ({sd:.3f}) m")
    assert got[KE.I_V] == pytest.approx(sv, rel=0.02)
    assert got[KE.I_R] == pytest.approx(sr, rel=0.02)
    assert got[KE.I_R + 2] == pytest.approx(sd, rel=0.02)
    # the tilt turns into velocity error the right way: dv_N = -g eps_E (negative correlation)
    assert P[KE.I_V, KE.I_E + 1] < 0.0
