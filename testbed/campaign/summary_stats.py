"""Campaign summary statistics (issue 5): over the runs of a campaign store.

:func:`summarize` reads a campaign directory (:mod:`testbed.campaign.store`) and returns the
``summary.json`` object (:mod:`.summary_tables` renders it, :mod:`.summary` writes the files).

Only runs with status "ok" enter the statistics; failed runs are counted and listed.  Every
statistic is over runs: a run contributes one value per group (for an RMS metric, its RMS over
the samples of the mode), so "p95" is the 95th percentile of the runs' RMS values, not of the
error samples.  Confidence intervals are percentile-bootstrap intervals: the runs of a group
are resampled with replacement ``n_boot`` times and the 2.5th and 97.5th percentiles of the
resampled statistic are the bounds.  The resampling indices for a sample of n runs come from
``np.random.default_rng(seed)`` alone, so a group's interval depends on its own values and the
seed only (not on which other groups the campaign holds), and the same seed gives the same
bytes.  With a dozen runs the interval of the p95 is necessarily crude (a resample's p95 can
never exceed the sample's maximum).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.campaign import store
from testbed.errors import InputError
from testbed.io.schema import MODES
from testbed.scoring import SCORE_KEYS, SCORE_PLATFORMS, json_ready, nees_stats

#: The axes a run's rows are grouped by; ``mode`` is a truth label or "all" (the whole run).
GROUP_KEYS = ("mission", "imu", "calibration", "gnss", "schedule", "mode", "platform")
#: The campaign cell of a run (the matrix axes and the outage schedule).
CELL_KEYS = ("mission", "imu", "calibration", "gnss", "schedule")
#: The RMS metrics summarized (every ``*_rms_*`` score key): roll, pitch, heading [deg],
#: velocity [m/s], horizontal and vertical position [m].
RMS_KEYS = tuple(k for k in SCORE_KEYS if "_rms_" in k)
#: Drift times after the first outage's start [s] (the ``drift_h_{T}_m`` columns).
DRIFT_AFTER_S = tuple(int(a) for a in store.DRIFT_AFTER)
DRIFT_PERCENTILES = (5, 25, 50, 75, 95)
#: Degrees of freedom of a platform's NEES (attitude, velocity, position errors).
NEES_DOF = 9
CI_LEVEL = 0.95
#: A statistic over fewer runs than this is marked as indicative (``settings.few_runs`` of
#: ``summary.json``; the mark itself: :data:`~.summary_tables.FEW`).
FEW_RUNS = 10
#: Top-level keys of the summary (the contract of ``summary.json`` and ``--json``).
SUMMARY_KEYS = ("campaign", "runs", "failed", "settings", "metrics", "groups", "nees", "drift",
                "mode_detection")


# ---------------------------------------------------------------------------
# Reading a campaign directory
# ---------------------------------------------------------------------------

def load(out_dir) -> tuple[dict, pd.DataFrame]:
    """(manifest, every stored row) of a campaign directory; :class:`InputError` (exit 2)
    when it holds no campaign (no ``manifest.json``)."""
    d = Path(out_dir)
    mp = d / store.MANIFEST
    if not mp.is_file():
        raise InputError(f"{d}: no campaign here (no {store.MANIFEST}); "
                         "run `testbed campaign FILE --out DIR` first")
    return store.read_manifest(d), store.read_results(d)


def _order(values, preferred) -> list:
    """The distinct ``values``: those in ``preferred`` in its order, then the rest sorted."""
    present = {v for v in values if v is not None and not pd.isna(v)}
    return [v for v in preferred if v in present] + sorted(present - set(preferred))


def axis_orders(manifest: dict, df: pd.DataFrame) -> dict[str, list]:
    """Display order of each group axis: the manifest's order (missions, grades, GNSS specs,
    schedules), truth modes in :data:`MODES` order then "all", platforms in
    :data:`SCORE_PLATFORMS` order; values the manifest does not name come after, sorted."""
    pref = {"mission": manifest.get("missions", []), "imu": manifest.get("imu", []),
            "calibration": manifest.get("calibration", ["none"]),
            "gnss": manifest.get("gnss", []), "schedule": list(manifest.get("outage_schedules", {})),
            "mode": [*MODES, "all"], "platform": list(SCORE_PLATFORMS)}
    return {k: _order(df[k].tolist(), pref[k]) for k in GROUP_KEYS}


def ok_rows(manifest: dict, df: pd.DataFrame) -> pd.DataFrame:
    """The rows of "ok" runs sorted by the group axes (:func:`axis_orders`), then run id."""
    ok = df[df["status"] == "ok"].copy()
    # plain object columns: grouping on Arrow-backed strings cost more than the statistics
    for k in (*GROUP_KEYS, "run_id", "outages"):
        ok[k] = ok[k].astype(object)
    orders = axis_orders(manifest, ok)
    for k in GROUP_KEYS:
        ok[f"_{k}"] = pd.Categorical(ok[k], categories=orders[k], ordered=True)
    ok = ok.sort_values([f"_{k}" for k in GROUP_KEYS] + ["run_id"], kind="stable")
    return ok.drop(columns=[f"_{k}" for k in GROUP_KEYS]).reset_index(drop=True)


def mission_name(mission: str) -> str:
    """A mission as tables show it: the file's stem ("/x/maneuvering.toml" -> "maneuvering")."""
    return Path(str(mission)).stem if str(mission).endswith(".toml") else str(mission)


