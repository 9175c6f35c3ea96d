"""A navigator run against its truth: :func:`score_run`, the ``score.json`` object of
``testbed run``, computed without tables (the mode groups once, each platform's error series
and 3-sigma counts in one compiled pass), and :func:`error_magnitudes` for errors.png."""

from __future__ import annotations

import numpy as np
import pandas as pd

from testbed.scoring.consistency import covariance_nees
from testbed.scoring.contract import (SCORE_METRICS, SCORE_STATS, json_ready, score_key,
                                      score_platforms)
from testbed.scoring.errors import _solution_rows, _truth_rows, scored_rows, truth_at
from testbed.scoring.modes import MASTER_MODE_MAPPING, _ModeGroups, sample_intervals
from testbed.scoring.stats import OUTAGE_AFTER_S, _abs_stats, _drift_rows, _inside_shares


#: Every truth column :func:`score_run` and :func:`error_magnitudes` read (the NEES
#: interpolates the quaternion too, the wind score the wind): a truth table of these alone
#: scores a run as the whole (in the truth table's column order).
SCORED_TRUTH_COLS = ("t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps",
                     "qw", "qx", "qy", "qz", "roll_rad", "pitch_rad", "yaw_rad",
                     "wind_n_mps", "wind_e_mps", "mode")

#: Truth columns a score reads (:func:`nav_errors`'s, less the quaternion).
_SCORE_TRUTH_COLS = ("t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps",
                     "roll_rad", "pitch_rad", "yaw_rad")

#: The series of :func:`testbed.kernels.scoring.score_series`, in its order.
_KERNEL_SERIES = ("roll_deg", "pitch_deg", "heading_deg", "vel_mps", "pos_h_m", "pos_v_m")


#: the |error| series of :func:`error_magnitudes`, units deg, deg, deg, m/s, m, m
MAGNITUDES = ("roll", "pitch", "heading", "vel", "pos_h", "pos_v")


def error_magnitudes(truth: pd.DataFrame, run):
    """(times [s], truth mode labels (categorical when the truth's are), {platform: callable()
    -> {name of :data:`MAGNITUDES`: |error| (n,)}}) on the scored rows of a run: roll, pitch,
    heading [deg], NED velocity norm [m/s], horizontal and vertical position [m], each
    platform's computed when asked for, in the score's compiled pass (48 bytes per row), so
    that errors.png holds one platform's series at a time.  The values are those of
    :func:`run_errors` to rounding (|wrapped angle| in degrees, the norms)."""
    rows = scored_rows(truth, run)
    t_nav = np.asarray(run.t_s, dtype=float)[rows]
    tc, codes, names = _scored_columns(truth, t_nav)
    labels = pd.Categorical.from_codes(codes, categories=names)      # names are distinct
    no_groups = np.zeros(len(t_nav), dtype=np.intp)

    def series(p):
        out, _, _, _ = _kernel_series(tc, run.solutions[p], rows, None, no_groups, 1)
        np.abs(out, out=out)
        return {k: out[i] for i, k in enumerate(MAGNITUDES)}
    return tc["t_s"], labels, {p: (lambda p=p: series(p)) for p in score_platforms(run)}


def _label_codes(mode: pd.Series, rows) -> tuple[np.ndarray, list[str]]:
    """(integer code per row of ``mode[rows]``, label of each code): the categorical's own
    codes when its categories are distinct strings and no row is missing, else the
    factorized strings of ``mode.astype(str)`` (as :func:`_scored_truth` labels them)."""
    if isinstance(mode.dtype, pd.CategoricalDtype):
        cats = list(mode.cat.categories)
        codes = mode.cat.codes.to_numpy()[rows]
        if (all(isinstance(c, str) for c in cats) and len(set(cats)) == len(cats)
                and not (codes.size and codes.min() < 0)):
            return codes, cats
    labels = np.asarray(mode.astype(str).to_numpy()[rows]).astype(str)
    codes, uniq = pd.factorize(labels)
    return codes, [str(u) for u in uniq]


def _scored_columns(truth: pd.DataFrame, t_nav: np.ndarray):
    """:func:`_scored_truth` as ({column: float array} of :data:`_SCORE_TRUTH_COLS`, mode
    codes, their labels), without building the table: views of the truth's columns when the
    scored rows are a contiguous run of truth rows."""
    rows = _truth_rows(truth, t_nav)
    if rows is not None:
        cols = {c: np.ascontiguousarray(truth[c].to_numpy()[rows], dtype=float)
                for c in _SCORE_TRUTH_COLS}
        return (cols, *_label_codes(truth["mode"], rows))
    T = truth_at(truth, t_nav)
    cols = {c: np.ascontiguousarray(T[c].to_numpy(), dtype=float) for c in _SCORE_TRUTH_COLS}
    return (cols, *_label_codes(T["mode"], slice(None)))


