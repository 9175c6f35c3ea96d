"""Numba kernel: a platform's INS-minus-GNSS error at the antenna, at a fix's valid time
(the per-fix arithmetic of :meth:`testbed.nav.platforms.base.Platform.antenna_at`,
compiled because every aided platform calls it at every fix)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from testbed.earth import A_M, E2
from testbed.kernels.ekf import dcm_into


@njit(cache=True)
def antenna_error(t, lat, lon, alt, v, q, k, t_fix, lever, w_b, f_lat, f_lon, f_alt, f_v):
    """(dr NED [m], dv NED [m/s], C_nb) = INS (+ lever arm) - GNSS at t_fix in (t[k-1], t[k]].

    Position and velocity are linear between rows k-1 and k, the attitude is the nearer
    row's; dr in the local NED frame through the meridian and normal radii."""
    t0 = t[k - 1]
    t1 = t[k]
    w = (t_fix - t0) / (t1 - t0)
    w = min(max(w, 0.0), 1.0)
    la = (1.0 - w) * lat[k - 1] + w * lat[k]
    lo = (1.0 - w) * lon[k - 1] + w * lon[k]
    h = (1.0 - w) * alt[k - 1] + w * alt[k]
    kq = k if w >= 0.5 else k - 1
    C = np.empty((3, 3))
    dcm_into(q[kq, 0], q[kq, 1], q[kq, 2], q[kq, 3], C)
    wl = np.empty(3)
    wl[0] = w_b[1] * lever[2] - w_b[2] * lever[1]
    wl[1] = w_b[2] * lever[0] - w_b[0] * lever[2]
    wl[2] = w_b[0] * lever[1] - w_b[1] * lever[0]
    s = math.sin(la)
    d = 1.0 - E2 * s * s
    re = A_M / math.sqrt(d)
    rn = re * (1.0 - E2) / d
    dr = np.empty(3)
    dv = np.empty(3)
    dr[0] = (la - f_lat) * (rn + h)
    dr[1] = (lo - f_lon) * (re + h) * math.cos(la)
    dr[2] = -(h - f_alt)
    for i in range(3):
        dr[i] += C[i, 0] * lever[0] + C[i, 1] * lever[1] + C[i, 2] * lever[2]
        vi = (1.0 - w) * v[k - 1, i] + w * v[k, i]
        dv[i] = vi + C[i, 0] * wl[0] + C[i, 1] * wl[1] + C[i, 2] * wl[2] - f_v[i]
    return dr, dv, C


@njit(cache=True, inline="always")
def _search_left(t, lo, hi, x):
    """numpy.searchsorted(t[lo:hi], x) + lo (side "left": the first row with t >= x)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if t[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def antenna_error_at(t, a, b, lat, lon, alt, v, q, t_fix, lever, dtheta, f_lat, f_lon, f_alt, f_v):
    """:func:`antenna_error` at the fix's row within the block's rows a..b, with the body rate
    of the run's row covering t_fix (compensated increments ``dtheta`` over its interval).

    One compiled call per platform and fix instead of two numpy searches, two clips and the
    kernel (the per-fix Python was ~40 us of each aided platform's tick)."""
    m = b + 1 - a
    k = _search_left(t, a, b + 1, t_fix) - a
    k = min(max(k, 1), m - 1) + a
    n = t.shape[0]
    kr = min(max(_search_left(t, 0, n, t_fix), 1), n - 1)
    w_b = np.empty(3)
    dt = t[kr] - t[kr - 1]
    for i in range(3):
        w_b[i] = dtheta[kr, i] / dt
    return antenna_error(t, lat, lon, alt, v, q, k, t_fix, lever, w_b, f_lat, f_lon, f_alt, f_v)
