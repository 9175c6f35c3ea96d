"""What each streamed vehicle says about itself: flight mode, health, battery, landed state,
time, altitude, odometry, wind and its estimator's innovation test ratios.

Ground stations read a vehicle's state from a handful of messages; this module computes
their content from the run directory (nothing here is recomputed navigation: it reads the
solutions, sigmas and sensor streams the run wrote).

**Flight mode.**  Every vehicle's HEARTBEAT claims ``MAV_AUTOPILOT_PX4`` and carries a PX4
custom mode (``main_mode << 16 | sub_mode << 24``): MAVProxy (``interpret_px4_mode``) and
MAVSDK (``to_flight_mode_from_px4_mode``) decode it alike, so both show a name (with
``MAV_AUTOPILOT_GENERIC`` MAVProxy read the custom mode as ArduPlane's and MAVSDK as PX4's).
The names stand for the navigation state, not for a control law (the testbed flies no
control loop of a flight stack); the ladder follows what PX4 itself needs for each mode
(manual: nothing, stabilized: attitude, altitude: + a height aid, position: + GNSS):

=====================================  ====================  ==========================
vehicle state                          MAVProxy shows        MAVSDK ``FlightMode``
=====================================  ====================  ==========================
not aligned (no solution yet)          ``MANUAL``            ``MANUAL``
master: ground                         ``LOITER``            ``HOLD``
master: hover, GNSS fix                ``POSCTL``            ``POSCTL``
master: hover, no GNSS fix             ``ALTCTL``            ``ALTCTL``
master: smooth flight, GNSS fix        ``POSCTL``            ``POSCTL``
master: smooth flight, no GNSS fix     ``ALTCTL``            ``ALTCTL``
master: maneuver, GNSS fix             ``ACRO``              ``ACRO``
master: maneuver, no GNSS fix          ``STABILIZED``        ``STABILIZED``
single platform, GNSS-aided, fix       ``POSCTL``            ``POSCTL``
single platform otherwise (baro only)  ``ALTCTL``            ``ALTCTL``
truth                                  ``MISSION``           ``MISSION``
=====================================  ====================  ==========================

The master's class is its detected mode (``master.mode`` of nav.parquet), the GNSS state
the receiver's last delivered fix.  HEARTBEAT ``system_status`` is ``MAV_STATE_CALIBRATING``
while the vehicle is not aligned (the INS is aligning: not flight-ready), ``ACTIVE`` after.

**Health** (SYS_STATUS, every vehicle): present and enabled are the aircraft's sensors
(3-axis gyro and accelerometer, magnetometer when the run has one, static and differential
pressure, GPS, the battery monitor) and the vehicle's estimator (AHRS) with its pre-arm check;
healthy: gyro/accelerometer unless they saturated during the second before, GPS with a fix,
AHRS and pre-arm once the vehicle's solution exists.  A sensor that is not fitted has no
error: its health bit is set for the ones MAVProxy's warning module checks regardless of
presence (magnetometer, geofence, terrain, logging).  MAVSDK's ``health_all_ok`` needs a
calibrated magnetometer, so it is true only for a run sensed with one (``testbed sense
--mag``): without one ``is_magnetometer_calibration_ok`` stays false, as it should.

**Battery.**  The airframes burn fuel (JSBSim's piston engines); what a ground station shows
as the battery is a modelled avionics battery (:data:`BATTERY`): a 3-cell LiPo of 5 Ah,
full at the mission start, at a constant 1.2 A (flight computer, IMU, receiver, radio),
cell voltage linear in the remaining charge from 4.2 V (full) to 3.5 V (empty).

**Landed state** (EXTENDED_SYS_STATE): truth from its motion-mode labels (ground: on ground,
takeoff, landing, else in air); the navigation vehicles from the master's ground detection
(ground: on ground, smooth or maneuver: in air, not aligned: undefined).

**Innovation test ratios** (ESTIMATOR_STATUS, EKF_STATUS_REPORT).  The run directory holds
no innovation record of the filters (nav.parquet has their solutions and predicted sigmas),
so the ratios are recomputed here, for each navigation vehicle, from what it holds: at each
delivered GNSS fix, the fix (position at the antenna: the receiver's lever arm from
errors.json applied with the vehicle's attitude; velocity) minus the vehicle's solution at
the fix's measurement time, against the innovation variance the vehicle's own predicted
sigma and the receiver's reported sigma give, on the EKF's 5-sigma gate (PX4's and
ArduPilot's definition, ``innovation^2 / (gate^2 variance)``: below 1 a fix passes its
gate)::

    pos_horiz = (dN^2 + dE^2) / (25 (sN^2 + sE^2 + rN^2 + rE^2))
    pos_vert  = dD^2 / (25 (sD^2 + rD^2))
    vel       = |dv|^2 / (25 (|s_v|^2 + |r_v|^2))

(s: the vehicle's predicted 1-sigma at that row, r: the fix's).  A ratio is held until
the next fix and is 0 once no fix has arrived for two receiver intervals (nothing to fuse).
EKF_STATUS_REPORT carries their square roots, as ArduPilot sends them.  For a platform that
does not fuse GNSS (schuler, self_damped) the ratios say how far the fixes lie from its
claimed accuracy.

**Wind** (WIND_COV): the truth vehicle sends the true wind.  A navigation vehicle sends the
wind estimate of nav.parquet (columns ``P.wind_n_mps``, ``P.wind_e_mps`` of the vehicle, or of
``ekf`` for the master; ``P.sigma_wind_n_mps``/``_e_mps`` as the accuracy) when the run holds
one; otherwise the wind triangle of its own solution and the airspeed sensor -- ground
velocity minus TAS along the body x axis (angle of attack and sideslip neglected), a 10 s
causal mean, its scatter as the variability -- once the vehicle is aligned.  Vertical wind
is not estimated (0, variance NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.stream import messages as M
from testbed.stream.mavlink_env import mavlink as L

# --- flight modes: PX4 custom modes ------------------------------------------------------
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
            "STABILIZED": 7, "RATTITUDE": 8}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}


def px4_custom_mode(name: str) -> int:
    """PX4 custom_mode of a mode name (a main mode, or an AUTO sub mode such as "MISSION")."""
    if name in PX4_MAIN:
        return PX4_MAIN[name] << 16
    return (PX4_MAIN["AUTO"] << 16) | (PX4_AUTO_SUB[name] << 24)


#: Mode name (as MAVProxy shows it) per vehicle state; see the module's table.
MODE_NAMES = {"none": "MANUAL", "ground": "LOITER", ("smooth", True): "POSCTL",
              ("smooth", False): "ALTCTL", ("maneuver", True): "ACRO",
              ("maneuver", False): "STABILIZED", ("hover", True): "POSCTL", ("hover", False): "ALTCTL",
              "aided": "POSCTL", "unaided": "ALTCTL",
              "truth": "MISSION"}
#: Platforms whose solution is aided by GNSS (the others use the baro only).
GNSS_AIDED = ("gnss_damped", "ekf", "scalar")
BASE_MODE = L.MAV_MODE_FLAG_SAFETY_ARMED | L.MAV_MODE_FLAG_AUTO_ENABLED | L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def master_mode_names(master_mode, gnss_ok) -> np.ndarray:
    """Mode name per packet of the master from its detected class ("none" before the
    navigator starts) and the GNSS state."""
    m = np.asarray(master_mode).astype(str)
    ok = np.asarray(gnss_ok, bool)
    out = np.full(len(m), MODE_NAMES["none"], dtype=object)
    out[m == "ground"] = MODE_NAMES["ground"]
    for cls in ("smooth", "maneuver", "hover"):
        out[(m == cls) & ok] = MODE_NAMES[(cls, True)]
        out[(m == cls) & ~ok] = MODE_NAMES[(cls, False)]
    return out


def platform_mode_names(valid, platform: str, gnss_ok) -> np.ndarray:
    """Mode name per packet of a single platform's vehicle (MANUAL before its solution)."""
    aided = platform in GNSS_AIDED
    out = np.where(np.asarray(gnss_ok, bool) & aided, MODE_NAMES["aided"], MODE_NAMES["unaided"]).astype(object)
    out[~np.asarray(valid, bool)] = MODE_NAMES["none"]
    return out


