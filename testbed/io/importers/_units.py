"""Unit tables, stated-unit parsing and scaling, and the unit-mistake heuristics.

The heuristics and their thresholds are described in the :mod:`testbed.io.importers`
docstring ("Heuristics and thresholds").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from testbed import earth
from testbed.earth import FT_M, G0_MPS2, KT_MPS
from testbed.errors import InputError, did_you_mean, format_problem
from testbed.io.importers._stream import _Stream
from testbed.io.schema import QUAT_COLS, RPY_COLS
from testbed.rotations import DEG, quat_from_euler


#: quantity -> {unit name: factor into SI}.  For increments a rate unit names the same scale.
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
    "gyro": {"rad/s": 1.0, "deg/s": DEG, "rad": 1.0, "deg": DEG},
    "accel": {"m/s^2": 1.0, "g": G0_MPS2, "mg": G0_MPS2 * 1e-3, "ft/s^2": FT_M,
              "m/s": 1.0, "g*s": G0_MPS2, "ft/s": FT_M},
    "latlon": {"rad": 1.0, "deg": DEG},
    "alt": {"m": 1.0, "ft": FT_M},
    "vel": {"m/s": 1.0, "knots": KT_MPS, "km/h": 1.0 / 3.6, "ft/s": FT_M, "mph": 0.44704},
    "sigma": {"m": 1.0, "ft": FT_M},
    "angles": {"rad": 1.0, "deg": DEG},
    "pressure": {"Pa": 1.0, "hPa": 100.0, "kPa": 1000.0},
}

#: Allowed median of the specific-force norm [m/s^2]: 0.5 g .. 3 g.
ACCEL_MEDIAN_BAND_MPS2 = (0.5 * G0_MPS2, 3.0 * G0_MPS2)
#: Largest allowed block median of the angular-rate norm [rad/s] (573 deg/s).
GYRO_SUSTAINED_MAX_RADPS = 10.0
#: Block length [s] of the gyro heuristic.
GYRO_BLOCK_S = 0.5
#: Largest allowed median ground speed between fixes [m/s].
GROUND_SPEED_MAX_MPS = 1000.0

_VEL_RATIO_BAND = (0.8, 1.25)
_VEL_MIN_MPS = 5.0
_VD_MIN_MPS = 2.0
_MIN_BASELINES = 10
_QUAT_NORM_TOL = 1e-3
_ATT_CONSISTENCY_RAD = 0.01


# ---------------------------------------------------------------------------
# units stated by the caller
# ---------------------------------------------------------------------------

def _parse_units(path, units: Mapping[str, str] | None, allowed_keys: Iterable[str]) -> dict[str, str]:
    allowed_keys = list(allowed_keys)
    out: dict[str, str] = {}
    for key, unit in dict(units or {}).items():
        if key not in allowed_keys:
            raise InputError(format_problem(path, f"units[{key!r}]",
                                            f"unknown quantity{did_you_mean(str(key), allowed_keys)}",
                                            allowed_keys))
        if unit not in UNITS[key]:
            raise InputError(format_problem(path, f"units[{key!r}]",
                                            f"unknown unit {unit!r}{did_you_mean(str(unit), UNITS[key])}",
                                            list(UNITS[key])))
        out[key] = unit
    return out


def _scale(s: _Stream, cols: Iterable[str], factor: float) -> None:
    cols = [c for c in cols if c in s.df]
    if factor != 1.0 and cols:
        s.df[cols] = s.df[cols].to_numpy(dtype=np.float64) * factor


# ---------------------------------------------------------------------------
# unit / kind heuristics
# ---------------------------------------------------------------------------

def _num(x: float) -> str:
    """2 decimals for ordinary magnitudes, 3 significant digits otherwise."""
    return f"{x:.2f}" if 1.0 <= abs(x) < 1e4 else f"{x:.3g}"


def _check_accel(s: _Stream, cols: list[str], kind: str, unit: str, repair: set[str],
                 kind_advice: bool = True) -> None:
    """Specific-force median in 0.5 g .. 3 g, else say which unit / kind fits (see the package doc)."""
    v = s.df[cols].to_numpy(dtype=np.float64)
    t = s.col("t_s")
    a = np.linalg.norm(v[1:], axis=1)
    dt = np.diff(t)
    per = {"increments": a / dt, "rates": a}
    med = {k: float(np.median(x)) for k, x in per.items()}
    lo, hi = ACCEL_MEDIAN_BAND_MPS2
    m = med[kind]
    if lo <= m <= hi:
        return
    other = "rates" if kind == "increments" else "increments"
    decl = UNITS["accel"][unit]
    # explanations in order of prior likelihood; near-ties in closeness to 1 g keep this order
    # (at 100 Hz "in mg" and "rates read as increments" differ by 2 % only)
    prior = [(kind, "g"), (other, "m/s^2"), (other, "g"), (kind, "mg"), (kind, "ft/s^2"),
             (other, "mg"), (other, "ft/s^2"), (kind, "m/s^2")]
    cands = []
    for rank, (k2, u) in enumerate(prior):
        if (k2 != kind and not kind_advice) or (k2 == kind and UNITS["accel"][u] == decl):
            continue
        c = med[k2] / decl * UNITS["accel"][u]
        if lo <= c <= hi:
            cands.append((abs(math.log(c / G0_MPS2)), rank, k2, u))
    if cands:
        best = min(c[0] for c in cands)
        cands.sort(key=lambda c: (c[0] > best + math.log(1.25), c[1]))
    cands = [c[1:] for c in cands]
    off = np.flatnonzero((per[kind] < lo) | (per[kind] > hi))
    i = int(off[0]) + 1 if off.size else 1
    axis = cols[int(np.argmax(np.median(np.abs(v[1:]), axis=0)))]
    if cands and cands[0][1:] == (kind, "g") and decl == 1.0 and "accel_g" in repair:
        s.df[cols] = v * G0_MPS2
        s.repair(f"accel_g: {', '.join(cols)} converted from g to SI (x {G0_MPS2}): the specific force "
                 f"norm averaged {_num(m)} m/s^2, expected ~9.8 m/s^2")
        return
    how = "|dv|/dt" if kind == "increments" else "|f|"
    found = (f"specific force norm averages {_num(m)} m/s^2 (median of {how} over rows "
             f"{s.row[1]}..{s.row[-1]}), expected ~9.8 m/s^2 (allowed {lo:.2f}..{hi:.2f})")
    hints = []
    for _, k2, u in cands:
        parts = []
        if k2 != kind:
            if k2 == "rates":
                parts.append("the values look like specific force [m/s^2], not increments "
                             "(dv per sample ~ g, not ~ g*dt)")
            else:
                parts.append(f"the values look like increments dv [m/s] per sample (~ g*dt = "
                             f"{G0_MPS2 * s.nominal_dt:.3g}), not specific force (~ g)")
        if UNITS["accel"][u] != decl:
            parts.append(f"the accelerometer looks like it is in {u}")
        fix = []
        if k2 != kind:
            fix.append(f"kind='{k2}'")
        if UNITS["accel"][u] != decl:
            fix.append(f"units={{'accel': '{u}'}}")
        alt = " or repair={'accel_g'}" if (k2 == kind and u == "g" and decl == 1.0) else ""
        if kind_advice or k2 == kind:
            hints.append(f"{' and '.join(parts)} (pass {' and '.join(fix)}{alt})")
    if not hints:
        hints = ["not explained by g, mg, ft/s^2" + (" or by increments/rates confusion" if kind_advice
                                                     else "") + "; check the accelerometer columns"]
    raise s.error(axis, i, f"{found}: {'; or '.join(hints)}")


def _check_gyro(s: _Stream, cols: list[str], kind: str, unit: str, repair: set[str]) -> None:
    """Largest 0.5 s block median of |w| below 10 rad/s, else suggest deg/s (see the package doc)."""
    v = s.df[cols].to_numpy(dtype=np.float64)
    t = s.col("t_s")
    w = np.linalg.norm(v[1:], axis=1)
    if kind == "increments":
        w = w / np.diff(t)
    n = w.size
    blk = max(3, int(round(GYRO_BLOCK_S / s.nominal_dt)))
    nb = n // blk
    meds = list(np.median(w[:nb * blk].reshape(nb, blk), axis=1)) if nb else []
    if n - nb * blk >= max(3, blk // 2) or not meds:
        meds.append(float(np.median(w[nb * blk:])))
    meds = np.asarray(meds)
    thr = GYRO_SUSTAINED_MAX_RADPS
    over = np.flatnonzero(meds > thr)
    if not over.size:
        return
    j = int(over[0])
    seg = w[j * blk:(j + 1) * blk]
    i = j * blk + int(np.argmax(seg > thr)) + 1
    peak = float(meds.max())
    decl = UNITS["gyro"][unit]
    is_rad = decl == 1.0
    deg_fits = is_rad and peak * DEG <= thr
    if deg_fits and "gyro_deg" in repair:
        s.df[cols] = v * DEG
        s.repair(f"gyro_deg: {', '.join(cols)} converted from degrees to radians (x pi/180): the "
                 f"angular rate stayed above {thr:g} rad/s (block median up to {peak:.3g} rad/s)")
        return
    how = "|dtheta|/dt" if kind == "increments" else "|w|"
    found = (f"angular rate norm ({how}) stays above {thr:g} rad/s for more than half of "
             f"{GYRO_BLOCK_S:g} s (block median up to {_num(peak)} rad/s), "
             f"expected sustained rates below {thr:g} rad/s ({thr / DEG:.0f} deg/s; aerobatic rolls "
             "reach ~7 rad/s = 400 deg/s)")
    if deg_fits:
        hint = "the gyro looks like it is in deg/s (pass units={'gyro': 'deg/s'} or repair={'gyro_deg'})"
    else:
        hint = ("implausible for rad/s and deg/s alike; check the gyro columns, units and kind "
                "(or pass check_units=False for a legitimately faster vehicle)")
    axis = cols[int(np.argmax(np.abs(v[i])))]
    raise s.error(axis, i, f"{found}: {hint}")


def _fix_mask(s: _Stream) -> np.ndarray:
    """Rows usable for position heuristics: finite lat/lon/alt and (if present) fix_type > 0."""
    ok = np.isfinite(s.col("lat_rad")) & np.isfinite(s.col("lon_rad")) & np.isfinite(s.col("alt_m"))
    if "fix_type" in s.df:
        ok &= s.col("fix_type") > 0
    return ok


def _baselines(t: np.ndarray, span_s: float, nominal_dt: float) -> tuple[np.ndarray, np.ndarray]:
    m = max(1, int(math.ceil(span_s / nominal_dt - 1e-9)))
    i0 = np.arange(0, t.size - m, m)
    return i0, i0 + m


def _check_latlon(s: _Stream, unit: str, repair: set[str]) -> None:
    lat, lon = s.col("lat_rad"), s.col("lon_rad")
    ok = np.isfinite(lat) & np.isfinite(lon)
    tol = 1e-9
    bad_lat = ok & (np.abs(lat) > math.pi / 2 + tol)
    bad_lon = ok & ((lon < -math.pi - tol) | (lon > 2 * math.pi + tol))
    if bad_lat.any() or bad_lon.any():
        k = int(np.flatnonzero(bad_lat | bad_lon)[0])
        c = "lat_rad" if bad_lat[k] else "lon_rad"
        x = lat[k] if c == "lat_rad" else lon[k]
        rng = "+-pi/2 (+-1.5708)" if c == "lat_rad" else "-pi..2 pi (-3.1416..6.2832)"
        deg_ok = (UNITS["latlon"][unit] == 1.0 and np.all(np.abs(lat[ok]) <= 90.0)
                  and np.all((lon[ok] >= -180.0) & (lon[ok] <= 360.0)))
        if deg_ok and "latlon_deg" in repair:
            s.df["lat_rad"], s.df["lon_rad"] = lat * DEG, lon * DEG
            s.repair(f"latlon_deg: lat_rad, lon_rad converted from degrees to radians (x pi/180): "
                     f"{c[:3]} {x:g} at {s.where(k)} is outside {rng} rad")
            return
        what = "latitude" if c == "lat_rad" else "longitude"
        hint = ("lat/lon look like degrees (pass units={'latlon': 'deg'} or repair={'latlon_deg'})"
                if deg_ok else "out of range in degrees too; check the column")
        raise s.error(c, k, f"{what} {x:g} rad is outside {rng}, expected radians: {hint}")
    # near the equator / prime meridian: degrees read as radians make the track 57x too fast
    use = _fix_mask(s)
    t = s.col("t_s")[use]
    if t.size < 4:
        return
    la, lo_, h = lat[use], lon[use], np.clip(s.col("alt_m")[use], -1e4, 1e5)
    i0, i1 = _baselines(t, 1.0, s.nominal_dt)
    if i0.size < 3:
        return
    spd = _ground_speed(la, lo_, h, t, i0, i1)
    med = float(np.median(spd))
    if med <= GROUND_SPEED_MAX_MPS:
        return
    rows = np.flatnonzero(use)
    k = int(rows[i0[int(np.argmax(spd > GROUND_SPEED_MAX_MPS))]])
    deg_ok = UNITS["latlon"][unit] == 1.0 and med * DEG <= GROUND_SPEED_MAX_MPS
    if deg_ok and "latlon_deg" in repair:
        s.df["lat_rad"], s.df["lon_rad"] = lat * DEG, lon * DEG
        s.repair(f"latlon_deg: lat_rad, lon_rad converted from degrees to radians (x pi/180): the "
                 f"positions implied a median ground speed of {med:.4g} m/s")
        return
    hint = ("lat/lon look like degrees (pass units={'latlon': 'deg'} or repair={'latlon_deg'})"
            if deg_ok else "check the lat/lon columns and their unit")
    raise s.error(["lat_rad", "lon_rad"], k, f"positions imply a median ground speed of {med:.4g} m/s "
                  f"between fixes ~1 s apart, expected below {GROUND_SPEED_MAX_MPS:g} m/s: {hint}")


def _ground_speed(lat, lon, h, t, i0, i1) -> np.ndarray:
    rn, re = earth.radii(0.5 * (lat[i0] + lat[i1]))
    dn = (lat[i1] - lat[i0]) * (rn + 0.5 * (h[i0] + h[i1]))
    dlon = np.angle(np.exp(1j * (lon[i1] - lon[i0])))
    de = dlon * (re + 0.5 * (h[i0] + h[i1])) * np.cos(0.5 * (lat[i0] + lat[i1]))
    return np.hypot(dn, de) / (t[i1] - t[i0])


def _window_mean(x: np.ndarray, i0: np.ndarray, i1: np.ndarray) -> np.ndarray:
    """Mean of x over rows i0..i1 inclusive (x may be (n,) or (n, k))."""
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    cnt = (i1 - i0 + 1).reshape((-1,) + (1,) * (x.ndim - 1))
    return (c[i1 + 1] - c[i0]) / cnt


def _robust_ratio(r: np.ndarray) -> tuple[float, float]:
    med = float(np.median(r))
    se = 1.4826 * float(np.median(np.abs(r - med))) / math.sqrt(r.size)
    return med, se


def _check_velocity(s: _Stream, vel_unit: str, latlon_unit: str, repair: set[str]) -> None:
    """Positions' ground speed vs |(vn, ve)| (see the package doc)."""
    use = _fix_mask(s) & np.isfinite(s.col("vn_mps")) & np.isfinite(s.col("ve_mps"))
    t = s.col("t_s")[use]
    if t.size < 2 * _MIN_BASELINES:
        return
    lat, lon = s.col("lat_rad")[use], s.col("lon_rad")[use]
    h = np.clip(s.col("alt_m")[use], -1e4, 1e5)
    vh = np.column_stack([s.col("vn_mps")[use], s.col("ve_mps")[use]])
    i0, i1 = _baselines(t, 1.0, s.nominal_dt)
    sv = np.linalg.norm(_window_mean(vh, i0, i1), axis=1)
    sel = sv > _VEL_MIN_MPS
    if sel.sum() < _MIN_BASELINES:
        return
    sp = _ground_speed(lat, lon, h, t, i0, i1)[sel]
    r_i = sp / sv[sel]
    r, se = _robust_ratio(r_i)
    lo, hi = _VEL_RATIO_BAND
    if lo <= r <= hi or abs(r - 1.0) <= 5.0 * se:
        return
    rows = np.flatnonzero(use)[i0[sel]]
    off = np.flatnonzero((r_i < lo) | (r_i > hi))
    k = int(rows[off[0]]) if off.size else int(rows[0])
    decl = UNITS["vel"][vel_unit]
    cands = []
    for u, f in UNITS["vel"].items():
        if f != decl:
            cands.append((f / decl, f"the velocity looks like it is in {u} (pass units={{'vel': '{u}'}})"))
    if UNITS["latlon"][latlon_unit] == 1.0:
        cands.append((1.0 / DEG, "lat/lon look like degrees (pass units={'latlon': 'deg'} or "
                                  "repair={'latlon_deg'})"))
    else:
        cands.append((DEG, "lat/lon look like radians, not degrees (drop units['latlon'])"))
    best = min(cands, key=lambda c: abs(math.log(r / c[0])))
    fits = abs(math.log(r / best[0])) < math.log(1.1)
    if fits and best[0] == 1.0 / DEG and "latlon_deg" in repair:
        s.df["lat_rad"], s.df["lon_rad"] = s.col("lat_rad") * DEG, s.col("lon_rad") * DEG
        s.repair(f"latlon_deg: lat_rad, lon_rad converted from degrees to radians (x pi/180): the "
                 f"lat/lon track was {r:.1f} x faster than vn/ve")
        return
    hint = (best[1] if fits else
            "check the units of vn/ve and lat/lon, and that vn/ve are the Earth-relative NED velocity")
    raise s.error(["vn_mps", "ve_mps"], k,
                  f"ground speed from vn/ve (median {np.median(sv[sel]):.4g} m/s) disagrees with the "
                  f"lat/lon track ({np.median(sp):.4g} m/s): track/velocity ratio {r:.3f}, expected "
                  f"~1 ({lo:g}..{hi:g}): {hint}")


