"""A ``testbed replay`` directory as a stream source: a recorded flight watched in a ground
station with the multiplatform solution beside the autopilot's.

A replay directory (:func:`testbed.replay.write_replay`) has no truth: its reference
(``reference.parquet``: the autopilot's own solution, kind ``autopilot-ekf``, or a truth
table, kind ``truth``) stands in for it as vehicle 2, and the streams the log held
(``imu``, ``gnss``, ``baro``, ``airspeed``, ``mag``) are sent as they were read.  What
the stream's truth vehicle carries beyond a reference is derived, never invented:

* attitude, velocity, position: the reference, at its rows with an attitude; gaps in its
  velocity or position interpolated (a reference without any position is refused);
* body rates: from consecutive reference attitudes (the rotation between them over their
  interval); specific force: the IMU's mean over each reference interval;
* airspeed and static pressure: the log's airspeed sensor and baro (NaN where it has none:
  a ground station shows the field as unknown); wind: unknown (NaN);
* height above ground: above the reference's first altitude (a log has no terrain);
* landed state: the master's detected class (ground -> on ground, else in the air);
* HEARTBEAT type: a quadrotor for a multirotor's log (``replay.json``'s vehicle), else a
  fixed wing.

A log without a baro or airspeed sensor gets a one-row table of NaN for it (the stream
sends those fields as unknown).  Times are the replay's ``t_s``; the GPS time of ``t_s = 0``
(``replay.json``'s ``gps_time_of_t0``) dates the ``.tlog``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.errors import InputError
from testbed.io.schema import MODES, TRUTH_COLS
from testbed.rotations import quat_conj, quat_mult, quat_to_rotvec
from testbed.stream.rundata import COLUMNS, RunData, check_nav, nav_metadata, read_parquet

REPLAY_FILE = "replay.json"
REFERENCE_FILE = "reference.parquet"
#: files a replay directory must hold for the stream
REQUIRED_FILES = (REPLAY_FILE, REFERENCE_FILE, "nav.parquet", "imu.parquet", "gnss.parquet")


def is_replay_dir(d: Path) -> bool:
    """A directory written by ``testbed replay`` (its replay.json, no truth.parquet)."""
    return (d / REPLAY_FILE).is_file() and not (d / "truth.parquet").is_file()


def _rates_from_quat(t, q) -> np.ndarray:
    """(n, 3) body rates [rad/s] at the rows of q_nb (n, 4): the rotation from row k to k+1
    over its interval, assigned to the interval's midpoint and interpolated to the rows."""
    if len(t) < 2:
        return np.zeros((len(t), 3))
    dq = quat_mult(quat_conj(q[:-1]), q[1:])
    w = quat_to_rotvec(dq) / np.diff(t)[:, None]
    tm = 0.5 * (t[:-1] + t[1:])
    return np.column_stack([np.interp(t, tm, w[:, i]) for i in range(3)])


def _mean_force(imu: pd.DataFrame, t) -> np.ndarray:
    """(n, 3) specific force [m/s^2] at times t: the IMU's mean over the interval from the
    previous time (the sum of its velocity increments over the elapsed time)."""
    ti = imu["t_s"].to_numpy(float)
    c = np.vstack([np.zeros(3), np.cumsum(imu[["dvx_mps", "dvy_mps", "dvz_mps"]].to_numpy(float)[1:], axis=0)])
    k = np.clip(np.searchsorted(ti, t, side="right") - 1, 0, len(ti) - 1)
    kp = np.concatenate([[0], k[:-1]])
    dt = ti[k] - ti[kp]
    f = (c[k] - c[kp]) / np.where(dt > 0, dt, np.nan)[:, None]
    return pd.DataFrame(f).bfill().fillna(0.0).to_numpy()


def _hold_col(src: pd.DataFrame | None, col: str, t) -> np.ndarray:
    if src is None or len(src) == 0:
        return np.full(len(t), np.nan)
    ts = src["t_s"].to_numpy(float)
    k = np.searchsorted(ts, t, side="right") - 1
    return np.where(k >= 0, src[col].to_numpy(float)[np.maximum(k, 0)], np.nan)


def reference_truth(ref: pd.DataFrame, imu: pd.DataFrame, baro, airspeed, nav: pd.DataFrame, path: Path):
    """The stream's truth table (the columns of :data:`testbed.io.schema.TRUTH_COLS`) from a
    replay's reference (module docstring)."""
    q = ref[["qw", "qx", "qy", "qz"]].to_numpy(float)
    r = ref[np.isfinite(q).all(axis=1)].reset_index(drop=True)
    if len(r) < 2:
        raise InputError(f"{path}: fewer than two rows with an attitude (qw, qx, qy, qz) "
                         f"(allowed: a replay whose log has the autopilot's attitude, or --reference FILE)")
    pos = r[["lat_rad", "lon_rad", "alt_m"]]
    if not np.isfinite(pos.to_numpy(float)).all(axis=1).any():
        raise InputError(f"{path}: no position (lat_rad, lon_rad, alt_m): the stream's vehicle 2 needs one "
                         f"(allowed: a replay of a log with the autopilot's position, or --reference FILE)")
    T = r.copy()
    for cols in (["lat_rad", "lon_rad", "alt_m"], ["vn_mps", "ve_mps", "vd_mps"]):
        T[cols] = T[cols].interpolate(limit_direction="both").fillna(0.0)
    t = T["t_s"].to_numpy(float)
    qn = T[["qw", "qx", "qy", "qz"]].to_numpy(float)
    w = _rates_from_quat(t, qn)
    f = _mean_force(imu, t)
    for i, c in enumerate(("wx_radps", "wy_radps", "wz_radps")):
        T[c] = w[:, i]
    for i, c in enumerate(("fx_mps2", "fy_mps2", "fz_mps2")):
        T[c] = f[:, i]
    for c in ("dthx_rad", "dthy_rad", "dthz_rad", "dvx_mps", "dvy_mps", "dvz_mps",
              "wind_n_mps", "wind_e_mps", "wind_d_mps"):
        T[c] = np.nan
    T["tas_mps"] = _hold_col(airspeed, "tas_mps", t)
    T["static_pressure_pa"] = _hold_col(baro, "pressure_pa", t)
    T["pressure_alt_m"] = _hold_col(baro, "baro_alt_m", t)
    T["agl_m"] = T["alt_m"] - float(T["alt_m"].iloc[0])
    for c in TRUTH_COLS:
        if c not in T and c not in ("segment", "mode"):
            T[c] = np.nan
    T["segment"] = np.zeros(len(T), np.int64)
    tn = nav["t_s"].to_numpy(float)
    det = (nav["master.mode"].astype(str).to_numpy() if "master.mode" in nav.columns
           else np.full(len(tn), "none"))
    k = np.clip(np.searchsorted(tn, t, side="right") - 1, 0, len(tn) - 1)
    T["mode"] = pd.Categorical(np.where(det[k] == "ground", "ground", "cruise"), categories=list(MODES))
    return T[TRUTH_COLS]


