"""Accuracy regression checks: a small committed campaign against a committed baseline.

``campaigns/regression.toml`` is run fresh (never resumed: a stored result would be the old
code's), its per-run figures are grouped by (mission, imu, gnss, schedule, mode, platform,
metric) and each group's mean over the draws is compared with the baseline's
(``campaigns/regression-baseline.json``, written by ``testbed regress --update``).

Tolerance, from the baseline's own spread.  Run-to-run errors are skewed and heavy-tailed
(roughly log-normal: a few draws carry most of an RMS mean), so error figures are compared on
a log scale (their geometric means), fractions and consistency measures on a linear one.  With
n draws per group, c the baseline's mean over them on that scale and s their sample standard
deviation, the new mean c' is::

    worse   if  c' - c >  k * s * sqrt(2 / n) + f
    better  if  c - c' >  k * s * sqrt(2 / n) + f

for a lower-is-better figure (signs flipped for mode accuracy), k = 3.5, f = log(1.01) on the
log scale (1 %) and 0.01 * |c| on the linear one.  s * sqrt(2 / n) is the standard error of
the difference of two n-draw means of the same spread, so a change that only alters which
random realizations are drawn (a reordered draw, another summation order) stays inside the
band (one-sided false alarm 2e-4 per figure under normality), while a change of the
distribution by more than 3.5 of those standard errors is caught: with the regression
campaign's 8 draws and the typical log spread of a run's RMS error (s ~ 0.45), a figure is
flagged when its geometric mean grows by a factor ~2.2 (roll ~1.8).  A whole-platform
breakage moves every figure of that platform at once; a subtle one needs more draws than a
CI check can afford.  The floor f keeps figures with almost no spread over draws from flagging
last-bit differences between machines.  Unchanged code on the same seeds gives the same
figures exactly.

Tracked figures: every RMS metric per mode and platform (roll, pitch, heading, velocity,
horizontal and vertical position); the first outage's horizontal drift 60 s and 120 s into it
(per platform); the master's mode-detection accuracy (higher is better); and for platforms
with a covariance the NEES consistency ``|ln(ANEES / 9)|`` (0 for a consistent filter, 9
degrees of freedom; lower is better, whichever side it errs on).  A group whose runs failed
is worse by definition; a group missing on either side is reported, not compared.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.campaign import store
from testbed.campaign.engines import run_campaign
from testbed.campaign.spec import Campaign, load_campaign
from testbed.errors import InputError
from testbed.io.outpath import out_dir, out_file
from testbed.io.rundir import atomic_output

K_SIGMA = 3.5
REL_FLOOR = 0.01
NEES_DOF = 9
GROUP_COLS = ("mission", "imu", "calibration", "gnss", "schedule", "mode", "platform")
DRIFT_METRICS = ("drift_h_60_m", "drift_h_120_m")
LINEAR_METRICS = ("mode_accuracy", "nees_log_ratio")   # every other figure: log scale
LOG_TINY = 1e-9                                       # an exact 0 error on the log scale
BASELINE_VERSION = 1


def rms_metrics() -> tuple[str, ...]:
    from testbed.scoring import SCORE_KEYS
    return tuple(k for k in SCORE_KEYS if "_rms_" in k)


def scale_of(metric: str) -> str:
    """"log" or "linear": the scale a figure is compared on (see the module)."""
    return "linear" if metric in LINEAR_METRICS else "log"


def to_scale(v, scale: str):
    """Values on a comparison scale: ln(max(v, LOG_TINY)) or v."""
    v = np.asarray(v, dtype=float)
    return np.log(np.maximum(v, LOG_TINY)) if scale == "log" else v


def figures(df: pd.DataFrame) -> pd.DataFrame:
    """Long table of the tracked per-run figures of a campaign's stored rows: columns
    GROUP_COLS, ``metric``, ``direction`` ("lower"/"higher" is better), ``draw``, ``value``.
    Failed runs give rows with ``value`` NaN and ``failed`` True for every figure their
    cell tracks (so the comparison sees the failure)."""
    df = df.copy()
    df["mission"] = df["mission"].map(lambda m: Path(str(m)).stem)
    ok = df[df["status"] == "ok"]
    parts = []
    for m in rms_metrics():
        parts.append(_long(ok, m, "lower"))
    whole = ok[ok["mode"] == "all"]
    for m in DRIFT_METRICS:
        parts.append(_long(whole[whole[m].notna()], m, "lower"))
    master = whole[whole["platform"] == "master"]
    parts.append(_long(master[master["mode_accuracy"].notna()], "mode_accuracy", "higher"))
    cov = whole[whole["nees"].notna()].copy()
    cov["nees_log_ratio"] = np.abs(np.log(cov["nees"].to_numpy(float) / NEES_DOF))
    parts.append(_long(cov, "nees_log_ratio", "lower"))
    out = pd.concat(parts, ignore_index=True)
    out["failed"] = False
    bad = df[df["status"] != "ok"]
    if len(bad):
        # a failed run stands for every figure its cell (mission, imu, gnss, schedule) tracks
        cells = out.drop_duplicates([*GROUP_COLS, "metric"]).drop(columns=["draw", "value"])
        cell = [c for c in GROUP_COLS if c not in ("mode", "platform")]
        lost = cells.merge(bad[[*cell, "draw"]], on=cell)
        lost["value"], lost["failed"] = np.nan, True
        out = pd.concat([out, lost], ignore_index=True)
    return out


def _long(rows: pd.DataFrame, metric: str, direction: str) -> pd.DataFrame:
    r = rows[[*GROUP_COLS, "draw", metric]].rename(columns={metric: "value"})
    r = r.assign(metric=metric, direction=direction)
    return r[[*GROUP_COLS, "metric", "direction", "draw", "value"]]


def baseline_from(df: pd.DataFrame, manifest: dict) -> dict:
    """The baseline document of a campaign's stored rows (``--update``)."""
    bad = df[df["status"] != "ok"]
    if len(bad):
        first = str(bad["error"].iloc[0]).splitlines()[0]
        raise InputError(f"cannot take a baseline from a campaign with failed runs: "
                         f"{', '.join(sorted(set(bad['run_id'])))} (first: {first})")
    fig = figures(df)
    entries = []
    for key, g in fig.groupby([*GROUP_COLS, "metric"], sort=True):
        g = g.sort_values("draw")
        v = g["value"].to_numpy(float)
        scale = scale_of(key[-1])
        x = to_scale(v, scale)
        entries.append({**dict(zip([*GROUP_COLS, "metric"], key)),
                        "direction": g["direction"].iloc[0], "n": int(v.size),
                        "mean": float(np.mean(v)), "scale": scale, "center": float(np.mean(x)),
                        "spread": float(np.std(x, ddof=1)) if v.size > 1 else 0.0,
                        "values": [float(x) for x in v]})
    return {"version": BASELINE_VERSION, "campaign": manifest.get("name"),
            "campaign_path": manifest.get("path"), "run_ids": manifest.get("run_ids"),
            "tolerance": {"k_sigma": K_SIGMA, "rel_floor": REL_FLOOR,
                          "rule": "on the figure's scale (log: ln(value), linear: value), "
                                  "|center' - center| > k_sigma * spread * sqrt(2/n) + floor; "
                                  "floor = ln(1 + rel_floor) (log) or rel_floor * |center| (linear)"},
            "figures": entries}