def _check_vertical(s: _Stream, alt_unit: str) -> None:
    """Height rate vs -vd: feet or an up-positive vd (see the package doc)."""
    use = _fix_mask(s) & np.isfinite(s.col("vd_mps"))
    t = s.col("t_s")[use]
    if t.size < 2 * _MIN_BASELINES:
        return
    h, vd = s.col("alt_m")[use], s.col("vd_mps")[use]
    i0, i1 = _baselines(t, 5.0, s.nominal_dt)
    vbar = _window_mean(vd, i0, i1)
    sel = np.abs(vbar) > _VD_MIN_MPS
    if sel.sum() < _MIN_BASELINES:
        return
    hdot = (h[i1] - h[i0]) / (t[i1] - t[i0])
    r_i = hdot[sel] / -vbar[sel]
    r, se = _robust_ratio(r_i)
    if abs(r - 1.0) <= 5.0 * se:
        return
    k = int(np.flatnonzero(use)[i0[sel]][0])
    found = (f"height rate from alt_m is {r:.3f} x the climb rate -vd (median over {int(sel.sum())} "
             "baselines of ~5 s), expected ~1")
    if UNITS["alt"][alt_unit] == 1.0 and r > 0 and abs(math.log(r / (1.0 / FT_M))) < math.log(1.2):
        raise s.error("alt_m", k, f"{found}: heights look like they are in feet "
                      "(pass units={'alt': 'ft'})")
    if abs(r + 1.0) < 0.3:
        raise s.error("vd_mps", k, f"{found}: vd looks positive up (a climb rate); NED vd is positive "
                      "down (map the negated column, columns={'vd_mps': '-<column>'})")


