"""SI -> MAVLink field conversions, in one place, vectorized over the run.

Every integer field of the common message set has a unit and a C type; each converter here
takes SI arrays (rad, m, m/s, Pa, s) and returns the integer the field carries, rounded to
nearest and clamped to the type's range, with the field's "unknown" value where the input is
NaN.  The precision a receiver gets back is the field's resolution, half of it after the
rounding:

=====================  ===================  =======================================
field unit             converter            decoded precision
=====================  ===================  =======================================
degE7 (lat, lon)       :func:`deg_e7`       0.5e-7 deg (about 5.6 mm of latitude)
mm (alt, relative_alt) :func:`mm`           0.5 mm
cm/s (vx, vy, vz)      :func:`cm_s`         0.5 cm/s; int16 clamps at +-327.67 m/s
cdeg (hdg, cog)        :func:`cdeg_0_360`   0.005 deg, 0..35999, UINT16_MAX unknown
DOP x 100 (eph, epv)   :func:`centi`        0.005, UINT16_MAX unknown
float fields           (float32 on wire)    float32 rounding of the SI value
=====================  ===================  =======================================

:class:`Table` is one message type of one vehicle over the run: its send times and the
positional arguments of pymavlink's ``<name>_send`` per packet, built column-wise with numpy
(no per-sample Python arithmetic) and turned into tuples once.

Altitudes: the simulated world's mean sea level is the WGS-84 ellipsoid (JSBSim's atmosphere
is referenced to it; the baro tracks ``alt_m`` to centimetres, see
:mod:`testbed.sensors.baro`), so the "MSL" altitude fields carry ``alt_m`` and
``alt_ellipsoid`` carries the same number.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from testbed.earth import G0_MPS2
# the ISA atmosphere is sensors.baro's (re-exported: the message fields use it)
from testbed.sensors.baro import (RHO0_KGPM3, air_density, dynamic_pressure_pa, eas_mps,  # noqa: F401
                                  isa_temperature_k)

INT8 = (-(2 ** 7), 2 ** 7 - 1)
UINT8 = (0, 2 ** 8 - 1)
INT16 = (-(2 ** 15), 2 ** 15 - 1)
UINT16 = (0, 2 ** 16 - 1)
INT32 = (-(2 ** 31), 2 ** 31 - 1)
UINT32 = (0, 2 ** 32 - 1)
UINT16_MAX = UINT16[1]
UINT32_MAX = UINT32[1]

UT_PER_GAUSS = 100.0


def clamp_int(x, lim: tuple[int, int], invalid: int | None = None) -> np.ndarray:
    """``x`` rounded to nearest and clamped into ``lim`` (int64 array); NaN -> ``invalid``
    (None: the clamped 0).  Clamping, not wrapping: a 400 m/s velocity in an int16 cm/s field
    reads 327.67 m/s, never a negative number."""
    x = np.asarray(x, dtype=float)
    bad = ~np.isfinite(x)
    with np.errstate(invalid="ignore"):
        y = np.clip(np.rint(np.where(bad, 0.0, x)), lim[0], lim[1]).astype(np.int64)
    if invalid is not None and bad.any():
        y[bad] = invalid
    return y


def deg_e7(rad) -> np.ndarray:
    """Latitude/longitude [rad] -> degE7 (int32)."""
    return clamp_int(np.degrees(np.asarray(rad, float)) * 1e7, INT32)


def mm(m, lim=INT32, invalid=None) -> np.ndarray:
    """Length [m] -> mm (int32 by default)."""
    return clamp_int(np.asarray(m, float) * 1e3, lim, invalid)


def cm_s(mps, lim=INT16, invalid=None) -> np.ndarray:
    """Speed [m/s] -> cm/s (int16 by default)."""
    return clamp_int(np.asarray(mps, float) * 100.0, lim, invalid)


def cdeg_0_360(rad) -> np.ndarray:
    """Heading/course [rad] -> cdeg in 0..35999 (uint16); NaN -> UINT16_MAX (unknown)."""
    a = np.asarray(rad, float)
    c = np.rint(np.mod(np.degrees(a), 360.0) * 100.0)
    return clamp_int(np.where(c >= 36000.0, c - 36000.0, c), UINT16, UINT16_MAX)


def deg_0_360(rad) -> np.ndarray:
    """Heading [rad] -> whole degrees 0..359 (VFR_HUD.heading, int16); NaN -> 0."""
    d = np.rint(np.mod(np.degrees(np.asarray(rad, float)), 360.0))
    return clamp_int(np.where(d >= 360.0, d - 360.0, d), INT16)


def centi(x, lim=UINT16, invalid=UINT16_MAX) -> np.ndarray:
    """A dimensionless figure (DOP) -> x 100 (uint16); NaN -> UINT16_MAX (unknown)."""
    return clamp_int(np.asarray(x, float) * 100.0, lim, invalid)


def time_ms(t_s) -> np.ndarray:
    """Time since boot [s] -> ms (``time_boot_ms``, uint32)."""
    return clamp_int(np.asarray(t_s, float) * 1e3, UINT32)


def time_us(t_s) -> np.ndarray:
    """Time since boot [s] -> us (``time_usec``, uint64; non-negative)."""
    t = np.asarray(t_s, float)
    return np.rint(np.maximum(t, 0.0) * 1e6).astype(np.int64)


def hpa(pa) -> np.ndarray:
    """Pressure [Pa] -> hPa (float fields)."""
    return np.asarray(pa, float) / 100.0


def mg(mps2) -> np.ndarray:
    """Specific force [m/s^2] -> milli-g (int16), g = 9.80665 m/s^2."""
    return clamp_int(np.asarray(mps2, float) / G0_MPS2 * 1e3, INT16)


def chars(text: str, size: int) -> bytes:
    """A char[size] field: UTF-8, cut to ``size`` bytes (MAVLink pads with NUL)."""
    return text.encode("utf-8")[:size]


# ---------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------

@dataclass
class Table:
    """One message type of one vehicle: ``rows[i]`` are the positional arguments of
    ``MAVLink.<name.lower()>_send`` for the packet sent at ``t_s[i]`` [s, simulated].

    ``prio`` orders packets of the same time (lower first), so that a plan is a total order
    independent of how the tables were assembled."""
    name: str
    sysid: int
    t_s: np.ndarray
    rows: list = field(repr=False)
    prio: int = 50

    def __post_init__(self):
        self.t_s = np.asarray(self.t_s, dtype=float)
        if len(self.rows) != len(self.t_s):
            raise ValueError(f"{self.name}: {len(self.rows)} rows for {len(self.t_s)} times")

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def msgid(self) -> int:
        from testbed.stream.mavlink_env import mavlink
        return getattr(mavlink, f"MAVLINK_MSG_ID_{self.name}")


def rows_of(*cols) -> list[tuple]:
    """Per-packet argument tuples from columns (numpy arrays become Python ints/floats via
    ``tolist``; a column may also be a list, e.g. of bytes or of 4-float lists)."""
    return list(zip(*(c.tolist() if isinstance(c, np.ndarray) else c for c in cols)))


def const(value, n: int) -> list:
    """A column of ``n`` copies of ``value``."""
    return [value] * n


# ---------------------------------------------------------------------------
# Message builders: SI arrays -> one Table each (units of every argument as the common set)
# ---------------------------------------------------------------------------

def heartbeat(sysid: int, t_s, system_status, base_mode, mav_type: int, autopilot: int,
              custom_mode=0) -> Table:
    """HEARTBEAT: ``system_status`` (n,) MAV_STATE, ``base_mode`` and ``custom_mode`` (a
    scalar or (n,) per packet: the flight mode, see :mod:`testbed.stream.status`)."""
    n = len(t_s)
    col = lambda x: np.broadcast_to(np.asarray(x, np.int64), (n,)).copy()     # noqa: E731
    return Table("HEARTBEAT", sysid, t_s, rows_of(const(mav_type, n), const(autopilot, n),
                                                   col(base_mode), col(custom_mode),
                                                   np.asarray(system_status, np.int64)), prio=0)


def sys_status(sysid: int, t_s, present: int, health, voltage_v=None, current_a=None,
               remaining=None) -> Table:
    """SYS_STATUS: sensor bitmaps (present = enabled), ``health`` (n,) bitmap per packet, and
    the battery: voltage [V] -> mV, current [A] -> cA, remaining share 0..1 -> % (each (n,);
    None or NaN: the field's "not measured" value, UINT16_MAX, -1, -1)."""
    n = len(t_s)
    nan = np.full(n, np.nan)
    v = mm(nan if voltage_v is None else voltage_v, UINT16, UINT16_MAX)
    c = clamp_int(np.asarray(nan if current_a is None else current_a, float) * 100.0, INT16, -1)
    r = clamp_int(np.asarray(nan if remaining is None else remaining, float) * 100.0, (0, 100), -1)
    return Table("SYS_STATUS", sysid, t_s, rows_of(
        const(present, n), const(present, n), np.asarray(health, np.int64), const(0, n),
        v, c, r, *(const(0, n) for _ in range(6))), prio=1)


def battery_status(sysid: int, t_s, cell_v, cells: int, current_a, consumed_ah, energy_j, remaining,
                   time_remaining_s, battery_function: int, battery_type: int) -> Table:
    """BATTERY_STATUS of one battery (id 0): ``cells`` cell voltages of ``cell_v`` (n,) [V]
    (the rest UINT16_MAX, "no cell"), current [A] -> cA, consumed charge [Ah] -> mAh, energy [J]
    -> hJ, remaining share 0..1 -> %, time remaining [s]; temperature unknown (INT16_MAX)."""
    n = len(t_s)
    mv = mm(cell_v, UINT16, UINT16_MAX).tolist()
    volts = [[x] * cells + [UINT16_MAX] * (10 - cells) for x in mv]
    return Table("BATTERY_STATUS", sysid, t_s, rows_of(
        const(0, n), const(battery_function, n), const(battery_type, n), const(INT16[1], n), volts,
        clamp_int(np.asarray(current_a, float) * 100.0, INT16, -1),
        clamp_int(np.asarray(consumed_ah, float) * 1e3, INT32, -1),
        clamp_int(np.asarray(energy_j, float) / 100.0, INT32, -1),
        clamp_int(np.asarray(remaining, float) * 100.0, (0, 100), -1),
        clamp_int(time_remaining_s, INT32, 0)), prio=3)


def extended_sys_state(sysid: int, t_s, landed_state) -> Table:
    """EXTENDED_SYS_STATE: not a VTOL (MAV_VTOL_STATE_UNDEFINED), MAV_LANDED_STATE (n,)."""
    n = len(t_s)
    return Table("EXTENDED_SYS_STATE", sysid, t_s, rows_of(const(0, n), np.asarray(landed_state, np.int64)),
                 prio=4)


def system_time(sysid: int, t_s, epoch_us: int) -> Table:
    """SYSTEM_TIME: UTC [us since the Unix epoch] of simulated time ``t_s`` on the run's
    epoch ``epoch_us`` (its GPS time at t = 0), and the time since boot [ms]."""
    return Table("SYSTEM_TIME", sysid, t_s, rows_of(int(epoch_us) + time_us(t_s), time_ms(t_s)), prio=5)


def altitude(sysid: int, t_s, monotonic_m, amsl_m, local_m, relative_m, terrain_m, clearance_m) -> Table:
    """ALTITUDE [m, up]: monotonic (the baro's), AMSL, local (above the local origin),
    relative (above home), above terrain (< -1000: unknown) and bottom clearance (< 0: no
    measurement)."""
    return Table("ALTITUDE", sysid, t_s, rows_of(
        time_us(t_s), *(np.asarray(x, float) for x in (monotonic_m, amsl_m, local_m, relative_m,
                                                       terrain_m, clearance_m))), prio=17)


def odometry(sysid: int, t_s, ned_m, q, v_body_mps, w_radps, pose_cov, vel_cov, estimator_type: int) -> Table:
    """ODOMETRY: position [m] in MAV_FRAME_LOCAL_NED (from home), attitude q_nb (w first),
    velocity [m/s] and rates [rad/s] in MAV_FRAME_BODY_FRD, and the 21-element upper triangles
    of the pose (x, y, z, roll, pitch, yaw) and velocity covariances ((n, 21); NaN first:
    unknown)."""
    p, v, w = (np.asarray(x, float) for x in (ned_m, v_body_mps, w_radps))
    n = len(p)
    return Table("ODOMETRY", sysid, t_s, rows_of(
        time_us(t_s), const(1, n), const(12, n), p[:, 0], p[:, 1], p[:, 2],
        np.asarray(q, float).tolist(), v[:, 0], v[:, 1], v[:, 2], w[:, 0], w[:, 1], w[:, 2],
        np.asarray(pose_cov, float).tolist(), np.asarray(vel_cov, float).tolist(), const(0, n),
        const(estimator_type, n), const(0, n)), prio=18)


def wind_cov(sysid: int, t_s, wind_ned_mps, var_horiz, var_vert, alt_m, horiz_acc_mps, vert_acc_mps) -> Table:
    """WIND_COV: wind [m/s] NED (the direction it blows to), variability [m^2/s^2], altitude
    [m AMSL], 1-sigma accuracy [m/s] (NaN: not claimed)."""
    w = np.asarray(wind_ned_mps, float)
    return Table("WIND_COV", sysid, t_s, rows_of(
        time_us(t_s), w[:, 0], w[:, 1], w[:, 2], *(np.asarray(x, float) for x in (
            var_horiz, var_vert, alt_m, horiz_acc_mps, vert_acc_mps))), prio=19)


def attitude(sysid: int, t_s, rpy_rad, w_radps) -> Table:
    """ATTITUDE: Euler 3-2-1 [rad] and body rates [rad/s] (float)."""
    rpy, w = np.asarray(rpy_rad, float), np.asarray(w_radps, float)
    return Table("ATTITUDE", sysid, t_s, rows_of(time_ms(t_s), rpy[:, 0], rpy[:, 1], rpy[:, 2],
                                                  w[:, 0], w[:, 1], w[:, 2]), prio=10)


def attitude_quaternion(sysid: int, t_s, q, w_radps) -> Table:
    """ATTITUDE_QUATERNION: q_nb scalar first (q1 = w), body rates [rad/s]."""
    q, w = np.asarray(q, float), np.asarray(w_radps, float)
    return Table("ATTITUDE_QUATERNION", sysid, t_s, rows_of(
        time_ms(t_s), q[:, 0], q[:, 1], q[:, 2], q[:, 3], w[:, 0], w[:, 1], w[:, 2]), prio=11)


def global_position_int(sysid: int, t_s, lat_rad, lon_rad, alt_m, home_alt_m: float, v_ned_mps,
                        yaw_rad) -> Table:
    """GLOBAL_POSITION_INT: degE7, alt and relative_alt (above home) in mm, NED velocity in
    cm/s (int16, clamped), hdg in cdeg 0..35999 (UINT16_MAX unknown)."""
    v = np.asarray(v_ned_mps, float)
    alt = np.asarray(alt_m, float)
    return Table("GLOBAL_POSITION_INT", sysid, t_s, rows_of(
        time_ms(t_s), deg_e7(lat_rad), deg_e7(lon_rad), mm(alt), mm(alt - home_alt_m),
        cm_s(v[:, 0]), cm_s(v[:, 1]), cm_s(v[:, 2]), cdeg_0_360(yaw_rad)), prio=12)


def local_position_ned(sysid: int, t_s, ned_m, v_ned_mps) -> Table:
    """LOCAL_POSITION_NED: position [m] from the local origin (home), velocity [m/s]."""
    p, v = np.asarray(ned_m, float), np.asarray(v_ned_mps, float)
    return Table("LOCAL_POSITION_NED", sysid, t_s, rows_of(
        time_ms(t_s), p[:, 0], p[:, 1], p[:, 2], v[:, 0], v[:, 1], v[:, 2]), prio=13)


def vfr_hud(sysid: int, t_s, airspeed_mps, v_ned_mps, yaw_rad, alt_m) -> Table:
    """VFR_HUD: indicated (equivalent) airspeed and ground speed [m/s], heading [deg 0..359],
    throttle 0 (not recorded), MSL altitude [m], climb rate [m/s, up]."""
    v = np.asarray(v_ned_mps, float)
    n = len(t_s)
    return Table("VFR_HUD", sysid, t_s, rows_of(
        np.nan_to_num(np.asarray(airspeed_mps, float)), np.hypot(v[:, 0], v[:, 1]),
        deg_0_360(yaw_rad), const(0, n), np.asarray(alt_m, float), -v[:, 2]), prio=14)


def estimator_status(sysid: int, t_s, flags, pos_h_sigma_m, pos_v_sigma_m, vel_ratio=None,
                     pos_h_ratio=None, pos_v_ratio=None) -> Table:
    """ESTIMATOR_STATUS: validity flags, the innovation test ratios of velocity, horizontal and
    vertical position (None: 0, nothing fused; magnetometer, height above ground and airspeed
    are not fused: 0), predicted 1-sigma horizontal (radial, sqrt(sN^2 + sE^2)) and vertical
    accuracy [m]."""
    n = len(t_s)
    z = np.zeros(n)
    r = [z if x is None else np.asarray(x, float) for x in (vel_ratio, pos_h_ratio, pos_v_ratio)]
    return Table("ESTIMATOR_STATUS", sysid, t_s, rows_of(
        time_us(t_s), np.asarray(flags, np.int64), *r, z, z, z,
        np.asarray(pos_h_sigma_m, float), np.asarray(pos_v_sigma_m, float)), prio=15)


def ekf_status_report(sysid: int, t_s, flags, vel, pos_h, pos_v) -> Table:
    """EKF_STATUS_REPORT (ArduPilot's): EKF_STATUS_FLAGS and, in its "variance" fields, the
    square roots of the innovation test ratios (as ArduPilot sends them: < 0.5 good, > 1 the
    measurement fails its gate); compass, terrain and airspeed not fused (0)."""
    n = len(t_s)
    z = np.zeros(n)
    return Table("EKF_STATUS_REPORT", sysid, t_s, rows_of(
        np.asarray(flags, np.int64), *(np.sqrt(np.asarray(x, float)) for x in (vel, pos_h, pos_v)), z, z, z),
        prio=15)


def named_value_float(sysid: int, t_s, values: dict) -> Table:
    """NAMED_VALUE_FLOAT: one packet per name and time, names in ``values`` order (each
    <= 10 characters, the field's size)."""
    t = np.asarray(t_s, float)
    names = list(values)
    for k in names:
        if len(k.encode()) > 10:
            raise ValueError(f"NAMED_VALUE_FLOAT name {k!r} is longer than 10 characters")
    n, m = len(t), len(names)
    tt = np.repeat(t, m)
    name_col = [chars(k, 10) for k in names] * n
    vals = np.stack([np.asarray(values[k], float) for k in names], axis=1).reshape(-1) if m else np.zeros(0)
    return Table("NAMED_VALUE_FLOAT", sysid, tt, rows_of(time_ms(tt), name_col, vals), prio=16)


def statustext(sysid: int, t_s, severity, texts) -> Table:
    """STATUSTEXT: MAV_SEVERITY and text (<= 50 bytes, one chunk)."""
    return Table("STATUSTEXT", sysid, t_s, rows_of(np.asarray(severity, np.int64),
                                                    [chars(s, 50) for s in texts]), prio=2)


def gps_raw_int(sysid: int, t_send_s, t_fix_s, fix_type, lat_rad, lon_rad, alt_m, v_ned_mps,
                hdop, vdop, num_sats, h_acc_m, v_acc_m, vel_acc_mps) -> Table:
    """GPS_RAW_INT of the simulated receiver: eph/epv = HDOP/VDOP x 100 (dimensionless, as
    the common set defines them), h_acc/v_acc in mm, vel_acc in mm/s; without a fix lat/lon/alt
    0 and every accuracy "unknown" (UINT16_MAX, UINT32_MAX)."""
    v = np.asarray(v_ned_mps, float)
    nofix = np.asarray(fix_type) == 0
    vel = np.hypot(v[:, 0], v[:, 1])
    cog = np.arctan2(v[:, 1], v[:, 0])
    alt = mm(np.where(nofix, 0.0, alt_m))
    return Table("GPS_RAW_INT", sysid, t_send_s, rows_of(
        time_us(t_fix_s), np.asarray(fix_type, np.int64),
        deg_e7(np.where(nofix, 0.0, lat_rad)), deg_e7(np.where(nofix, 0.0, lon_rad)), alt,
        centi(hdop), centi(vdop), cm_s(vel, UINT16, UINT16_MAX), cdeg_0_360(cog),
        clamp_int(num_sats, UINT8), alt, mm(h_acc_m, UINT32, UINT32_MAX),
        mm(v_acc_m, UINT32, UINT32_MAX), mm(vel_acc_mps, UINT32, UINT32_MAX),
        const(0, len(v)), const(0, len(v))), prio=20)


def imu_sensor(name: str, sysid: int, t_s, acc_mps2, gyro_radps, mag_uT, abs_pressure_pa,
               diff_pressure_pa, pressure_alt_m, temperature_k, fields_updated) -> Table:
    """HIGHRES_IMU or HIL_SENSOR (same layout): specific force [m/s^2] and rate [rad/s] in
    body FRD, field [gauss], pressures [hPa], pressure altitude [m], temperature [degC], and
    the bitmap of the fields updated since the previous packet."""
    a, w, b = (np.asarray(x, float) for x in (acc_mps2, gyro_radps, mag_uT))
    g = np.nan_to_num(b) / UT_PER_GAUSS
    return Table(name, sysid, t_s, rows_of(
        time_us(t_s), a[:, 0], a[:, 1], a[:, 2], w[:, 0], w[:, 1], w[:, 2], g[:, 0], g[:, 1], g[:, 2],
        hpa(abs_pressure_pa), hpa(diff_pressure_pa), np.asarray(pressure_alt_m, float),
        np.asarray(temperature_k, float) - 273.15, np.asarray(fields_updated, np.int64),
        const(0, len(a))), prio=30 if name == "HIGHRES_IMU" else 40)


def scaled_pressure(sysid: int, t_s, abs_pressure_pa, diff_pressure_pa, temperature_k) -> Table:
    """SCALED_PRESSURE: pressures [hPa], temperature [cdegC, int16]."""
    temp = clamp_int((np.asarray(temperature_k, float) - 273.15) * 100.0, INT16)
    return Table("SCALED_PRESSURE", sysid, t_s, rows_of(
        time_ms(t_s), hpa(abs_pressure_pa), hpa(diff_pressure_pa), temp, const(0, len(temp))), prio=31)
