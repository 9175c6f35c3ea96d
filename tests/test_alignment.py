"""Alignment from the sensor streams: leveling (exact, noise sigma, bias B/g), GNSS-track heading
(sigma, crab), stationary detection (edges), and ground/air alignment of a flown mission
against the truth.

The full-flight mission opens the throttle at t = 0 (no static period on the runway), so
the end-to-end tests put a 60 s pre-takeoff hold in front of the flown truth: rows of the
t = 0 state at rest (static_truth increments, same attitude and position), the flight
shifted by 60 s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from testbed import earth
from testbed.io.schema import DTHETA_COLS, DV_COLS, FORCE_COLS, QUAT_COLS, RATE_COLS
from testbed.nav.alignment import (STATIC, AlignmentError, ImuPrior, align, crab_angle_rad,
                                   gnss_velocity_noise, heading_from_gnss_track,
                                   level_error_from_bias, level_from_accel, stationary_detector)
from testbed.rotations import dcm_from_quat, euler_from_quat, quat_from_euler
from testbed.sensors.gnss import GNSS_SPECS
from testbed.sensors.grades import load_grade
from testbed.sensors.imu import simulate_imu
from testbed.sensors.sense import SensorSuite, sense
from testbed.sensors.static import static_truth

LAT, ALT = math.radians(47.0), 400.0
ATTITUDES = [(0.0, 0.0, 0.0), (0.3, -0.2, 1.0), (-1.2, 0.6, -2.5), (2.9, -1.1, 0.4),
             (0.05, 1.35, 3.0)]
NOISE_ONLY = ("bias_fixed", "bias_rtr", "bias_instability", "rate_random_walk", "scale_factor",
              "misalignment", "g_misalignment")


def _static(rpy, seconds=60.0, rate_hz=100.0):
    return static_truth(seconds / 3600.0, rate_hz, LAT, ALT, quat_from_euler(*rpy))


def _window(imu):
    """The increments of every row but row 0, and their interval lengths."""
    t = imu["t_s"].to_numpy()
    return imu[DV_COLS].to_numpy()[1:], np.diff(t)


def _deflection_error(rpy):
    """Level error the J2 gravity's north component causes: as if a bias -C_bn (g_N, 0, 0)."""
    g_n = earth.gravity_j2_n(LAT, ALT)
    B = -dcm_from_quat(quat_from_euler(*rpy)).T @ np.array([g_n[0], 0.0, 0.0])
    return level_error_from_bias(B, rpy[0], rpy[1], float(np.linalg.norm(g_n)))


# --- leveling -------------------------------------------------------------------------------

@pytest.mark.parametrize("rpy", ATTITUDES)
def test_level_perfect_imu_exact(rpy):
    """Perfect IMU: level = truth up to the gravity-model deflection, predicted to 1e-9 rad."""
    imu = simulate_imu(_static(rpy), load_grade("perfect")).imu
    roll, pitch, sig = level_from_accel(*_window(imu))
    d_roll, d_pitch = _deflection_error(rpy)
    assert abs(d_roll) < 1e-4 and abs(d_pitch) < 7e-6      # the deflection is ~6e-6 rad
    assert abs(roll - rpy[0] - d_roll) < 1e-9
    assert abs(pitch - rpy[1] - d_pitch) < 1e-9
    assert np.all(sig < 1e-12)                               # no noise, nothing predicted


def test_level_noise_within_predicted_sigma():
    """Noise only (industrial-mems VRW + quantization): each error within 3 sigma, the sigma is
    VRW / (g sqrt(T)) for a level body, and the normalized errors have unit RMS."""
    grade = load_grade("industrial-mems")
    T, g = 60.0, float(np.linalg.norm(earth.gravity_j2_n(LAT, ALT)))
    z = []
    for k in range(8):
        for i, rpy in enumerate(ATTITUDES):       # one seed per case: independent realizations
            imu = simulate_imu(_static(rpy, T), grade, seed=100 * k + i, disabled=NOISE_ONLY).imu
            roll, pitch, sig = level_from_accel(*_window(imu))
            d_roll, d_pitch = _deflection_error(rpy)
            e = np.array([roll - rpy[0] - d_roll, pitch - rpy[1] - d_pitch])
            if k == 0:
                assert np.all(np.abs(e) < 3.0 * sig), (rpy, e, sig)
            if rpy == (0.0, 0.0, 0.0):
                expected = grade.accel.random_walk / (g * math.sqrt(T))      # 8.1e-6 rad
                assert sig == pytest.approx([expected, expected], rel=0.05)
            z.extend(e / sig)
    z = np.array(z)
    assert 0.75 < np.sqrt(np.mean(z ** 2)) < 1.25           # chi-square, 80 values: 99 % in 0.80-1.21
    assert np.max(np.abs(z)) < 4.0


