"""The implemented damping laws against their python-control models (testbed.nav.damping).

Each platform's own code runs on a synthetic single-channel case: a perfect IMU at rest
at 45 deg latitude, level, heading north (body x = north, so an accelerometer bias on x
is B_N and drives the north channel, dV_N with the tilt Phi = eps_E; a gyro drift on y is
the drift of that channel), with a step error from t = 0 and, for P2, perfect GNSS fixes
at rest at 1 Hz.  The tilt it produces is fitted by the law's model family (free
(tau_s, zeta) for P1, (omega_n, zeta) for P2); the fitted model's damping ratio and
natural period are compared with the nominal model's, and the steady tilt with B/g.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from testbed import earth
from testbed.nav import damping as D
from testbed.nav.alignment import ImuPrior
from testbed.nav.navigator import Compensation, Context, NavConfig
from testbed.errors import InputError
from testbed.nav.navigator import navigate
from testbed.nav.platforms import PLATFORM_NAMES, check_params, make_platform, platform_keywords
from testbed.nav.platforms.base import Block, Fix, InitState
from testbed.rotations import quat_conj, quat_mult, quat_to_rotvec
from helpers import stationary_increments

LAT = math.radians(45.0)
LON = math.radians(8.0)
H = 0.0
Q0 = np.array([1.0, 0.0, 0.0, 0.0])


def drive(name, T_s, rate_hz=10.0, accel_bias_b=(0, 0, 0), gyro_drift_b=(0, 0, 0),
          v0=(0.0, 0.0, 0.0), gnss=False, tick_s=1.0, **params):
    """Run platform ``name`` on the synthetic case; returns (t_s at ticks, eps (m, 3) [rad]
    n-frame attitude error, v_n (m, 3) [m/s], the platform)."""
    n = int(round(T_s * rate_hz)) + 1
    dt = 1.0 / rate_hz
    dth, dv = stationary_increments(LAT, H, Q0, n, dt)
    dth[1:] += np.asarray(gyro_drift_b, float) * dt
    dv[1:] += np.asarray(accel_bias_b, float) * dt
    t = np.arange(n) * dt
    ctx = Context(t, dth, dv, Compensation(), NavConfig(), np.zeros(3), "j2",
                  np.full(3, 0.05), ImuPrior(accel_bias_mps2=1e-3, gyro_bias_radps=1e-5))
    ctx.bias_sigma = (1e-6, 1e-4)
    init = InitState(0, LAT, LON, H, np.asarray(v0, float), Q0, np.full(3, 1e-3),
                     np.full(3, 0.1), np.full(3, 1.0))
    p = make_platform(name, init, t, ctx, **params)
    baro = np.full(n, H)
    step = int(round(tick_s * rate_hz))
    ticks = np.arange(step, n, step)
    a = 0
    out_t, eps, vel = [], [], []
    for b in ticks:
        blk = Block(a, b, t[a:b + 1], dth[a:b + 1], dv[a:b + 1], baro[a:b + 1])
        p.advance(blk)
        if gnss:
            p.aid([Fix(float(t[b]), float(t[b]), LAT, LON, H, np.zeros(3), np.full(3, 1.0),
                       np.full(3, 0.05))], blk)
        p.report(blk)
        q = p.sol.q_nb[b]
        out_t.append(t[b])
        eps.append(quat_to_rotvec(quat_mult(q, quat_conj(Q0))))
        vel.append(p.sol.v_n_mps[b].copy())
        a = b
    return np.array(out_t), np.array(eps), np.array(vel), p


def test_schuler_heading_sigma_keeps_the_error_already_made():
    """P0's heading integrates the residual z gyro bias of every block: a drift of 1e-4
    rad/s for 100 s that the shared compensation then learns (its sigma falls from 1e-4 to
    1e-6 rad/s and the drift leaves the increments) leaves a heading error of 0.01 rad for
    good.  The predicted heading sigma is the alignment's plus the sum of sigma_g dt:
    1e-3 + 1e-4 x 100 + 1e-6 x 100 = 0.0111 rad at 200 s, above the error; the former
    figure, today's sigma times the whole run (hypot(1e-3, 1e-6 x 200)), was 10x below it
    (tuning seed 100, c172x, book-mems: 13.6 deg claimed, 47 deg off)."""
    rate, T = 10.0, 200.0
    n = int(round(T * rate)) + 1
    t = np.arange(n) / rate
    dth, dv = stationary_increments(LAT, H, Q0, n, 1.0 / rate)
    dth[1:, 2] += np.where(t[1:] <= 100.0, 1e-4, 0.0) / rate
    ctx = Context(t, dth, dv, Compensation(), NavConfig(), np.zeros(3), "j2",
                  np.full(3, 0.05), ImuPrior(accel_bias_mps2=1e-3, gyro_bias_radps=1e-4))
    init = InitState(0, LAT, LON, H, np.zeros(3), Q0, np.full(3, 1e-3), np.full(3, 0.1),
                     np.full(3, 1.0))
    p = make_platform("schuler", init, t, ctx)
    baro = np.full(n, H)
    for a in range(0, n - 1, 10):
        b = a + 10
        ctx.bias_sigma = (1e-4 if t[b] <= 100.0 else 1e-6, 1e-4)
        blk = Block(a, b, t[a:b + 1], dth[a:b + 1], dv[a:b + 1], baro[a:b + 1])
        p.advance(blk)
        p.report(blk)
    err = quat_to_rotvec(quat_mult(p.sol.q_nb[-1], quat_conj(Q0)))[2]
    assert abs(err) == pytest.approx(0.01, rel=0.02)
    assert p.sigma[-1, 2] == pytest.approx(1e-3 + 1e-4 * 100.0 + 1e-6 * 100.0, rel=1e-3)
    assert p.sigma[-1, 2] > abs(err)


def _fit(model_of, x0, t, y, input_name, amplitude):
    """Parameters of ``model_of(*x)`` whose step response on ``input_name`` fits y(t)."""
    tt = np.concatenate([[0.0], t])

    def res(x):
        r = model_of(*x).forced(tt, **{input_name: amplitude})
        return (r["tilt"][1:] - y) / np.max(np.abs(y))
    sol = least_squares(res, x0, x_scale="jac")
    return sol.x, float(np.sqrt(np.mean(sol.fun ** 2)))


# --- P0 -------------------------------------------------------------------------------

def test_schuler_platform_period():
    """A 1 m/s north velocity error at rest swings with the Schuler period, 84.4 min."""
    t, eps, v, p = drive("schuler", 2 * 5200.0, rate_hz=5.0, v0=(1.0, 0.0, 0.0))
    vn = v[:, 0]
    k = np.flatnonzero((vn[:-1] > 0) & (vn[1:] <= 0))
    tz = t[k] + vn[k] / (vn[k] - vn[k + 1]) * (t[k + 1] - t[k])
    period = float(np.diff(tz)[0])
    model = D.schuler(LAT, H).natural_period_s()
    assert abs(period - model) / model < 0.01
    assert abs(period / 60.0 - 84.4) / 84.4 < 0.01


# --- P1 -------------------------------------------------------------------------------

B = 0.02     # m/s^2 accelerometer bias step
W = math.radians(0.01)   # rad/s gyro drift step


@pytest.fixture(scope="module")
def p1_bias():
    return drive("self_damped", 1500.0, accel_bias_b=(B, 0.0, 0.0))


def test_self_damped_bias_tilt_is_B_over_g(p1_bias):
    t, eps, v, p = p1_bias
    g = float(np.linalg.norm(earth.gravity_j2_n(LAT, H)))
    # north channel: Phi = eps_E settles at B/g
    assert abs(eps[-1, 1] - B / g) / (B / g) < 0.05
    # the other channel stays level
    assert abs(eps[-1, 0]) < 0.01 * B / g


def test_self_damped_damping_matches_model(p1_bias):
    """P1 runs as a sampled-data loop (1 s ticks, block-mean measurement, held command):
    its code follows the exact discrete model, and that model keeps the design's zeta and
    omega_n; a fit of the code's response within the discrete family recovers them."""
    t, eps, v, p = p1_bias
    model = p.model()                                   # damping.self_damped_discrete
    zeta0, wn0 = model.damping()
    design = model.design
    assert abs(zeta0 - design["zeta"]) / design["zeta"] < 0.10
    assert abs(wn0 - design["omega_n_radps"]) / design["omega_n_radps"] < 0.05
    r = model.forced(np.concatenate([[0.0], t]), accel_bias=B)
    assert np.max(np.abs(r["tilt"][1:] - eps[:, 1])) < 0.02 * np.max(np.abs(eps[:, 1]))
    dt, K = p.nominal_dt_s, p.K_smooth
    (tau, zeta), rms = _fit(lambda tau, z: D.self_damped_discrete(tau, z, dt, K, LAT, H),
                            [100.0, 0.5], t, eps[:, 1], "accel_bias", B)
    zf, wf = D.self_damped_discrete(tau, zeta, dt, K, LAT, H).damping()
    assert rms < 0.02                                  # the family describes the response
    assert abs(zf - zeta0) / zeta0 < 0.10
    assert abs(wf - wn0) / wn0 < 0.05


