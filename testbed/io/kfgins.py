"""Text files in the formats read and written by KF-GINS.

KF-GINS is the open-source EKF GNSS/INS filter of the i2Nav group, Wuhan
University (https://github.com/i2Nav-WHU/KF-GINS).  Its formats (README
section 2.2 "Data format"; readers ``src/fileio/fileloader.cc``,
``imufileloader.h``, ``gnssfileloader.h``; writer ``src/fileio/filesaver.cc``):

* No header, one record per line, fields separated by any of space, comma or
  tab (``absl::StrSplit(line, ByAnyChar(", \\t"), SkipWhitespace())``, each
  field parsed with ``strtod``).  Reading stops at the first empty line, so
  these writers never write one.
* IMU file (``imudatalen: 7``): GNSS seconds of week [s]; incremental angle
  x y z [rad]; incremental velocity x y z [m/s]; IMU frame forward-right-down.
  KF-GINS takes ``dt`` from consecutive timestamps (``imudatarate`` only when
  the gap is >= 0.1 s).  An optional 8th column (odometer speed) is ignored
  here.
* GNSS position file (7 columns): GNSS seconds of week [s]; latitude [deg];
  longitude [deg]; ellipsoidal height [m]; position STD north east down [m].
* Navigation result / ground truth ``.nav`` (11 columns): GNSS week; GNSS
  seconds of week [s]; latitude [deg]; longitude [deg]; ellipsoidal height
  [m]; velocity north east down [m/s]; roll pitch yaw [deg] (ZYX Euler).
  KF-GINS writes every field as ``%-15.9lf``; the demo GNSS file uses 3
  decimals for time and 10 for lat/lon.

Precision here: time ``%.9f``; IMU increments ``%.16e`` (17 significant
digits: the float64 values read back bit-identical); lat/lon and angles in
degrees ``%.12f``; heights, velocities and STDs ``%.9f``.

Week rollover: seconds of week are reduced to [0, 604800) and, in ``.nav``,
the week number advanced.  The IMU and GNSS files carry no week, so their
time steps back by 604800 s at a rollover; :func:`read_imu` and
:func:`read_gnss` undo that by default.  KF-GINS itself cannot process across
a week boundary (it rejects ``endtime > 604800`` and would see a negative dt).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from testbed.errors import InputError
from testbed.io.rundir import atomic_output

#: Seconds in a GPS week.
GPS_WEEK_S = 604800.0

IMU_FMT = "%.9f" + " % .16e" * 6
NAV_FMT = "%d %.9f %.12f %.12f %.9f %.9f %.9f %.9f %.12f %.12f %.12f"
GNSS_FMT = "%.9f %.12f %.12f %.9f %.9f %.9f %.9f"

_CHUNK = 20000


class ImuText(NamedTuple):
    """IMU file contents: ``t_gps_sow_s`` (N,) s; ``dtheta_rad`` (N,3); ``dv_mps`` (N,3), body FRD."""
    t_gps_sow_s: np.ndarray
    dtheta_rad: np.ndarray
    dv_mps: np.ndarray


class NavText(NamedTuple):
    """``.nav`` contents, SI: week (N,) int; sow_s (N,) s; lat/lon rad; alt_m; v_ned_mps (N,3); rpy_rad (N,3)."""
    gps_week: np.ndarray
    sow_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    alt_m: np.ndarray
    v_ned_mps: np.ndarray
    rpy_rad: np.ndarray


class GnssText(NamedTuple):
    """GNSS file contents, SI: sow_s (N,) s; lat/lon rad; alt_m m; sigma_ned_m (N,3) m."""
    sow_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    alt_m: np.ndarray
    sigma_ned_m: np.ndarray


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def split_week(gps_week, sow_s) -> tuple[np.ndarray, np.ndarray]:
    """Normalise (week, seconds of week) so that 0 <= sow < 604800.

    ``gps_week``: int or (N,) ints; ``sow_s``: (N,) s, may exceed 604800 (or
    be negative).  Returns ``(week (N,) int64, sow (N,) float64 s)``.  The
    subtraction of whole weeks is exact in float64.
    """
    sow = np.asarray(sow_s, dtype=np.float64)
    k = np.floor(sow / GPS_WEEK_S)
    sow = sow - k * GPS_WEEK_S
    # guard against sow landing exactly on 604800 after rounding of the division
    over = sow >= GPS_WEEK_S
    sow = np.where(over, sow - GPS_WEEK_S, sow)
    k = k + over
    week = np.asarray(gps_week, dtype=np.int64) + k.astype(np.int64)
    return np.broadcast_to(week, sow.shape).copy(), sow


def unwrap_week(sow_s: np.ndarray) -> np.ndarray:
    """Undo week rollovers in a seconds-of-week series without week numbers.

    Adds 604800 s after every step back of more than half a week.  ``sow_s``
    (N,) s; returns (N,) s, continuous across rollovers.
    """
    sow = np.asarray(sow_s, dtype=np.float64)
    if sow.size < 2:
        return sow.copy()
    jumps = np.diff(sow) < -0.5 * GPS_WEEK_S
    return sow + GPS_WEEK_S * np.concatenate([[0.0], np.cumsum(jumps)])


def _col(name: str, x, n: int | None = None, width: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if width is None:
        a = np.atleast_1d(a)
        if a.ndim != 1:
            raise ValueError(f"{name}: expected shape (N,), got {a.shape}")
    elif a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{name}: expected shape (N, {width}), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name}: {a.shape[0]} rows, expected {n}")
    if not np.all(np.isfinite(a)):
        k = int(np.flatnonzero(~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1))[0])
        raise ValueError(f"{name}: non-finite value in row {k}")
    return a


def _write_rows(path, fmt: str, columns: list[np.ndarray]) -> Path:
    """Write rows ``fmt % row`` (no header, ``\\n`` line ends) atomically."""
    path = Path(path)
    data = np.column_stack(columns)
    with atomic_output(path, "w") as f:
        for i in range(0, data.shape[0], _CHUNK):
            rows = data[i:i + _CHUNK].tolist()
            f.write("\n".join(fmt % tuple(r) for r in rows))
            f.write("\n")
    return path


def _load(path, min_cols: int, what: str, max_cols: int | None = None) -> np.ndarray:
    """Load a KF-GINS text file (space/comma/tab separated) as (N, min_cols) float64
    (up to ``max_cols`` columns where the file has more)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: not found") from None
    # KF-GINS stops at the first empty line: do the same
    lines = text.split("\n")
    for i, line in enumerate(lines):
        if not line.strip():
            lines = lines[:i]
            break
    if not lines:
        raise InputError(f"{path}: empty {what} file")
    body = "\n".join(lines).replace(",", " ").replace("\t", " ")
    try:
        arr = np.loadtxt(io.StringIO(body), dtype=np.float64, ndmin=2, comments=None)
    except ValueError as e:
        raise InputError(f"{path}: not a KF-GINS {what} file: {e}") from None
    if arr.shape[1] < min_cols:
        raise InputError(f"{path}: {arr.shape[1]} columns, a KF-GINS {what} file needs {min_cols}")
    return arr[:, :max(min_cols, max_cols or 0)]


