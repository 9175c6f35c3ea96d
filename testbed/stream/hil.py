"""HIL output (``testbed stream --hil``): the run's corrupted sensors as a flight stack's input.

* ``HIL_SENSOR`` at the IMU rate: the IMU's specific force and rate (its increments over the
  output interval divided by the interval), the magnetometer, the baro's absolute pressure,
  pressure altitude and temperature, and the pitot's differential pressure, each with its
  ``fields_updated`` bit set only in the packet that follows a new sample of that sensor (the
  IMU every packet; baro and airspeed at their 20 Hz, the magnetometer at its rate).  PX4 reads
  those bits to decide which sensor topics to publish.
* ``HIL_GPS`` at the receiver's rate, sent when the receiver delivered the fix (``t_avail_s``),
  ``fix_type`` 0 and no position during outages.
* ``HIL_STATE_QUATERNION`` at the navigation rate: the truth (PX4 logs it as ground truth).

Magnetometer: the run's ``mag.parquet`` when it was sensed with one (``testbed sense --mag``);
``testbed run`` makes none, and then HIL_SENSOR carries an ideal magnetometer computed from the
truth attitude in the field of :class:`testbed.sensors.mag.MagSpec`'s default model (WMM2025 at
47 N 8 E, constant over the flight area), without iron or noise (:func:`ideal_mag`).

``eph``/``epv`` of HIL_GPS: the common set defines them as HDOP/VDOP x 100 (dimensionless),
and ArduPilot's MAVLink GPS driver reads them so (its ``hdop``/``vdop``).  PX4's simulator
interface reads them as the horizontal/vertical position accuracy in cm (``eph * 1e-2`` m),
which feeds its EKF's GNSS noise.  ``hil_eph="dop"`` (default) sends the common-set DOPs;
``"cm"`` sends the receiver's 1-sigma accuracy in cm, for PX4.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from testbed.stream.messages import (UINT8, UINT16, UINT16_MAX, Table, cdeg_0_360, centi, clamp_int,
                                     cm_s, deg_e7, mg, mm, rows_of, time_us)

#: HIL_GPS eph/epv encodings (see the module docstring).
HIL_EPH_MODES = ("dop", "cm")

# HIL_SENSOR_UPDATED_FLAGS (= HIGHRES_IMU_UPDATED_FLAGS) bits
ACCEL_GYRO_BITS = 0x3F          # x/y/z acc, x/y/z gyro
MAG_BITS = 0x1C0                # x/y/z mag
ABS_PRESSURE_BIT = 0x200
DIFF_PRESSURE_BIT = 0x400
PRESSURE_ALT_BIT = 0x800
TEMPERATURE_BIT = 0x1000
BARO_BITS = ABS_PRESSURE_BIT | PRESSURE_ALT_BIT | TEMPERATURE_BIT


def ideal_mag(truth, rate_hz: float | None = None):
    """(t_s, (n, 3) body field [uT]) of a perfect magnetometer on the truth: the default
    :class:`~testbed.sensors.mag.MagSpec` field model with hard/soft iron and noise zero, so it
    is exactly C_bn B_n (deterministic: the zero-sigma draws do not change it)."""
    from testbed.sensors.mag import MagSpec, simulate_mag
    spec = dataclasses.replace(MagSpec(), hard_iron_sigma_uT=0.0, soft_iron_diag_sigma=0.0,
                               soft_iron_offdiag_sigma=0.0, noise_sigma_uT=0.0,
                               **({"rate_hz": rate_hz} if rate_hz else {}))
    df = simulate_mag(truth, spec, np.random.default_rng(0))
    return df["t_s"].to_numpy(float), df[["mx_uT", "my_uT", "mz_uT"]].to_numpy(float)


def hil_gps(sysid: int, t_send_s, t_fix_s, fix_type, lat_rad, lon_rad, alt_m, v_ned_mps, hdop,
            vdop, num_sats, h_sigma_m, v_sigma_m, eph: str = "dop") -> Table:
    """HIL_GPS of the simulated receiver (``eph``: see the module docstring)."""
    if eph not in HIL_EPH_MODES:
        raise ValueError(f"eph {eph!r} unknown (allowed: {', '.join(HIL_EPH_MODES)})")
    v = np.asarray(v_ned_mps, float)
    nofix = np.asarray(fix_type) == 0
    h, vv = (hdop, vdop) if eph == "dop" else (h_sigma_m, v_sigma_m)
    n = len(v)
    return Table("HIL_GPS", sysid, t_send_s, rows_of(
        time_us(t_fix_s), np.asarray(fix_type, np.int64), deg_e7(np.where(nofix, 0.0, lat_rad)),
        deg_e7(np.where(nofix, 0.0, lon_rad)), mm(np.where(nofix, 0.0, alt_m)),
        centi(h), centi(vv), cm_s(np.hypot(v[:, 0], v[:, 1]), UINT16, UINT16_MAX),
        cm_s(np.nan_to_num(v[:, 0])), cm_s(np.nan_to_num(v[:, 1])), cm_s(np.nan_to_num(v[:, 2])),
        cdeg_0_360(np.arctan2(v[:, 1], v[:, 0])), clamp_int(num_sats, UINT8),
        np.zeros(n, np.int64), np.zeros(n, np.int64)), prio=41)


def hil_state_quaternion(sysid: int, t_s, q, w_radps, lat_rad, lon_rad, alt_m, v_ned_mps,
                         eas_mps, tas_mps, f_b_mps2) -> Table:
    """HIL_STATE_QUATERNION of the truth: q_nb, body rates [rad/s], degE7/mm, NED velocity
    [cm/s], indicated (equivalent) and true airspeed [cm/s], specific force [mG]."""
    q, w, v, f = (np.asarray(x, float) for x in (q, w_radps, v_ned_mps, f_b_mps2))
    return Table("HIL_STATE_QUATERNION", sysid, t_s, rows_of(
        time_us(t_s), q.tolist(), w[:, 0], w[:, 1], w[:, 2], deg_e7(lat_rad), deg_e7(lon_rad),
        mm(alt_m), cm_s(v[:, 0]), cm_s(v[:, 1]), cm_s(v[:, 2]), cm_s(eas_mps, UINT16),
        cm_s(tas_mps, UINT16), mg(f[:, 0]), mg(f[:, 1]), mg(f[:, 2])), prio=42)