def test_self_damped_absorbs_gyro_drift():
    """A gyro drift step: the integral absorbs it, the tilt returns to ~0 (peak ~ w/omega)."""
    t, eps, v, p = drive("self_damped", 1500.0, gyro_drift_b=(0.0, W, 0.0))
    peak = np.max(np.abs(eps[:, 1]))
    r = p.model().forced(np.concatenate([[0.0], t]), gyro_drift=W)
    assert abs(peak - np.max(np.abs(r["tilt"]))) / np.max(np.abs(r["tilt"])) < 0.10
    assert abs(eps[-1, 1]) < 0.02 * peak


def _p1_filter(**params):
    """A P1 whose channel filter starts at its smooth-flight steady state (e = 0)."""
    p = drive("self_damped", 2.0, **params)[3]
    p.e[:] = 0.0
    p.P[:] = p.P_smooth
    p.m[:] = 0.0
    p.xi[:] = 0.0
    p.held_s[:] = 0.0
    return p


def _turn_z(e_true, A=2.6, T=30.0, ramp=3.0, pre=120.0, post=120.0):
    """1 s apparent accelerations of one channel [m/s^2]: the acceleration error e_true plus
    the centripetal acceleration of a 90-degree turn in T s at 2.6 m/s^2 (a 15-degree bank),
    rolled in and out over ``ramp`` s, between two straight legs."""
    t = np.arange(0.0, pre + T + post)
    u = t - pre
    amp = A * np.clip(np.minimum(u / ramp, (T - u) / ramp), 0.0, 1.0)
    return t, e_true + amp * np.cos(0.5 * np.pi * np.clip(u, 0.0, T) / T)


