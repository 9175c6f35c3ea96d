"""The fast score against its reference, to the bit: :func:`testbed.scoring.score_run` (one
compiled pass per platform, the mode groups once) gives the figures of the tabular reference
(:mod:`testbed.scoring.reference`: run_errors, per_mode_metrics, mode_confusion,
outage_drift, sigma_consistency), and the reference's statistics are numpy's plain ones
(np.sqrt(np.mean(a**2)), np.percentile(a, 95), a.max(), the sum of the sample intervals)
over each truth mode's boolean mask.

On the session's navigator runs (conftest's ``navigated``, shared with test_master.py: no
flight and no navigation of its own): maneuvering with industrial-mems (the master's mode
detection, the ekf's covariance, every platform's sigmas) and smooth-cruise with book-mems
and a 120 s GNSS outage (outage drift, the self-damped platform's hand-over in it); and two
cheap variants of the first that take the score's other truth paths: its rows every 3rd
truth row (truth rows by index, not a slice) and its times half a step before the truth's
(truth interpolated to them, :func:`testbed.scoring.truth_at`).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from conftest import CRUISE_OUTAGE_RUN, MANEUVERING_RUN
from testbed.scoring import (MASTER_MODE_MAPPING, OUTAGE_AFTER_S, SCORE_METRICS, SCORE_STATS,
                             covariance_nees, error_series, json_ready, mode_confusion,
                             outage_drift, per_mode_metrics, run_errors, sample_intervals,
                             score_key, score_platforms, score_run, scored_rows, sigma_consistency)


def reference_score(truth, run, outages, errors=None, mapping=MASTER_MODE_MAPPING) -> dict:
    """score_run's object, built from the reference tables (the comparable keys: modes,
    overall, mode_detection, outages, nees, consistency); ``errors``: run_errors(truth, run)
    when already computed."""
    T, errs = errors or run_errors(truth, run)
    labels = T["mode"].astype(str).to_numpy()
    dt = sample_intervals(T["t_s"].to_numpy())
    rows = scored_rows(truth, run)      # the rows of T: row0 on, inside the truth's span
    platforms = score_platforms(run)
    modes, overall = {}, {}
    for p in platforms:
        df = per_mode_metrics(errs[p], labels, p, metrics=SCORE_METRICS)
        for row in df.itertuples(index=False):
            per = overall if row.mode == "all" else modes.setdefault(row.mode, {})
            e = per.setdefault(p, {"duration_s": row.duration_s})
            for st in SCORE_STATS:
                e[score_key(row.metric, st)] = float(getattr(row, st))
    out = {"platforms": platforms, "modes": modes, "overall": overall}
    # mode detection: the accuracy through the mapping, the seconds per raw truth label
    if run.mode is None:
        out["mode_detection"] = None
    else:
        det = np.asarray(run.mode)[rows].astype(str)
        accuracy = mode_confusion(labels, det, mapping, weights=dt).attrs["accuracy"]
        raw = mode_confusion(labels, det, None, weights=dt)
        classes = list(dict.fromkeys(mapping.values()))
        classes += sorted(set(det) - set(classes))
        # a class neither detected nor a truth label has no column: no time
        out["mode_detection"] = {"accuracy": accuracy, "confusion": {
            m: {c: float(raw.loc[m, ("count", c)]) if ("count", c) in raw.columns else 0.0
                for c in classes} for m in modes}}
    handovers = (run.info or {}).get("handovers_s") or {}
    drift = {p: outage_drift(errs[p], outages, handovers_s=handovers.get(p)) for p in platforms}
    out["outages"] = [
        {"start_s": float(s), "duration_s": float(d),
         "drift_h_m": {p: {f"{a:g}": float(drift[p].loc[(drift[p]["outage"] == i) & (drift[p]["after_s"] == a),
                                                       "drift_h_m"].iloc[0])
                           for a in OUTAGE_AFTER_S} for p in platforms}}
        for i, (s, d) in enumerate(outages)]
    nees = {p: r for p in platforms if (r := covariance_nees(truth, run, p)) is not None}
    out["nees"] = {p: r["anees"] for p, r in nees.items()}
    inside = {}
    for p in platforms:
        sg = (run.sigmas or {}).get(p)
        if sg is None:
            continue
        for m, d in sigma_consistency(errs[p], np.asarray(sg, float)[rows], labels).items():
            inside.setdefault(m, {})[p] = d
    out["consistency"] = {"inside_3sigma": inside, "nees": nees}
    return json_ready(out)


def differences(a, b, path="") -> list[str]:
    """Every leaf where a and b differ (floats compared bit for bit: == on finite values, None
    for NaN on both sides after json_ready), with the difference in units of the last place."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}: keys {sorted(set(a) ^ set(b))}"] if set(a) != set(b) else []
        if list(a) != list(b) and not out:
            out.append(f"{path}: key order {list(a)} != {list(b)}")
        return out + [d for k in a if k in b for d in differences(a[k], b[k], f"{path}/{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        if a == b and math.copysign(1.0, a) == math.copysign(1.0, b):
            return []
        return [f"{path}: {a!r} != {b!r} ({abs(a - b) / math.ulp(max(abs(a), abs(b))):.3g} ulp)"]
    return [] if a == b and type(a) is type(b) else [f"{path}: {a!r} != {b!r}"]


def _decimated(run, stride):
    """The run on every ``stride``-th row (its row0 on the row at or after the original)."""
    r = copy.copy(run)
    r.t_s = run.t_s[::stride]
    r.row0 = -(-int(run.row0) // stride)
    r.solutions = {p: copy.copy(s) for p, s in run.solutions.items()}
    for s in r.solutions.values():
        for f in ("t_s", "lat_rad", "lon_rad", "alt_m", "v_n_mps", "q_nb"):
            setattr(s, f, getattr(s, f)[::stride])
    r.sigmas = {p: x[::stride] for p, x in run.sigmas.items()}
    r.mode = None if run.mode is None else run.mode[::stride]
    return r


def _shifted(run, dt_s):
    """The run with its times moved by dt_s: the truth is then interpolated to them."""
    r = copy.copy(run)
    r.t_s = run.t_s + dt_s
    return r


CASES = {
    "maneuvering": (MANEUVERING_RUN, lambda run: run),
    "cruise-outage": (CRUISE_OUTAGE_RUN, lambda run: run),
    "maneuvering-every-3rd-row": (MANEUVERING_RUN, lambda run: _decimated(run, 3)),
    "maneuvering-half-step-early": (MANEUVERING_RUN, lambda run: _shifted(run, -0.0025)),
    # the last row lies past the truth's end: it is not scored (no truth label, no truth)
    "maneuvering-half-step-late": (MANEUVERING_RUN, lambda run: _shifted(run, +0.0025)),
}


@pytest.fixture(scope="module", params=list(CASES))
def scored(request, navigated):
    """(case name, truth, run, outages, score_run object, run_errors of the run)."""
    key, variant = CASES[request.param]
    truth, run, _ = navigated.get(*key)
    run = variant(run)
    outages = [(float(s), float(d)) for s, d in (key[3] if len(key) > 3 else ())]
    score = score_run(truth, run, outages, mission=key[0], aircraft="c172x", imu=key[1], seed=1)
    return request.param, truth, run, outages, score, run_errors(truth, run)


def test_score_run_equals_the_reference_to_the_bit(scored):
    name, truth, run, outages, score, errors = scored
    ref = reference_score(truth, run, outages, errors)
    # the runs do exercise every part of the score
    assert len(score["modes"]) >= 3 and len(score["platforms"]) == 6, name
    assert score["mode_detection"] is not None and score["nees"], name
    assert score["consistency"]["inside_3sigma"], name
    if outages:
        assert any(v is not None for o in score["outages"] for d in o["drift_h_m"].values()
                   for v in d.values())
        assert (run.info or {}).get("handovers_s"), "the outage case should hold a hand-over"
    # the confusion seconds apart (below); every other figure to the bit
    score = copy.deepcopy(score)
    conf, ref_conf = score["mode_detection"].pop("confusion"), ref["mode_detection"].pop("confusion")
    diff = differences({k: score[k] for k in ref}, ref)
    assert not diff, f"{name}: {len(diff)} figures differ:\n" + "\n".join(diff[:40])
    # The seconds per (truth label, detected class) are numpy's pairwise sums of the sample
    # intervals over the boolean mask, to the bit; mode_confusion's come from pd.crosstab,
    # whose grouped sum is Kahan-compensated, so they agree within the rounding of numpy's
    # sum (measured: 1 ulp, cruise/smooth, 63858 intervals summing to 319.29 s).
    T = errors[0]
    labels = T["mode"].astype(str).to_numpy()
    dt = sample_intervals(T["t_s"].to_numpy())
    det = np.asarray(run.mode)[scored_rows(truth, run)].astype(str)
    assert list(conf) == list(ref_conf)
    for m, row in conf.items():
        assert list(row) == list(ref_conf[m])
        for c, sec in row.items():
            w = dt[(labels == m) & (det == c)]
            assert sec == float(w.sum()), (name, m, c)
            assert abs(sec - ref_conf[m][c]) <= pairwise_sum_error_bound(w.size, float(np.abs(w).sum())), (
                name, m, c, sec, ref_conf[m][c])


def pairwise_sum_error_bound(n: int, abs_total: float) -> float:
    """The rounding bound of numpy's pairwise sum of n values (plus a compensated sum's 2u)
    [units of the values]: numpy adds blocks of up to 128 values in 8 interleaved lanes of up
    to 16 sequential additions, combines the lanes in 3 pairwise levels and the blocks in
    ceil(log2(n / 128)) more, each addition rounding by at most u = 2^-53 of the running
    magnitude: |error| <= (16 + 3 + ceil(log2(n / 128)) + 2) u sum|x|."""
    levels = 16 + 3 + max(0, math.ceil(math.log2(max(n, 1) / 128))) + 2
    return levels * 2.0 ** -53 * abs_total


@pytest.mark.parametrize("scored", [c for c in CASES if c != "cruise-outage"], indirect=True)
def test_per_mode_metrics_are_numpys_plain_statistics(scored):
    """The reference's RMS, p95, max and duration are numpy's figures over each mode's boolean
    mask, bit for bit (per_mode_metrics gathers the groups and interpolates np.partition's
    order statistics itself).  Not on the long cruise (426k rows: 5 s of np.percentile per
    mask), whose statistics go through the same code."""
    name, _, _, _, _, (T, errs) = scored
    labels = T["mode"].astype(str).to_numpy()
    dt = sample_intervals(T["t_s"].to_numpy())
    masks = {m: labels == m for m in dict.fromkeys(labels)} | {"all": np.ones(labels.size, bool)}
    bad, n_checked = [], 0
    for p, e in errs.items():
        df = per_mode_metrics(e, labels, p, metrics=SCORE_METRICS).set_index(["mode", "metric"])
        series = error_series(e)
        for m, mask in masks.items():
            for metric in SCORE_METRICS:
                row = df.loc[(m, metric)]
                x = series[metric][mask]
                a = np.abs(x[np.isfinite(x)])
                want = ((np.sqrt(np.mean(a ** 2)), np.percentile(a, 95), a.max(), a.size) if a.size
                        else (np.nan, np.nan, np.nan, 0))
                got = (row["rms"], row["p95"], row["max"], row["n_samples"])
                want_dur = float(dt[mask].sum())
                for k, (g, w) in enumerate(zip(got + (row["duration_s"],), want + (want_dur,))):
                    n_checked += 1
                    if not (g == w or (np.isnan(g) and np.isnan(w))):
                        bad.append(f"{p}/{m}/{metric}/{('rms', 'p95', 'max', 'n', 'duration')[k]}: {g!r} != {w!r}")
    assert n_checked > 500 and not bad, f"{name}:\n" + "\n".join(bad[:40])


def _clipped(run, n):
    """The run's first ``n`` rows (its covariance records and master blend up to the last
    row's time): a navigator that stopped there."""
    r = _decimated(run, 1)
    t_end = float(run.t_s[n - 1])
    r.t_s = run.t_s[:n]
    for s in r.solutions.values():
        for f in ("t_s", "lat_rad", "lon_rad", "alt_m", "v_n_mps", "q_nb"):
            setattr(s, f, getattr(s, f)[:n])
    r.sigmas = {p: x[:n] for p, x in run.sigmas.items()}
    r.mode = None if run.mode is None else run.mode[:n]
    r.covariances = {}
    for p, c in (run.covariances or {}).items():
        keep = np.asarray(c["t_s"], float) <= t_end
        r.covariances[p] = {**c, **{k: np.asarray(c[k])[keep] for k in ("t_s", "P", "nees_cov") if k in c}}
    b = getattr(run, "master_blend", None)
    if b is not None:
        keep = np.asarray(b["t_s"], float) <= t_end
        r.master_blend = {k: (v[keep] if k in ("rows", "t_s") else
                              {g: np.asarray(w)[:, keep] for g, w in v.items()}
                              if k in ("weights", "convicted") else v) for k, v in b.items()}
    return r


def test_navigation_past_the_truths_end_is_scored_over_the_truth_only(navigated):
    """A navigation that runs on past its truth (a truth cut 10 s before the navigator's last
    row, as when another navigator's output is scored against a shorter flight) is scored on
    the rows inside the truth's time span, as if the navigator had stopped at the truth's end:
    the rows past it have no truth to compare with (they used to reach the mode detection as
    an empty truth label: ValueError "truth labels not in mapping: ['']")."""
    truth, run, _ = navigated.get(*MANEUVERING_RUN)
    cut = truth.iloc[: len(truth) - 2000].reset_index(drop=True)     # 10 s at 200 Hz
    t_end = float(cut["t_s"].iloc[-1])
    n_in = int(np.searchsorted(np.asarray(run.t_s, float), t_end, side="right"))
    assert n_in == len(run.t_s) - 2000
    args = dict(mission="maneuvering", aircraft="c172x", imu=MANEUVERING_RUN[1], seed=1)
    score = score_run(cut, run, [], **args)
    want = score_run(cut, _clipped(run, n_in), [], **args)
    diff = differences(score, want)
    assert not diff, f"{len(diff)} figures differ:\n" + "\n".join(diff[:40])
    # the scored time ends at the truth's end: rows row0 .. n_in - 1
    t = np.asarray(run.t_s, float)
    assert score["overall"]["master"]["duration_s"] == pytest.approx(
        t[n_in - 1] - t[int(run.row0)] + float(np.median(np.diff(t))), abs=1e-9)
    assert "" not in score["modes"] and score["mode_detection"]["accuracy"] > 0.5
    # the reference agrees: run_errors gives the same rows
    T, errs = run_errors(cut, run)
    assert len(T) == n_in - int(run.row0) and T["mode"].astype(str).ne("").all()
    assert all(np.isfinite(e.pos_h_m).all() for e in errs.values())
