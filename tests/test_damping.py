"""Damping-law models (testbed.nav.damping) against the analytic single-channel results."""

from dataclasses import replace

import numpy as np
import pytest

from testbed.nav import damping as D

DEG = np.pi / 180.0
W_DRIFT = 0.01 * DEG / 3600.0       # 0.01 deg/h gyro drift [rad/s]
B_ACC = 1e-3                        # 1 mg-ish accelerometer bias [m/s^2]


def _rel(a, b):
    return abs(a - b) / abs(b)


# --- P0 Schuler -------------------------------------------------------------------------

@pytest.mark.parametrize("lat_deg, alt_m", [(0.0, 0.0), (45.0, 0.0), (60.0, 10e3)])
def test_schuler_period_and_zero_damping(lat_deg, alt_m):
    m = D.schuler(lat_deg * DEG, alt_m)
    g, R = D.earth_g_R(lat_deg * DEG, alt_m)
    period = 2 * np.pi / np.abs(m.poles().imag).max()
    assert _rel(period, 2 * np.pi * np.sqrt(R / g)) < 1e-6
    assert _rel(m.natural_period_s(), 2 * np.pi * np.sqrt(R / g)) < 1e-6
    if alt_m == 0.0:
        assert abs(period / 60.0 - 84.4) < 0.1
    zeta, wn = m.damping()
    assert abs(zeta) < 1e-12
    assert np.max(np.abs(m.poles().real)) < 1e-15


def test_schuler_gyro_drift_short_and_long_term():
    m = D.schuler()
    nu = np.sqrt(m.g_mps2 / m.R_m)
    # t << 84 min: tilt w t, velocity error -g w t^2/2 (first terms of the sin/cos series;
    # at 30 s their relative truncation error is (nu t)^2/6 = 2e-4)
    r = m.step("gyro_drift", 30.0, W_DRIFT)
    t = r["t_s"][1:]
    np.testing.assert_allclose(r["tilt"][1:], W_DRIFT * t, rtol=1e-3)
    np.testing.assert_allclose(r["vel_err"][1:], -m.g_mps2 * W_DRIFT * t**2 / 2, rtol=1e-3)
    # over three Schuler periods: the exact undamped solution
    r = m.step("gyro_drift", 3 * 5070.0, W_DRIFT, n_points=3001)
    t = r["t_s"]
    np.testing.assert_allclose(r["tilt"], W_DRIFT * np.sin(nu * t) / nu,
                               atol=1e-8 * W_DRIFT / nu)
    np.testing.assert_allclose(r["vel_err"], -m.R_m * W_DRIFT * (1 - np.cos(nu * t)),
                               atol=1e-8 * m.R_m * W_DRIFT)


def test_schuler_immune_to_acceleration_and_centred_on_bias_tilt():
    m = D.schuler()
    r = m.step("true_accel", 600.0, 5.0)
    assert np.all(r["tilt"] == 0.0) and np.all(r["vel_err"] == 0.0)
    ss = m.steady_state("accel_bias", B_ACC)
    assert _rel(ss["tilt"], B_ACC / m.g_mps2) < 1e-12
    r = m.step("accel_bias", 5070.0, B_ACC)          # swings 0 .. 2B/g about B/g
    assert _rel(r["tilt"].max(), 2 * B_ACC / m.g_mps2) < 1e-4


# --- P1 self-damped ---------------------------------------------------------------------

@pytest.mark.parametrize("tau_s", [60.0, 90.0, 120.0])
def test_self_damped_poles_placed(tau_s):
    m = D.self_damped(tau_s=tau_s, zeta=0.7)
    p = m.poles()
    pair = p[np.abs(p.imag) > 0]
    assert len(pair) == 2
    np.testing.assert_allclose(pair.real, -1.0 / tau_s, rtol=1e-9)
    assert np.min(np.abs(p)) < 1e-12           # the int(a_E) mode, velocity only
    zeta, wn = m.damping()
    assert abs(zeta - 0.7) < 1e-9
    assert _rel(wn, 1.0 / (0.7 * tau_s)) < 1e-9
    # closed loop s (s^2 + 2 zeta wn s + wn^2), the placement's own claim
    np.testing.assert_allclose(np.poly(m.sys.A), [1, 2 * 0.7 * wn, wn**2, 0],
                               rtol=1e-9, atol=1e-18)