# ---------------------------------------------------------------------------
# IMU
# ---------------------------------------------------------------------------

def write_imu(path: str | os.PathLike, t_gps_sow_s, dtheta_rad, dv_mps) -> Path:
    """Write a KF-GINS IMU text file (7 columns).

    ``t_gps_sow_s`` (N,) GPS seconds of week [s] (values past 604800 are
    reduced modulo the week); ``dtheta_rad`` (N,3) gyro increments [rad] and
    ``dv_mps`` (N,3) accelerometer increments [m/s], body FRD, row k the
    increment over (t_{k-1}, t_k].  Increments are written unchanged with 17
    significant digits (they read back bit-identical).  Returns the path.
    """
    t = _col("t_gps_sow_s", t_gps_sow_s)
    dth = _col("dtheta_rad", dtheta_rad, len(t), 3)
    dv = _col("dv_mps", dv_mps, len(t), 3)
    _, sow = split_week(0, t)
    return _write_rows(path, IMU_FMT, [sow, dth, dv])


def read_imu(path: str | os.PathLike, unwrap: bool = True) -> ImuText:
    """Read a KF-GINS IMU text file (first 7 columns).

    Returns :class:`ImuText` (time s, dθ rad, dv m/s).  With ``unwrap`` the
    time is made continuous across week rollovers (see :func:`unwrap_week`).
    :class:`InputError` on a missing or malformed file.
    """
    a = _load(path, 7, "IMU")
    t = unwrap_week(a[:, 0]) if unwrap else a[:, 0].copy()
    return ImuText(t, a[:, 1:4].copy(), a[:, 4:7].copy())


