"""Data sets of separate stream files as a :class:`~testbed.io.importers.recorded.Recording`:
a KF-GINS text data set (:func:`read_kfgins_set`) and a directory of CSV or Parquet
streams (:func:`read_stream_dir`), both through the importers (:func:`load_imu`,
:func:`load_gnss`, :func:`load_truth`).

KF-GINS (``path`` the directory, or a file in it):

* IMU: ``imu.txt`` (any case), else the one ``*imu*.txt`` (``truth_imu.txt`` last);
* GNSS: a 13-column file (KF-GINS's GNSS file with velocity: time, lat, lon, height,
  v N E D, position STD N E D, velocity STD N E D; this project's optional 14th column:
  when each fix was delivered, ``t_avail_s``) named ``*gnss*.txt`` is preferred; a
  7-column GNSS position file has no velocity, so the velocity is the central difference
  of the positions (recorded: ``derived``), its noise left for the navigator to estimate;
* truth: the ``.nav`` file (``truth.nav`` first): it is the reference (kind ``truth``);
* baro (this project's addition, which KF-GINS ignores): ``baro.txt`` = GPS seconds of
  week, baro altitude [m], static pressure [Pa].

Times are GPS seconds of week (week rollovers undone); ``t_s`` = 0 at the first IMU
sample, every file on that base, snapped to whole nanoseconds (the text's 9 decimals).

CSV / Parquet (``path`` a directory): ``imu``, ``gnss``, ``baro``, ``airspeed``, ``mag``
(``.csv`` or ``.parquet``) in the canonical columns (as ``testbed sense`` and ``testbed
export --format csv`` write them); a ``truth`` table there is the reference (kind
``truth``).  ``t_s`` is kept as in the files, so a run directory replays on its own clock.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from testbed import earth
from testbed.errors import InputError
from testbed.io import kfgins
from testbed.io.importers import load_gnss, load_imu, load_truth
from testbed.io.importers.recorded import (REF_COLS, Recording, bad_log, check_imu, empty_gnss,
                                           finish_gnss_record, gap_record, nominal_dt)


def _find(d: Path, names, pattern, exclude=()):
    for n in names:
        for p in sorted(d.iterdir()):
            if p.name.lower() == n:
                return p
    hits = [p for p in sorted(d.glob(pattern)) if p.is_file() and not any(p.name.lower().startswith(e) for e in exclude)]
    return hits[0] if hits else None


def _columns(path: Path) -> int:
    with open(path, encoding="utf-8", errors="replace") as f:
        line = f.readline()
    return len(line.replace(",", " ").replace("\t", " ").split())


def read_kfgins_set(path: str | os.PathLike) -> Recording:
    """A KF-GINS text data set (module docstring) as a Recording."""
    path = Path(path)
    d = path if path.is_dir() else path.parent
    record: dict = {"format": "kfgins", "file": str(path)}
    imu_p = path if path.is_file() and "imu" in path.name.lower() else (
        _find(d, ["imu.txt"], "*[iI][mM][uU]*.txt", exclude=("truth",)) or _find(d, [], "*[iI][mM][uU]*.txt"))
    if imu_p is None:
        raise bad_log(d, "no KF-GINS IMU file (imu.txt or *imu*.txt)", "a directory with a KF-GINS IMU file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        imu = load_imu(imu_p, fmt="kfgins")
    sow0 = float(imu.attrs["gps_sow_s"])
    imu["t_s"] = _ns(imu["t_s"].to_numpy(float))
    record["files"] = {"imu": str(imu_p)}
    check_imu(imu_p, imu, record, imu_p.name)
    record["imu"]["increments"] = "increments as written (KF-GINS IMU file)"
    gn = sorted(p for p in d.glob("*.txt") if "gnss" in p.name.lower() or "gps" in p.name.lower())
    gnss_p = next((p for p in gn if _columns(p) >= 13), gn[0] if gn else None)
    vel_sigma = None
    if gnss_p is None:
        gnss = empty_gnss()
        record.setdefault("missing", []).append("gnss")
    elif _columns(gnss_p) >= 13:
        a = kfgins.read_gnss_vel(gnss_p)
        t = kfgins.unwrap_week(a.sow_s) - sow0
        gnss = pd.DataFrame({"t_s": _ns(t), **({} if a.avail_sow_s is None else
                                               {"t_avail_s": _ns(a.avail_sow_s - sow0)}),
                             "lat_rad": a.lat_rad, "lon_rad": a.lon_rad, "alt_m": a.alt_m,
                             "vn_mps": a.v_ned_mps[:, 0], "ve_mps": a.v_ned_mps[:, 1], "vd_mps": a.v_ned_mps[:, 2],
                             "sigma_n_m": a.sigma_ned_m[:, 0], "sigma_e_m": a.sigma_ned_m[:, 1],
                             "sigma_d_m": a.sigma_ned_m[:, 2]})
        vs = np.median(a.sigma_v_ned_mps, axis=0)
        vel_sigma = tuple(float(x) for x in vs) if np.all(vs > 0) else None
        record.setdefault("gnss", {})["velocity"] = "logged (13-column KF-GINS GNSS file)"
        record["gnss"]["vel_sigma"] = ({"source": "the file's velocity STD (median)", "sigma_mps": list(vel_sigma)}
                                       if vel_sigma else {"source": "file's velocity STD not positive"})
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            g = load_gnss(gnss_p, fmt="kfgins", t0_s=sow0)
        g["t_s"] = _ns(g["t_s"].to_numpy(float))
        gnss = _with_derived_velocity(g)
        record.setdefault("gnss", {})["velocity"] = ("derived: central difference of the positions "
                                                     "(a 7-column KF-GINS GNSS file has no velocity)")
    if gnss_p is not None:
        record["files"]["gnss"] = str(gnss_p)
        finish_gnss_record(gnss_p, gnss, record, gnss_p.name)
        record["gnss"]["latency"] = {"s": 0.0, "source": "KF-GINS times are the fixes' epochs" + (
            "; delivered at the 14th column's times" if "t_avail_s" in gnss else "")}
    baro = None
    bp = _find(d, ["baro.txt"], "baro*.txt")
    if bp is not None:
        b = np.loadtxt(bp, ndmin=2)
        baro = pd.DataFrame({"t_s": _ns(kfgins.unwrap_week(b[:, 0]) - sow0), "baro_alt_m": b[:, 1],
                             "pressure_pa": b[:, 2] if b.shape[1] > 2 else np.nan})
        record["files"]["baro"] = str(bp)
        record["baro"] = {"samples": int(len(baro)), "rate_hz": round(1.0 / nominal_dt(baro["t_s"]), 6)}
    else:
        record.setdefault("missing", []).append("baro")
    nav_p = _find(d, ["truth.nav"], "*.nav")
    ref = info = None
    if nav_p is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tr = load_truth(nav_p, fmt="kfgins", t0_s=sow0)
        tr["t_s"] = _ns(tr["t_s"].to_numpy(float))
        ref = truth_reference(tr)
        info = {"kind": "truth", "source": f"KF-GINS .nav {nav_p}"}
        record["files"]["truth"] = str(nav_p)
    return Recording(path, "kfgins", imu, gnss, baro, None, None, ref, info, None, 0.0, vel_sigma,
                     None, sow0, record)


def _ns(t_s) -> np.ndarray:
    """Times [s] from the first IMU sample snapped to whole nanoseconds: the text's seconds
    of week have 9 decimals, so the difference of two of them is a whole number of ns, but
    as float64 near 3e5 s each carries up to 3e-11 s of rounding that the subtraction keeps
    (enough to move a sample across a window edge)."""
    return np.round(np.asarray(t_s, np.float64) * 1e9) / 1e9


def _with_derived_velocity(g: pd.DataFrame) -> pd.DataFrame:
    t = g["t_s"].to_numpy(float)
    lat, lon, alt = (g[c].to_numpy(float) for c in ("lat_rad", "lon_rad", "alt_m"))
    R_N, R_E = earth.radii(lat)
    v = np.full((len(t), 3), np.nan)
    if len(t) >= 3:
        dt = t[2:] - t[:-2]
        v[1:-1, 0] = (lat[2:] - lat[:-2]) * (R_N[1:-1] + alt[1:-1]) / dt
        v[1:-1, 1] = (lon[2:] - lon[:-2]) * (R_E[1:-1] + alt[1:-1]) * np.cos(lat[1:-1]) / dt
        v[1:-1, 2] = -(alt[2:] - alt[:-2]) / dt
    out = g.copy()
    out["vn_mps"], out["ve_mps"], out["vd_mps"] = v[:, 0], v[:, 1], v[:, 2]
    return out.iloc[1:-1].reset_index(drop=True)


def truth_reference(tr: pd.DataFrame) -> pd.DataFrame:
    """A truth table (:func:`load_truth`) as a reference table (REF_COLS; NaN where absent)."""
    from testbed.io.importers.recorded import reference_frame
    q = tr[["qw", "qx", "qy", "qz"]].to_numpy(float) if "qw" in tr else None
    rpy = tr[["roll_rad", "pitch_rad", "yaw_rad"]].to_numpy(float) if "roll_rad" in tr and q is None else None
    v = tr[["vn_mps", "ve_mps", "vd_mps"]].to_numpy(float) if "vn_mps" in tr else None
    lla = tuple(tr[c].to_numpy(float) for c in ("lat_rad", "lon_rad", "alt_m"))
    return reference_frame(tr["t_s"].to_numpy(float), q_nb=q, rpy_rad=rpy, v_ned_mps=v, lla=lla)[REF_COLS]


def _table(d: Path, name: str):
    for ext in (".parquet", ".csv"):
        p = d / f"{name}{ext}"
        if p.is_file():
            return p
    return None


def read_stream_dir(path: str | os.PathLike, fmt: str) -> Recording:
    """A directory of canonical stream tables (module docstring) as a Recording."""
    d = Path(path)
    if not d.is_dir():
        raise bad_log(d, f"--format {fmt}: not a directory of stream files",
                      "a directory with imu and gnss tables (imu.csv, gnss.csv, ...; a run directory)")
    record: dict = {"format": fmt, "file": str(d)}
    ip = _table(d, "imu")
    if ip is None:
        raise bad_log(d, "no IMU table (imu.parquet or imu.csv)", "a directory holding imu and gnss tables")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            imu = load_imu(ip, allow_gaps=True)
    except InputError:
        raise
    record["files"] = {"imu": str(ip)}
    check_imu(ip, imu, record, ip.name)
    gp = _table(d, "gnss")
    if gp is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gnss = load_gnss(gp, allow_gaps=True)
        record["files"]["gnss"] = str(gp)
        finish_gnss_record(gp, gnss, record, gp.name)
        record["gnss"]["latency"] = {"s": 0.0, "source": "t_s of the table is the fixes' epoch (t_avail_s "
                                                       "their delivery, where given)"}
        if "vn_mps" not in gnss:
            gnss = _with_derived_velocity(gnss)
            record["gnss"]["velocity"] = "derived: central difference of the positions (no velocity columns)"
    else:
        gnss = empty_gnss()
        record.setdefault("missing", []).append("gnss")
    streams = {}
    for name, need in (("baro", ["t_s", "baro_alt_m"]), ("airspeed", ["t_s", "tas_mps"]),
                       ("mag", ["t_s", "mx_uT", "my_uT", "mz_uT"])):
        p = _table(d, name)
        if p is None:
            record.setdefault("missing", []).append(name)
            streams[name] = None
            continue
        df = pd.read_parquet(p) if p.suffix == ".parquet" else pd.read_csv(p)
        miss = [c for c in need if c not in df]
        if miss:
            raise bad_log(p, f"missing column(s) {', '.join(miss)}", ", ".join(need))
        streams[name] = df.reset_index(drop=True)
        t = df["t_s"].to_numpy(float)
        record[name] = {"file": str(p), "samples": int(len(df)), "gaps": gap_record(t, nominal_dt(t))}
    ref = info = None
    tp = _table(d, "truth")
    if tp is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tr = load_truth(d if tp.suffix == ".parquet" and (d / "run.json").is_file() else tp)
        ref = truth_reference(tr)
        info = {"kind": "truth", "source": f"truth table {tp}"}
    return Recording(d, fmt, imu, gnss, streams["baro"], streams["airspeed"], streams["mag"], ref, info,
                     None, 0.0, None, None, None, record)