@pytest.mark.parametrize("rpy", ATTITUDES[:4])
def test_accel_bias_tilts_by_b_over_g(rpy):
    """An accelerometer bias B (0.3-0.4 mg) changes the level by the analytic first-order B/g,
    to 1e-6 rad at any attitude (the second-order term, (B/g / cos(pitch))^2, stays below it)."""
    imu = simulate_imu(_static(rpy), load_grade("perfect")).imu
    dv, dt = _window(imu)
    r0, p0, _ = level_from_accel(dv, dt)
    g = float(np.linalg.norm(dv.sum(axis=0) / dt.sum()))
    for B in (np.array([0.3e-3, -0.25e-3, 0.2e-3]) * 9.80665, np.array([-0.2e-3, 0.3e-3, -0.3e-3]) * 9.80665):
        r, p, _ = level_from_accel(dv + B * dt[:, None], dt)
        d_roll, d_pitch = level_error_from_bias(B, r0, p0, g)
        assert abs((r - r0) - d_roll) < 1e-6
        assert abs((p - p0) - d_pitch) < 1e-6
        assert max(abs(d_roll), abs(d_pitch)) > 1.5e-4     # the effect itself is not negligible


def test_accel_bias_level_body_3mg():
    """Level body, 3 mg / -2 mg horizontal bias: pitch error B_x / g, roll error -B_y / g (1e-6)."""
    imu = simulate_imu(_static((0.0, 0.0, 0.7)), load_grade("perfect")).imu
    dv, dt = _window(imu)
    r0, p0, _ = level_from_accel(dv, dt)
    B = np.array([3e-3, -2e-3, 0.0]) * 9.80665
    r, p, _ = level_from_accel(dv + B * dt[:, None], dt)
    g = float(np.linalg.norm(dv.sum(axis=0) / dt.sum()))
    assert abs((p - p0) - B[0] / g) < 1e-6
    assert abs((r - r0) + B[1] / g) < 1e-6


def test_level_industrial_mems_error_is_the_bias():
    """Full industrial-mems: the level error is the realized bias + misalignment, B_eff / g, to
    within 3 sigma of the noise; B_eff/g (mrad) is what the score shows, not the noise sigma."""
    grade = load_grade("industrial-mems")
    for rpy in ATTITUDES[:4]:
        truth = _static(rpy)
        run = simulate_imu(truth, grade, seed=5)
        roll, pitch, sig = level_from_accel(*_window(run.imu))
        M = np.array(run.errors["accel"]["error_matrix"])
        b = run.bias[["accel_bias_x_mps2", "accel_bias_y_mps2", "accel_bias_z_mps2"]].to_numpy()[1:].mean(axis=0)
        f = truth[FORCE_COLS].to_numpy()[1]
        fb = f + b + M @ f                                   # the specific force it senses
        r_b, p_b = math.atan2(-fb[1], -fb[2]), math.atan2(fb[0], math.hypot(fb[1], fb[2]))
        assert abs(roll - r_b) < 3.0 * sig[0] and abs(pitch - p_b) < 3.0 * sig[1]
        d_roll, d_pitch = level_error_from_bias(b + M @ f, rpy[0], rpy[1], float(np.linalg.norm(f)))
        dr0, dp0 = _deflection_error(rpy)
        assert abs(roll - rpy[0] - dr0 - d_roll) < 3.0 * sig[0] + 2e-5
        assert abs(pitch - rpy[1] - dp0 - d_pitch) < 3.0 * sig[1] + 2e-5
        assert math.hypot(d_roll, d_pitch) > 50 * sig.max()


def test_level_rejects_bad_input():
    with pytest.raises(ValueError):
        level_from_accel(np.zeros((10, 3)), 0.01)
    with pytest.raises(ValueError):
        level_from_accel(np.zeros((10, 2)), 0.01)


