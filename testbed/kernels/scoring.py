"""Numba kernels of the scoring (:mod:`testbed.scoring`): every platform of every run is
compared with truth at every IMU row, so the per-row error arithmetic is compiled, and so
are the per-mode order statistics and the 3-sigma counts of :func:`testbed.scoring.score_run`.

The kernels repeat numpy's arithmetic operation for operation (no fast-math: no fused or
reordered floating-point operations), so their figures are the numpy formulation's to the
bit: ``(a + pi) % (2 pi) - pi`` for a wrap (Python's and numpy's float remainder), ``x *
(180 / pi)`` for np.degrees, libm ``hypot`` for np.hypot, ``sqrt((x*x + y*y) + z*z)`` for
the norm of a 3-vector.  Sums over many rows (the RMS, a mode's duration) stay numpy's own
(pairwise summation), taken over the same arrays in the same order.  The one exception is
libm's ``atan2`` and ``hypot`` in the Euler angles: numpy's own loops for them are SIMD
(AVX-512 here) and differ from libm by up to 1 ulp (tests/test_kernels.py), so the angles
are :func:`testbed.rotations.euler_from_quat`'s within 1 ulp; the score's reference
(:func:`testbed.scoring.nav_errors`) takes them from this kernel too."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from testbed.earth import A_M, E2
from testbed.kernels.master import rel_rotvec

PI = math.pi
TWO_PI = 2.0 * math.pi
RAD2DEG = 180.0 / math.pi


@njit(cache=True, inline="always")
def _ecef(lat, lon, h):
    s = math.sin(lat)
    c = math.cos(lat)
    re = A_M / math.sqrt(1.0 - E2 * s * s)
    return ((re + h) * c * math.cos(lon), (re + h) * c * math.sin(lon), (re * (1.0 - E2) + h) * s)


@njit(cache=True, inline="always")
def _pos_err(lat, lon, alt, lat_t, lon_t, alt_t):
    """NED position error [m] of one row in the true local frame (through ECEF)."""
    x, y, z = _ecef(lat, lon, alt)
    xt, yt, zt = _ecef(lat_t, lon_t, alt_t)
    dx, dy, dz = x - xt, y - yt, z - zt
    sl, cl = math.sin(lat_t), math.cos(lat_t)
    so, co = math.sin(lon_t), math.cos(lon_t)
    return (-sl * co * dx - sl * so * dy + cl * dz,
            -so * dx + co * dy,
            -cl * co * dx - cl * so * dy - sl * dz)


@njit(cache=True)
def position_error_ned(lat, lon, alt, lat_t, lon_t, alt_t):
    """(n, 3) position error [m] in the true local NED frame, exact through ECEF."""
    n = lat.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        out[k, 0], out[k, 1], out[k, 2] = _pos_err(lat[k], lon[k], alt[k], lat_t[k], lon_t[k], alt_t[k])
    return out


@njit(cache=True, inline="always")
def _euler(aw, ax, ay, az):
    """Euler 3-2-1 (roll, pitch, yaw) [rad] of a finite quaternion, as
    testbed.rotations.euler_from_dcm (atan2 pitch, gimbal lock, (-pi, pi] folding)."""
    c20 = 2.0 * (ax * az - aw * ay)
    c21 = 2.0 * (ay * az + aw * ax)
    c22 = 1.0 - 2.0 * (ax * ax + ay * ay)
    c10 = 2.0 * (ax * ay + aw * az)
    c00 = 1.0 - 2.0 * (ay * ay + az * az)
    c01 = 2.0 * (ax * ay - aw * az)
    c11 = 1.0 - 2.0 * (ax * ax + az * az)
    cp = math.hypot(c21, c22)
    p = math.atan2(-c20, cp)
    if cp < 1e-12:
        r, yw = 0.0, math.atan2(-c01, c11)
    else:
        r, yw = math.atan2(c21, c22), math.atan2(c10, c00)
    return (r + 2.0 * math.pi if r <= -math.pi else r, p,
            yw + 2.0 * math.pi if yw <= -math.pi else yw)


@njit(cache=True, inline="always")
def _finite4(q, k):
    return (math.isfinite(q[k, 0]) and math.isfinite(q[k, 1]) and math.isfinite(q[k, 2])
            and math.isfinite(q[k, 3]))


@njit(cache=True)
def attitude_errors(q, q_t):
    """(rotation vector of q q_t^-1 (n, 3) [rad], Euler roll, pitch, yaw of q (n, 3) [rad]);
    NaN rows where q is not finite."""
    n = q.shape[0]
    att = rel_rotvec(q, q_t)
    rpy = np.full((n, 3), np.nan)
    for k in range(n):
        if _finite4(q, k):
            rpy[k, 0], rpy[k, 1], rpy[k, 2] = _euler(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
    return att, rpy


@njit(cache=True, inline="always")
def _wrap(a):
    """testbed.rotations.wrap_pi of one value: (a + pi) % (2 pi) - pi, the float remainder
    of Python and numpy.  The remainder of a value already in [0, 2 pi) is that value (fmod
    is exact; a zero of either sign gives -pi after the subtraction), so only the others
    pay for fmod (a fifth of the fused kernel's time otherwise)."""
    b = a + PI
    if not (0.0 <= b < TWO_PI):
        b = b % TWO_PI
    return b - PI


@njit(cache=True)
def score_series(lat, lon, alt, lat_t, lon_t, alt_t, v, vn_t, ve_t, vd_t, q, roll_t, pitch_t,
                 yaw_t, sigma, codes, n_codes):
    """One platform's rows against truth, fused: what :func:`testbed.scoring.nav_errors`,
    :func:`~testbed.scoring.error_series` and :func:`~testbed.scoring.sigma_consistency`
    compute, without the attitude rotation vector (the score does not use it).

    Returns (series (6, n): roll, pitch, heading [deg], |velocity error| [m/s], horizontal
    and |down| position error [m] (the score's metrics, error_series's values); pos (3, n)
    NED position error [m]; n_ok, n_in (n_codes, 9) per mode code and component (order of
    the sigma columns) the number of rows with a finite, positive sigma and a finite error,
    and of those with |error| <= 3 sigma).  ``sigma`` (n, 9), or (0, 9) for none."""
    n = lat.shape[0]
    series = np.empty((6, n))
    pos = np.empty((3, n))
    n_ok = np.zeros((n_codes, 9), np.int64)
    n_in = np.zeros((n_codes, 9), np.int64)
    have_sigma = sigma.shape[0] == n
    e = np.empty(9)
    acc_ok = np.zeros(9, np.int64)      # counts of the current run of one mode code
    acc_in = np.zeros(9, np.int64)
    cur = codes[0] if n else 0
    for k in range(n):
        pn, pe, pd = _pos_err(lat[k], lon[k], alt[k], lat_t[k], lon_t[k], alt_t[k])
        dvn, dve, dvd = v[k, 0] - vn_t[k], v[k, 1] - ve_t[k], v[k, 2] - vd_t[k]
        if _finite4(q, k):
            r, p, y = _euler(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        else:
            r, p, y = np.nan, np.nan, np.nan
        # nav_errors wraps roll and heading differences, error_series/component_errors again
        r = _wrap(_wrap(r - roll_t[k]))
        p = p - pitch_t[k]
        y = _wrap(_wrap(y - yaw_t[k]))
        series[0, k] = r * RAD2DEG
        series[1, k] = p * RAD2DEG
        series[2, k] = y * RAD2DEG
        series[3, k] = math.sqrt(dvn * dvn + dve * dve + dvd * dvd)
        series[4, k] = math.hypot(pn, pe)
        series[5, k] = abs(pd)
        pos[0, k], pos[1, k], pos[2, k] = pn, pe, pd
        if have_sigma:
            c = codes[k]
            if c != cur:
                for i in range(9):
                    n_ok[cur, i] += acc_ok[i]
                    n_in[cur, i] += acc_in[i]
                    acc_ok[i] = 0
                    acc_in[i] = 0
                cur = c
            e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8] = r, p, y, dvn, dve, dvd, pn, pe, pd
            for i in range(9):
                # finite positive sigma, finite error (as isfinite(s) & isfinite(e) & (s > 0))
                s = sigma[k, i]
                ae = abs(e[i])
                ok = (s > 0.0) & (s < np.inf) & (ae < np.inf)
                acc_ok[i] += ok
                acc_in[i] += ok & (ae <= 3.0 * s)
    if have_sigma and n:
        for i in range(9):
            n_ok[cur, i] += acc_ok[i]
            n_in[cur, i] += acc_in[i]
    return series, pos, n_ok, n_in


@njit(cache=True)
def group_abs(x, rows, bounds):
    """|x| over the finite rows of each group, group g being rows ``rows[bounds[g]:bounds[g+1]]``:
    (count (G,), a (len(rows),) with group g's values in row order at ``bounds[g]:bounds[g] +
    count[g]``, sq: their squares a * a, as a**2)."""
    G = bounds.shape[0] - 1
    count = np.zeros(G, np.int64)
    a = np.empty(rows.shape[0])
    sq = np.empty(rows.shape[0])
    for g in range(G):
        b0 = bounds[g]
        m = b0
        for j in range(b0, bounds[g + 1]):
            v = x[rows[j]]
            if math.isfinite(v):
                v = abs(v)
                a[m] = v
                sq[m] = v * v
                m += 1
        count[g] = m - b0
    return count, a, sq
