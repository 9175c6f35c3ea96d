"""The statistics both the reference tables (:mod:`testbed.scoring.reference`) and the fast
score (:mod:`testbed.scoring.score`) take: RMS, p95 and max of |x| per mode group, the
position-error growth into GNSS outages, the shares inside 3 sigma from counts per mode."""

from __future__ import annotations

import math

import numpy as np

from testbed.scoring.contract import SIGMA_NAMES
from testbed.scoring.modes import _ModeGroups


#: numpy.percentile(a, 95)'s quantile (np.true_divide(95, 100)).
_P95 = 95 / 100


def _abs_stats(x, groups: _ModeGroups) -> list[tuple]:
    """(rms, p95, max, n) of |x| over the finite rows of each group (NaN where none), the
    figures of ``np.sqrt(np.mean(a**2)), np.percentile(a, 95), a.max(), a.size`` for
    ``a = np.abs(x[mask][np.isfinite(x[mask])])`` to the bit: the groups are gathered in
    :func:`testbed.kernels.scoring.group_abs`, the two order statistics np.percentile
    interpolates come from np.partition and are interpolated as numpy's "linear" method
    does, the mean of the squares is numpy's over the same array."""
    from testbed.kernels import scoring as KS
    count, a, sq = KS.group_abs(np.ascontiguousarray(x, dtype=float), groups.rows, groups.bounds)
    out = []
    for g, m in enumerate(count.tolist()):
        if not m:
            out.append((np.nan, np.nan, np.nan, 0))
            continue
        b0 = int(groups.bounds[g])
        ag = a[b0:b0 + m]
        # numpy's _quantile, "linear": virtual index (n - 1) q, previous index its floor (-1,
        # the last value, from n - 1 on), gamma = index - previous, lerp from the nearer side
        vi = (m - 1) * _P95
        if vi >= m - 1:
            top = lo = hi = float(ag.max())
            gamma = vi - (-1.0)
        else:
            k = math.floor(vi)
            part = np.partition(ag, k)
            rest = part[k + 1:]
            lo, hi, top = float(part[k]), float(rest.min()), float(rest.max())
            gamma = vi - k
        d = hi - lo
        p95 = hi - d * (1 - gamma) if gamma >= 0.5 else lo + d * gamma
        out.append((np.sqrt(np.mean(sq[b0:b0 + m])), p95, top, m))
    return out


OUTAGE_AFTER_S = (10.0, 30.0, 60.0, 120.0)


def _drift_rows(t, pos, outages, after_s, handovers_s=None) -> list[tuple]:
    """The rows of :func:`outage_drift` from the time axis ``t`` and the three NED position
    error columns ``pos`` (contiguous: np.interp then reads them in place).

    ``handovers_s``: times (s) at which the platform took another platform's state (the
    self-damped platform re-seeded from the EKF when aiding is lost, a few seconds into the
    outage).  For an outage with a hand-over inside it the drift is measured from the first
    sample after the hand-over (the state the platform coasts from), not from the start:
    otherwise the jump of the hand-over itself would read as drift."""
    def at(tq):
        if not (t.size and t[0] <= tq <= t[-1]):
            return np.full(3, np.nan)
        k = int(np.clip(np.searchsorted(t, tq), 1, max(t.size - 1, 1)))
        if not all(np.isfinite(c[k]) and np.isfinite(c[k - 1]) for c in pos):
            return np.full(3, np.nan)
        return np.array([np.interp(tq, t, c) for c in pos])

    rows = []
    for i, (start, dur) in enumerate(outages):
        p0 = at(start)
        inside = [h for h in (handovers_s or ()) if start <= h <= start + dur]
        if inside:
            k0 = int(np.searchsorted(t, inside[0], side="right"))
            p0 = (np.array([c[k0] for c in pos]) if k0 < t.size else np.full(3, np.nan))
        h0, v0 = float(np.hypot(p0[0], p0[1])), float(abs(p0[2]))
        for T in after_s:
            p = at(start + T) if T <= dur else np.full(3, np.nan)
            h, v = float(np.hypot(p[0], p[1])), float(abs(p[2]))
            d = p - p0
            rows.append((i, float(start), float(dur), float(T), h - h0, v - v0, h, v,
                         float(np.hypot(d[0], d[1])), float(abs(d[2]))))
    return rows


def _inside_shares(modes, index, n_ok, n_in) -> dict:
    """:func:`sigma_consistency`'s dict from the counts per mode code (rows ``index[mode]``
    of ``n_ok``, ``n_in`` (codes, 9); ``"all"``: their sums)."""
    out = {}
    for mode in modes:
        if mode == "all":
            a, b = n_ok.sum(axis=0), n_in.sum(axis=0)
        else:
            a, b = n_ok[index[mode]], n_in[index[mode]]
        d = {c: float(b[i] / a[i]) for i, c in enumerate(SIGMA_NAMES) if a[i] > 0}
        if d:
            out[mode] = d
    return out
