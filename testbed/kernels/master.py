"""Numba kernels of the master filter: hysteresis of the mode decision, the drift detector's
capped CUSUM, rate-limited tracking of the blend target."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from testbed.kernels.strapdown import _radii, gravity_ned


@njit(cache=True)
def hysteresis(raw, t, enter_s, exit_s, start):
    """Debounced class per row.  raw: (n,) int8 raw class (0 smooth, 1 maneuver, 2 ground);
    a change to a *more* demanding class (maneuver) is accepted after it has held for
    enter_s [s], a return to a calmer one after exit_s [s].  Rows before ``start``: -1."""
    n = raw.shape[0]
    out = np.full(n, -1, np.int8)
    if start >= n:
        return out
    cur = raw[start]
    cand = cur
    t_cand = t[start]
    for k in range(start, n):
        r = raw[k]
        if r == cur:
            cand = cur
        else:
            if r != cand:
                cand = r
                t_cand = t[k]
            hold = enter_s if r == 1 else exit_s
            if t[k] - t_cand >= hold:
                cur = r
        out[k] = cur
    return out


@njit(cache=True)
def capped_cusum(inc, cap):
    """S_k = min(max(S_{k-1} + inc_k, 0), cap) from S = 0: the drift detector's evidence sum
    (testbed.nav.master._drift_exclusion).  inc (m,) finite; returns (m,)."""
    m = inc.shape[0]
    out = np.empty(m)
    S = 0.0
    for j in range(m):
        S = min(max(S + inc[j], 0.0), cap)
        out[j] = S
    return out


@njit(cache=True)
def rate_limited(target, limit, start):
    """x[k] = x[k-1] + clip(target[k] - x[k-1], -limit, +limit), per column, from row start
    (x[start] = target[start]); NaN targets hold the last value.  target (n, m), limit (m,)."""
    n, m = target.shape
    x = np.full((n, m), np.nan)
    if start >= n:
        return x
    for j in range(m):
        x[start, j] = target[start, j]
    for k in range(start + 1, n):
        for j in range(m):
            p = x[k - 1, j]
            tg = target[k, j]
            if tg != tg:
                x[k, j] = p
                continue
            if p != p:
                x[k, j] = tg
                continue
            d = tg - p
            if d > limit[j]:
                d = limit[j]
            elif d < -limit[j]:
                d = -limit[j]
            x[k, j] = p + d
    return x


@njit(cache=True)
def rel_rotvec(q, q_ref):
    """Rotation vector (n, 3) [rad] of q q_ref^-1 per row (NaN where either is NaN)."""
    n = q.shape[0]
    out = np.full((n, 3), np.nan)
    for k in range(n):
        aw, ax, ay, az = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        bw, bx, by, bz = q_ref[k, 0], -q_ref[k, 1], -q_ref[k, 2], -q_ref[k, 3]
        if aw != aw or bw != bw:
            continue
        w = aw * bw - ax * bx - ay * by - az * bz
        x = aw * bx + ax * bw + ay * bz - az * by
        y = aw * by - ax * bz + ay * bw + az * bx
        z = aw * bz + ax * by - ay * bx + az * bw
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        s = math.sqrt(x * x + y * y + z * z)
        f = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
        out[k, 0] = f * x
        out[k, 1] = f * y
        out[k, 2] = f * z
    return out


@njit(cache=True)
def track_attitude(q_tgt, dth, start, limit_rad):
    """The master's own attitude: propagated with the body increments and pulled toward
    the blend target by at most ``limit_rad`` per sample.

    q[k] = exp(c_k) q[k-1] exp(dth[k]),  c_k = e_k * min(1, limit / |e_k|),
    e_k = rotvec(q_tgt[k] (q[k-1] exp(dth[k]))^-1) (n-frame); q[start] = q_tgt[start].
    The n-frame's own rotation (Earth and transport rate, ~1e-4 rad/s) is left to the pull,
    which absorbs it within the limit.  NaN target rows: pure propagation."""
    n = q_tgt.shape[0]
    out = np.full((n, 4), np.nan)
    if start >= n:
        return out
    qw, qx, qy, qz = q_tgt[start, 0], q_tgt[start, 1], q_tgt[start, 2], q_tgt[start, 3]
    out[start, 0] = qw
    out[start, 1] = qx
    out[start, 2] = qy
    out[start, 3] = qz
    for k in range(start + 1, n):
        # q <- q exp(dth)
        x, y, z = dth[k, 0], dth[k, 1], dth[k, 2]
        th = math.sqrt(x * x + y * y + z * z)
        c = math.cos(0.5 * th)
        s = 0.5 if th < 1e-12 else math.sin(0.5 * th) / th
        bw, bx, by, bz = c, s * x, s * y, s * z
        pw = qw * bw - qx * bx - qy * by - qz * bz
        px = qw * bx + qx * bw + qy * bz - qz * by
        py = qw * by - qx * bz + qy * bw + qz * bx
        pz = qw * bz + qx * by - qy * bx + qz * bw
        tw = q_tgt[k, 0]
        if tw == tw:
            # e = rotvec(q_tgt conj(p))
            tx, ty, tz = q_tgt[k, 1], q_tgt[k, 2], q_tgt[k, 3]
            ew = tw * pw + tx * px + ty * py + tz * pz
            ex = -tw * px + tx * pw - ty * pz + tz * py
            ey = -tw * py + tx * pz + ty * pw - tz * px
            ez = -tw * pz - tx * py + ty * px + tz * pw
            if ew < 0.0:
                ew, ex, ey, ez = -ew, -ex, -ey, -ez
            sn = math.sqrt(ex * ex + ey * ey + ez * ez)
            ang = 2.0 * math.atan2(sn, ew)
            if sn > 1e-15:
                a = min(ang, limit_rad)
                h = 0.5 * a
                cw = math.cos(h)
                cs = math.sin(h) / sn
                cx, cy, cz = cs * ex, cs * ey, cs * ez
                nw = cw * pw - cx * px - cy * py - cz * pz
                nx = cw * px + cx * pw + cy * pz - cz * py
                ny = cw * py - cx * pz + cy * pw + cz * px
                nz = cw * pz + cx * py - cy * px + cz * pw
                pw, px, py, pz = nw, nx, ny, nz
        nn = 1.0 / math.sqrt(pw * pw + px * px + py * py + pz * pz)
        qw, qx, qy, qz = pw * nn, px * nn, py * nn, pz * nn
        out[k, 0] = qw
        out[k, 1] = qx
        out[k, 2] = qy
        out[k, 3] = qz
    return out


@njit(cache=True)
def rotate(q, v):
    """C_nb v per row: (n, 4) scalar-first q_nb, (n, 3) body vectors -> (n, 3) n-frame."""
    n = q.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        a, b, c = v[k, 0], v[k, 1], v[k, 2]
        tx = 2.0 * (y * c - z * b)
        ty = 2.0 * (z * a - x * c)
        tz = 2.0 * (x * b - y * a)
        out[k, 0] = a + w * tx + (y * tz - z * ty)
        out[k, 1] = b + w * ty + (z * tx - x * tz)
        out[k, 2] = c + w * tz + (x * ty - y * tx)
    return out


@njit(cache=True)
def interp_rows(n, xp, fp):
    """(n, c): every column of fp (m, c), given at the rows xp (m,) (increasing), linearly
    interpolated to the rows 0..n-1: ``np.interp(np.arange(n), xp, fp[:, j])`` for each j,
    bit for bit (numpy's slope (dy / dx), its order of operations and its NaN fall-backs),
    in one pass instead of c numpy calls and a stack."""
    m, c = fp.shape
    out = np.empty((n, c))
    if m == 0:
        out[:] = np.nan
        return out
    slopes = np.empty((max(m - 1, 0), c))
    for i in range(m - 1):
        for q in range(c):
            slopes[i, q] = (fp[i + 1, q] - fp[i, q]) / (xp[i + 1] - xp[i])
    j = 0
    for i in range(n):
        xv = float(i)
        if xv >= xp[m - 1]:
            j = m - 1
        elif xv < xp[0]:
            j = -1
        else:
            while j + 1 < m and xp[j + 1] <= xv:
                j += 1
            while j > 0 and xp[j] > xv:
                j -= 1
        for q in range(c):
            if j == -1:
                out[i, q] = fp[0, q]
            elif j == m - 1 or xp[j] == xv:
                out[i, q] = fp[j, q]
            else:
                s = slopes[j, q]
                r = s * (xv - xp[j]) + fp[j, q]
                if math.isnan(r):
                    r = s * (xv - xp[j + 1]) + fp[j + 1, q]
                    if math.isnan(r) and fp[j, q] == fp[j + 1, q]:
                        r = fp[j, q]
                out[i, q] = r
    return out


@njit(cache=True)
def nan_to_num_flat(x):
    """``np.nan_to_num`` of a 1-d float array (NaN -> 0, +-inf -> +-max float) in one pass
    (numpy's makes a copy and three masked passes; the master calls it ~100 times a run)."""
    big = np.finfo(np.float64).max
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        v = x[i]
        if v != v:
            v = 0.0
        elif v == np.inf:
            v = big
        elif v == -np.inf:
            v = -big
        out[i] = v
    return out


@njit(cache=True)
def track_nav(q, dv, t, lat_t, lon_t, alt_t, v_t, gravity_model, lim_v, lim_p, start,
              lat, lon, alt, v):
    """The master's own velocity and position: integrated from the compensated
    accelerometer increments turned by its own attitude, pulled toward the blend.

    v[k] = v[k-1] + C_nb[k] dv[k] + g_n dt + clip(v_t[k] - (that), +-lim_v) per axis;
    position by the trapezoid of v in geodetic coordinates, then pulled toward
    (lat_t, lon_t, alt_t)[k] by at most lim_p [m] per axis (NED).  No platform's motion
    carries it, so a platform that jumps (a reset, a fault) or a change of the platforms
    trusted moves where the output is pulled, never where it is.  The n-frame's rotation
    (Coriolis, transport rate: ~1e-2 m/s^2) is left to the pull.  q (n, 4), dv (n, 3),
    t (n,); targets (n,) and (n, 3), NaN rows hold the integration alone; outputs lat, lon,
    alt (n,), v (n, 3) written from ``start`` (the targets there)."""
    n = t.shape[0]
    if start >= n:
        return
    lat[start] = lat_t[start]
    lon[start] = lon_t[start]
    alt[start] = alt_t[start]
    for j in range(3):
        v[start, j] = v_t[start, j]
    for k in range(start + 1, n):
        dt = t[k] - t[k - 1]
        qw, qx, qy, qz = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        a, b, c = dv[k, 0], dv[k, 1], dv[k, 2]
        tx = 2.0 * (qy * c - qz * b)
        ty = 2.0 * (qz * a - qx * c)
        tz = 2.0 * (qx * b - qy * a)
        fn0 = a + qw * tx + (qy * tz - qz * ty)
        fn1 = b + qw * ty + (qz * tx - qx * tz)
        fn2 = c + qw * tz + (qx * ty - qy * tx)
        if fn0 != fn0:
            fn0 = fn1 = fn2 = 0.0
        gn, gd = gravity_ned(lat[k - 1], alt[k - 1], gravity_model)
        p0 = v[k - 1, 0] + fn0 + gn * dt
        p1 = v[k - 1, 1] + fn1
        p2 = v[k - 1, 2] + fn2 + gd * dt
        for j, pj in ((0, p0), (1, p1), (2, p2)):
            tg = v_t[k, j]
            d = 0.0
            if tg == tg:
                d = tg - pj
                if d > lim_v:
                    d = lim_v
                elif d < -lim_v:
                    d = -lim_v
            v[k, j] = pj + d
        rn, re = _radii(lat[k - 1])
        h = alt[k - 1]
        vn = 0.5 * (v[k - 1, 0] + v[k, 0])
        ve = 0.5 * (v[k - 1, 1] + v[k, 1])
        vd = 0.5 * (v[k - 1, 2] + v[k, 2])
        la = lat[k - 1] + vn * dt / (rn + h)
        lo = lon[k - 1] + ve * dt / ((re + h) * math.cos(lat[k - 1]))
        al = h - vd * dt
        if lat_t[k] == lat_t[k]:
            dn = (lat_t[k] - la) * (rn + al)
            de = (lon_t[k] - lo) * (re + al) * math.cos(la)
            dd = -(alt_t[k] - al)
            dn = min(max(dn, -lim_p), lim_p)
            de = min(max(de, -lim_p), lim_p)
            dd = min(max(dd, -lim_p), lim_p)
            la += dn / (rn + al)
            lo += de / ((re + al) * math.cos(la))
            al -= dd
        lat[k] = la
        lon[k] = lo
        alt[k] = al