# ---------------------------------------------------------------------------
# navigation result / truth
# ---------------------------------------------------------------------------

def write_nav(path: str | os.PathLike, gps_week, sow_s, lat_rad, lon_rad, alt_m,
              v_ned, rpy_rad) -> Path:
    """Write a KF-GINS ``.nav`` file (navigation result / ground truth, 11 columns).

    ``gps_week`` int (or (N,) ints) and ``sow_s`` (N,) s: GPS time, the week
    advanced wherever sow reaches 604800; ``lat_rad``, ``lon_rad`` (N,) rad
    geodetic WGS-84 (written in degrees); ``alt_m`` (N,) m ellipsoidal
    height; ``v_ned`` (N,3) m/s NED; ``rpy_rad`` (N,3) rad Euler 3-2-1 roll
    pitch yaw (written in degrees, yaw range unchanged).  Returns the path.
    """
    sow = _col("sow_s", sow_s)
    n = len(sow)
    week, sow = split_week(np.broadcast_to(np.asarray(gps_week, dtype=np.int64), (n,)), sow)
    lat = np.degrees(_col("lat_rad", lat_rad, n))
    lon = np.degrees(_col("lon_rad", lon_rad, n))
    alt = _col("alt_m", alt_m, n)
    v = _col("v_ned", v_ned, n, 3)
    rpy = np.degrees(_col("rpy_rad", rpy_rad, n, 3))
    return _write_rows(path, NAV_FMT, [week.astype(np.float64), sow, lat, lon, alt, v, rpy])


def read_nav(path: str | os.PathLike) -> NavText:
    """Read a KF-GINS ``.nav`` file (11 columns) back to SI units (deg -> rad).

    Returns :class:`NavText`; :class:`InputError` on a missing or malformed file.
    """
    a = _load(path, 11, "nav")
    return NavText(a[:, 0].astype(np.int64), a[:, 1].copy(),
                   np.radians(a[:, 2]), np.radians(a[:, 3]), a[:, 4].copy(),
                   a[:, 5:8].copy(), np.radians(a[:, 8:11]))


# ---------------------------------------------------------------------------
# GNSS position
# ---------------------------------------------------------------------------

def write_gnss(path: str | os.PathLike, sow_s, lat_rad, lon_rad, alt_m, sigma_ned_m) -> Path:
    """Write a KF-GINS GNSS position file (7 columns).

    ``sow_s`` (N,) GPS seconds of week [s] (reduced modulo the week);
    ``lat_rad``, ``lon_rad`` (N,) rad (written in degrees); ``alt_m`` (N,) m
    ellipsoidal height; ``sigma_ned_m`` (N,3) position STD north east down
    [m].  The position is that of the antenna (KF-GINS applies ``antlever``).
    Returns the path.
    """
    t = _col("sow_s", sow_s)
    n = len(t)
    _, sow = split_week(0, t)
    lat = np.degrees(_col("lat_rad", lat_rad, n))
    lon = np.degrees(_col("lon_rad", lon_rad, n))
    alt = _col("alt_m", alt_m, n)
    sig = _col("sigma_ned_m", sigma_ned_m, n, 3)
    return _write_rows(path, GNSS_FMT, [sow, lat, lon, alt, sig])


def read_gnss(path: str | os.PathLike, unwrap: bool = True) -> GnssText:
    """Read a KF-GINS GNSS position file (first 7 columns) back to SI units.

    Returns :class:`GnssText`; with ``unwrap`` the time is made continuous
    across week rollovers.  :class:`InputError` on a missing or malformed file.
    """
    a = _load(path, 7, "GNSS")
    t = unwrap_week(a[:, 0]) if unwrap else a[:, 0].copy()
    return GnssText(t, np.radians(a[:, 1]), np.radians(a[:, 2]), a[:, 3].copy(), a[:, 4:7].copy())