# ---------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------

def boot_index(n: int, n_boot: int, seed: int) -> np.ndarray:
    """(n_boot, n) resampling indices of a sample of n runs: ``default_rng(seed)`` alone."""
    return np.random.default_rng(seed).integers(0, n, size=(n_boot, n))


def _finite(x) -> np.ndarray:
    x = np.asarray(x, dtype=float).ravel()
    return x[np.isfinite(x)]


def _sorted_percentile(a: np.ndarray, qs, axis: int) -> np.ndarray:
    """np.percentile(a, qs, axis) (linear interpolation) of ``a`` already sorted along
    ``axis``: two gathers instead of a partition per call, which dominated the summary."""
    n = a.shape[axis]
    h = (n - 1) * np.asarray(qs, dtype=float) / 100.0
    k = np.floor(h).astype(int)
    lo = np.take(a, k, axis=axis)
    hi = np.take(a, np.minimum(k + 1, n - 1), axis=axis)
    w = (h - k).reshape((1,) * axis + (-1,) + (1,) * (a.ndim - axis - 1))
    return np.moveaxis(lo + w * (hi - lo), axis, 0)


_STATS = ("mean", "mean_ci", "median", "median_ci", "p95", "p95_ci")


def describe(x, n_boot: int = 2000, seed: int = 0, _cache: dict | None = None) -> dict:
    """Mean, median and 95th percentile of the finite values of ``x`` (units of ``x``), each
    with its percentile-bootstrap interval (``*_ci`` = [lo, hi]): ``{"n", "mean", "mean_ci",
    "median", "median_ci", "p95", "p95_ci"}``; None for every statistic when n = 0.
    Percentiles are numpy's linear interpolation."""
    return describe_columns(np.asarray(x, dtype=float).reshape(-1, 1), n_boot, seed, _cache)[0]


def describe_columns(X, n_boot: int = 2000, seed: int = 0, _cache: dict | None = None) -> list[dict]:
    """:func:`describe` of each column of ``X`` (runs, k), the columns that are finite in the
    same runs (usually all of them) bootstrapped together, on the same resamples."""
    X = np.asarray(X, dtype=float)
    ok = np.isfinite(X)
    out: list[dict | None] = [None] * X.shape[1]
    masks: dict[bytes, list[int]] = {}
    for j in range(X.shape[1]):
        masks.setdefault(ok[:, j].tobytes(), []).append(j)
    cache = {} if _cache is None else _cache
    for cols in masks.values():
        v = X[ok[:, cols[0]]][:, cols]                       # (n, len(cols))
        n = v.shape[0]
        if n == 0:
            for j in cols:
                out[j] = {"n": 0, **dict.fromkeys(_STATS)}
            continue
        key = (n, n_boot, seed)
        if key not in cache:
            cache[key] = boot_index(n, n_boot, seed)
        s = np.sort(v[cache[key]], axis=1)                   # (n_boot, n, cols): all replicates
        reps = np.sort(np.concatenate([s.mean(axis=1)[None], _sorted_percentile(s, (50, 95), 1)]),
                       axis=1)                               # (3 statistics, n_boot, cols)
        lo, hi = _sorted_percentile(reps, (100 * (1 - CI_LEVEL) / 2, 100 * (1 + CI_LEVEL) / 2), 1)
        point = np.concatenate([v.mean(axis=0)[None], np.percentile(v, [50, 95], axis=0)])
        for c, j in enumerate(cols):
            d = {"n": int(n)}
            for i, name in enumerate(("mean", "median", "p95")):
                d[name] = float(point[i, c])
                d[f"{name}_ci"] = [float(lo[i, c]), float(hi[i, c])]
            out[j] = d
    return out