def _table(path: Path, columns, fill=()) -> pd.DataFrame:
    df = read_parquet(path, [c for c in columns if c not in fill])
    for c in fill:
        if c not in df.columns:
            df[c] = np.nan
    return df


def _nan_table(t0: float, cols) -> pd.DataFrame:
    return pd.DataFrame({"t_s": [t0], **{c: [np.nan] for c in cols}})


def load_replay_dir(d: Path):
    """:class:`~testbed.stream.rundata.RunData` of a replay directory (module docstring);
    InputError naming what is missing."""
    missing = [f for f in REQUIRED_FILES if not (d / f).is_file()]
    if missing:
        raise InputError(f"{d}: missing {', '.join(missing)} (a replay directory from `testbed replay LOG "
                         f"--out DIR` holds them)")
    try:
        replay = json.loads((d / REPLAY_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise InputError(f"{d / REPLAY_FILE}: invalid JSON: {e}") from None
    if not isinstance(replay, dict):
        raise InputError(f"{d / REPLAY_FILE}: expected a JSON object, got {type(replay).__name__}")
    nav = read_parquet(d / "nav.parquet", ["t_s"])
    nav_meta = nav_metadata(d / "nav.parquet")
    imu = read_parquet(d / "imu.parquet", COLUMNS["imu.parquet"])
    gnss = _table(d / "gnss.parquet", COLUMNS["gnss.parquet"],
                  fill=("hdop", "vdop", "sigma_n_m", "sigma_e_m", "sigma_d_m"))
    if "t_avail_s" not in gnss.columns:
        gnss["t_avail_s"] = gnss["t_s"]
    gnss = gnss.sort_values("t_avail_s", kind="stable").reset_index(drop=True)
    if not (gnss["fix_type"].to_numpy() > 0).any():
        raise InputError(f"{d / 'gnss.parquet'}: no GNSS fix: the stream draws the vehicles on a map "
                         f"(allowed: a replay of a log with GNSS)")
    t0 = float(imu["t_s"].iloc[0])
    baro = (read_parquet(d / "baro.parquet", ["t_s", "baro_alt_m"]) if (d / "baro.parquet").is_file() else None)
    if baro is not None and "pressure_pa" not in baro.columns:
        baro["pressure_pa"] = np.nan
    airspeed = (read_parquet(d / "airspeed.parquet", COLUMNS["airspeed.parquet"])
                if (d / "airspeed.parquet").is_file() else None)
    mag = read_parquet(d / "mag.parquet", COLUMNS["mag.parquet"]) if (d / "mag.parquet").is_file() else None
    ref = read_parquet(d / REFERENCE_FILE, ["t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps",
                                            "qw", "qx", "qy", "qz"])
    platforms, stride = check_nav(d, nav, nav_meta, imu)
    truth = reference_truth(ref, imu, baro, airspeed, nav, d / REFERENCE_FILE)
    baro = baro if baro is not None and len(baro) else _nan_table(t0, ["baro_alt_m", "pressure_pa"])
    airspeed = airspeed if airspeed is not None and len(airspeed) else _nan_table(t0, ["tas_mps"])
    gps = replay.get("gps_time_of_t0") or {}
    kind = (replay.get("reference") or {}).get("kind") or "reference"
    meta = {"mission": Path(str(replay.get("log", d.name))).name, "aircraft": nav_meta.get("aircraft", ""),
            "gps_week": gps.get("week"), "gps_sow_s": gps.get("sow_s"), "replay": True,
            "reference": replay.get("reference")}
    sig = ((replay.get("config") or {}).get("gnss_vel_sigma") or {}).get("sigma_mps")
    errors = {"gnss": {"spec": {"vel_sigma_mps": list(sig)}}} if sig else {}
    from testbed.stream.mavlink_env import mavlink as L
    multirotor = ((replay.get("config") or {}).get("vehicle") or {}).get("type") == "multirotor"
    return RunData(d, truth, meta, nav, nav_meta, imu, gnss, baro, airspeed, mag, errors, platforms, stride,
                   truth_name=f"reference ({kind})",
                   mav_type=L.MAV_TYPE_QUADROTOR if multirotor else L.MAV_TYPE_FIXED_WING)
