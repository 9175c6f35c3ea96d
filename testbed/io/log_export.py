"""A sensed run directory as an ArduPilot DataFlash log or a PX4 ULog (``testbed export
--format ardupilot-bin|ulog``): the messages :mod:`testbed.io.importers.ardupilot` and
:mod:`testbed.io.importers.ulog` read, so that ``testbed replay`` on the export gives the
navigation of ``testbed run`` to the rounding of the log's fields.

What goes where (times: ``TimeUS`` / ``timestamp`` = round(t_s x 1e6) + :data:`BOOT_US`,
so the first IMU sample of a run starting at t_s = 0 reads back as t_s = 0):

=====================  ===============================  ====================================
stream                 DataFlash                        ULog
=====================  ===============================  ====================================
IMU increments         ``IMT`` DelA/DelV (float32; and  ``vehicle_imu`` delta_angle/velocity
                       ``IMU`` rates = increment / dt)  (float32), dt [us]
GNSS fix               ``GPS`` (Lat/Lng 1e-7 deg, Alt   ``vehicle_gps_position`` (lat/lon,
                       cm, Spd/GCrs/VZ float32) at the  heights float64, velocity float32) at
                       delivery time, ``GPA`` (HAcc/    ``timestamp`` = delivery,
                       VAcc cm, SMS = the epoch [ms],   ``timestamp_sample`` = the epoch, eph,
                       lag 0, Und 0)                    epv float32
baro                   ``BARO`` Alt, Press              ``vehicle_air_data``
airspeed               ``ARSP`` Airspeed (TAS)          ``airspeed`` true_airspeed_m_s
magnetometer           ``MAG`` [mGauss]                 ``vehicle_magnetometer`` [gauss]
IMU clipping           ``VIBE`` Clip (cumulative count  ``vehicle_imu`` delta_angle/velocity
                       of accel-clipped samples; no     _clipping (per axis)
                       gyro clipping in DataFlash)
the run's truth        ``ATT``, ``XKF1`` (VN VE VD),    ``vehicle_attitude``,
                       ``POS`` (as the autopilot's)     ``vehicle_local_position``,
                                                        ``vehicle_global_position``
GNSS lever arm         ``PARM`` GPS_POS1_X/Y/Z          parameter EKF2_GPS_POS_X/Y/Z
=====================  ===============================  ====================================

The truth is written at :data:`REFERENCE_RATE_HZ` where the autopilot's own solution would
be, so a replay of the export scores against the truth (rounded to the log's fields) under
the reference kind ``autopilot-ekf``; give ``--reference RUN_DIR`` to have it named truth.
The receiver's speed accuracy is left out (0: not reported), as the simulated receiver
reports none: the replay then estimates the velocity noise from the stream as ``testbed
run`` does.  In the simulated world MSL is the ellipsoid (undulation 0); ``undulation_m``
(N, the geoid's height above the ellipsoid) writes the MSL heights a receiver logs,
ellipsoidal - N, with N in ``GPA.Und`` or beside them as ``altitude_ellipsoid_m`` /
``alt_ellipsoid`` (``ellipsoid`` False: the fixes' ellipsoidal height zero, as a receiver
driver without one leaves it, EKF2's still logged); ``speed_accuracy_mps`` a reported speed accuracy (``GPA.SAcc``,
``s_variance_m_s``): for the readers' conversions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.errors import InputError

BOOT_US = 10_000_000
#: rate of the reference (truth) messages [Hz]
REFERENCE_RATE_HZ = 50.0


def _us(t_s) -> np.ndarray:
    return np.round(np.asarray(t_s, np.float64) * 1e6).astype(np.int64) + BOOT_US


def _streams(run):
    d = Path(run.run_dir)
    if not (d / "imu.parquet").is_file() or not (d / "gnss.parquet").is_file():
        raise InputError(f"{d}: no sensed streams (imu.parquet, gnss.parquet): a log export needs a run "
                         f"directory of testbed run or testbed sense (allowed: a sensed run directory)")
    s = {n: pd.read_parquet(d / f"{n}.parquet") for n in ("imu", "gnss", "baro", "airspeed", "mag")
         if (d / f"{n}.parquet").is_file()}
    lever = (0.0, 0.0, 0.0)
    if (d / "errors.json").is_file():
        try:
            lever = tuple(json.loads((d / "errors.json").read_text())["gnss"]["spec"]["lever_arm_b_m"])
        except (KeyError, ValueError, TypeError):
            pass
    return s, lever


def _reference_rows(truth: pd.DataFrame) -> pd.DataFrame:
    t = truth["t_s"].to_numpy(float)
    step = max(1, int(round(1.0 / (REFERENCE_RATE_HZ * float(np.median(np.diff(t)))))))
    return truth.iloc[::step].reset_index(drop=True)


def _gnss_parts(g: pd.DataFrame):
    fix = g["fix_type"].to_numpy() > 0
    z = lambda c: np.where(fix, g[c].to_numpy(float), 0.0)     # noqa: E731
    sn, se, sd = (g[c].to_numpy(float) if c in g else np.full(len(g), np.nan)
                  for c in ("sigma_n_m", "sigma_e_m", "sigma_d_m"))
    hacc = np.where(fix, np.hypot(sn, se), 0.0)
    vacc = np.where(fix, sd, 0.0)
    t_av = (g["t_avail_s"] if "t_avail_s" in g else g["t_s"]).to_numpy(float)
    return fix, z, np.nan_to_num(hacc), np.nan_to_num(vacc), t_av


def _vibe_rows(tus: np.ndarray, sat) -> tuple[np.ndarray, np.ndarray]:
    """(TimeUS, cumulative Clip) of VIBE messages that mark exactly the accel-clipped IMU
    samples: the count at the sample before each clipped one and at the clipped one (the
    reader flags the samples in (t_k, t_k+1] where the count rose); one row at the start."""
    clipped = np.zeros(len(tus), bool) if sat is None else (sat & 0b111000) > 0
    count = np.cumsum(clipped)
    k = np.flatnonzero(clipped)
    rows = np.unique(np.concatenate([[0], np.maximum(k - 1, 0), k]))
    return tus[rows], count[rows]


def export_ardupilot(run, out_dir: Path, undulation_m: float = 0.0, speed_accuracy_mps: float = 0.0) -> list[Path]:
    """``run.bin``: the run as an ArduPilot DataFlash log (module docstring)."""
    from testbed.io.dataflash import DataFlashWriter
    s, lever = _streams(run)
    w = DataFlashWriter()
    w.define("PARM", "QNf", "TimeUS,Name,Value")
    w.define("MSG", "QZ", "TimeUS,Message")
    w.define("IMU", "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz")
    w.define("IMT", "QBfffffffff", "TimeUS,I,DelT,DelvT,DelaT,DelAX,DelAY,DelAZ,DelVX,DelVY,DelVZ")
    w.define("GPS", "QBBIHBcLLeffffB", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U")
    w.define("GPA", "QBCCCCfBIHfHHf", "TimeUS,I,VDop,HAcc,VAcc,SAcc,YAcc,VV,SMS,Delta,Und,RFU,RFD,lag")
    w.define("BARO", "QBfffI", "TimeUS,I,Alt,Press,Temp,SMS")
    w.define("ARSP", "QBff", "TimeUS,I,Airspeed,DiffPress")
    w.define("MAG", "QBhhh", "TimeUS,I,MagX,MagY,MagZ")
    w.define("VIBE", "QBfffI", "TimeUS,IMU,VibeX,VibeY,VibeZ,Clip")
    w.define("ATT", "QffffffffB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF")
    w.define("XKF1", "QBfffffffff", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,PN,PE,PD")
    w.define("POS", "QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt")
    imu = s["imu"]
    t = imu["t_s"].to_numpy(float)
    tus = _us(t)
    w.add("MSG", TimeUS=[tus[0]], Message=["ArduPlane V4.5.0 (testbed export)"])
    names = ["GPS_POS1_X", "GPS_POS1_Y", "GPS_POS1_Z"]
    w.add("PARM", TimeUS=np.full(3, tus[0]), Name=names, Value=np.asarray(lever, float))
    dth = imu[["dthx_rad", "dthy_rad", "dthz_rad"]].to_numpy(float)
    dv = imu[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy(float)
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    w.add("IMT", TimeUS=tus, I=0, DelT=dt, DelvT=dt, DelaT=dt, DelAX=dth[:, 0], DelAY=dth[:, 1], DelAZ=dth[:, 2],
          DelVX=dv[:, 0], DelVY=dv[:, 1], DelVZ=dv[:, 2])
    # rates over each sample's interval; a stream with a repeated or backwards timestamp
    # (written to test the reader's repairs) gets non-finite rates there, as a logger would
    with np.errstate(divide="ignore", invalid="ignore"):
        w_b, f_b = dth / dt[:, None], dv / dt[:, None]
    w.add("IMU", TimeUS=tus, I=0, GyrX=w_b[:, 0], GyrY=w_b[:, 1], GyrZ=w_b[:, 2],
          AccX=f_b[:, 0], AccY=f_b[:, 1], AccZ=f_b[:, 2], GH=1, AH=1,
          GHz=int(round(1 / np.median(dt))), AHz=int(round(1 / np.median(dt))))
    tv, clip = _vibe_rows(tus, imu["sat_flags"].to_numpy(np.uint8) if "sat_flags" in imu else None)
    w.add("VIBE", TimeUS=tv, IMU=0, Clip=clip)
    g = s["gnss"]
    fix, z, hacc, vacc, t_av = _gnss_parts(g)
    week, sow = run.gps_time(g["t_s"].to_numpy(float))
    vn, ve = z("vn_mps"), z("ve_mps")
    w.add("GPS", TimeUS=_us(t_av), I=0, Status=np.where(fix, np.maximum(g["fix_type"].to_numpy(), 2), 1),
          GMS=np.round(np.mod(sow, 604800.0) * 1e3).astype(np.int64), GWk=week + np.floor(sow / 604800.0),
          NSats=g["num_sats"].to_numpy() if "num_sats" in g else 10, HDop=np.nan_to_num(z("hdop")) if "hdop" in g else 1.0,
          Lat=np.degrees(z("lat_rad")), Lng=np.degrees(z("lon_rad")), Alt=z("alt_m") - undulation_m,
          Spd=np.hypot(vn, ve), GCrs=np.mod(np.degrees(np.arctan2(ve, vn)), 360.0), VZ=z("vd_mps"), U=1)
    w.add("GPA", TimeUS=_us(t_av), I=0, VDop=np.nan_to_num(z("vdop")) if "vdop" in g else 0.0, HAcc=hacc, VAcc=vacc,
          SAcc=float(speed_accuracy_mps), VV=1, SMS=np.round(g["t_s"].to_numpy(float) * 1e3 + BOOT_US / 1e3).astype(np.int64),
          Und=float(undulation_m), lag=0.0)
    if "baro" in s:
        b = s["baro"]
        w.add("BARO", TimeUS=_us(b["t_s"]), I=0, Alt=b["baro_alt_m"].to_numpy(float),
              Press=b["pressure_pa"].to_numpy(float) if "pressure_pa" in b else 0.0)
    if "airspeed" in s:
        a = s["airspeed"]
        w.add("ARSP", TimeUS=_us(a["t_s"]), I=0, Airspeed=a["tas_mps"].to_numpy(float))
    if "mag" in s:
        m = s["mag"]
        w.add("MAG", TimeUS=_us(m["t_s"]), I=0, **{f"Mag{ax.upper()}": np.round(m[f"m{ax}_uT"].to_numpy(float) * 10.0)
                                                  for ax in "xyz"})
    r = _reference_rows(run.truth)
    tr = _us(r["t_s"])
    rpy = np.degrees(r[["roll_rad", "pitch_rad", "yaw_rad"]].to_numpy(float))
    w.add("ATT", TimeUS=tr, Roll=rpy[:, 0], Pitch=rpy[:, 1], Yaw=np.mod(rpy[:, 2], 360.0))
    w.add("XKF1", TimeUS=tr, C=0, Roll=rpy[:, 0], Pitch=rpy[:, 1], Yaw=np.mod(rpy[:, 2], 360.0),
          VN=r["vn_mps"].to_numpy(float), VE=r["ve_mps"].to_numpy(float), VD=r["vd_mps"].to_numpy(float))
    w.add("POS", TimeUS=tr, Lat=np.degrees(r["lat_rad"].to_numpy(float)), Lng=np.degrees(r["lon_rad"].to_numpy(float)),
          Alt=r["alt_m"].to_numpy(float) - undulation_m)
    return [w.write(Path(out_dir) / "run.bin")]


def export_ulog(run, out_dir: Path, undulation_m: float = 0.0, ellipsoid: bool = True,
                speed_accuracy_mps: float = 0.0, velocity_valid: bool = True) -> list[Path]:
    """``run.ulg``: the run as a PX4 ULog (module docstring); ``velocity_valid`` False:
    the fixes' velocity fields 0 with ``vel_ned_valid`` 0, as a receiver that measures none
    writes them (PX4 v1.8's SITL GPS, for one)."""
    from testbed.io.ulog_writer import ULogWriter
    s, lever = _streams(run)
    imu = s["imu"]
    t = imu["t_s"].to_numpy(float)
    tus = _us(t)
    w = ULogWriter(int(tus[0]))
    w.info("sys_name", "PX4")
    w.info("ver_hw", "TESTBED_EXPORT")
    w.param("EKF2_GPS_DELAY", 0.0)
    for ax, v in zip("XYZ", lever):
        w.param(f"EKF2_GPS_POS_{ax}", float(v))
    w.param("MAV_TYPE", 1.0)
    U8, U16, U32, U64, F, D = "uint8_t", "uint16_t", "uint32_t", "uint64_t", "float", "double"
    w.topic("vehicle_imu", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (U32, "accel_device_id", 1),
                            (U32, "gyro_device_id", 1), (F, "delta_angle", 3), (F, "delta_velocity", 3),
                            (U16, "delta_angle_dt", 1), (U16, "delta_velocity_dt", 1),
                            (U8, "delta_angle_clipping", 1), (U8, "delta_velocity_clipping", 1)])
    dt_us = np.diff(tus, prepend=tus[0] - (tus[1] - tus[0]))
    sat = imu["sat_flags"].to_numpy(np.uint8) if "sat_flags" in imu else np.zeros(len(t), np.uint8)
    w.add("vehicle_imu", timestamp=tus, timestamp_sample=tus,
          delta_angle=imu[["dthx_rad", "dthy_rad", "dthz_rad"]].to_numpy(float),
          delta_velocity=imu[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy(float),
          delta_angle_dt=dt_us, delta_velocity_dt=dt_us, delta_angle_clipping=sat & 0b111,
          delta_velocity_clipping=(sat >> 3) & 0b111)
    g = s["gnss"]
    fix, z, hacc, vacc, t_av = _gnss_parts(g)
    week, sow = run.gps_time(g["t_s"].to_numpy(float))
    utc = np.round((week * 604800.0 + sow + 315964800 - 18) * 1e6).astype(np.int64)
    w.topic("vehicle_gps_position", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (U64, "time_utc_usec", 1),
                                     (D, "latitude_deg", 1), (D, "longitude_deg", 1), (D, "altitude_msl_m", 1),
                                     (D, "altitude_ellipsoid_m", 1), (F, "s_variance_m_s", 1), (F, "eph", 1),
                                     (F, "epv", 1), (F, "hdop", 1), (F, "vdop", 1), (F, "vel_n_m_s", 1),
                                     (F, "vel_e_m_s", 1), (F, "vel_d_m_s", 1), (U8, "fix_type", 1),
                                     (U8, "satellites_used", 1), (U8, "vel_ned_valid", 1)])
    w.add("vehicle_gps_position", timestamp=_us(t_av), timestamp_sample=_us(g["t_s"]), time_utc_usec=utc,
          latitude_deg=np.degrees(z("lat_rad")), longitude_deg=np.degrees(z("lon_rad")), altitude_msl_m=z("alt_m") - undulation_m,
          altitude_ellipsoid_m=z("alt_m") if ellipsoid else 0.0 * z("alt_m"), eph=hacc, epv=vacc, hdop=np.nan_to_num(z("hdop")) if "hdop" in g else 0.0,
          vdop=np.nan_to_num(z("vdop")) if "vdop" in g else 0.0, fix_type=np.where(fix, g["fix_type"].to_numpy(), 1),
          s_variance_m_s=float(speed_accuracy_mps),
          satellites_used=g["num_sats"].to_numpy() if "num_sats" in g else 10,
          vel_ned_valid=(fix & velocity_valid).astype(np.uint8),
          **{f"vel_{a}_m_s": z(f"v{a}_mps") if velocity_valid else 0.0 * z(f"v{a}_mps") for a in "ned"})
    if "baro" in s:
        b = s["baro"]
        w.topic("vehicle_air_data", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (F, "baro_alt_meter", 1),
                                     (F, "baro_pressure_pa", 1)])
        w.add("vehicle_air_data", timestamp=_us(b["t_s"]), timestamp_sample=_us(b["t_s"]),
              baro_alt_meter=b["baro_alt_m"].to_numpy(float),
              baro_pressure_pa=b["pressure_pa"].to_numpy(float) if "pressure_pa" in b else 0.0)
    if "airspeed" in s:
        a = s["airspeed"]
        w.topic("airspeed", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (F, "true_airspeed_m_s", 1)])
        w.add("airspeed", timestamp=_us(a["t_s"]), timestamp_sample=_us(a["t_s"]), true_airspeed_m_s=a["tas_mps"])
    if "mag" in s:
        m = s["mag"]
        w.topic("vehicle_magnetometer", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (F, "magnetometer_ga", 3)])
        w.add("vehicle_magnetometer", timestamp=_us(m["t_s"]), timestamp_sample=_us(m["t_s"]),
              magnetometer_ga=m[["mx_uT", "my_uT", "mz_uT"]].to_numpy(float) * 0.01)
    r = _reference_rows(run.truth)
    tr = _us(r["t_s"])
    w.topic("vehicle_attitude", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (F, "q", 4)])
    w.add("vehicle_attitude", timestamp=tr, timestamp_sample=tr, q=r[["qw", "qx", "qy", "qz"]].to_numpy(float))
    w.topic("vehicle_local_position", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (F, "vx", 1), (F, "vy", 1),
                                       (F, "vz", 1), (U8, "v_xy_valid", 1)])
    w.add("vehicle_local_position", timestamp=tr, timestamp_sample=tr, vx=r["vn_mps"], vy=r["ve_mps"],
          vz=r["vd_mps"], v_xy_valid=np.ones(len(r), np.uint8))
    w.topic("vehicle_global_position", [(U64, "timestamp", 1), (U64, "timestamp_sample", 1), (D, "lat", 1),
                                        (D, "lon", 1), (F, "alt", 1), (F, "alt_ellipsoid", 1)])
    w.add("vehicle_global_position", timestamp=tr, timestamp_sample=tr, lat=np.degrees(r["lat_rad"]),
          lon=np.degrees(r["lon_rad"]), alt=r["alt_m"] - undulation_m, alt_ellipsoid=r["alt_m"])
    w.topic("vehicle_status", [(U64, "timestamp", 1), (U8, "vehicle_type", 1), (U8, "is_vtol", 1)])
    w.add("vehicle_status", timestamp=tus[:1], vehicle_type=[2], is_vtol=[0])
    return [w.write(Path(out_dir) / "run.ulg")]


