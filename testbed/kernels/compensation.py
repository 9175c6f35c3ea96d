"""Numba kernel of the navigator's shared compensation (:class:`testbed.nav.navigator.Compensation`):
raw increments minus bias times interval, once per block (two numpy outers and subtractions
per block were ~10 us of every tick)."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def compensate(dt, dth_raw, dv_raw, b_g, b_a, out_dth, out_dv):
    """out_dth = dth_raw - dt b_g^T, out_dv = dv_raw - dt b_a^T (rows of one block; dt (m,)),
    element by element as numpy's ``raw - np.outer(dt, b)``."""
    for i in range(dt.shape[0]):
        d = dt[i]
        for j in range(3):
            out_dth[i, j] = dth_raw[i, j] - d * b_g[j]
            out_dv[i, j] = dv_raw[i, j] - d * b_a[j]