def custom_modes(names) -> np.ndarray:
    """PX4 custom_mode per packet of mode names."""
    table = {n: px4_custom_mode(n) for n in set(np.asarray(names, dtype=object).tolist())}
    return np.array([table[n] for n in names], dtype=np.int64)


def system_state(valid) -> np.ndarray:
    """HEARTBEAT system_status: CALIBRATING (aligning) until the vehicle's solution exists."""
    return np.where(np.asarray(valid, bool), L.MAV_STATE_ACTIVE, L.MAV_STATE_CALIBRATING)


# --- landed state ------------------------------------------------------------------------
def truth_landed_state(labels) -> np.ndarray:
    """MAV_LANDED_STATE of truth motion-mode labels."""
    lab = np.asarray(labels).astype(str)
    out = np.full(len(lab), L.MAV_LANDED_STATE_IN_AIR, np.int64)
    out[lab == "ground"] = L.MAV_LANDED_STATE_ON_GROUND
    out[lab == "takeoff"] = L.MAV_LANDED_STATE_TAKEOFF
    out[lab == "landing"] = L.MAV_LANDED_STATE_LANDING
    return out


def detected_landed_state(master_mode) -> np.ndarray:
    """MAV_LANDED_STATE from the master's detected class: ground -> on ground, smooth or
    maneuver -> in air, none (not aligned) -> undefined."""
    m = np.asarray(master_mode).astype(str)
    out = np.full(len(m), L.MAV_LANDED_STATE_UNDEFINED, np.int64)
    out[m == "ground"] = L.MAV_LANDED_STATE_ON_GROUND
    out[(m == "smooth") | (m == "maneuver")] = L.MAV_LANDED_STATE_IN_AIR
    return out