# ---------------------------------------------------------------------------
# GNSS position and velocity (13 columns)
# ---------------------------------------------------------------------------

#: KF-GINS's 13-column GNSS file (``GnssFileLoader``: a 13-column file holds the velocity):
#: time, lat, lon, height, v N E D, position STD N E D, velocity STD N E D
GNSS_VEL_FMT = GNSS_FMT + " %.9f %.9f %.9f %.9f %.9f %.9f"
#: ... and this project's 14th column: the GPS second of week the fix was delivered (a
#: receiver's latency: the fix is valid at column 1, usable from column 14).  KF-GINS
#: ignores it: its loader takes the position STD from columns 8-10 of any line with more
#: than 7 fields.
GNSS_VEL_AVAIL_FMT = GNSS_VEL_FMT + " %.9f"


class GnssVelText(NamedTuple):
    """13-column GNSS file, SI: sow_s; lat/lon rad; alt_m; v_ned_mps (N,3); sigma_ned_m (N,3);
    sigma_v_ned_mps (N,3)."""
    sow_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    alt_m: np.ndarray
    v_ned_mps: np.ndarray
    sigma_ned_m: np.ndarray
    sigma_v_ned_mps: np.ndarray
    avail_sow_s: np.ndarray | None = None    # the 14th column (delivery time), when written


def write_gnss_vel(path: str | os.PathLike, sow_s, lat_rad, lon_rad, alt_m, v_ned_mps, sigma_ned_m,
                   sigma_v_ned_mps, avail_sow_s=None) -> Path:
    """Write a 13-column KF-GINS GNSS file (position, velocity NED [m/s] and their STDs);
    arguments as :func:`write_gnss` plus ``v_ned_mps`` and ``sigma_v_ned_mps`` (N, 3).
    ``avail_sow_s``: the delivery times [GPS s of week] as a 14th column
    (:data:`GNSS_VEL_AVAIL_FMT`; same week as ``sow_s``)."""
    t = _col("sow_s", sow_s)
    n = len(t)
    _, sow = split_week(0, t)
    cols = [sow, np.degrees(_col("lat_rad", lat_rad, n)), np.degrees(_col("lon_rad", lon_rad, n)),
            _col("alt_m", alt_m, n), _col("v_ned_mps", v_ned_mps, n, 3),
            _col("sigma_ned_m", sigma_ned_m, n, 3), _col("sigma_v_ned_mps", sigma_v_ned_mps, n, 3)]
    if avail_sow_s is None:
        return _write_rows(path, GNSS_VEL_FMT, cols)
    # the delivery on the fix's week: a fix delivered past a rollover keeps counting
    ta = _col("avail_sow_s", avail_sow_s, n)
    return _write_rows(path, GNSS_VEL_AVAIL_FMT, cols + [sow + (ta - t)])


def read_gnss_vel(path: str | os.PathLike, unwrap: bool = True) -> GnssVelText:
    """Read a 13-column KF-GINS GNSS file back to SI units (:class:`GnssVelText`; its
    ``avail_sow_s`` from a 14th column where the file has one)."""
    a = _load(path, 13, "GNSS (13-column, with velocity)", max_cols=14)
    t = unwrap_week(a[:, 0]) if unwrap else a[:, 0].copy()
    avail = (t + (a[:, 13] - a[:, 0])) if a.shape[1] >= 14 else None
    return GnssVelText(t, np.radians(a[:, 1]), np.radians(a[:, 2]), a[:, 3].copy(), a[:, 4:7].copy(),
                       a[:, 7:10].copy(), a[:, 10:13].copy(), avail)


BARO_FMT = "%.9f %.9f %.6f"


def write_baro(path: str | os.PathLike, sow_s, baro_alt_m, pressure_pa) -> Path:
    """Write a baro text file beside a KF-GINS data set (this project's, KF-GINS ignores it):
    GPS seconds of week [s], baro altitude [m], static pressure [Pa]."""
    t = _col("sow_s", sow_s)
    n = len(t)
    _, sow = split_week(0, t)
    return _write_rows(path, BARO_FMT, [sow, _col("baro_alt_m", baro_alt_m, n), _col("pressure_pa", pressure_pa, n)])
