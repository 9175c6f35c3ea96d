"""What every recorded-log reader returns (:class:`Recording`) and the checks they share.

A flight log (ArduPilot DataFlash, PX4 ULog, a KF-GINS data set, CSV/Parquet streams)
becomes the canonical streams of :mod:`testbed.io.schema` on one time base ``t_s`` [s]
(0 at the first IMU sample kept), plus the autopilot's own solution (or a truth file) as
a *reference*, plus a record of everything the reader found and did: rates, gaps,
repairs, the instance used, what was missing and which default replaced it.  The record
goes into ``replay.json`` unchanged, so that nothing about a log is decided silently.

Rules common to every reader (the functions below):

* Times: rows with a non-finite time or value are dropped (counted); a repeated
  timestamp keeps its first row (counted); a step back is sorted (stable, counted).  A
  step longer than :data:`GAP_FACTOR` nominal periods is a *gap*: kept as it is (never
  filled; the navigator integrates the increment of the row after it over the gap) and
  listed with its length.
* IMU: at least :data:`MIN_IMU_RATE_HZ` (nominal, from the median interval) and
  :data:`MIN_LOG_S` of samples; body axes must be forward-right-down (the median
  specific force on the z axis must be below -g/2: a z-up IMU reads +g there);
  saturated samples (a clipping counter that moved, or a value at the sensor's range)
  are flagged in ``sat_flags`` and counted.
* GNSS: position 1-sigma from the receiver's own accuracy where logged (``eph``/``epv``,
  ``HAcc``/``VAcc``: sigma_N = sigma_E = eph / sqrt(2), sigma_D = epv); otherwise the
  navigator's DOP- or default-based sigmas apply (:func:`testbed.nav.alignment.gnss_sigma_ned`),
  and the record says which.  Heights are ellipsoidal: an MSL height is converted with the
  geoid undulation where the log gives it, else used as it is and the record says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.earth import G0_MPS2, radii
from testbed.errors import InputError, format_problem
from testbed.io.schema import DTHETA_COLS, DV_COLS, GNSS_COLS, GNSS_SIGMA_COLS, IMU_COLS

#: a step longer than this many nominal periods is a gap (as the importers' GAP_FACTOR)
GAP_FACTOR = 2.0
#: the slowest IMU the strapdown is run on [Hz] (coning and sculling errors grow with the
#: interval squared; a 10 Hz log of a flying vehicle is not an IMU record)
MIN_IMU_RATE_HZ = 40.0
#: the shortest usable log [s] (alignment needs seconds of data)
MIN_LOG_S = 10.0
#: the receiver's velocity 1-sigma used when a log reports no speed accuracy [m/s]
DEFAULT_GNSS_VEL_SIGMA_MPS = 0.3

REF_COLS = ["t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps",
            "qw", "qx", "qy", "qz", "roll_rad", "pitch_rad", "yaw_rad"]


@dataclass
class Recording:
    """A recorded log as canonical streams (SI, ``t_s`` on one clock, body FRD, NED).

    ``imu`` (:data:`~testbed.io.schema.IMU_COLS`), ``gnss`` (:data:`~testbed.io.schema.GNSS_COLS`,
    possibly no rows), ``baro`` (t_s, baro_alt_m [m], pressure_pa [Pa]) or None, ``airspeed``
    (t_s, tas_mps or eas_mps [m/s]) or None, ``mag`` (t_s, mx_uT, my_uT, mz_uT, body FRD) or
    None; ``reference`` (:data:`REF_COLS`, NaN where the source has no such quantity) or
    None, described by ``reference_info`` {"kind": "autopilot-ekf" | "truth", "source": ...};
    ``vehicle`` "multirotor", "fixed-wing" or None (unknown); ``gnss_latency_s`` the fixes'
    latency the log states [s] (None: unknown) and ``gnss_vel_sigma_mps`` the receiver's
    reported velocity 1-sigma per NED axis [m/s] (None: not logged); ``gps_week``,
    ``gps_sow_s``: GPS time of ``t_s = 0`` (None: unknown); ``record``: what the reader found
    and did (JSON-ready, goes into replay.json); ``gnss_lever_arm_b_m`` the antenna position
    the autopilot was configured with (None: not logged)."""
    path: Path
    fmt: str
    imu: pd.DataFrame
    gnss: pd.DataFrame
    baro: pd.DataFrame | None = None
    airspeed: pd.DataFrame | None = None
    mag: pd.DataFrame | None = None
    reference: pd.DataFrame | None = None
    reference_info: dict | None = None
    vehicle: str | None = None
    gnss_latency_s: float | None = None
    gnss_vel_sigma_mps: tuple | None = None
    gps_week: int | None = None
    gps_sow_s: float | None = None
    record: dict = field(default_factory=dict)
    #: the GNSS antenna from the IMU, body FRD [m], where the log's parameters give it
    gnss_lever_arm_b_m: tuple | None = None


def bad_log(path, what: str, allowed: str | None = None) -> InputError:
    """The error of a log that cannot be replayed: ``FILE: PROBLEM (allowed: ...)``."""
    return InputError(format_problem(path, None, what, allowed))


# ---------------------------------------------------------------------------
# times
# ---------------------------------------------------------------------------

def clean_rows(t, values: dict, name: str, record: dict, key_cols=None):
    """(order of the rows kept, t kept) after dropping non-finite rows, sorting steps back
    and dropping repeated timestamps; counts go to ``record[name]["repairs"]``.

    ``t`` (n,) [s]; ``values`` {column: (n,) or (n, k) array}: a row with a non-finite
    entry in any of them is dropped."""
    t = np.asarray(t, dtype=np.float64)
    ok = np.isfinite(t)
    for v in values.values():
        a = np.asarray(v, dtype=np.float64)
        ok &= np.isfinite(a.reshape(len(t), -1)).all(axis=1)
    rec = record.setdefault(name, {})
    reps = rec.setdefault("repairs", [])
    n_nan = int((~ok).sum())
    if n_nan:
        reps.append(f"dropped {n_nan} rows with a non-finite time or value")
    idx = np.flatnonzero(ok)
    tt = t[idx]
    back = int(np.sum(np.diff(tt) < 0)) if tt.size > 1 else 0
    if back:
        order = np.argsort(tt, kind="stable")
        idx, tt = idx[order], tt[order]
        reps.append(f"sorted {back} steps back in time")
    dup = np.r_[False, np.diff(tt) == 0] if tt.size else np.zeros(0, bool)
    if dup.any():
        reps.append(f"dropped {int(dup.sum())} rows repeating the previous timestamp (the first kept)")
        idx, tt = idx[~dup], tt[~dup]
    return idx, tt


def clean_table(df: pd.DataFrame, name: str, record: dict, value_cols) -> pd.DataFrame:
    """A sensor table (``t_s`` and ``value_cols``) after :func:`clean_rows`; its sample count
    and rate go to ``record[name]``."""
    idx, t = clean_rows(df["t_s"].to_numpy(), {c: df[c].to_numpy() for c in value_cols}, name, record)
    out = df.iloc[idx].reset_index(drop=True)
    out["t_s"] = t
    record[name].update(samples=int(len(out)), rate_hz=round(1.0 / nominal_dt(t), 6) if len(out) > 1 else None)
    return out


def gap_record(t, nominal_dt_s: float, limit: int = 50) -> dict:
    """{"count", "total_s", "max_s", "list": [{"after_t_s", "dt_s"}] (the first ``limit``)}
    of the steps longer than :data:`GAP_FACTOR` nominal periods."""
    t = np.asarray(t, dtype=np.float64)
    if t.size < 2:
        return {"count": 0, "total_s": 0.0, "max_s": 0.0, "list": []}
    dt = np.diff(t)
    k = np.flatnonzero(dt > GAP_FACTOR * nominal_dt_s)
    return {"count": int(k.size), "total_s": float(dt[k].sum()) if k.size else 0.0,
            "max_s": float(dt[k].max()) if k.size else 0.0,
            "list": [{"after_t_s": float(t[i]), "dt_s": float(dt[i])} for i in k[:limit]]}


def nominal_dt(t) -> float:
    """Median sample interval [s] (inf for fewer than 2 samples)."""
    t = np.asarray(t, dtype=np.float64)
    return float(np.median(np.diff(t))) if t.size > 1 else math.inf


# ---------------------------------------------------------------------------
# IMU
# ---------------------------------------------------------------------------

def increments_from_rates(t, w, f, scheme: str):
    """(dtheta (n, 3) [rad], dv (n, 3) [m/s]) from rates w [rad/s] and specific force f
    [m/s^2] at the times t [s], over each sample's own interval (t_{k-1}, t_k]:

    * ``"mean"``: the values are interval means (PX4 ``sensor_combined``: the integral over
      the interval divided by it): inc_k = x_k (t_k - t_{k-1});
    * ``"trapezoid"``: the values are samples at t_k (ArduPilot ``IMU``): inc_k =
      (x_{k-1} + x_k) / 2 (t_k - t_{k-1}).

    Row 0 is zero (it owns no interval)."""
    t = np.asarray(t, dtype=np.float64)
    dt = np.diff(t)[:, None]
    out = []
    for x in (np.asarray(w, np.float64), np.asarray(f, np.float64)):
        inc = np.zeros_like(x)
        inc[1:] = (x[1:] * dt) if scheme == "mean" else 0.5 * (x[:-1] + x[1:]) * dt
        out.append(inc)
    return out[0], out[1]


def imu_from_log(ts_us, a, b, kind: str, record: dict, sat=None):
    """(IMU table, t0_us, rows kept) from a log's integer timestamps ``ts_us`` [us] and per
    row ``a``, ``b`` (n, 3): increments [rad, m/s] (``kind="increments"``) or gyro rate
    [rad/s] and specific force [m/s^2] (``"mean"`` or ``"trapezoid"``, see
    :func:`increments_from_rates`).  Rows are cleaned (:func:`clean_rows`); t_s =
    (ts_us - t0_us) / 1e6 with t0_us the first row kept, so t_s = 0 there."""
    ts_us = np.asarray(ts_us, np.int64)
    base = int(ts_us.min()) if ts_us.size else 0
    idx, _ = clean_rows((ts_us - base) / 1e6, {"a": a, "b": b}, "imu", record)
    t0_us = int(ts_us[idx[0]]) if idx.size else base
    t = (ts_us[idx] - t0_us) / 1e6
    if kind == "increments":
        dth, dv = np.array(a[idx], np.float64), np.array(b[idx], np.float64)
        if len(t):
            dth[0] = 0.0
            dv[0] = 0.0
    else:
        dth, dv = increments_from_rates(t, a[idx], b[idx], kind)
    return imu_frame(t, dth, dv, None if sat is None else np.asarray(sat)[idx]), t0_us, idx


def imu_frame(t, dth, dv, sat=None) -> pd.DataFrame:
    """The canonical IMU table (:data:`~testbed.io.schema.IMU_COLS`)."""
    cols = {"t_s": np.asarray(t, np.float64)}
    for j, c in enumerate(DTHETA_COLS):
        cols[c] = np.asarray(dth, np.float64)[:, j]
    for j, c in enumerate(DV_COLS):
        cols[c] = np.asarray(dv, np.float64)[:, j]
    n = len(cols["t_s"])
    cols["sat_flags"] = (np.zeros(n, np.uint8) if sat is None else np.asarray(sat, np.uint8))
    return pd.DataFrame(cols)[IMU_COLS]


def check_imu(path, imu: pd.DataFrame, record: dict, source: str) -> None:
    """Rate, duration and axes of an IMU stream (module docstring); InputError naming the
    file and what is wrong.  Writes ``record["imu"]`` rate, span, gaps, saturation."""
    t = imu["t_s"].to_numpy(np.float64)
    rec = record.setdefault("imu", {})
    rec["source"] = source
    if len(t) < 3:
        raise bad_log(path, f"{source}: {len(t)} IMU samples, no IMU record to navigate on",
                      f"a log with at least {MIN_LOG_S:g} s of IMU samples at >= {MIN_IMU_RATE_HZ:g} Hz")
    h = nominal_dt(t)
    rate = 1.0 / h
    span = float(t[-1] - t[0])
    rec.update(rate_hz=round(rate, 6), samples=int(len(t)), span_s=span,
               gaps=gap_record(t, h))
    if rate < MIN_IMU_RATE_HZ:
        raise bad_log(path, f"{source}: the IMU is logged at {rate:.3g} Hz (median interval "
                      f"{h * 1e3:.1f} ms): too slow for strapdown navigation",
                      f"an IMU logged at >= {MIN_IMU_RATE_HZ:g} Hz")
    if span < MIN_LOG_S:
        raise bad_log(path, f"{source}: the IMU record covers {span:.2f} s: too short to align and navigate",
                      f"a log of at least {MIN_LOG_S:g} s")
    dv = imu[DV_COLS].to_numpy(np.float64)
    f = dv[1:] / np.diff(t)[:, None]
    fz = float(np.median(f[:, 2]))
    if fz > -0.5 * G0_MPS2:
        raise bad_log(path, f"{source}: the median specific force on the IMU z axis is {fz:+.2f} m/s^2: "
                      "not a body forward-right-down IMU (a z-up or unscaled sensor)",
                      "body FRD axes: about -9.8 m/s^2 on z when level")
    sat = imu["sat_flags"].to_numpy() if "sat_flags" in imu else np.zeros(len(t), np.uint8)
    rec["saturated_samples"] = {"gyro": int(np.sum((sat & 0b111) > 0)),
                                "accel": int(np.sum((sat & 0b111000) > 0))}


def clip_flags(gyro_clip=None, accel_clip=None, n=None) -> np.ndarray:
    """sat_flags (uint8: bits 0-2 gyro x/y/z, 3-5 accel) from per-axis clipping indicators
    ((n, 3) booleans or a (n,) bitmask with bits 0-2 = x/y/z), None where not logged."""
    out = np.zeros(n, np.uint8)
    for shift, c in ((0, gyro_clip), (3, accel_clip)):
        if c is None:
            continue
        c = np.asarray(c)
        bits = (c.astype(np.uint8) & 0b111) if c.ndim == 1 else (
            c[:, 0].astype(np.uint8) | (c[:, 1].astype(np.uint8) << 1) | (c[:, 2].astype(np.uint8) << 2))
        out |= (bits << shift).astype(np.uint8)
    return out


# ---------------------------------------------------------------------------
# GNSS
# ---------------------------------------------------------------------------

def gnss_frame(cols: dict) -> pd.DataFrame:
    """The canonical GNSS table from the columns a reader has (others left out), in
    :data:`~testbed.io.schema.GNSS_COLS` order; no-fix rows keep NaN positions."""
    df = pd.DataFrame({c: cols[c] for c in GNSS_COLS if c in cols})
    for c in ("fix_type", "num_sats"):
        if c in df:
            df[c] = df[c].astype(np.int64)
    return df


def empty_gnss() -> pd.DataFrame:
    return pd.DataFrame({c: np.zeros(0) for c in ["t_s", "lat_rad", "lon_rad", "alt_m",
                                                  "vn_mps", "ve_mps", "vd_mps"]})


def sigma_from_accuracy(h_acc_m, v_acc_m):
    """(sigma_n, sigma_e, sigma_d) [m] from a receiver's horizontal / vertical accuracy
    (uBlox hAcc, vAcc; PX4 eph, epv: 1-sigma estimates of the horizontal radial and vertical
    error): per horizontal axis hAcc / sqrt(2).  Non-positive values become NaN."""
    h = np.asarray(h_acc_m, np.float64)
    v = np.asarray(v_acc_m, np.float64)
    h = np.where(h > 0, h, np.nan) / math.sqrt(2.0)
    v = np.where(v > 0, v, np.nan)
    return h, h.copy(), v


def vel_sigma_from_speed_accuracy(s_acc_mps, record: dict) -> tuple | None:
    """The receiver's velocity 1-sigma per NED axis [m/s]: the median of its reported speed
    accuracy (uBlox sAcc, PX4 s_variance_m_s, both 1-sigma), the same on each axis; None
    when not logged.  Recorded in ``record["gnss"]``."""
    s = np.asarray(s_acc_mps, np.float64) if s_acc_mps is not None else np.zeros(0)
    s = s[np.isfinite(s) & (s > 0)]
    rec = record.setdefault("gnss", {})
    if s.size == 0:
        rec["vel_sigma"] = {"source": "not logged"}
        return None
    m = float(np.median(s))
    rec["vel_sigma"] = {"source": "receiver speed accuracy (median)", "sigma_mps": m,
                        "p5_p95_mps": [float(np.percentile(s, 5)), float(np.percentile(s, 95))]}
    return (m, m, m)


def velocity_from_positions(gnss: pd.DataFrame, invalid, record: dict, vel_sigma: tuple | None):
    """(gnss with the velocity of the rows ``invalid`` replaced, the velocity 1-sigma per NED
    axis [m/s]) where the receiver flags its velocity as not measured (PX4
    ``vel_ned_valid = 0``: the fields then hold placeholders, zeros, that a filter would take
    for a vehicle at rest whatever it does).

    The velocity of those rows is the time derivative of the fixes' positions
    (:func:`numpy.gradient` over the fixes with a position: central differences, one-sided
    at the ends), dlat/dt (R_N + h), dlon/dt (R_E + h) cos(lat), -dh/dt.  Its 1-sigma, with
    independent position errors sigma_p on fixes dt apart, is sigma_p / (sqrt(2) dt) per
    axis (the receiver's median position sigma, the median fix interval); the velocity
    sigma of the whole stream becomes the larger of that and ``vel_sigma`` (the receiver's,
    or None), so no differenced velocity is trusted beyond what its positions allow.
    Without a finite position sigma: :data:`DEFAULT_GNSS_VEL_SIGMA_MPS`.  Recorded in
    ``record["gnss"]["velocity"]`` and ``["vel_sigma"]``."""
    invalid = np.asarray(invalid, bool)
    rec = record.setdefault("gnss", {})
    pos = ["lat_rad", "lon_rad", "alt_m"]
    have = np.isfinite(gnss[pos].to_numpy(np.float64)).all(axis=1)
    bad = invalid & have
    if not bad.any():
        return gnss, vel_sigma
    out = gnss.copy()
    rows = np.flatnonzero(have)
    t = out["t_s"].to_numpy(np.float64)[rows]
    lat, lon, h = (out[c].to_numpy(np.float64)[rows] for c in pos)
    v = np.full((len(rows), 3), np.nan)
    if len(rows) >= 2:
        rn, re = radii(lat)
        v = np.column_stack([np.gradient(lat, t) * (rn + h),
                             np.gradient(np.unwrap(lon), t) * (re + h) * np.cos(lat), -np.gradient(h, t)])
    put = bad[rows]
    for j, c in enumerate(("vn_mps", "ve_mps", "vd_mps")):
        col = out[c].to_numpy(np.float64).copy()
        col[rows[put]] = v[put, j]
        out[c] = col
    sig = out[["sigma_n_m", "sigma_e_m", "sigma_d_m"]].to_numpy(np.float64)[rows] if all(
        c in out for c in ("sigma_n_m", "sigma_e_m", "sigma_d_m")) else np.full((len(rows), 3), np.nan)
    dt = nominal_dt(t)
    if np.isfinite(sig).all(axis=1).any() and np.isfinite(dt) and dt > 0:
        s_p = np.median(sig[np.isfinite(sig).all(axis=1)], axis=0)
        derived = tuple(float(x) for x in s_p / (math.sqrt(2.0) * dt))
        how = (f"the fixes' median position sigma / (sqrt(2) x the median fix interval {dt:.3g} s): "
               "central differences of independent position errors")
    else:
        derived = (DEFAULT_GNSS_VEL_SIGMA_MPS,) * 3
        how = f"default {DEFAULT_GNSS_VEL_SIGMA_MPS} m/s (no position sigma to derive it from)"
    sigma = derived if vel_sigma is None else tuple(max(a, b) for a, b in zip(derived, vel_sigma))
    rec["velocity"] = {"from_positions": int(bad.sum()),
                       "why": "the receiver flags its velocity as not measured (vel_ned_valid = 0): "
                              "the time derivative of the fixes' positions instead"}
    rec["vel_sigma"] = {"source": "the velocity differenced from the positions: " + how
                        + ("" if vel_sigma is None else "; the larger of that and the receiver's"),
                        "sigma_mps": list(sigma)}
    return out, sigma


def finish_gnss_record(path, gnss: pd.DataFrame, record: dict, source: str) -> None:
    """Rate, gaps, fixes and the sigma source of a GNSS stream into ``record["gnss"]``."""
    rec = record.setdefault("gnss", {})
    rec["source"] = source
    if len(gnss) == 0:
        rec.update(fixes=0, note="no GNSS in the log: attitude-only (AHRS) replay, position "
                                 "outputs unavailable")
        return
    t = gnss["t_s"].to_numpy(np.float64)
    h = nominal_dt(t)
    valid = np.ones(len(gnss), bool) if "fix_type" not in gnss else gnss["fix_type"].to_numpy() > 0
    rec.update(rate_hz=round(1.0 / h, 6) if np.isfinite(h) and h > 0 else None, epochs=int(len(t)),
               fixes=int(valid.sum()), gaps=gap_record(t, h))
    sig = gnss[[c for c in GNSS_SIGMA_COLS if c in gnss]].to_numpy(np.float64)
    if sig.shape[1] == 3 and np.isfinite(sig[valid]).all():
        rec["sigma_source"] = "receiver accuracy"
    elif "hdop" in gnss:
        rec["sigma_source"] = ("no receiver accuracy: the navigator's DOP x UERE sigmas "
                               "(testbed.nav.alignment.gnss_sigma_ned)")
    else:
        rec["sigma_source"] = ("no receiver accuracy nor DOP: the navigator's default sigmas "
                               "(testbed.nav.alignment.DEFAULT_GNSS_SIGMA_NED_M)")


# ---------------------------------------------------------------------------
# reference (the autopilot's solution or a truth table)
# ---------------------------------------------------------------------------

def reference_frame(t, q_nb=None, rpy_rad=None, v_ned_mps=None, lla=None) -> pd.DataFrame:
    """A reference table (:data:`REF_COLS`) at the times t [s] from what a source has:
    attitude as q_nb (n, 4) (scalar first, body FRD -> NED) or Euler 3-2-1 (n, 3) [rad],
    velocity NED (n, 3) [m/s], position (lat_rad, lon_rad, alt_m) arrays; NaN elsewhere."""
    from testbed.rotations import euler_from_quat, quat_from_euler

    t = np.asarray(t, np.float64)
    n = len(t)
    nan3 = np.full((n, 3), np.nan)
    q = np.full((n, 4), np.nan)
    rpy = nan3.copy()
    if q_nb is not None:
        q = np.asarray(q_nb, np.float64)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        ok = np.isfinite(q).all(axis=1)
        if ok.any():
            rpy[ok] = np.column_stack(euler_from_quat(q[ok]))
    elif rpy_rad is not None:
        rpy = np.asarray(rpy_rad, np.float64)
        ok = np.isfinite(rpy).all(axis=1)
        if ok.any():
            q[ok] = quat_from_euler(rpy[ok, 0], rpy[ok, 1], rpy[ok, 2])
    v = nan3 if v_ned_mps is None else np.asarray(v_ned_mps, np.float64)
    p = nan3 if lla is None else np.column_stack([np.asarray(x, np.float64) for x in lla])
    cols = {"t_s": t, "lat_rad": p[:, 0], "lon_rad": p[:, 1], "alt_m": p[:, 2],
            "vn_mps": v[:, 0], "ve_mps": v[:, 1], "vd_mps": v[:, 2],
            "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
            "roll_rad": rpy[:, 0], "pitch_rad": rpy[:, 1], "yaw_rad": rpy[:, 2]}
    return pd.DataFrame(cols)[REF_COLS]


def resample(t_src, x, t_dst, max_gap_s: float) -> np.ndarray:
    """x (n,) or (n, k) sampled at t_src, linearly interpolated to t_dst; NaN where the
    nearest source sample is farther than ``max_gap_s`` or outside the source's span."""
    t_src = np.asarray(t_src, np.float64)
    x = np.asarray(x, np.float64)
    t_dst = np.asarray(t_dst, np.float64)
    one = x.ndim == 1
    x2 = x[:, None] if one else x
    out = np.full((len(t_dst), x2.shape[1]), np.nan)
    if len(t_src) == 0:
        return out[:, 0] if one else out
    for j in range(x2.shape[1]):
        ok = np.isfinite(x2[:, j])
        if ok.sum() >= 1:
            out[:, j] = np.interp(t_dst, t_src[ok], x2[ok, j], left=np.nan, right=np.nan)
    k = np.searchsorted(t_src, t_dst)
    lo, hi = np.clip(k - 1, 0, len(t_src) - 1), np.clip(k, 0, len(t_src) - 1)
    near = np.minimum(np.abs(t_src[lo] - t_dst), np.abs(t_src[hi] - t_dst))
    out[near > max_gap_s] = np.nan
    return out[:, 0] if one else out


def lever_arm(params: dict, names, record: dict, source: str):
    """(x, y, z) [m] from three parameters of the log (None when absent), recorded."""
    if not all(n in params for n in names):
        record.setdefault("gnss", {})["lever_arm"] = {"m": None, "source": f"not logged ({', '.join(names)})"}
        return None
    v = tuple(float(params[n]) for n in names)
    record.setdefault("gnss", {})["lever_arm"] = {"m": list(v), "source": source}
    return v