# --- battery -----------------------------------------------------------------------------
@dataclass(frozen=True)
class BatteryModel:
    """A modelled avionics battery (the airframes' engines burn fuel): ``cells`` LiPo cells
    of ``capacity_ah``, full at t = 0, discharged at a constant ``current_a``; cell voltage
    linear in the remaining charge from ``full_cell_v`` to ``empty_cell_v``."""
    cells: int = 3
    capacity_ah: float = 5.0
    current_a: float = 1.2
    full_cell_v: float = 4.2
    empty_cell_v: float = 3.5

    def remaining(self, t_s) -> np.ndarray:
        """Remaining share of the charge (0..1) at mission time ``t_s`` [s]."""
        t = np.maximum(np.asarray(t_s, float), 0.0)
        return np.clip(1.0 - self.current_a * t / (3600.0 * self.capacity_ah), 0.0, 1.0)

    def cell_v(self, t_s) -> np.ndarray:
        """Cell voltage [V]."""
        return self.empty_cell_v + (self.full_cell_v - self.empty_cell_v) * self.remaining(t_s)

    def voltage_v(self, t_s) -> np.ndarray:
        """Pack voltage [V]."""
        return self.cells * self.cell_v(t_s)

    def consumed_ah(self, t_s) -> np.ndarray:
        return self.capacity_ah * (1.0 - self.remaining(t_s))

    def energy_j(self, t_s) -> np.ndarray:
        """Energy drawn since t = 0 [J]: the integral of pack voltage x current."""
        t = np.minimum(np.maximum(np.asarray(t_s, float), 0.0), 3600.0 * self.capacity_ah / self.current_a)
        dv = self.full_cell_v - self.empty_cell_v
        integral = self.full_cell_v * t - dv * self.current_a * t * t / (7200.0 * self.capacity_ah)
        return self.cells * self.current_a * integral

    def time_remaining_s(self, t_s) -> np.ndarray:
        return 3600.0 * self.capacity_ah * self.remaining(t_s) / self.current_a


