"""The tabular reference of the score (DESIGN.md section 6): per-mode metrics, GNSS-outage
drift, mode-detection confusion and 3-sigma consistency as tables, from the error series of
:func:`run_errors`.  Slow and plain; :func:`testbed.scoring.score.score_run` computes the
same figures without the tables (tests/test_scoring_reference.py holds them equal to the bit).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from testbed.scoring.contract import score_platforms
from testbed.scoring.errors import (NavErrors, _scored_truth, _solution_rows, component_errors,
                                    error_series, nav_errors, scored_rows)
from testbed.scoring.modes import (DEFAULT_MODE_MAPPING, _mode_labels, _ModeGroups, _ordered_modes,
                                   sample_intervals)
from testbed.scoring.stats import OUTAGE_AFTER_S, _abs_stats, _drift_rows, _inside_shares


METRIC_COLS = ["platform", "mode", "metric", "rms", "p95", "max", "n_samples", "duration_s"]


def per_mode_metrics(errors: NavErrors, modes, platform: str, metrics=None) -> pd.DataFrame:
    """Long-format error statistics per motion mode, plus mode ``"all"``.

    ``modes``: one label per error sample (strings of :data:`MODES`, or their integer
    codes).  One row per (mode, metric) with columns :data:`METRIC_COLS`: ``rms`` (of
    the signed error for components, of the magnitude for norms), ``p95`` and ``max``
    of |error| (units of the metric: deg, m/s or m), ``n_samples`` and ``duration_s``
    (s, the sum of :func:`sample_intervals` of the mode's samples).  Statistics are
    plain sample statistics (the truth rows are uniformly sampled).  Modes follow the
    order of :data:`MODES`; non-finite samples are left out of a metric.  ``metrics``: a
    subset of :data:`METRICS` names (None: all).
    """
    series = error_series(errors)
    if metrics is not None:
        series = {k: series[k] for k in metrics}
    groups = _ModeGroups.of_labels(_mode_labels(modes, len(errors.t_s)))
    dur = groups.sums(sample_intervals(errors.t_s))
    stats = {name: _abs_stats(x, groups) for name, x in series.items()}
    rows = [(platform, mode, name, *stats[name][g], dur[g])
            for g, mode in enumerate(groups.modes) for name in series]
    return pd.DataFrame(rows, columns=METRIC_COLS)


def outage_drift(errors: NavErrors, outages, after_s=OUTAGE_AFTER_S, handovers_s=None) -> pd.DataFrame:
    """Position-error growth into each GNSS outage.

    ``outages``: ``(start_s, duration_s)`` pairs (s, on the errors' time axis).  One row
    per (outage, T in ``after_s``): ``h_m``/``v_m`` the horizontal/vertical position error
    (m) at start + T, ``dh_m``/``dv_m`` that minus the error at the start (m), and
    ``drift_h_m``/``drift_v_m`` the horizontal norm / |down| of the *vector* change of the
    NED error since the start (m): what the solution drifted in the outage, whatever
    error it had when the outage began (``dh_m`` can be negative, ``drift_h_m`` cannot).
    The NED error is linearly interpolated between samples.  NaN where T exceeds the
    outage's duration, start or start + T lies outside the run, or the error there is NaN.
    ``handovers_s``: the platform's hand-over times (``NavRun.info["handovers_s"]``); in an
    outage with one, the changes are taken from the first sample after it (see
    :func:`_drift_rows`).
    """
    rows = _drift_rows(errors.t_s, [np.ascontiguousarray(errors.pos_ned_m[:, i]) for i in range(3)],
                       outages, after_s, handovers_s)
    return pd.DataFrame(rows, columns=["outage", "start_s", "duration_s", "after_s",
                                       "dh_m", "dv_m", "h_m", "v_m", "drift_h_m", "drift_v_m"])


def mode_confusion(true_modes, est_modes, mapping: dict[str, str] | None = DEFAULT_MODE_MAPPING,
                   weights=None) -> pd.DataFrame:
    """Confusion matrix of a mode detector against the truth labels.

    ``mapping`` maps every truth label onto the estimator's class (None: identity).
    Rows (index "truth"): mapped truth class; columns: a MultiIndex ``("count", class)``
    (samples, or the sum of ``weights`` when given, e.g. :func:`sample_intervals` for
    seconds) and ``("share", class)`` (row-normalized, NaN for an empty row), over the
    union of the mapping's classes (in its order) and the estimated classes.
    ``df.attrs["accuracy"]``: the share of all samples (of the total weight) whose
    estimated class equals the mapped truth class.
    """
    tm = _mode_labels(true_modes, len(true_modes))
    em = np.asarray(est_modes).astype(str)
    if em.shape != tm.shape:
        raise ValueError(f"est_modes has shape {em.shape}, true_modes {tm.shape}")
    if mapping is not None:
        missing = sorted(set(tm) - set(mapping))
        if missing:
            raise ValueError(f"truth labels not in mapping: {missing}")
        tm = np.array([mapping[m] for m in tm], dtype=str)
    order = list(dict.fromkeys(mapping.values())) if mapping else _ordered_modes(tm)
    classes = order + sorted((set(tm) | set(em)) - set(order))
    w = None if weights is None else np.asarray(weights, dtype=float)
    if w is not None and w.shape != tm.shape:
        raise ValueError(f"weights has shape {w.shape}, true_modes {tm.shape}")
    kw = {} if w is None else {"values": w, "aggfunc": "sum"}
    counts = (pd.crosstab(pd.Categorical(tm, classes), pd.Categorical(em, classes), dropna=False, **kw)
              .reindex(index=classes, columns=classes, fill_value=0))
    if w is not None:
        counts = counts.fillna(0.0)
    shares = counts.div(counts.sum(axis=1).replace(0, np.nan), axis=0)
    out = pd.concat({"count": counts, "share": shares}, axis=1)
    out.index.name, out.columns.names = "truth", [None, "estimated"]
    hit = tm == em
    out.attrs["accuracy"] = (np.nan if not tm.size else float(np.mean(hit)) if w is None
                             else float(np.sum(w[hit]) / np.sum(w)) if np.sum(w) > 0 else np.nan)
    return out


def run_errors(truth: pd.DataFrame, run) -> tuple[pd.DataFrame, dict[str, NavErrors]]:
    """(truth on the scored rows, {platform: :class:`NavErrors`}) of a
    :class:`~testbed.nav.navigator.NavRun`: rows ``run.row0`` on (before it the navigator
    has no solution) inside the truth's time span (:func:`scored_rows`), truth interpolated
    to the run's times if they are not the truth's."""
    rows = scored_rows(truth, run)
    t_nav = np.asarray(run.t_s, dtype=float)[rows]
    T = _scored_truth(truth, t_nav)
    return T, {p: nav_errors(T, *_solution_rows(run.solutions[p], rows)) for p in score_platforms(run)}


def sigma_consistency(errors: NavErrors, sigma, labels) -> dict:
    """Per mode (and ``"all"``): {component: share of samples with |error| <= 3 sigma} over
    the samples where the component's sigma is finite; components with no finite sigma in a
    mode are left out (and a mode with none at all).  ``sigma`` (n, 9) as the platforms'."""
    e = component_errors(errors)
    s = np.asarray(sigma, dtype=float)
    ok = np.isfinite(s) & np.isfinite(e) & (s > 0)
    inside = np.abs(e) <= 3.0 * np.where(ok, s, np.inf)
    # per mode and component at once: counts by integer mode code (bincount), not masks
    codes, uniq = pd.factorize(np.asarray(labels))
    nm = len(uniq)
    n_ok = np.stack([np.bincount(codes, weights=ok[:, i], minlength=nm) for i in range(9)], axis=1)
    n_in = np.stack([np.bincount(codes, weights=ok[:, i] & inside[:, i], minlength=nm)
                     for i in range(9)], axis=1)
    return _inside_shares(_ordered_modes(labels) + ["all"], {str(u): j for j, u in enumerate(uniq)},
                          n_ok, n_in)