# --- GNSS track heading -------------------------------------------------------------------

def _gnss_track(v_n, n=1000, rate_hz=5.0, sigma=(0.05, 0.05, 0.08), seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    v = np.broadcast_to(np.asarray(v_n, float), (n, 3)) + rng.standard_normal((n, 3)) * sigma
    return pd.DataFrame({"t_s": t, "t_avail_s": t + 0.11, "lat_rad": LAT, "lon_rad": 0.14,
                         "alt_m": ALT, "vn_mps": v[:, 0], "ve_mps": v[:, 1], "vd_mps": v[:, 2],
                         "fix_type": 4, "sigma_n_m": 1.4, "sigma_e_m": 1.4, "sigma_d_m": 2.5})


@pytest.mark.parametrize("psi", [1.1, math.pi - 0.01, -2.0])
def test_heading_from_track_within_sigma(psi):
    """Constant velocity at 20 m/s: the track is the heading within its predicted sigma
    sigma_v / speed (2.5 mrad), per epoch and on average; the noise is estimated from the stream."""
    speed = 20.0
    gnss = _gnss_track([speed * math.cos(psi), speed * math.sin(psi), 0.0])
    vs = gnss_velocity_noise(gnss)
    assert vs == pytest.approx([0.05, 0.05, 0.08], rel=0.12)
    h, s = heading_from_gnss_track(gnss, gnss["t_s"].to_numpy(), min_speed_mps=10.0)
    e = (h - psi + math.pi) % (2 * math.pi) - math.pi
    z = e / s
    assert np.all(np.isfinite(z))
    assert np.median(s) == pytest.approx(0.05 / speed, rel=0.12)
    assert 0.9 < np.std(z) < 1.1
    assert np.max(np.abs(z)) < 4.5
    assert abs(np.mean(e)) < 3.0 * np.median(s) / math.sqrt(len(e))
    h0, s0 = heading_from_gnss_track(gnss, 100.03, vel_sigma_mps=(0.05, 0.05, 0.08))   # nearest epoch
    assert isinstance(h0, float) and s0 == pytest.approx(0.05 / speed, rel=0.02)
    assert abs((h0 - psi + math.pi) % (2 * math.pi) - math.pi) < 3.0 * s0


def test_heading_below_min_speed_is_nan():
    gnss = _gnss_track([3.0, 4.0, 0.0], n=100)
    h, s = heading_from_gnss_track(gnss, gnss["t_s"].to_numpy(), min_speed_mps=10.0)
    assert np.all(np.isnan(h)) and np.all(np.isnan(s))
    h, s = heading_from_gnss_track(gnss, 1e6)                # no epoch near
    assert math.isnan(h)


def test_crosswind_crab_is_the_track_error():
    """Heading 0.4 rad at 40 m/s airspeed, 5 m/s across from the left and 3 m/s headwind:
    the track is off the heading by crab_angle_rad (7.7 deg), whatever the velocity noise."""
    psi, V, w_cross, w_head = 0.4, 40.0, 5.0, 3.0
    x = np.array([math.cos(psi), math.sin(psi), 0.0])
    y = np.array([-math.sin(psi), math.cos(psi), 0.0])
    gnss = _gnss_track(V * x + w_cross * y - w_head * x, sigma=(0.0, 0.0, 0.0), n=50)
    h, _ = heading_from_gnss_track(gnss, 2.0, vel_sigma_mps=0.05)
    crab = float(crab_angle_rad(w_cross, V, w_head))
    assert h - psi == pytest.approx(crab, abs=1e-12)
    assert math.degrees(crab) == pytest.approx(7.70, abs=0.01)
    assert float(crab_angle_rad(5.0, 40.0)) == pytest.approx(math.atan(5.0 / 40.0))


# --- stationary detector -------------------------------------------------------------------

def _moving_static_moving(t_on, t_off, seconds=100.0, rate_hz=100.0):
    tr = _static((0.1, -0.05, 2.0), seconds, rate_hz)
    t = tr["t_s"].to_numpy()
    dt = 1.0 / rate_hz
    mov = (t <= t_on) | (t > t_off)
    for a, (c_th, c_dv) in enumerate(zip(DTHETA_COLS, DV_COLS)):
        tr.loc[mov, c_th] += 0.05 * np.sin(2 * np.pi * (0.7 + 0.2 * a) * t[mov]) * dt
        tr.loc[mov, c_dv] += 0.5 * np.sin(2 * np.pi * (1.3 + 0.3 * a) * t[mov]) * dt
    tr.loc[0, DTHETA_COLS + DV_COLS] = 0.0
    return tr


def test_stationary_detector_edges_within_one_window():
    """Moving, static from 20.37 s to 80.63 s, moving: one interval, edges within one window
    (industrial-mems with all its errors: 0.2 deg/s gyro and 3 mg accelerometer biases)."""
    tr = _moving_static_moving(20.37, 80.63)
    imu = simulate_imu(tr, load_grade("industrial-mems"), seed=3).imu
    for window_s in (1.0, 2.0):
        iv = stationary_detector(imu, window_s=window_s, min_duration_s=5.0)
        assert iv.shape == (1, 2), iv
        assert 20.37 <= iv[0, 0] <= 20.37 + window_s
        assert 80.63 - window_s <= iv[0, 1] <= 80.63


def test_stationary_detector_takeoff_run():
    """Static until 40.37 s, then a rotation-free 1.4 m/s^2 forward acceleration (a takeoff run,
    which the per-window tests alone would take for a tilt): the static interval ends within
    one window of the onset; nothing starting before the onset extends past it."""
    tr = _static((0.0, 0.01, 1.57), 80.0)
    t = tr["t_s"].to_numpy()
    acc = np.where(t > 40.37, 1.4 - 0.005 * (t - 40.37), 0.0)
    tr["dvx_mps"] += acc * 0.01
    tr.loc[0, DV_COLS] = 0.0
    imu = simulate_imu(tr, load_grade("industrial-mems"), seed=4).imu
    iv = stationary_detector(imu, window_s=1.0, g_mps2=np.linalg.norm(earth.gravity_j2_n(LAT, ALT)))
    assert iv[0, 0] == 0.0
    assert 40.37 - 1.0 <= iv[0, 1] <= 40.37
    assert np.all(iv[iv[:, 0] < 40.37, 1] <= 40.37)


def test_stationary_detector_consumer_mems_needs_wider_bias_tolerance():
    """Consumer MEMS at rest: its noise passes the scatter tests, but this unit's 2 deg/s turn-on
    gyro bias (|b| = 0.035 rad/s) exceeds the default gyro_norm_radps (0.02); widening the bias
    tolerances (not the scatter ones) finds the whole 30 s."""
    assert STATIC.gyro_norm_radps == 0.02 and STATIC.accel_norm_mps2 == 0.1
    imu = simulate_imu(_static((0.0, 0.0, 0.0), 30.0), load_grade("consumer-mems"), seed=2).imu
    assert stationary_detector(imu, window_s=1.0).shape == (0, 2)
    iv = stationary_detector(imu, window_s=1.0, thresholds=dataclasses.replace(
        STATIC, accel_norm_mps2=0.5, gyro_norm_radps=0.1))
    assert iv.shape == (1, 2) and iv[0, 1] - iv[0, 0] >= 29.0


# --- end to end on a flown mission --------------------------------------------------------

def with_hold(truth: pd.DataFrame, hold_s: float) -> pd.DataFrame:
    """The truth with ``hold_s`` of rest at its t = 0 state in front (flight shifted by hold_s)."""
    t = truth["t_s"].to_numpy()
    dt = float(np.median(np.diff(t[:100])))
    n = int(round(hold_s / dt))
    r0 = truth.iloc[0]
    st = static_truth(n * dt / 3600.0, 1.0 / dt, float(r0["lat_rad"]), float(r0["alt_m"]),
                      r0[QUAT_COLS].to_numpy(float))
    cols = DTHETA_COLS + DV_COLS + RATE_COLS + FORCE_COLS
    pre = truth.iloc[np.zeros(n, int)].reset_index(drop=True)
    pre[cols] = st[cols].to_numpy()[:n]
    pre["t_s"] = st["t_s"].to_numpy()[:n]
    pre["mode"] = "ground"
    flown = truth.copy()
    flown["t_s"] = t + n * dt
    flown.loc[0, cols] = st[cols].to_numpy()[1]       # its row 0 (zeros) now ends a rest interval
    return pd.concat([pre, flown], ignore_index=True)


@pytest.fixture(scope="module")
def mission(flights):
    truth, _ = flights.get("full-flight", "c172x")
    T = truth                       # the mission starts with a 60 s hold on the runway
    grade = load_grade("industrial-mems")
    streams, errors = sense(T, SensorSuite(imu=grade), seed=0)
    perfect, _ = sense(T, SensorSuite(imu=load_grade("perfect")), seed=0)
    return T, grade, streams, perfect


def _errors(T, a):
    """Alignment minus truth at a.t_s: (roll, pitch, yaw) [rad], NED position [m], velocity [m/s]."""
    k = int(np.searchsorted(T["t_s"].to_numpy(), a.t_s))
    assert abs(T["t_s"].iloc[k] - a.t_s) < 1e-9
    tr = T.iloc[k]
    rpy = np.array(a.euler_rad) - tr[["roll_rad", "pitch_rad", "yaw_rad"]].to_numpy(float)
    rpy[2] = (rpy[2] + math.pi) % (2 * math.pi) - math.pi
    R_N, R_E = earth.radii(tr["lat_rad"])
    pos = np.array([(a.lat_rad - tr["lat_rad"]) * (R_N + tr["alt_m"]),
                    (a.lon_rad - tr["lon_rad"]) * (R_E + tr["alt_m"]) * math.cos(tr["lat_rad"]),
                    -(a.alt_m - tr["alt_m"])])
    return rpy, pos, a.v_n_mps - tr[["vn_mps", "ve_mps", "vd_mps"]].to_numpy(float)


def test_align_ground_full_flight(mission):
    """Ground alignment on full-flight (industrial-mems): level on the runway hold, heading
    from the takeoff run; roll/pitch/heading/position/velocity within 3 predicted sigma."""
    T, grade, s, _ = mission
    a = align(s["imu"], s["gnss"], s["baro"], mode="ground", prior=ImuPrior.from_grade(grade))
    rpy, pos, vel = _errors(T, a)
    assert np.all(np.abs(rpy) < 3.0 * a.sigma_rpy_rad), (rpy, a.sigma_rpy_rad)
    assert np.all(np.abs(pos) < 3.0 * a.sigma_pos_ned_m), (pos, a.sigma_pos_ned_m)
    assert np.all(np.abs(vel) < 3.0 * a.sigma_v_n_mps), (vel, a.sigma_v_n_mps)
    # the procedure: level during the hold, heading on the runway after the run starts
    assert a.mode == "ground" and a.info["on_ground"]
    assert a.level_window_s[1] <= 60.0 and a.level_window_s[1] - a.level_window_s[0] >= 50.0
    assert 60.0 < a.heading_window_s[0] < a.heading_window_s[1] == pytest.approx(a.t_s, abs=1e-6)
    mode = T["mode"].to_numpy()[int(np.searchsorted(T["t_s"].to_numpy(), a.t_s))]
    assert mode == "takeoff" and T["agl_m"].iloc[int(np.searchsorted(T["t_s"].to_numpy(), a.t_s))] < 2.0
    # the tilt sigma is the accelerometer bias (3 mg -> 3 mrad), the heading sigma the track
    assert 2.5e-3 < a.sigma_rpy_rad[0] < 4e-3
    assert a.sigma_breakdown["tilt_accel_noise"].max() < 1e-4
    # gyro bias estimated from the hold: the realized bias to ARW / sqrt(T) (1.3e-5 rad/s)
    tb = s["imu_bias"]["t_s"].to_numpy()
    k = (tb > a.level_window_s[0]) & (tb <= a.level_window_s[1])
    b_true = s["imu_bias"][["gyro_bias_x_radps", "gyro_bias_y_radps", "gyro_bias_z_radps"]].to_numpy()[k].mean(axis=0)
    assert np.all(np.abs(a.gyro_bias_b_radps - b_true) < 5e-5)
    assert a.baro_offset_m is not None and abs(a.baro_offset_m) < 10.0


def test_align_ground_perfect_imu_closure(mission):
    """Perfect IMU: roll/pitch at the alignment epoch to 1e-7 rad after 18 s of strapdown, heading
    to the runway sideslip + GNSS noise; continuing the navigation keeps the attitude."""
    T, _, _, s = mission
    from testbed.nav.platforms.base import InitState
    a = align(s["imu"], s["gnss"], mode="ground")
    assert isinstance(a, InitState) and a.row == a.imu_index        # the platforms' start state
    rpy, _, _ = _errors(T, a)
    assert np.all(np.abs(rpy[:2]) < 1e-7), rpy
    assert abs(rpy[2]) < 3.0 * a.sigma_rpy_rad[2] and abs(rpy[2]) < 1e-3
    imu = s["imu"]
    k1 = a.imu_index + 60 * 200
    sol = a.strapdown().run(imu["t_s"].to_numpy()[a.imu_index:k1 + 1],
                            imu[DTHETA_COLS].to_numpy()[a.imu_index:k1 + 1],
                            imu[DV_COLS].to_numpy()[a.imu_index:k1 + 1])
    r, p, y = euler_from_quat(sol.q_nb[-1])
    tr = T.iloc[k1]
    assert abs(r - tr["roll_rad"]) < 1e-4 and abs(p - tr["pitch_rad"]) < 1e-4
    assert abs((y - tr["yaw_rad"] + math.pi) % (2 * math.pi) - math.pi - rpy[2]) < 1e-4


def test_align_air_full_flight(mission):
    """Air alignment (first steady straight climb): attitude, position, velocity within 3 sigma;
    the heading error is the c172x's climb sideslip (~1 deg), covered by the crab/sideslip sigma."""
    T, grade, s, _ = mission
    a = align(s["imu"], s["gnss"], mode="air", prior=ImuPrior.from_grade(grade))
    rpy, pos, vel = _errors(T, a)
    assert np.all(np.abs(rpy) < 3.0 * a.sigma_rpy_rad), (rpy, a.sigma_rpy_rad)
    assert np.all(np.abs(pos) < 3.0 * a.sigma_pos_ned_m)
    assert np.all(np.abs(vel) < 3.0 * a.sigma_v_n_mps)
    k = int(np.searchsorted(T["t_s"].to_numpy(), a.t_s))
    assert T["agl_m"].iloc[k] > 50.0 and a.info["mean_speed_mps"] > 30.0
    assert a.gyro_bias_b_radps is None


def test_align_without_a_hold_fails_clearly(mission):
    """Without the hold (data from t = 60 s, when the throttle opens) there is no static
    window: ground alignment refuses, naming what is missing; air alignment still works."""
    _, grade, s, _ = mission
    with pytest.raises(AlignmentError, match="no static interval"):
        align(s["imu"], s["gnss"], mode="ground", t_align_s=60.0)
    a = align(s["imu"], s["gnss"], mode="air", t_align_s=60.0, prior=ImuPrior.from_grade(grade))
    assert a.t_s > 60.0
    with pytest.raises(ValueError, match="mode"):
        align(s["imu"], s["gnss"], mode="sea")


def test_align_ground_removes_gnss_lever_arm(mission):
    """RTK receiver (2 cm) with its antenna 1.2 m forward and 1.5 m above the IMU: the aligned
    IMU position is within 3 sigma only with the lever arm removed (1.9 m otherwise)."""
    T, grade, _, _ = mission
    lever = (1.2, 0.0, -1.5)
    spec = dataclasses.replace(GNSS_SPECS["rtk"], lever_arm_b_m=lever)
    s, _ = sense(T, SensorSuite(imu=grade, gnss=spec), seed=0)
    a = align(s["imu"], s["gnss"], mode="ground", prior=ImuPrior.from_grade(grade),
              gnss_lever_arm_b_m=lever)
    _, pos, vel = _errors(T, a)
    assert np.all(a.sigma_pos_ned_m < 0.05)
    assert np.all(np.abs(pos) < 3.0 * a.sigma_pos_ned_m), (pos, a.sigma_pos_ned_m)
    assert np.all(np.abs(vel) < 3.0 * a.sigma_v_n_mps)
    b = align(s["imu"], s["gnss"], mode="ground", prior=ImuPrior.from_grade(grade))
    _, pos_b, _ = _errors(T, b)
    assert np.linalg.norm(pos_b) > 1.5