BATTERY = BatteryModel()


def battery_tables(sysid: int, t_s, model: BatteryModel = BATTERY) -> list:
    """BATTERY_STATUS of the modelled avionics battery at times ``t_s``."""
    t = np.asarray(t_s, float)
    n = len(t)
    return [M.battery_status(sysid, t, model.cell_v(t), model.cells, np.full(n, model.current_a),
                             model.consumed_ah(t), model.energy_j(t), model.remaining(t),
                             model.time_remaining_s(t), L.MAV_BATTERY_FUNCTION_AVIONICS,
                             L.MAV_BATTERY_TYPE_LIPO)]


# --- health --------------------------------------------------------------------------------
SENSORS = (L.MAV_SYS_STATUS_SENSOR_3D_GYRO | L.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | L.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | L.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
           | L.MAV_SYS_STATUS_SENSOR_GPS | L.MAV_SYS_STATUS_AHRS | L.MAV_SYS_STATUS_SENSOR_BATTERY
           | L.MAV_SYS_STATUS_PREARM_CHECK)
#: Absent, so not in error (MAVProxy's warning module checks these whether present or not).
ABSENT_OK = (L.MAV_SYS_STATUS_GEOFENCE | L.MAV_SYS_STATUS_TERRAIN | L.MAV_SYS_STATUS_LOGGING)


def sys_status_table(sysid: int, t_s, has_mag: bool, gps_fix, valid, gyro_sat, accel_sat,
                     model: BatteryModel = BATTERY):
    """SYS_STATUS at times ``t_s``: the bits of the module docstring; ``gps_fix``, ``valid``
    (the vehicle's solution exists), ``gyro_sat``/``accel_sat`` (saturated during the second
    before) per packet; the battery's voltage, current and remaining charge."""
    mag = L.MAV_SYS_STATUS_SENSOR_3D_MAG
    present = SENSORS | (mag if has_mag else 0)
    health = np.full(len(t_s), present | ABSENT_OK | (0 if has_mag else mag), np.int64)
    for bad, bits in ((~np.asarray(gps_fix, bool), L.MAV_SYS_STATUS_SENSOR_GPS),
                      (~np.asarray(valid, bool), L.MAV_SYS_STATUS_AHRS | L.MAV_SYS_STATUS_PREARM_CHECK),
                      (np.asarray(gyro_sat, bool), L.MAV_SYS_STATUS_SENSOR_3D_GYRO),
                      (np.asarray(accel_sat, bool), L.MAV_SYS_STATUS_SENSOR_3D_ACCEL)):
        health = np.where(bad, health & ~bits, health)
    t = np.asarray(t_s, float)
    return M.sys_status(sysid, t, present, health, model.voltage_v(t), np.full(len(t), model.current_a),
                        model.remaining(t))


# --- innovation test ratios ----------------------------------------------------------------
GATE_SIGMA = 5.0


@dataclass
class Fixes:
    """The receiver's delivered fixes (fix_type > 0): measurement and delivery times [s],
    position, velocity NED, reported 1-sigma position [m] and velocity [m/s] (n, 3)."""
    t_s: np.ndarray
    t_avail_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    alt_m: np.ndarray
    v_mps: np.ndarray
    sigma_m: np.ndarray
    vel_sigma_mps: np.ndarray
    lever_arm_b_m: np.ndarray
    interval_s: float