def test_self_damped_steady_states_derived_and_simulated():
    m = D.self_damped(tau_s=120.0)
    g, R = m.g_mps2, m.R_m
    ki = m.gains["ki_rad_per_m"]
    ss = m.steady_state("accel_bias", B_ACC)
    assert _rel(ss["tilt"], B_ACC / g) < 1e-9
    assert abs(ss["vel_err"]) < 1e-9 * B_ACC * 120.0
    ss_w = m.steady_state("gyro_drift", W_DRIFT)
    assert abs(ss_w["tilt"]) < 1e-12 * W_DRIFT
    assert _rel(ss_w["vel_err"], -W_DRIFT / (1 / R + ki)) < 1e-9
    ss_a = m.steady_state("true_accel", 1.0)
    assert _rel(ss_a["tilt"], ki / (g * (1 / R + ki))) < 1e-9
    assert ss_a["vel_err"] == -np.inf
    # the limits are reached in simulation (40 time constants: e^-40 ~ 4e-18)
    r = m.step("accel_bias", 40 * 120.0, B_ACC)
    assert _rel(r["tilt"][-1], B_ACC / g) < 1e-9
    assert abs(r["vel_err"][-1]) < 1e-9 * B_ACC * 120.0
    r = m.step("gyro_drift", 40 * 120.0, W_DRIFT)
    assert abs(r["tilt"][-1]) < 1e-9 * W_DRIFT * 120.0
    assert _rel(r["vel_err"][-1], ss_w["vel_err"]) < 1e-9
    # under a held acceleration the tilt settles (erects to ~a/g), the velocity error ramps
    r = m.step("true_accel", 40 * 120.0, 1.0)
    assert _rel(r["tilt"][-1], ss_a["tilt"]) < 1e-9
    assert r["vel_err"][-1] < -0.9 * 40 * 120.0


def _second_order_step(b1, b0, zeta, wn, t):
    """Step response of (b1 s + b0)/(s^2 + 2 zeta wn s + wn^2), closed form."""
    s, wd = zeta * wn, wn * np.sqrt(1 - zeta**2)
    e = np.exp(-s * t)
    return (b0 / wn**2 * (1 - e * (np.cos(wd * t) + s / wd * np.sin(wd * t)))
            + b1 / wd * e * np.sin(wd * t))


def test_self_damped_turn_tilt():
    m = D.self_damped(tau_s=120.0, zeta=0.7)
    end, peak = D.turn_tilt(m, 30 * DEG, 60.0)
    a = m.g_mps2 * np.tan(30 * DEG)
    zeta, wn = m.damping()
    expect = _second_order_step(m.gains["kp_rad_s_per_m"] * a, m.gains["ki_rad_per_m"] * a,
                                zeta, wn, 60.0)
    assert _rel(end, expect) < 1e-9
    # many degrees: 25.1 deg (the PI law's proportional path doubles the first-order
    # erection's initial rate, whose figure is 33 deg (1 - e^-0.5) = 13 deg)
    assert 24.5 * DEG < end < 25.5 * DEG
    assert peak >= end
    assert D.turn_tilt(D.self_damped(tau_s=60.0))[0] > end        # faster leveling, worse
    # the aided and the undamped platforms never see it
    assert D.turn_tilt(D.schuler()) == (0.0, 0.0)
    assert D.turn_tilt(D.gnss_damped()) == (0.0, 0.0)


# --- P2 GNSS-velocity damped -----------------------------------------------------------

@pytest.mark.parametrize("omega_n, zeta, p", [(0.05, 0.7, None), (0.02, 0.5, 0.04)])
def test_gnss_damped_roots_placed(omega_n, zeta, p):
    m = D.gnss_damped(omega_n, zeta, p)
    p = omega_n if p is None else p
    wd = omega_n * np.sqrt(1 - zeta**2)
    want = np.array([-p, -zeta * omega_n + 1j * wd, -zeta * omega_n - 1j * wd])
    got = m.poles()
    for w in want:
        assert np.min(np.abs(got - w)) < 1e-9 * omega_n
    z, wn = m.damping()
    assert abs(z - zeta) < 1e-9 and _rel(wn, omega_n) < 1e-9


def test_gnss_damped_default_gains():
    m = D.gnss_damped()
    nu2 = m.g_mps2 / m.R_m
    k = m.gains
    assert abs(k["K1_per_s"] - 0.12) < 1e-15
    assert 3800 < k["K2"] < 4000 and 80 < k["K3_per_s"] < 83     # nu^2 ~ 1.54e-6 s^-2
    assert _rel(k["K2"], (0.05**2 + 2 * 0.7 * 0.05**2) / nu2 - 1) < 1e-12
    assert _rel(k["K3_per_s"], 0.05**3 / nu2) < 1e-12