def _kernel_series(tc: dict, sol, rows: slice, sigma, codes, n_codes: int):
    """:func:`testbed.kernels.scoring.score_series` of one platform's solution rows against
    the scored truth columns ``tc``: (series (6, n), pos (3, n), n_ok, n_in)."""
    from testbed.kernels import scoring as KS
    n = tc["t_s"].size

    def col(x):         # as nav_errors
        return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (n,)))
    lat, lon, alt, v, q = _solution_rows(sol, rows)
    v = np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (n, 3)))
    q = np.ascontiguousarray(np.asarray(q, dtype=float))
    s = (np.empty((0, 9)) if sigma is None else
         np.ascontiguousarray(np.broadcast_to(np.asarray(sigma, dtype=float), (n, 9))))
    return KS.score_series(
        col(lat), col(lon), col(alt), tc["lat_rad"], tc["lon_rad"], tc["alt_m"], v,
        tc["vn_mps"], tc["ve_mps"], tc["vd_mps"], q, tc["roll_rad"], tc["pitch_rad"],
        tc["yaw_rad"], s, codes, n_codes)


def _platform_score(tc: dict, sol, rows: slice, sigma, groups: _ModeGroups):
    """One platform of :func:`score_run`: ({mode or "all": score entry}, (3 contiguous NED
    position error columns), (n_ok, n_in) 3-sigma counts per mode code or None)."""
    series, pos, n_ok, n_in = _kernel_series(tc, sol, rows, sigma, groups.codes, groups.n_codes)
    stats = {m: _abs_stats(series[_KERNEL_SERIES.index(m)], groups) for m in SCORE_METRICS}
    entries = {}
    for g, mode in enumerate(groups.modes):
        e = {}
        for m in SCORE_METRICS:
            for k, st in enumerate(SCORE_STATS):
                e[score_key(m, st)] = float(stats[m][g][k])
        entries[mode] = e
    return entries, tuple(pos), (None if sigma is None else (n_ok, n_in))


def _mode_detection(groups: _ModeGroups, det: np.ndarray, dt: np.ndarray, mapping) -> dict:
    """:func:`score_run`'s ``mode_detection``: the accuracy of :func:`mode_confusion` (with
    weights ``dt``) and the seconds per (truth label, detected class), from the mode groups
    and integer class codes instead of string comparisons per pair."""
    classes = list(dict.fromkeys(mapping.values()))
    det_code = np.full(det.shape, -1, dtype=np.intp)
    for j, c in enumerate(classes):
        det_code[det == c] = j
    rest = det_code < 0
    if rest.any():
        for c in sorted(set(det[rest].tolist())):
            det_code[rest & (det == c)] = len(classes)
            classes.append(c)
    modes = groups.modes[:-1]
    missing = sorted(set(np.asarray(modes, dtype=str)) - set(mapping))    # as mode_confusion's
    if missing:
        raise ValueError(f"truth labels not in mapping: {missing}")
    confusion, hit = {}, np.zeros(det.shape, dtype=bool)
    for g, m in enumerate(modes):
        rows = groups.group(g)
        dc, w = det_code[rows], dt[rows]
        confusion[m] = {c: float(w[dc == j].sum()) for j, c in enumerate(classes)}
        hit[rows] = dc == classes.index(mapping[m])
    # mode_confusion's accuracy: weighted share of the rows whose class is the mapped label
    accuracy = (np.nan if not det.size else float(np.sum(dt[hit]) / np.sum(dt)) if np.sum(dt) > 0
                else np.nan)
    return {"accuracy": accuracy, "confusion": confusion}