def nees_summary(values, n_boot: int = 2000, seed: int = 0, _cache: dict | None = None) -> dict:
    """ANEES over runs of the runs' time-mean NEES ``values``, with its chi-square band.

    Convention (as :func:`testbed.scoring.covariance_nees` stores it): a run's ``nees`` is the
    mean over its covariance epochs of e^T P^-1 e with e the 9 error states (attitude,
    velocity, position), *not* divided by the degrees of freedom, so a consistent filter gives
    9.  ANEES over N runs is the mean of the N values; the two-sided 95 % band is
    [chi2.ppf(0.025, 9N) / N, chi2.ppf(0.975, 9N) / N] (:func:`testbed.scoring.nees_stats`),
    which treats each run as one chi2(9) draw (standard deviation sqrt(18) = 4.2).  A run's
    value is a time mean over its epochs, which spreads less than one draw unless the errors
    stay correlated over the whole run; where ``sd`` (the runs' actual spread) is well below
    4.2 the band is conservative, and an ANEES inside it is necessary, not sufficient, for
    consistency.  ``mean_ci``, the bootstrap interval of the ANEES, uses the actual spread: 9
    outside it is the sharper sign.

    Returns nees_stats ({"anees", "lo", "hi", "inside", "n", "dof", "alpha"}) plus
    ``mean_ci``, ``sd`` (run-to-run standard deviation, ddof 1), ``min`` and ``max``.
    """
    v = _finite(values)
    out = nees_stats(v, NEES_DOF, alpha=1.0 - CI_LEVEL)
    d = describe(v, n_boot, seed, _cache)
    out.update(mean_ci=d["mean_ci"], sd=float(v.std(ddof=1)) if v.size > 1 else None,
               min=float(v.min()) if v.size else None, max=float(v.max()) if v.size else None)
    return out


def _keys(row_key, names) -> dict:
    return dict(zip(names, (None if pd.isna(k) else str(k) for k in row_key)))


def _run_counts(manifest: dict, df: pd.DataFrame) -> tuple[dict, list[dict]]:
    status = df.drop_duplicates("run_id").set_index("run_id")
    planned = list(manifest.get("run_ids") or [])
    stored = set(status.index)
    counts = {"planned": int(manifest.get("n_runs", len(planned))), "stored": len(stored),
              "ok": int((status["status"] == "ok").sum()),
              "failed": int((status["status"] == "failed").sum()),
              "pending": len(set(planned) - stored)}
    rank = {r: i for i, r in enumerate(planned)}
    bad = status[status["status"] == "failed"]
    failed = []
    for rid in sorted(bad.index, key=lambda r: (rank.get(r, len(rank)), r)):
        r = bad.loc[rid]
        err = "" if pd.isna(r["error"]) else str(r["error"]).strip()
        failed.append({"run_id": str(rid), **{k: str(r[k]) for k in CELL_KEYS},
                       "draw": int(r["draw"]), "error": err.splitlines()[0] if err else ""})
    return counts, failed