def _check_attitude(s: _Stream, unit: str) -> None:
    """Euler ranges, unit quaternions and their agreement (truth)."""
    have_rpy = all(c in s.df for c in RPY_COLS)
    have_q = all(c in s.df for c in QUAT_COLS)
    if have_rpy:
        r, p, y = (s.col(c) for c in RPY_COLS)
        tol = 1e-6
        bad = {"roll_rad": np.abs(r) > math.pi + tol, "pitch_rad": np.abs(p) > math.pi / 2 + tol,
               "yaw_rad": (y < -math.pi - tol) | (y > 2 * math.pi + tol)}
        hits = [(int(np.flatnonzero(b)[0]), c) for c, b in bad.items() if b.any()]
        if hits:
            k, c = min(hits)
            deg_ok = (UNITS["angles"][unit] == 1.0 and np.all(np.abs(r) <= 180) and np.all(np.abs(p) <= 90)
                      and np.all((y >= -180) & (y <= 360)))
            rng = {"roll_rad": "+-pi", "pitch_rad": "+-pi/2", "yaw_rad": "-pi..2 pi"}[c]
            hint = ("the Euler angles look like degrees (pass units={'angles': 'deg'})" if deg_ok
                    else "out of range in degrees too (unwrapped angles? wrap them to +-pi)")
            if deg_ok and c == "yaw_rad":
                hint += " (or, if yaw is unwrapped radians, wrap it to (-pi, pi])"
            raise s.error(c, k, f"{c[:-4]} {s.col(c)[k]:g} rad is outside {rng}, expected Euler 3-2-1 "
                          f"in radians: {hint}")
    if have_q:
        q = s.df[QUAT_COLS].to_numpy(dtype=np.float64)
        nerr = np.abs(np.linalg.norm(q, axis=1) - 1.0)
        bad = np.flatnonzero(nerr > _QUAT_NORM_TOL)
        if bad.size:
            k = int(bad[0])
            raise s.error(QUAT_COLS, k, f"quaternion norm {np.linalg.norm(q[k]):.6f}, expected a unit "
                          f"quaternion (| |q| - 1 | <= {_QUAT_NORM_TOL:g})")
    if have_rpy and have_q:
        q = s.df[QUAT_COLS].to_numpy(dtype=np.float64)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        qe = quat_from_euler(*(s.col(c) for c in RPY_COLS))
        ang = 2.0 * np.arccos(np.clip(np.abs(np.sum(q * qe, axis=1)), 0.0, 1.0))
        bad = np.flatnonzero(ang > _ATT_CONSISTENCY_RAD)
        if bad.size:
            k = int(bad[0])
            raise s.error(QUAT_COLS + RPY_COLS, k,
                          f"quaternion and Euler angles disagree by {ang[k]:.4g} rad, expected the same "
                          f"attitude within {_ATT_CONSISTENCY_RAD:g} rad (q_nb scalar first, Euler 3-2-1 "
                          "of C_nb; is the quaternion scalar-last, or the Euler order another?)")