def test_self_damped_gate_holds_the_acceleration_error_through_a_turn():
    """The maneuver gate keeps a turn's true acceleration out of e: after the turn e is
    within 0.015 m/s^2 of the acceleration error (measured 0.007; a 1.5 mrad tilt) where the
    adaptive R alone (gate_sigma=0) lets 0.062 m/s^2 in (a 6 mrad tilt to settle)."""
    err = {}
    for gate in (3.0, 0.0):
        p = _p1_filter(gate_sigma=gate)
        t, z = _turn_z(0.02)
        e = np.array([(p._smooth(0, zk, 1.0), p.e[0])[1] for zk in z])
        err[gate] = float(np.max(np.abs(e[(t > 150.0) & (t < 270.0)] - 0.02)))
        assert np.max(np.abs(e[60:120] - 0.02)) < 1e-4        # converged before the turn
    assert err[3.0] < 0.015
    assert err[0.0] > 0.04


def test_self_damped_gate_takes_up_a_lasting_error():
    """An acceleration error step beyond the gate (0.5 m/s^2, a 50 mrad tilt) is held for
    hold_max_s, then taken up: within 10 % before hold_max_s + 15 s (measured 67 s), not
    before hold_max_s; while held, e follows the loop's model under the held command,
    e(t) = e0 exp(-g kp t)."""
    p = _p1_filter()
    z = np.r_[np.zeros(60), np.full(300, 0.5)]
    e = np.array([(p._smooth(0, zk, 1.0), p.e[0])[1] for zk in z])
    k = int(np.flatnonzero(np.abs(e - 0.5) < 0.05)[0]) - 59      # seconds after the step
    assert p.hold_max_s <= k < p.hold_max_s + 15.0
    # the held model: from a known e0, ten gated ticks
    p = _p1_filter()
    p.e[0] = 0.1
    for _ in range(10):
        assert p._smooth(0, 0.1 + 3.0, 1.0) == 0.0
    assert p.e[0] == pytest.approx(0.1 * math.exp(-p.g * p.kp * 10.0), rel=1e-12)
    assert p.held_s[0] == 10.0