def summarize_rows(manifest: dict, df: pd.DataFrame, n_boot: int = 2000, seed: int = 0) -> dict:
    """:func:`summarize` of a campaign's manifest and stored rows (:func:`load`)."""
    ok = ok_rows(manifest, df)
    counts, failed = _run_counts(manifest, df)
    cache: dict = {}
    groups = []
    for key, g in ok.groupby(list(GROUP_KEYS), sort=False, observed=True):
        groups.append({**_keys(key, GROUP_KEYS), "n_runs": int(g["run_id"].nunique()),
                       "metrics": dict(zip(RMS_KEYS, describe_columns(
                           g[list(RMS_KEYS)].to_numpy(float), n_boot, seed, cache)))})
    whole = ok[ok["mode"] == "all"]
    cell_platform = list(CELL_KEYS) + ["platform"]
    nees, drift = [], []
    for key, g in whole.groupby(cell_platform, sort=False, observed=True):
        if np.isfinite(g["nees"].to_numpy(float)).any():
            nees.append({**_keys(key, cell_platform), **nees_summary(g["nees"], n_boot, seed, cache)})
        cols = [f"drift_h_{a}_m" for a in store.DRIFT_AFTER]
        if np.isfinite(g[cols].to_numpy(float)).any():
            drift.append({**_keys(key, cell_platform), **_drift_stats(g, cols)})
    detection = []
    per_run = whole.drop_duplicates("run_id")
    for key, g in per_run.groupby(list(CELL_KEYS), sort=False, observed=True):
        v = _finite(g["mode_accuracy"])
        if v.size:
            d = describe(v, n_boot, seed, cache)
            detection.append({**_keys(key, CELL_KEYS), "n": d["n"], "mean": d["mean"],
                              "mean_ci": d["mean_ci"], "min": float(v.min()), "max": float(v.max())})
    return json_ready({
        "campaign": {k: manifest.get(k) for k in ("name", "description", "path", "n_runs")},
        "runs": counts, "failed": failed,
        "settings": {"n_boot": int(n_boot), "seed": int(seed), "ci_level": CI_LEVEL,
                     "ci_method": "percentile bootstrap, runs resampled with replacement",
                     "nees_dof": NEES_DOF, "drift_percentiles": list(DRIFT_PERCENTILES),
                     "few_runs": FEW_RUNS},
        "metrics": {m: m.rsplit("_", 1)[1] for m in RMS_KEYS},
        "groups": groups, "nees": nees, "drift": drift, "mode_detection": detection})


def _drift_stats(g: pd.DataFrame, cols: list[str]) -> dict:
    """Drift statistics of a group at each :data:`DRIFT_AFTER_S` time (m; None where no run
    has a value, e.g. a time beyond the outage)."""
    out = {"after_s": list(DRIFT_AFTER_S), "n": [], "mean": [],
           **{f"p{q}": [] for q in DRIFT_PERCENTILES}}
    for c in cols:
        v = _finite(g[c])
        out["n"].append(int(v.size))
        out["mean"].append(float(v.mean()) if v.size else None)
        qs = np.percentile(v, DRIFT_PERCENTILES) if v.size else [None] * len(DRIFT_PERCENTILES)
        for q, x in zip(DRIFT_PERCENTILES, qs):
            out[f"p{q}"].append(None if x is None else float(x))
    firsts = (json.loads(o) for o in g["outages"].dropna())
    out["outage_duration_s"] = sorted({float(o[0][1]) for o in firsts if o})
    return out


def summarize(out_dir, n_boot: int = 2000, seed: int = 0) -> dict:
    """The summary of the campaign in ``out_dir`` (the ``summary.json`` object, JSON-ready:
    NaN as None).  Keys (:data:`SUMMARY_KEYS`)::

        {"campaign": {"name", "description", "path", "n_runs"},        # from the manifest
         "runs": {"planned", "stored", "ok", "failed", "pending"},      # run counts
         "failed": [{"run_id", "mission", "imu", "calibration", "gnss", "schedule", "draw",
                     "error": first line}],
         "settings": {"n_boot", "seed", "ci_level", "ci_method", "nees_dof", "drift_percentiles",
                      "few_runs"},                                   # FEW_RUNS
         "metrics": {metric: unit},                                     # RMS_KEYS
         "groups": [{"mission", "imu", "calibration", "gnss", "schedule", "mode", "platform", "n_runs",
                     "metrics": {metric: describe()}}],                 # mode "all": whole run
         "nees": [{"mission", "imu", "calibration", "gnss", "schedule", "platform",
                   **nees_summary()}],                                  # platforms with a covariance
         "drift": [{"mission", "imu", "calibration", "gnss", "schedule", "platform", "after_s": [10, 30, 60, 120],
                    "n", "mean", "p5", "p25", "p50", "p75", "p95": [m per time],
                    "outage_duration_s": [first outages' durations]}],  # groups with an outage
         "mode_detection": [{"mission", "imu", "calibration", "gnss", "schedule", "n", "mean", "mean_ci",
                             "min", "max"}]}                            # master's time share

    Metric units: deg, m/s, m as the metric's name says; drift in m (first outage, horizontal,
    mode "all" rows); mode detection as a share (0-1).  Groups, NEES, drift and detection
    entries follow :func:`axis_orders`.  :class:`InputError` when ``out_dir`` holds no campaign.
    """
    manifest, df = load(out_dir)
    return summarize_rows(manifest, df, n_boot, seed)