def fixes_of(run) -> Fixes:
    """The valid fixes of a run directory's gnss.parquet, with the receiver's velocity
    sigma and lever arm from errors.json (0 when not recorded)."""
    g = run.gnss
    ok = g["fix_type"].to_numpy() > 0
    t = g["t_s"].to_numpy(float)
    ta = (g["t_avail_s"] if "t_avail_s" in g.columns else g["t_s"]).to_numpy(float)
    spec = ((run.errors or {}).get("gnss") or {}).get("spec") or {}

    def vec(key, default):
        try:
            v = np.asarray(spec[key], float).reshape(3)
            return v if np.isfinite(v).all() else np.asarray(default, float)
        except (KeyError, TypeError, ValueError):
            return np.asarray(default, float)
    vs = vec("vel_sigma_mps", [np.nan] * 3)
    col = lambda c: g[c].to_numpy(float)[ok]      # noqa: E731
    dt = np.diff(t)
    return Fixes(t[ok], ta[ok], col("lat_rad"), col("lon_rad"), col("alt_m"),
                 np.column_stack([col("vn_mps"), col("ve_mps"), col("vd_mps")]),
                 np.column_stack([col("sigma_n_m"), col("sigma_e_m"), col("sigma_d_m")]),
                 np.broadcast_to(vs, (int(ok.sum()), 3)), vec("lever_arm_b_m", [0.0, 0.0, 0.0]),
                 float(np.median(dt)) if dt.size else 1.0)