# --- P2 -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def p2_bias():
    return drive("gnss_damped", 600.0, accel_bias_b=(B, 0.0, 0.0), gnss=True)


def test_gnss_damped_bias_tilt_is_B_over_g(p2_bias):
    t, eps, v, p = p2_bias
    g = float(np.linalg.norm(earth.gravity_j2_n(LAT, H)))
    assert abs(eps[-1, 1] - B / g) / (B / g) < 0.05
    assert abs(v[-1, 0]) < 1e-3


def test_gnss_damped_damping_matches_model(p2_bias):
    t, eps, v, p = p2_bias
    zeta0, wn0 = p.model.damping()
    (wn, zeta), rms = _fit(lambda w, z: D.gnss_damped(w, z, lat_rad=LAT, alt_m=H),
                           [0.04, 0.5], t, eps[:, 1], "accel_bias", B)
    zf, wf = D.gnss_damped(wn, zeta, lat_rad=LAT, alt_m=H).damping()
    assert rms < 0.03
    assert abs(zf - zeta0) / zeta0 < 0.10
    assert abs(wf - wn0) / wn0 < 0.05


def test_gnss_damped_recovers_gyro_drift():
    """The K3 integral cancels a drift step: tilt and velocity error return to ~0."""
    t, eps, v, p = drive("gnss_damped", 600.0, gyro_drift_b=(0.0, W, 0.0), gnss=True)
    peak = np.max(np.abs(eps[:, 1]))
    r = p.model.step("gyro_drift", 600.0, W)
    assert abs(peak - np.max(np.abs(r["tilt"]))) / np.max(np.abs(r["tilt"])) < 0.10
    assert abs(eps[-1, 1]) < 0.02 * peak


# --- keyword overrides (NavConfig.params): an unknown one is refused, naming it ---

def test_unknown_platform_keyword_is_refused_naming_it_and_the_allowed_ones():
    with pytest.raises(InputError) as e:
        drive("self_damped", 10.0, tau_secs=60.0)
    msg = str(e.value)
    assert msg.startswith("NavConfig.params: self_damped.tau_secs: unknown keyword")
    assert "(did you mean 'tau_s'?)" in msg
    assert "(allowed: tau_s, zeta, smoothing_tau_s, accel_floor_mps2, release_tau_s, " in msg
    # a known keyword still overrides its default
    drive("self_damped", 10.0, tau_s=90.0)


def test_check_params_lists_every_problem():
    with pytest.raises(InputError) as e:
        check_params({"ekf": {"gate_sigma": 4.0, "gate_sigmaa": 4.0, "bogus": 1}, "ekff": {},
                      "schuler": {"tau_s": 1.0}})
    p = e.value.problems
    assert len(p) == 4
    assert p[0].startswith("NavConfig.params: ekf.gate_sigmaa: unknown keyword (did you mean 'gate_sigma'?)")
    assert p[1].startswith("NavConfig.params: ekf.bogus: unknown keyword (allowed: gyro_errors, ")
    assert p[2] == ("NavConfig.params: ekff: unknown platform (did you mean 'ekf'?) (allowed: "
                    "schuler, self_damped, gnss_damped, ekf, scalar, ekf_tc)")
    assert p[3] == ("NavConfig.params: schuler.tau_s: unknown keyword "
                    "(allowed: none: it takes no keywords)")


