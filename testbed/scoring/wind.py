"""The wind estimate's score: ``score.json``'s ``"wind"`` (issue 13's claim: error RMS at most
1 m/s in steady flight).

A wind-estimating filter (the ``ekf``'s two wind states, :meth:`EkfPlatform.wind_record`)
records its horizontal wind N, E [m/s, the direction it blows toward] and their 1-sigma at
every tick.  Its error is taken against the truth's total wind (``wind_n_mps``,
``wind_e_mps``: mean, gusts and turbulence) averaged over a centred :data:`TRUTH_MEAN_S`
window: the turbulence a 2-state random walk neither can nor should follow is not counted,
the gusts and the mean are.  Steady flight is the truth labels :data:`STEADY_MODES`; the
estimate is *known* where both its sigmas are below :data:`KNOWN_SIGMA_MPS` (the threshold at
which the ``ekf`` starts fusing the airspeed, ``airspeed_wind_sigma_mps``): before the first
turn the wind along the track cannot be told from the heading and the airspeed's errors.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

#: truth labels of steady flight
STEADY_MODES = ("cruise", "climb", "descent")
#: the estimate counts as known below this 1-sigma per axis [m/s]
KNOWN_SIGMA_MPS = 2.0
#: the truth wind's averaging window [s], centred
TRUTH_MEAN_S = 10.0


def truth_mean_wind(truth: pd.DataFrame, window_s: float = TRUTH_MEAN_S) -> tuple[np.ndarray, np.ndarray]:
    """(t_s (n,), wind N, E (n, 2) [m/s]): the truth's total horizontal wind averaged over a
    centred window of ``window_s`` (shortened at the ends), by cumulative sums over the
    truth's rows."""
    t = truth["t_s"].to_numpy(float)
    w = truth[["wind_n_mps", "wind_e_mps"]].to_numpy(float)
    c = np.vstack([np.zeros((1, 2)), np.cumsum(w, axis=0)])
    lo = np.searchsorted(t, t - 0.5 * window_s, side="left")
    hi = np.searchsorted(t, t + 0.5 * window_s, side="right")
    return t, (c[hi] - c[lo]) / (hi - lo)[:, None]


def wind_scores(truth: pd.DataFrame, run) -> dict | None:
    """{platform: {"steady_s", "known_share", "rms_mps", "p95_mps", "max_mps",
    "inside_3sigma"}} of every wind-estimating platform of ``run`` (``run.winds``), None
    when there is none or the truth has no wind columns.  Over the ticks inside the truth's
    span whose truth label is steady: ``steady_s`` their time [s] (ticks x median tick
    interval), ``known_share`` the share of them with the estimate known, and over those the
    horizontal error's RMS, 95th percentile and maximum [m/s] and the share with both
    components inside 3 sigma (None where no tick is known)."""
    winds = getattr(run, "winds", None)
    if not winds or "wind_n_mps" not in truth.columns:
        return None
    tt, wm = truth_mean_wind(truth)
    labels = truth["mode"].astype(str).to_numpy()
    out = {}
    for p, rec in winds.items():
        t = np.asarray(rec["t_s"], float)
        inside = (t >= tt[0]) & (t <= tt[-1])
        t = t[inside]
        est = np.asarray(rec["wind_ne_mps"], float)[inside]
        sig = np.asarray(rec["sigma_ne_mps"], float)[inside]
        k = np.clip(np.searchsorted(tt, t), 0, len(tt) - 1)
        steady = np.isin(labels[k], STEADY_MODES)
        known = steady & (sig.max(axis=1) < KNOWN_SIGMA_MPS)
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        e = est - np.column_stack([np.interp(t, tt, wm[:, 0]), np.interp(t, tt, wm[:, 1])])
        err = np.hypot(e[:, 0], e[:, 1])[known]
        d = {"steady_s": float(steady.sum() * dt),
             "known_share": float(known.sum() / steady.sum()) if steady.any() else None}
        if err.size:
            d.update(rms_mps=math.sqrt(float(np.mean(err ** 2))),
                     p95_mps=float(np.percentile(err, 95)), max_mps=float(err.max()),
                     inside_3sigma=float(np.mean(np.all(np.abs(e[known]) <= 3 * sig[known], axis=1))))
        else:
            d.update(rms_mps=None, p95_mps=None, max_mps=None, inside_3sigma=None)
        out[p] = d
    return out
