"""Numba kernels of the master filter: hysteresis of the mode decision, rate-limited
tracking of the blend target."""

from __future__ import annotations

import numpy as np
from numba import njit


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