def test_platform_keywords_follow_the_constructors():
    """Each platform's own keywords; ekf_tc passes the rest on to the EKF: both are allowed."""
    import inspect
    from testbed.nav.platforms import platform_class
    for name in PLATFORM_NAMES:
        sig = list(inspect.signature(platform_class(name).__init__).parameters)[4:]
        assert platform_keywords(name) == tuple(sig)
    tc = platform_keywords("ekf_tc")
    assert "obs" in tc and "latency_s" in tc and "gate_sigma" in tc
    assert set(platform_keywords("ekf")) < set(tc)
    check_params({"ekf_tc": {"gate_sigma": 4.0, "latency_s": 0.1}})
    with pytest.raises(InputError, match=r"ekf_tc\.latency: unknown keyword \(did you mean 'latency_s'\?\)"):
        check_params({"ekf_tc": {"latency": 0.1}})


def test_platform_keywords_see_through_a_wrapping_subclass(monkeypatch):
    """A subclass that passes everything on (``__init__(self, *a, **k)``, as the tests'
    recording EKF) takes its base's keywords, and its own keyword-only ones."""
    from testbed.nav.platforms import ekf as ekf_mod
    want = platform_keywords("ekf")

    class Wrapped(ekf_mod.EkfPlatform):
        def __init__(self, *a, note=None, **k):
            super().__init__(*a, **k)

    monkeypatch.setattr(ekf_mod, "EkfPlatform", Wrapped)
    assert platform_keywords("ekf") == ("note",) + want
    check_params({"ekf": {"gate_sigma": 4.0, "note": 1}})
    with pytest.raises(InputError, match=r"ekf\.gate_sigmaa: unknown keyword"):
        check_params({"ekf": {"gate_sigmaa": 4.0}})


def test_navigate_refuses_a_misspelt_override_before_any_work():
    """The check comes first: not even the streams are looked at."""
    with pytest.raises(InputError, match=r"NavConfig.params: ekf.dt_sub: unknown keyword"):
        navigate(None, None, config=NavConfig(params={"ekf": {"dt_sub": 0.1}}))


def test_the_sigma_columns_have_one_order():
    """The predicted 1-sigma's columns are named once (platforms.base): the indices, the
    producers' row builder and the master's component groups agree."""
    from testbed.nav.master import GROUPS
    from testbed.nav.platforms import base as B
    assert B.SIGMA_COLS == ("roll_rad", "pitch_rad", "yaw_rad", "vn_mps", "ve_mps", "vd_mps",
                            "n_m", "e_m", "d_m")
    idx = (B.ROLL, B.PITCH, B.YAW, B.VN, B.VE, B.VD, B.PN, B.PE, B.PD)
    assert idx == tuple(range(B.N_SIGMA))
    row = B.sigma_row(1.0, 2.0, 3.0, (4.0, 5.0, 6.0), (7.0, 8.0, 9.0))
    assert dict(zip(B.SIGMA_COLS, row.tolist())) == {
        "roll_rad": 1.0, "pitch_rad": 2.0, "yaw_rad": 3.0, "vn_mps": 4.0, "ve_mps": 5.0,
        "vd_mps": 6.0, "n_m": 7.0, "e_m": 8.0, "d_m": 9.0}
    level = B.sigma_row(1.0, 2.0, 3.0)                      # no velocity or position claim
    assert level[B.ATTITUDE].tolist() == [1.0, 2.0, 3.0]
    assert np.isnan(level[B.VELOCITY]).all() and np.isnan(level[B.POSITION]).all()
    assert B.sigma_row(0, 0, 0, 2.5)[B.VELOCITY].tolist() == [2.5] * 3
    # the master's groups take every column once, in order
    assert [c for sl in GROUPS.values() for c in B.SIGMA_COLS[sl]] == list(B.SIGMA_COLS)
    assert B.SIGMA_COLS[GROUPS["level"]] == B.SIGMA_COLS[B.LEVEL] == ("roll_rad", "pitch_rad")