def _no_constant(c: str):
    raise ValueError(f"{c} is not a JSON number")


def load_baseline(path) -> dict:
    """A baseline file, checked (exit 2 on a malformed one): a JSON object, ``version`` 1,
    ``figures`` a non-empty list of objects with the group columns, ``metric``,
    ``direction`` (lower, higher), ``scale`` (log, linear) and finite numbers ``n`` (>= 1),
    ``mean``, ``center``, ``spread`` (>= 0); ``tolerance`` (optional) with finite
    ``k_sigma`` and ``rel_floor`` >= 0."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"), parse_constant=_no_constant)
    except FileNotFoundError:
        raise InputError(f"{p}: no such baseline (write one with testbed regress --update)") from None
    except OSError as e:
        raise InputError(f"{p}: cannot read file: {e.strerror or e}") from None
    except (ValueError, RecursionError) as e:     # not UTF-8, not JSON, NaN/Infinity
        raise InputError(f"{p}: not JSON ({e}) (allowed: a baseline from testbed regress --update)") from None
    if not isinstance(doc, dict) or doc.get("version") != BASELINE_VERSION:
        raise InputError(f"{p}: version: {doc.get('version') if isinstance(doc, dict) else doc!r} "
                         f"(allowed: {BASELINE_VERSION})")
    tol = doc.get("tolerance", {})
    if not isinstance(tol, dict):
        raise InputError(f"{p}: tolerance: expected an object, got {type(tol).__name__}")
    for k in ("k_sigma", "rel_floor"):
        if k in tol and not _finite(tol[k], 0.0):
            raise InputError(f"{p}: tolerance.{k}: {tol[k]!r} (allowed: a finite number >= 0)")
    figures = doc.get("figures")
    if not isinstance(figures, list) or not figures:
        raise InputError(f"{p}: figures: {'none' if not figures else type(figures).__name__} "
                         f"(allowed: a non-empty list of figures)")
    need = {*GROUP_COLS, "metric", "direction", "n", "mean", "scale", "center", "spread"}
    for i, e in enumerate(figures):
        if not isinstance(e, dict):
            raise InputError(f"{p}: figures[{i}]: expected an object, got {type(e).__name__}")
        e.setdefault("calibration", "none")   # baselines from before the calibration axis
        miss = need - set(e)
        if miss:
            raise InputError(f"{p}: figures[{i}]: missing {', '.join(sorted(miss))}")
        if e["direction"] not in ("lower", "higher"):
            raise InputError(f"{p}: figures[{i}].direction: {e['direction']!r} (allowed: lower, higher)")
        if e["scale"] not in ("log", "linear"):
            raise InputError(f"{p}: figures[{i}].scale: {e['scale']!r} (allowed: log, linear)")
        for k, lo in (("n", 1.0), ("mean", None), ("center", None), ("spread", 0.0)):
            if not _finite(e[k], lo):
                raise InputError(f"{p}: figures[{i}].{k}: {e[k]!r} (allowed: a finite number"
                                 + (f" >= {lo:g})" if lo is not None else ")"))
    return doc


def _finite(v, lo=None) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and (lo is None or v >= lo))


@dataclass
class Comparison:
    """Outcome of :func:`compare`.  ``table``: one row per compared figure with columns
    GROUP_COLS, metric, direction, scale, n, base_mean and new_mean (arithmetic means over the
    draws), center, spread, new_center (on the figure's scale), delta (new_center - center),
    tolerance (on that scale), ratio (new / baseline geometric mean, log-scale figures),
    verdict ("worse", "better", "same", "failed")."""
    table: pd.DataFrame
    missing: list          # figures of the baseline the new campaign did not produce
    extra: list            # figures the new campaign has and the baseline has not

    @property
    def worse(self) -> pd.DataFrame:
        return self.table[self.table["verdict"].isin(["worse", "failed"])]

    @property
    def better(self) -> pd.DataFrame:
        return self.table[self.table["verdict"] == "better"]

    @property
    def passed(self) -> bool:
        return self.worse.empty and not self.missing


def compare(df: pd.DataFrame, baseline: dict) -> Comparison:
    """Compare a campaign's stored rows with a baseline (the rule in the module docstring)."""
    tol = baseline.get("tolerance", {})
    k = float(tol.get("k_sigma", K_SIGMA))
    rel = float(tol.get("rel_floor", REL_FLOOR))
    keys = [*GROUP_COLS, "metric"]
    fig = figures(df)
    v = fig["value"].to_numpy(float)
    fig["x"] = np.where(fig["metric"].isin(LINEAR_METRICS), v, to_scale(v, "log"))
    new = fig.groupby(keys, sort=True).agg(new_mean=("value", "mean"), new_center=("x", "mean"),
                                           failed=("failed", "any")).reset_index()
    base = pd.DataFrame(baseline["figures"])
    base = base[[*keys, "direction", "n", "mean", "scale", "center", "spread"]].rename(
        columns={"mean": "base_mean"})
    t = base.merge(new, on=keys, how="outer", indicator=True)
    missing = t[t["_merge"] == "left_only"][keys].to_dict("records")
    extra = t[t["_merge"] == "right_only"][keys].to_dict("records")
    t = t[t["_merge"] == "both"].drop(columns="_merge").reset_index(drop=True)
    t["n"] = t["n"].astype(int)
    log = t["scale"] == "log"
    floor = np.where(log, np.log1p(rel), rel * t["center"].abs())
    t["tolerance"] = k * t["spread"] * np.sqrt(2.0 / t["n"].clip(lower=1)) + floor
    t["delta"] = t["new_center"] - t["center"]
    t["ratio"] = np.where(log, np.exp(t["delta"]), np.nan)   # new / base geometric mean
    sign = np.where(t["direction"] == "higher", -1.0, 1.0)     # + : got worse
    worse = sign * t["delta"]
    t["verdict"] = np.select([t["failed"].astype(bool), worse > t["tolerance"],
                              -worse > t["tolerance"]], ["failed", "worse", "better"], "same")
    cols = [*keys, "direction", "scale", "n", "base_mean", "new_mean", "center", "spread", "new_center",
            "delta", "tolerance", "ratio", "verdict"]
    return Comparison(t[cols], missing, extra)


@dataclass
class RegressionRun:
    """What :func:`run_regression` did.  ``summary``: :func:`~testbed.campaign.engines.run_campaign`'s
    (n_runs, ok, failed, wall_s, interrupted, dropped, ...); ``results``: every run's stored
    rows (None when interrupted); ``comparison``: against the baseline (None with ``update``
    or when interrupted); ``baseline``: the baseline written (``update``)."""
    campaign: Campaign
    summary: dict
    results: pd.DataFrame | None = None
    comparison: Comparison | None = None
    baseline: dict | None = None

    @property
    def interrupted(self) -> bool:
        return bool(self.summary["interrupted"])

    @property
    def failed(self) -> pd.DataFrame:
        """The rows of runs that failed (one per run and group, with its error)."""
        return self.results[self.results["status"] != "ok"]


def run_regression(campaign_file, baseline_file, update: bool = False, out=None, engine: str = "local",
                   workers: int | None = None, progress: bool = True) -> RegressionRun:
    """``testbed regress``: run the regression campaign ``campaign_file`` fresh and compare it
    with ``baseline_file`` (or, with ``update``, write that baseline from it, atomically).

    Checked before any run: the campaign, the baseline (taken from this campaign: the same
    run ids), ``out`` (a new or empty directory: a stored result would be the old code's;
    default a temporary directory, removed) and, with ``update``, that the baseline can be
    written; :class:`InputError` naming the file or option otherwise.  Ctrl-C during the
    campaign: a result with ``interrupted`` set and nothing compared."""
    c = load_campaign(campaign_file)
    base = None
    if not update:
        base = load_baseline(baseline_file)
        if base.get("run_ids") != [r.run_id for r in c.runs]:
            raise InputError(f"{baseline_file}: taken from another campaign than {campaign_file} "
                             f"(its run ids differ); compare with its own campaign or --update")
    if out and store.finished_ids(out_dir(out, "--out")):
        raise InputError(f"--out: {out} already holds results; regress runs fresh "
                         f"(use a new directory)")
    if update:
        out_file(baseline_file, "--baseline")
    with tempfile.TemporaryDirectory(prefix="testbed-regress-") as tmp:
        where = out or tmp
        r = run_campaign(c, where, engine=engine, workers=workers, progress=progress)
        if r["interrupted"]:              # a part of the campaign compares to nothing
            return RegressionRun(c, r)
        df = store.read_results(where)
    if update:
        doc = baseline_from(df, c.manifest())
        with atomic_output(Path(baseline_file), "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        return RegressionRun(c, r, df, baseline=doc)
    return RegressionRun(c, r, df, comparison=compare(df, base))


def format_comparison(c: Comparison, limit: int = 40) -> str:
    """The worse and better figures as text tables (at most ``limit`` rows each)."""
    lines = []
    n = len(c.table)
    lines.append(f"{n} figures compared: {len(c.worse)} worse, {len(c.better)} better, "
                 f"{n - len(c.worse) - len(c.better)} within tolerance"
                 + (f"; {len(c.missing)} missing" if c.missing else "")
                 + (f"; {len(c.extra)} new (not in the baseline)" if c.extra else ""))
    for title, part in (("WORSE", c.worse), ("better", c.better)):
        if part.empty:
            continue
        # the most significant first (failed groups have no delta: on top)
        part = part.assign(excess=part["delta"].abs() / part["tolerance"]).sort_values(
            "excess", ascending=False, na_position="first")
        lines.append("")
        lines.append(f"{title}:")
        hdr = (f"  {'mission':<14}{'imu':<17}{'sched':<8}{'mode':<10}{'platform':<12}"
               f"{'metric':<20}{'base':>10}{'new':>10}{'new/base':>10}{'allowed':>9}")
        lines.append(hdr)
        for _, r in part.head(limit).iterrows():
            new = "FAILED" if r["verdict"] == "failed" else _num(r["new_mean"])
            if r["scale"] == "log":       # the factor the geometric mean moved, and the allowed one
                ratio, allowed = f"×{r['ratio']:.3g}", f"×{math.exp(r['tolerance']):.3g}"
            else:
                ratio, allowed = f"{r['delta']:+.3g}", f"±{r['tolerance']:.3g}"
            lines.append(f"  {r['mission']:<14}{r['imu']:<17}{r['schedule']:<8}{r['mode']:<10}"
                         f"{r['platform']:<12}{r['metric']:<20}{_num(r['base_mean']):>10}"
                         f"{new:>10}{ratio:>10}{allowed:>9}")
        if len(part) > limit:
            lines.append(f"  ... and {len(part) - limit} more")
    for title, items in (("missing (in the baseline, not produced now)", c.missing),
                         ("new (produced now, not in the baseline)", c.extra)):
        if items:
            lines.append("")
            lines.append(f"{title}:")
            for it in items[:limit]:
                lines.append("  " + " ".join(str(it[x]) for x in (*GROUP_COLS, "metric")))
    return "\n".join(lines)


def _num(x) -> str:
    if x is None or not math.isfinite(float(x)):
        return "nan"
    x = float(x)
    return f"{x:.4g}"


def comparison_json(c: Comparison) -> dict:
    """JSON-ready comparison: {"passed", "n_compared", "worse": [...], "better": [...],
    "missing": [...], "extra": [...]}."""
    def rec(part):
        return json.loads(part.to_json(orient="records"))
    return {"passed": c.passed, "n_compared": int(len(c.table)), "worse": rec(c.worse),
            "better": rec(c.better), "missing": c.missing, "extra": c.extra}


__all__ = ["Comparison", "K_SIGMA", "REL_FLOOR", "baseline_from", "compare", "comparison_json",
           "figures", "format_comparison", "load_baseline", "scale_of", "to_scale"]