def kfgins_gnss_vel(run, out_dir: Path) -> list[Path]:
    """``gnss_vel.txt`` (the 13-column KF-GINS GNSS file: position and velocity, with the
    fixes' delivery times as a 14th column) and ``baro.txt`` beside the KF-GINS export,
    when the run was sensed."""
    from testbed.io import kfgins
    d = Path(run.run_dir)
    paths = []
    if (d / "gnss.parquet").is_file():
        g = pd.read_parquet(d / "gnss.parquet")
        g = g[g["fix_type"] > 0]
        _, sow = run.gps_time(g["t_s"].to_numpy(float))
        _, avail = run.gps_time((g["t_avail_s"] if "t_avail_s" in g else g["t_s"]).to_numpy(float))
        sig = g[["sigma_n_m", "sigma_e_m", "sigma_d_m"]].to_numpy(float)
        paths.append(kfgins.write_gnss_vel(out_dir / "gnss_vel.txt", sow, g["lat_rad"].to_numpy(), g["lon_rad"].to_numpy(),
                                           g["alt_m"].to_numpy(), g[["vn_mps", "ve_mps", "vd_mps"]].to_numpy(float), sig,
                                           np.zeros_like(sig), avail_sow_s=avail))
    if (d / "baro.parquet").is_file():
        b = pd.read_parquet(d / "baro.parquet")
        _, sow = run.gps_time(b["t_s"].to_numpy(float))
        paths.append(kfgins.write_baro(out_dir / "baro.txt", sow, b["baro_alt_m"].to_numpy(float),
                                       b["pressure_pa"].to_numpy(float)))
    return paths