def _unit_quat(q):
    q = np.asarray(q, float)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def innovation_ratios(run, solution: str, fixes: Fixes, gate: float = GATE_SIGMA) -> dict:
    """Test ratios of each fix against one navigation solution of the run (module docstring):
    {"t_avail_s", "vel", "pos_h", "pos_v"} per fix, NaN where the solution or its sigma does
    not exist at the fix's time."""
    from testbed.rotations import dcm_from_quat
    from testbed.scoring import position_error_ned

    nav = run.nav
    t = nav["t_s"].to_numpy(float)
    k = np.clip(np.searchsorted(t, fixes.t_s + 1e-9, side="right") - 1, 0, len(t) - 1)
    col = lambda c: nav[f"{solution}.{c}"].to_numpy(float)[k]      # noqa: E731
    lat, lon, alt = col("lat_rad"), col("lon_rad"), col("alt_m")
    v = np.column_stack([col("vn_mps"), col("ve_mps"), col("vd_mps")])
    q = np.column_stack([col("qw"), col("qx"), col("qy"), col("qz")])
    have_sigma = f"{solution}.sigma_n_m" in nav.columns
    sg = (np.column_stack([col(f"sigma_{c}") for c in ("n_m", "e_m", "d_m", "vn_mps", "ve_mps", "vd_mps")])
          if have_sigma else np.full((len(k), 6), np.nan))
    ok = np.isfinite(lat) & np.isfinite(q).all(axis=1) & np.isfinite(sg).all(axis=1)
    out = {"t_avail_s": fixes.t_avail_s, **{x: np.full(len(k), np.nan) for x in ("vel", "pos_h", "pos_v")}}
    if not ok.any():
        return out
    # the fix is the antenna's position: the solution (at the IMU) plus the lever arm in n
    d = position_error_ned(fixes.lat_rad[ok], fixes.lon_rad[ok], fixes.alt_m[ok], lat[ok], lon[ok], alt[ok])
    d = d - np.einsum("nij,j->ni", dcm_from_quat(_unit_quat(q[ok])), fixes.lever_arm_b_m)
    dv = fixes.v_mps[ok] - v[ok]
    s2, r2 = sg[ok] ** 2, fixes.sigma_m[ok] ** 2
    g2 = gate * gate
    out["pos_h"][ok] = (d[:, 0] ** 2 + d[:, 1] ** 2) / (g2 * (s2[:, 0] + s2[:, 1] + r2[:, 0] + r2[:, 1]))
    out["pos_v"][ok] = d[:, 2] ** 2 / (g2 * (s2[:, 2] + r2[:, 2]))
    rv2 = np.nan_to_num(fixes.vel_sigma_mps[ok] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        out["vel"][ok] = (dv ** 2).sum(axis=1) / (g2 * (s2[:, 3:6].sum(axis=1) + rv2.sum(axis=1)))
    # a zero sigma (a replay whose receiver's velocity sigma is unknown, a collapsed
    # covariance) makes a ratio overflow a MAVLink float: the largest float32 says "far out"
    big = float(np.finfo(np.float32).max)
    for x in ("vel", "pos_h", "pos_v"):
        out[x] = np.where(np.isnan(out[x]), np.nan, np.minimum(out[x], big))
    return out


def ratios_at(ratios: dict, t_s, stale_s: float) -> dict:
    """The latest fix's ratios at times ``t_s`` (0 before the first fix, when the latest is
    older than ``stale_s``, or NaN: nothing fused)."""
    ta = ratios["t_avail_s"]
    i = np.searchsorted(ta, np.asarray(t_s, float) + 1e-9, side="right") - 1
    fresh = (i >= 0) & (np.asarray(t_s, float) - ta[np.maximum(i, 0)] <= stale_s)
    return {x: np.where(fresh, np.nan_to_num(ratios[x][np.maximum(i, 0)]), 0.0) for x in ("vel", "pos_h", "pos_v")}


EST_FLAGS = (L.ESTIMATOR_ATTITUDE | L.ESTIMATOR_VELOCITY_HORIZ | L.ESTIMATOR_VELOCITY_VERT
             | L.ESTIMATOR_POS_HORIZ_REL | L.ESTIMATOR_POS_VERT_ABS)


def estimator_tables(sysid: int, t_s, valid, sigma_m, gnss_ok, ratios: dict) -> list:
    """ESTIMATOR_STATUS and EKF_STATUS_REPORT at the nav times: flags (nothing valid before
    the solution exists: EKF_UNINITIALIZED; absolute horizontal position with a fix; a GPS
    glitch when the horizontal position ratio exceeds 1), the test ratios, the predicted
    1-sigma horizontal and vertical accuracy [m]."""
    ok = np.asarray(valid, bool)
    glitch = ratios["pos_h"] > 1.0
    flags = np.where(gnss_ok, EST_FLAGS | L.ESTIMATOR_POS_HORIZ_ABS, EST_FLAGS | L.ESTIMATOR_PRED_POS_HORIZ_REL)
    flags = np.where(glitch, flags | L.ESTIMATOR_GPS_GLITCH, flags)
    flags = np.where(ok, flags, 0)
    # EKF_STATUS_FLAGS share the first ten bits; the glitch and "uninitialized" bits differ
    ekf = np.where(glitch, (flags & ~L.ESTIMATOR_GPS_GLITCH) | L.EKF_GPS_GLITCHING, flags)
    ekf = np.where(ok, ekf, L.EKF_UNINITIALIZED)
    sg = np.asarray(sigma_m, float)
    r = {x: np.where(ok, ratios[x], 0.0) for x in ratios}
    return [M.estimator_status(sysid, t_s, flags, np.hypot(sg[:, 0], sg[:, 1]), sg[:, 2],
                               r["vel"], r["pos_h"], r["pos_v"]),
            M.ekf_status_report(sysid, t_s, ekf, r["vel"], r["pos_h"], r["pos_v"])]


# --- odometry -------------------------------------------------------------------------------
_TRI = {(i, j): i * 6 - i * (i - 1) // 2 + (j - i) for i in range(6) for j in range(i, 6)}


def odometry_table(sysid: int, t_s, ned_m, q, v_ned_mps, w_radps, sigma, estimator_type: int):
    """ODOMETRY of a solution: local NED position from home, q_nb, body-frame velocity and
    rates; covariances from the predicted 1-sigma (n, 9) (SIGMA_COLS order: roll, pitch, yaw,
    vN, vE, vD, N, E, D; the velocity's rotated into the body frame; rate covariances unknown,
    NaN), zero for truth (``sigma`` None)."""
    from testbed.rotations import dcm_from_quat
    q = _unit_quat(q)
    C = dcm_from_quat(q)                                       # C_nb
    v_b = np.einsum("nji,nj->ni", C, np.asarray(v_ned_mps, float))
    n = len(q)
    pose, vel = np.zeros((n, 21)), np.zeros((n, 21))
    if sigma is not None:
        s2 = np.asarray(sigma, float) ** 2
        for i, c in enumerate((6, 7, 8, 0, 1, 2)):             # x y z roll pitch yaw
            pose[:, _TRI[(i, i)]] = s2[:, c]
        P_b = np.einsum("nji,nj,njk->nik", C, s2[:, 3:6], C)  # C^T diag(s^2) C
        for i in range(3):
            for j in range(i, 3):
                vel[:, _TRI[(i, j)]] = P_b[:, i, j]
        for i in range(3, 6):
            vel[:, _TRI[(i, i)]] = np.nan
    return M.odometry(sysid, t_s, ned_m, q, v_b, w_radps, pose, vel, estimator_type)


# --- wind -----------------------------------------------------------------------------------
WIND_WINDOW_S = 10.0


def _causal_mean(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(mean, variance) over the last ``n`` samples of each column (fewer at the start)."""
    c = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    c2 = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x * x, axis=0)])
    i = np.arange(1, len(x) + 1)
    j = np.maximum(i - n, 0)
    cnt = (i - j)[:, None]
    mean = (c[i] - c[j]) / cnt
    var = np.maximum((c2[i] - c2[j]) / cnt - mean ** 2, 0.0)
    return mean, var


def wind_triangle(v_ned_mps, q, tas_mps, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(wind (n, 3) [m/s], horizontal variability [m^2/s^2]): ground velocity minus TAS along
    the body x axis, horizontal, a :data:`WIND_WINDOW_S` causal mean (module docstring)."""
    from testbed.rotations import dcm_from_quat
    C = dcm_from_quat(_unit_quat(q))
    air = C[:, :2, 0] * np.asarray(tas_mps, float)[:, None]
    w = np.asarray(v_ned_mps, float)[:, :2] - air
    mean, var = _causal_mean(w, max(1, int(round(WIND_WINDOW_S * rate_hz))))
    return np.column_stack([mean, np.zeros(len(mean))]), var.sum(axis=1)


def wind_table(sysid: int, t_s, wind, var_h, alt_m, acc_h) -> object:
    n = len(t_s)
    return M.wind_cov(sysid, t_s, wind, var_h, np.full(n, np.nan), alt_m, acc_h, np.full(n, np.nan))


def nav_wind(run, solution: str, rows, t_s, v, q, alt, tas, rate_hz: float):
    """WIND_COV of a navigation vehicle at nav rows ``rows`` (module docstring), None when
    the vehicle has no solution there."""
    nav = run.nav
    for p in dict.fromkeys((solution, "ekf")):
        if f"{p}.wind_n_mps" in nav.columns and f"{p}.wind_e_mps" in nav.columns:
            w = np.column_stack([nav[f"{p}.wind_n_mps"].to_numpy(float)[rows],
                                 nav[f"{p}.wind_e_mps"].to_numpy(float)[rows], np.zeros(len(rows))])
            sig = [nav[f"{p}.sigma_wind_{c}_mps"].to_numpy(float)[rows] if f"{p}.sigma_wind_{c}_mps" in nav.columns
                   else np.full(len(rows), np.nan) for c in ("n", "e")]
            ok = np.isfinite(w).all(axis=1)
            _, var = _causal_mean(np.nan_to_num(w[:, :2]), max(1, int(round(WIND_WINDOW_S * rate_hz))))
            return ok, w, var.sum(axis=1), np.hypot(*sig)
    ok = np.isfinite(v).all(axis=1) & np.isfinite(q).all(axis=1) & np.isfinite(tas)
    w, var = np.full((len(rows), 3), np.nan), np.full(len(rows), np.nan)
    if ok.any():
        w[ok], var[ok] = wind_triangle(v[ok], q[ok], tas[ok], rate_hz)
    return ok, w, var, np.full(len(rows), np.nan)


def every_second(t_nav, t_hb) -> np.ndarray:
    """Indices of the nav samples at the heartbeat times (the latest at or before each)."""
    return np.clip(np.searchsorted(t_nav, np.asarray(t_hb) + 1e-9, side="right") - 1, 0, len(t_nav) - 1)


#: ALTITUDE.altitude_terrain of a vehicle without a terrain database or altimeter (the
#: common set: below -1000 m is unknown).
UNKNOWN_TERRAIN_M = -10000.0
