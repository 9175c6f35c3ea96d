"""Numba kernel of the scoring's per-row error arithmetic (:func:`testbed.scoring.nav_errors`):
every platform of every run is compared with truth at every IMU row, so it is compiled."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from testbed.earth import A_M, E2
from testbed.kernels.master import rel_rotvec


@njit(cache=True, inline="always")
def _ecef(lat, lon, h):
    s = math.sin(lat)
    c = math.cos(lat)
    re = A_M / math.sqrt(1.0 - E2 * s * s)
    return ((re + h) * c * math.cos(lon), (re + h) * c * math.sin(lon), (re * (1.0 - E2) + h) * s)


@njit(cache=True)
def position_error_ned(lat, lon, alt, lat_t, lon_t, alt_t):
    """(n, 3) position error [m] in the true local NED frame, exact through ECEF."""
    n = lat.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        x, y, z = _ecef(lat[k], lon[k], alt[k])
        xt, yt, zt = _ecef(lat_t[k], lon_t[k], alt_t[k])
        dx, dy, dz = x - xt, y - yt, z - zt
        sl, cl = math.sin(lat_t[k]), math.cos(lat_t[k])
        so, co = math.sin(lon_t[k]), math.cos(lon_t[k])
        out[k, 0] = -sl * co * dx - sl * so * dy + cl * dz
        out[k, 1] = -so * dx + co * dy
        out[k, 2] = -cl * co * dx - cl * so * dy - sl * dz
    return out


@njit(cache=True)
def attitude_errors(q, q_t):
    """(rotation vector of q q_t^-1 (n, 3) [rad], Euler roll, pitch, yaw of q (n, 3) [rad]);
    NaN rows where q is not finite."""
    n = q.shape[0]
    att = rel_rotvec(q, q_t)
    rpy = np.full((n, 3), np.nan)
    for k in range(n):
        aw, ax, ay, az = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        if not (math.isfinite(aw) and math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
            continue
        # Euler 3-2-1 of q, as testbed.rotations.euler_from_dcm (atan2 pitch, gimbal lock,
        # (-pi, pi] folding)
        c20 = 2.0 * (ax * az - aw * ay)
        c21 = 2.0 * (ay * az + aw * ax)
        c22 = 1.0 - 2.0 * (ax * ax + ay * ay)
        c10 = 2.0 * (ax * ay + aw * az)
        c00 = 1.0 - 2.0 * (ay * ay + az * az)
        c01 = 2.0 * (ax * ay - aw * az)
        c11 = 1.0 - 2.0 * (ax * ax + az * az)
        cp = math.hypot(c21, c22)
        rpy[k, 1] = math.atan2(-c20, cp)
        if cp < 1e-12:
            r, yw = 0.0, math.atan2(-c01, c11)
        else:
            r, yw = math.atan2(c21, c22), math.atan2(c10, c00)
        rpy[k, 0] = r + 2.0 * math.pi if r <= -math.pi else r
        rpy[k, 2] = yw + 2.0 * math.pi if yw <= -math.pi else yw
    return att, rpy