def score_run(truth: pd.DataFrame, run, outages, mission: str, aircraft: str, imu: str, seed: int,
              mapping: dict[str, str] = MASTER_MODE_MAPPING) -> dict:
    """Score a navigator run against its truth: the ``score.json`` object of ``testbed run``.

    truth : the flight's truth table; run : :class:`testbed.nav.navigator.NavRun` (rows on the
    truth's times, or interpolated to them); outages : the GNSS outages applied
    ((start_s, duration_s) pairs, s); mission, aircraft, imu, seed : recorded as given;
    mapping : truth label -> the master's detected class, for the detection accuracy.

    Rows from ``run.row0`` on whose times lie inside the truth's time span are scored
    (:func:`~testbed.scoring.errors.scored_rows`: a navigation that runs on past its truth is
    scored as if it had stopped at the truth's end).  Returns (JSON-ready: numpy as Python, NaN as None)::

        {"mission", "aircraft", "imu", "seed",
         "platforms": [names in SCORE_PLATFORMS order, those that ran],
         "modes": {truth label: {platform: {SCORE_KEYS}}},     # labels present, MODES order
         "overall": {platform: {SCORE_KEYS}},
         "mode_detection": {"accuracy": time share with detected == mapping[truth],
                            "confusion": {truth label: {class: seconds}}} or None (no run.mode),
         "outages": [{"start_s", "duration_s",
                      "drift_h_m": {platform: {"10", "30", "60", "120": m or None}}}],
         "nees": {platform: mean NEES (dof 9)}                  # platforms with a covariance
         "consistency": {"inside_3sigma": {label or "all": {platform: {component: share}}},
                         "nees": {platform: nees_stats + inside_3sigma per state}},
         "fault_detection": testbed.scoring.faults.fault_scores (None without a master),
         "wind": testbed.scoring.wind.wind_scores (only where a filter estimates the wind)}

    Statistics (:func:`per_mode_metrics`): roll/pitch/heading [deg] are signed component
    errors (RMS of the signed error, p95/max of |error|; roll and heading wrapped), vel the
    norm of the NED velocity error [m/s], pos_h the horizontal and pos_v the |down| position
    error [m]; duration_s the time the mode owns (:func:`sample_intervals`).  Outage drift
    (:func:`outage_drift`, ``drift_h_m``): the horizontal norm of the change of the position
    error between the outage start and start + T; None when T exceeds the outage or the
    flight.  ``consistency.inside_3sigma`` compares each error component with the platform's
    predicted 1-sigma (``run.sigmas``) where that is finite.

    The figures are those of the reference (:mod:`testbed.scoring.reference`:
    :func:`run_errors`, :func:`per_mode_metrics`, :func:`mode_confusion`,
    :func:`outage_drift` and :func:`sigma_consistency`) to the bit, computed without their
    tables: the mode groups once, each platform's error series and 3-sigma counts in one
    compiled pass (:func:`testbed.kernels.scoring.score_series`);
    tests/test_scoring_reference.py holds the two equal on the suite's flown runs.  The one
    exception, the confusion seconds: numpy's sums of the sample intervals over each mask,
    where :func:`mode_confusion`'s crosstab sums with compensation (equal within the
    rounding of numpy's pairwise sum, 1 ulp measured).
    """
    rows = scored_rows(truth, run)
    tc, codes, names = _scored_columns(truth, np.asarray(run.t_s, dtype=float)[rows])
    groups = _ModeGroups(codes, names)      # the mode masks, once for every platform
    modes = groups.modes[:-1]
    t = tc["t_s"]
    dt = sample_intervals(t)
    duration = groups.sums(dt)
    platforms = score_platforms(run)
    outages = [(float(s), float(d)) for s, d in outages]
    handovers = (getattr(run, "info", None) or {}).get("handovers_s") or {}
    # one platform's error series at a time: its outage drift is taken before the next
    per, drift, counts = {}, {}, {}
    for p in platforms:
        sg = (run.sigmas or {}).get(p)
        per[p], pos, counts[p] = _platform_score(
            tc, run.solutions[p], rows, None if sg is None else np.asarray(sg, float)[rows],
            groups)
        drift[p] = _drift_rows(t, pos, outages, OUTAGE_AFTER_S, handovers.get(p))
        del pos

    def entry(p, g):
        return {"duration_s": duration[g], **per[p][groups.modes[g]]}
    score = {"mission": mission, "aircraft": aircraft, "imu": imu, "seed": int(seed),
             "platforms": platforms,
             "modes": {m: {p: entry(p, g) for p in platforms} for g, m in enumerate(modes)},
             "overall": {p: entry(p, len(modes)) for p in platforms}}
    # mode detection
    det = None if run.mode is None else np.asarray(run.mode)[rows].astype(str)
    if det is None or det.shape != codes.shape:
        score["mode_detection"] = None
    else:
        score["mode_detection"] = _mode_detection(groups, det, dt, mapping)
    # outage drift
    score["outages"] = [
        {"start_s": s, "duration_s": d,
         "drift_h_m": {p: {f"{r[3]:g}": r[8] for r in drift[p] if r[0] == i} for p in platforms}}
        for i, (s, d) in enumerate(outages)]
    # filter consistency
    nees_detail = {p: r for p in platforms if (r := covariance_nees(truth, run, p)) is not None}
    score["nees"] = {p: r["anees"] for p, r in nees_detail.items()}
    inside = {}
    for p in platforms:
        if counts[p] is None:
            continue
        for m, d in _inside_shares(groups.modes, groups.code_of, *counts[p]).items():
            inside.setdefault(m, {})[p] = d
    score["consistency"] = {"inside_3sigma": inside, "nees": nees_detail}
    from testbed.scoring.faults import fault_scores
    score["fault_detection"] = fault_scores(truth, run)
    from testbed.scoring.wind import wind_scores
    if (w := wind_scores(truth, run)) is not None:
        score["wind"] = w
    return json_ready(score)