def test_gnss_damped_steady_states():
    m = D.gnss_damped()
    ss = m.steady_state("accel_bias", B_ACC)
    assert _rel(ss["tilt"], B_ACC / m.g_mps2) < 1e-9
    assert abs(ss["vel_err"]) < 1e-12
    ss = m.steady_state("gyro_drift", W_DRIFT)
    assert abs(ss["vel_err"]) < 1e-12 * W_DRIFT * m.R_m
    assert abs(ss["tilt"]) < 1e-12 * W_DRIFT
    r = m.step("gyro_drift", 600.0, W_DRIFT)
    assert abs(r["vel_err"][-1]) < 1e-6 * np.max(np.abs(r["vel_err"]))
    # without the integral the drift leaves a velocity error -w R/(1+K2) and a tilt
    k = m.gains
    m0 = D.gnss_damped_from_gains(k["K1_per_s"], k["K2"], 0.0)
    ss0 = m0.steady_state("gyro_drift", W_DRIFT)
    dv = -W_DRIFT * m.R_m / (1 + k["K2"])
    assert _rel(ss0["vel_err"], dv) < 1e-9
    assert _rel(ss0["tilt"], -k["K1_per_s"] * dv / m.g_mps2) < 1e-9


def test_gnss_damped_noise_step_against_transfer_functions():
    import control          # here, not at the top: collecting the suite does not load it

    m = D.gnss_damped()
    K1, K2, K3 = m.gains["K1_per_s"], m.gains["K2"], m.gains["K3_per_s"]
    nu2 = m.g_mps2 / m.R_m
    char = [1, K1, nu2 * (1 + K2), nu2 * K3]
    Hv = control.tf([K1, nu2 * K2, nu2 * K3], char)              # dV_E / n
    Hphi = control.tf([-K2 / m.R_m, -(K3 - K1) / m.R_m, 0], char)   # Phi_N / n
    n = 0.3
    r = m.step("gnss_vel_noise", 400.0, n, n_points=4001)
    t = r["t_s"]
    v_ref = control.forced_response(Hv, t, n * np.ones_like(t)).outputs
    p_ref = control.forced_response(Hphi, t, n * np.ones_like(t)).outputs
    np.testing.assert_allclose(r["vel_err"], v_ref, atol=1e-9 * n)
    np.testing.assert_allclose(r["tilt"], p_ref, atol=1e-9 * np.max(np.abs(p_ref)))
    # initial slope K1 n; INS follows the GNSS error, the tilt transient dies out
    assert _rel((r["vel_err"][1] - r["vel_err"][0]) / (t[1] - t[0]), K1 * n) < 1e-2
    ss = m.steady_state("gnss_vel_noise", n)
    assert _rel(ss["vel_err"], n) < 1e-12 and abs(ss["tilt"]) < 1e-15
    assert abs(r["vel_err"][-1] - n) < 1e-4 * n
    assert abs(r["tilt"][-1]) < 1e-3 * np.max(np.abs(r["tilt"]))


# --- discretization and validation -----------------------------------------------------

@pytest.mark.parametrize("make", [D.schuler, D.self_damped, D.gnss_damped])
@pytest.mark.parametrize("dt_s", [0.01, 1.0])
def test_discretize_matches_continuous_at_samples(make, dt_s):
    mc = make()
    md = D.discretize(mc, dt_s)
    assert md.sys.dt == dt_s and md.sys.input_labels == list(D.INPUTS)
    assert md.sys.output_labels == list(D.OUTPUTS)
    np.testing.assert_allclose(np.sort_complex(md.poles()),
                               np.sort_complex(np.exp(mc.poles() * dt_s)), atol=1e-12)
    zc, wc = mc.damping()
    zd, wd = md.damping()
    assert abs(zc - zd) < 1e-6 and _rel(wd, wc) < 1e-6
    amps = {"accel_bias": B_ACC, "gyro_drift": W_DRIFT, "true_accel": 2.0,
            "gnss_vel_noise": 0.5}
    for name, amp in amps.items():
        rd = md.step(name, 300.0, amp)
        rc = mc.forced(rd["t_s"], **{name: amp})
        for out in D.OUTPUTS:
            scale = max(np.max(np.abs(rc[out])), 1e-300)
            np.testing.assert_allclose(rd[out], rc[out], atol=1e-9 * scale)
        # limits taken on the discrete model itself (no continuous parent): z - 1 in
        # float64 keeps ~9 digits at dt = 1 s, ~6 at 10 ms
        if dt_s == 1.0:
            ssc, ssd = mc.steady_state(name, amp), replace(md, continuous=None).steady_state(
                name, amp)
            for out, atol in (("vel_err", 1e-9), ("tilt", 1e-12)):
                assert ssd[out] == pytest.approx(ssc[out], rel=1e-6, abs=atol)


def test_invalid_inputs_are_refused():
    m = D.self_damped()
    with pytest.raises(ValueError, match="expected one of"):
        m.step("wind", 10.0)
    with pytest.raises(ValueError, match="tau_s: expected a finite value > 0"):
        D.self_damped(tau_s=0.0)
    with pytest.raises(ValueError, match="omega_n"):
        D.gnss_damped(omega_n=-0.05)
    with pytest.raises(ValueError, match="continuous-time"):
        D.discretize(D.discretize(m, 0.1), 0.1)
