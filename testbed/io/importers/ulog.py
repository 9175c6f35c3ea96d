"""PX4 ULog (``.ulg``) reader: :func:`read_ulog` -> :class:`~testbed.io.importers.recorded.Recording`.

Parsed with ``pyulog``.  Topics (PX4 message definitions, ``msg/*.msg``):

==========================  ==================================================================
topic                       use
==========================  ==================================================================
``vehicle_imu`` (multi)     delta_angle[3] [rad], delta_velocity[3] [m/s] over delta_angle_dt /
                            delta_velocity_dt [us], at ``timestamp_sample``; clipping bitmasks
``sensor_combined``         gyro_rad[3] [rad/s], accelerometer_m_s2[3] [m/s^2]: the means over
                            gyro/accelerometer_integral_dt, at ``timestamp``; clipping bitmasks
``vehicle_gps_position``    the receiver the autopilot uses (blended or selected); else
``sensor_gps`` (multi)      instance 0.  latitude_deg / longitude_deg / altitude_ellipsoid_m
                            (newer) or lat / lon [1e-7 deg] / alt_ellipsoid [mm]; vel_n/e/d_m_s
                            (NED); eph, epv [m] -> position 1-sigma; s_variance_m_s [m/s] ->
                            velocity 1-sigma; vel_ned_valid = 0: the velocity is not measured
                            (placeholders), differenced from the positions instead;
                            fix_type, satellites_used, hdop, vdop
``vehicle_air_data``        baro_alt_meter [m], baro_pressure_pa [Pa]
``airspeed``                true_airspeed_m_s [m/s]
``vehicle_magnetometer``    magnetometer_ga[3] [gauss] -> uT (x 100), body FRD
``vehicle_attitude``        the reference attitude q[4] (Hamilton, body FRD -> NED, scalar first)
``vehicle_local_position``  reference velocity vx, vy, vz (NED) [m/s]
``vehicle_global_position`` reference position lat, lon [deg], alt_ellipsoid (else alt) [m]
``vehicle_status``          vehicle_type (1 rotary wing, 2 fixed wing), is_vtol
==========================  ==================================================================

IMU choice: ``imu_instance=N`` takes ``vehicle_imu`` instance N.  By default the first
``vehicle_imu`` instance logged at (nearly, >= 90 %) the rate of ``sensor_combined`` (true
increments), else ``sensor_combined`` (rates as interval means x each sample's own
interval).  Times: integer microseconds since boot, minus the first IMU sample's, in s.
The fixes: ``t_avail_s`` = ``timestamp`` (when the autopilot had it), ``t_s`` =
``timestamp_sample`` where logged (else ``timestamp``); the receiver delay PX4's EKF assumes
(parameter ``EKF2_GPS_DELAY`` [ms]) is the log's stated latency.  GPS time: from
``time_utc_usec`` (UTC + 18 leap seconds).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from testbed.io.importers.recorded import (lever_arm, MIN_IMU_RATE_HZ, Recording, bad_log, check_imu, clean_rows,
                                           clean_table, clip_flags, empty_gnss, finish_gnss_record,
                                           gnss_frame, imu_from_log, nominal_dt, reference_frame,
                                           resample, sigma_from_accuracy, vel_sigma_from_speed_accuracy,
                                           velocity_from_positions)

ULOG_MAGIC = b"ULog\x01\x12\x35"
#: GPS - UTC [s] since 2017-01-01
GPS_LEAP_S = 18
_GPS_EPOCH_UNIX_S = 315964800


def _open(path: Path):
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as e:
        raise bad_log(path, f"cannot read: {e.strerror or e}") from None
    if not head.startswith(ULOG_MAGIC):
        raise bad_log(path, "not a ULog file (no 'ULog' header magic)", "a PX4 .ulg log")
    from pyulog import ULog
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return ULog(str(path))
    except Exception as e:          # pyulog raises plain exceptions on a broken file
        raise bad_log(path, f"cannot parse the ULog: {type(e).__name__}: {e} (truncated or corrupt)",
                      "a complete PX4 .ulg log") from None


def _topics(u) -> dict:
    out: dict = {}
    for d in u.data_list:
        out.setdefault(d.name, {})[d.multi_id] = d.data
    return out


def _vec(d, base, n=3):
    return np.column_stack([np.asarray(d[f"{base}[{i}]"], np.float64) for i in range(n)])


def _rate(ts_us) -> float:
    h = nominal_dt(np.asarray(ts_us, np.float64) * 1e-6)
    return 1.0 / h if h > 0 else 0.0


def _clip_bits(d, name):
    return np.asarray(d[name], np.uint8) if name in d else None


def read_ulog(path: str | os.PathLike, imu_instance: int | None = None) -> Recording:
    """Read a PX4 ULog into canonical streams, the autopilot's solution as the reference,
    and the record (module docstring).  InputError naming the file and what is missing."""
    path = Path(path)
    u = _open(path)
    top = _topics(u)
    record: dict = {"format": "ulog", "file": str(path),
                    "software": {k: u.msg_info_dict.get(k) for k in ("sys_name", "ver_hw", "ver_sw",
                                                                    "ver_sw_release") if k in u.msg_info_dict}}
    if getattr(u, "file_corruption", False):
        record["file"] = str(path)
        record["repairs"] = ["the file is corrupt or truncated: pyulog skipped the damaged part"]
    params = dict(u.initial_parameters)

    # ---- IMU ------------------------------------------------------------------------------
    cands = {}
    for mid, d in sorted(top.get("vehicle_imu", {}).items()):
        ts = np.asarray(d.get("timestamp_sample", d["timestamp"]), np.int64)
        cands[f"vehicle_imu[{mid}]"] = _rate(ts)
    sc = top.get("sensor_combined", {}).get(0)
    if sc is not None:
        cands["sensor_combined"] = _rate(sc["timestamp"])
    record["imu_candidates_hz"] = {k: round(v, 3) for k, v in cands.items()}
    if not cands:
        raise bad_log(path, "no IMU topic (vehicle_imu, sensor_combined) in the log",
                      "a ULog with sensor_combined or vehicle_imu logged")
    if imu_instance is not None:
        src = f"vehicle_imu[{int(imu_instance)}]"
        if src not in cands:
            raise bad_log(path, f"--imu-instance {imu_instance}: no {src} in the log",
                          ", ".join(str(k[12:-1]) for k in cands if k.startswith("vehicle_imu")) or "none")
    else:
        sc_rate = cands.get("sensor_combined", 0.0)
        src = next((k for k, r in cands.items() if k.startswith("vehicle_imu")
                    and r >= MIN_IMU_RATE_HZ and r >= 0.9 * sc_rate), None)
        src = src or ("sensor_combined" if sc is not None else max(cands, key=cands.get))
    if src.startswith("vehicle_imu"):
        d = top["vehicle_imu"][int(src[12:-1])]
        ts = np.asarray(d.get("timestamp_sample", d["timestamp"]), np.int64)
        dth, dv = _vec(d, "delta_angle"), _vec(d, "delta_velocity")
        sat = clip_flags(_clip_bits(d, "delta_angle_clipping"), _clip_bits(d, "delta_velocity_clipping"),
                         len(ts))
        how = "increments (delta_angle, delta_velocity) as logged"
    else:
        d = sc
        ts = np.asarray(d["timestamp"], np.int64)
        w, f = _vec(d, "gyro_rad"), _vec(d, "accelerometer_m_s2")
        sat = clip_flags(_clip_bits(d, "gyro_clipping"), _clip_bits(d, "accelerometer_clipping"), len(ts))
        how = "interval-mean rates x each sample's own interval"
    kind = "increments" if src.startswith("vehicle_imu") else "mean"
    imu, t0_us, _ = imu_from_log(ts, dth if kind == "increments" else w, dv if kind == "increments" else f,
                                 kind, record, sat)
    check_imu(path, imu, record, src)
    record["imu"].update(instance=src, increments=how, clock="timestamp_sample [us] since boot"
                         if src.startswith("vehicle_imu") else "timestamp [us] since boot",
                         t0_us=t0_us)

    def tt(d, sample=True):
        x = d.get("timestamp_sample") if sample and "timestamp_sample" in d else d["timestamp"]
        return (np.asarray(x, np.int64) - t0_us) / 1e6

    # ---- GNSS -----------------------------------------------------------------------------
    gsrc = None
    if 0 in top.get("vehicle_gps_position", {}):
        gsrc, g = "vehicle_gps_position", top["vehicle_gps_position"][0]
    elif top.get("sensor_gps"):
        mid = min(top["sensor_gps"])
        gsrc, g = f"sensor_gps[{mid}]", top["sensor_gps"][mid]
    record.setdefault("gnss", {})["instances"] = (
        (["vehicle_gps_position"] if "vehicle_gps_position" in top else [])
        + [f"sensor_gps[{m}]" for m in sorted(top.get("sensor_gps", {}))])
    gps_week = gps_sow = None
    vel_sigma = None
    if gsrc is None:
        gnss = empty_gnss()
    else:
        has = (np.asarray(g["timestamp_sample"]) > 0) if "timestamp_sample" in g else np.zeros(len(g["timestamp"]), bool)
        cols, notes = _gnss_cols(g, np.where(has, tt(g, sample=True), tt(g, sample=False)), tt(g, sample=False),
                                 _undulation(top))
        record["gnss"].update(notes)
        keys = ["t_s", "lat_rad", "lon_rad", "alt_m"]
        idx, _ = clean_rows(cols["t_s"], {"t": cols["t_s"]}, "gnss", record)
        cols = {k: np.asarray(v)[idx] for k, v in cols.items()}
        gnss = gnss_frame(cols)
        nofix = gnss["fix_type"].to_numpy() == 0
        for k in keys[1:] + ["vn_mps", "ve_mps", "vd_mps"]:
            gnss.loc[nofix, k] = np.nan
        vel_sigma = vel_sigma_from_speed_accuracy(np.asarray(g.get("s_variance_m_s"))[idx]
                                                  if "s_variance_m_s" in g else None, record)
        if "vel_ned_valid" in g:
            gnss, vel_sigma = velocity_from_positions(gnss, np.asarray(g["vel_ned_valid"])[idx] == 0, record,
                                                      vel_sigma)
        if "time_utc_usec" in g:
            utc = np.asarray(g["time_utc_usec"], np.float64)[idx]
            ok = (utc > 1e15) & ~nofix
            if ok.any():
                # time_utc_usec is the receiver's time of the fix: on the board clock that is
                # its epoch (timestamp_sample), not when the autopilot received it
                gps_s = np.median(utc[ok] * 1e-6 - _GPS_EPOCH_UNIX_S + GPS_LEAP_S - cols["t_s"][ok])
                gps_week = int(gps_s // 604800)
                gps_sow = float(gps_s - gps_week * 604800)
                record["gnss"]["gps_time"] = {"of_t0": {"week": gps_week, "sow_s": gps_sow},
                                              "from": "time_utc_usec + 18 leap seconds"}
    finish_gnss_record(path, gnss, record, gsrc or "none")
    lat_ms = params.get("EKF2_GPS_DELAY")
    latency = None if lat_ms is None else float(lat_ms) * 1e-3
    record["gnss"]["latency"] = ({"s": latency, "source": "parameter EKF2_GPS_DELAY"} if latency is not None
                                 else {"s": None, "source": "not logged"})

    # ---- baro, airspeed, mag ------------------------------------------------------------------
    import pandas as pd
    baro = airspeed = mag = None
    if 0 in top.get("vehicle_air_data", {}):
        d = top["vehicle_air_data"][0]
        baro = pd.DataFrame({"t_s": tt(d), "baro_alt_m": np.asarray(d["baro_alt_meter"], np.float64),
                             "pressure_pa": np.asarray(d.get("baro_pressure_pa", np.full(len(d["timestamp"]), np.nan)),
                                                       np.float64)})
        baro = clean_table(baro, "baro", record, ["baro_alt_m"])
    if 0 in top.get("airspeed", {}) and "true_airspeed_m_s" in top["airspeed"][0]:
        d = top["airspeed"][0]
        airspeed = clean_table(pd.DataFrame({"t_s": tt(d), "tas_mps": np.asarray(d["true_airspeed_m_s"],
                                                                                   np.float64)}),
                                "airspeed", record, ["tas_mps"])
    if 0 in top.get("vehicle_magnetometer", {}):
        d = top["vehicle_magnetometer"][0]
        m = _vec(d, "magnetometer_ga") * 100.0
        mag = clean_table(pd.DataFrame({"t_s": tt(d), "mx_uT": m[:, 0], "my_uT": m[:, 1], "mz_uT": m[:, 2]}),
                           "mag", record, ["mx_uT", "my_uT", "mz_uT"])
    for name, df in (("baro", baro), ("airspeed", airspeed), ("mag", mag)):
        if df is None:
            record.setdefault("missing", []).append(name)

    # ---- reference -----------------------------------------------------------------------------
    ref, ref_info = _reference(top, tt, record)

    # ---- vehicle -----------------------------------------------------------------------------
    vehicle, why = _vehicle(top, params)
    record["vehicle"] = {"type": vehicle, "from": why}
    lever = lever_arm(params, ("EKF2_GPS_POS_X", "EKF2_GPS_POS_Y", "EKF2_GPS_POS_Z"), record, "parameters EKF2_GPS_POS_X/Y/Z")
    return Recording(path, "ulog", imu, gnss, baro, airspeed, mag, ref, ref_info, vehicle, latency,
                     vel_sigma, gps_week, gps_sow, record, gnss_lever_arm_b_m=lever)


def _undulation(top) -> float | None:
    """The geoid height N [m] (ellipsoidal - MSL) from vehicle_global_position where it logs
    both heights (alt, alt_ellipsoid non-zero): the median difference; else None."""
    gp = top.get("vehicle_global_position", {}).get(0)
    if gp is None or "alt_ellipsoid" not in gp:
        return None
    ell, msl = np.asarray(gp["alt_ellipsoid"], np.float64), np.asarray(gp["alt"], np.float64)
    ok = (ell != 0) & np.isfinite(ell) & np.isfinite(msl)
    return float(np.median(ell[ok] - msl[ok])) if ok.any() else None


def _gnss_cols(g, t_sample, t_avail, und_m=None):
    n = len(t_avail)
    notes = {}
    if "latitude_deg" in g:
        lat, lon = np.asarray(g["latitude_deg"], np.float64), np.asarray(g["longitude_deg"], np.float64)
    else:
        lat, lon = np.asarray(g["lat"], np.float64) * 1e-7, np.asarray(g["lon"], np.float64) * 1e-7
    ell = g.get("altitude_ellipsoid_m")
    ell = np.asarray(ell, np.float64) if ell is not None else (
        np.asarray(g["alt_ellipsoid"], np.float64) * 1e-3 if "alt_ellipsoid" in g else None)
    msl = g.get("altitude_msl_m")
    msl = np.asarray(msl, np.float64) if msl is not None else (
        np.asarray(g["alt"], np.float64) * 1e-3 if "alt" in g else None)
    if ell is not None and np.any(ell != 0):
        alt = ell
        notes["height"] = "ellipsoidal (altitude_ellipsoid_m / alt_ellipsoid)"
    elif und_m is not None:
        alt = msl + und_m
        notes["height"] = (f"ellipsoidal = MSL + {und_m:.3f} m, the geoid height EKF2 logs (median of "
                           "vehicle_global_position alt_ellipsoid - alt): the fixes have no ellipsoidal height")
    else:
        alt = msl
        notes["height"] = ("MSL used as ellipsoidal: the log has no ellipsoidal height (positions "
                           "off by the geoid height; relative heights unaffected)")
    ft = np.asarray(g.get("fix_type", np.full(n, 3)), np.int64)
    ft = np.where(ft >= 2, ft, 0)
    ts = t_sample
    cols = {"t_s": ts, "t_avail_s": np.maximum(t_avail, ts), "lat_rad": np.radians(lat),
            "lon_rad": np.radians(lon), "alt_m": alt,
            "vn_mps": np.asarray(g["vel_n_m_s"], np.float64), "ve_mps": np.asarray(g["vel_e_m_s"], np.float64),
            "vd_mps": np.asarray(g["vel_d_m_s"], np.float64), "fix_type": ft,
            "num_sats": np.asarray(g.get("satellites_used", np.zeros(n)), np.int64)}
    for k, s in (("hdop", "hdop"), ("vdop", "vdop")):
        if s in g:
            cols[k] = np.asarray(g[s], np.float64)
    if "eph" in g and "epv" in g:
        sn, se, sd = sigma_from_accuracy(g["eph"], g["epv"])
        cols.update(sigma_n_m=sn, sigma_e_m=se, sigma_d_m=sd)
        notes["sigma"] = "position 1-sigma from eph / sqrt(2) per horizontal axis, epv"
    return cols, notes


def _reference(top, tt, record):
    att = top.get("vehicle_attitude", {}).get(0)
    if att is None:
        record.setdefault("missing", []).append("reference (vehicle_attitude)")
        return None, None
    t = tt(att, sample=False)
    q = _vec(att, "q", 4)
    idx, t = clean_rows(t, {"q": q}, "reference", record)
    q = q[idx]
    parts = ["vehicle_attitude (q)"]
    v = lla = None
    lp = top.get("vehicle_local_position", {}).get(0)
    if lp is not None:
        tl = tt(lp, sample=False)
        vv = np.column_stack([lp["vx"], lp["vy"], lp["vz"]]).astype(np.float64)
        if "v_xy_valid" in lp:
            vv[~np.asarray(lp["v_xy_valid"], bool)] = np.nan
        v = resample(tl, vv, t, 0.5)
        parts.append("vehicle_local_position (vx, vy, vz)")
    gp = top.get("vehicle_global_position", {}).get(0)
    if gp is not None:
        tg = tt(gp, sample=False)
        ell = "alt_ellipsoid" in gp and bool(np.any(np.asarray(gp["alt_ellipsoid"]) != 0))
        alt = gp["alt_ellipsoid"] if ell else gp["alt"]
        p = np.column_stack([np.radians(np.asarray(gp["lat"], np.float64)),
                             np.radians(np.asarray(gp["lon"], np.float64)), np.asarray(alt, np.float64)])
        lla = tuple(resample(tg, p, t, 0.5).T)
        parts.append("vehicle_global_position (lat, lon, " + ("alt_ellipsoid)" if ell else "alt MSL)"))
    else:
        record.setdefault("missing", []).append("reference position (vehicle_global_position)")
    ref = reference_frame(t, q_nb=q, v_ned_mps=v, lla=lla)
    record["reference"].update(samples=int(len(ref)), rate_hz=round(1.0 / nominal_dt(t), 3) if len(t) > 1 else None)
    return ref, {"kind": "autopilot-ekf", "source": "PX4 EKF2: " + ", ".join(parts)}


#: PX4 MAV_TYPE values of multirotors (quad, coax, heli, hexa, octo, tri, dodeca, ...)
_MULTIROTOR_MAV_TYPES = {2, 3, 4, 13, 14, 15, 29, 35}


def _vehicle(top, params):
    vs = top.get("vehicle_status", {}).get(0)
    if vs is not None and "vehicle_type" in vs:
        vt = np.asarray(vs["vehicle_type"])
        vals, counts = np.unique(vt, return_counts=True)
        v = int(vals[np.argmax(counts)])
        if v == 1:
            return "multirotor", "vehicle_status.vehicle_type = 1 (rotary wing)"
        if v == 2:
            return "fixed-wing", "vehicle_status.vehicle_type = 2 (fixed wing)"
    mt = params.get("MAV_TYPE")
    if mt is not None:
        mt = int(mt)
        if mt == 1:
            return "fixed-wing", "parameter MAV_TYPE = 1"
        if mt in _MULTIROTOR_MAV_TYPES:
            return "multirotor", f"parameter MAV_TYPE = {mt}"
    return None, "unknown (no vehicle_status.vehicle_type, MAV_TYPE not a fixed wing or multirotor)"


