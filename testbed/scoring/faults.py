"""Fault scores: does the master leave a platform whose error has left its claimed sigma,
and does it leave the healthy ones alone?

On the master's blend grid (``run.master_blend``: per component group the weight each
platform had and whether the fault detector convicted it), against the truth:

* a platform is **bad** in a group at a row when one of the group's components is off by
  more than 3 times its predicted 1-sigma (NaN sigma: no claim, never bad);
* it is **exposed** when it is bad and still carries more than ``EXPOSED_WEIGHT`` of that
  group in the master (it pulls the output by an error it does not own up to);
* a **healthy conviction** is a conviction by the fault detector in a group where the
  platform is not bad.

Per run (``score["fault_detection"]``): each platform's share of the scored time with a
healthy conviction (the claim: at most 1 % in a run without faults) and its exposed seconds.
Per injected fault: from its onset to ``AFTER_S`` past its end, each platform's exposed
seconds and longest exposure, when the detector first convicted it, and for the ``ekf``'s
own aiding sources (airspeed, magnetometer) when its gate first rejected them; the fault's
``longest_exposure_s`` is over the platforms it reaches (``affected``: its target, the
filters that use the faulted source, or all for a gyro step in the sensor).  The claim:
at most 10 s.
"""

from __future__ import annotations

import math

import numpy as np

from testbed.nav.master import GROUPS

#: a platform with more than this share of a group's weight is in the blend [-]
EXPOSED_WEIGHT = 0.05
#: how long after a fault's end its effects are still the fault's [s]
AFTER_S = 60.0
#: the ekf's measurement kind fed by each faulted source
SOURCE_KIND = {"airspeed_frozen": "airspeed", "mag_disturbance": "mag"}


def _affected(fault: dict, names) -> list:
    """The platforms a fault reaches: its target; the ekf and ekf_tc for an airspeed or
    magnetometer fault (the sources only they use); every platform for a gyro step in the
    sensor."""
    if fault.get("target", "imu") != "imu":
        return [fault["target"]] if fault["target"] in names else []
    if fault["kind"] in SOURCE_KIND:
        return [p for p in ("ekf", "ekf_tc") if p in names]
    return list(names)


def _bad(truth, run, rows, t_s, names):
    """{platform: {group: (m,) bool}} of |error| > 3 sigma on the blend rows."""
    from testbed.scoring.errors import component_errors, nav_errors, truth_at
    T = truth_at(truth, t_s, with_mode=False)
    out = {}
    for p in names:
        s = run.solutions[p]
        e = component_errors(nav_errors(T, s.lat_rad[rows], s.lon_rad[rows], s.alt_m[rows],
                                        s.v_n_mps[rows], s.q_nb[rows]))
        sg = np.asarray(run.sigmas[p], float)[rows]
        with np.errstate(invalid="ignore"):
            over = np.abs(e) > 3.0 * sg          # NaN sigma or error: False
        out[p] = {g: over[:, sl].any(axis=1) for g, sl in GROUPS.items()}
    return out


def _runs(mask: np.ndarray, dt: np.ndarray) -> tuple[float, float]:
    """(total, longest contiguous) seconds of ``mask``."""
    if not mask.any():
        return 0.0, 0.0
    total = float(dt[mask].sum())
    edges = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    c = np.r_[0.0, np.cumsum(dt)]
    return total, float(max(c[e] - c[s] for s, e in zip(starts, ends)))


def fault_scores(truth, run) -> dict | None:
    """``score["fault_detection"]`` (see the module), or None without a master blend."""
    blend = getattr(run, "master_blend", None)
    if blend is None:
        return None
    t = np.asarray(blend["t_s"], float)
    t_run = np.asarray(run.t_s, float)
    # the blend's rows by their times: a run resampled after the master (a decimated
    # solution) has other row numbers; each blend time takes the run's row at or after it
    rows = np.clip(np.searchsorted(t_run, t), 0, len(t_run) - 1)
    keep = ((t >= float(truth["t_s"].iloc[0])) & (t <= float(truth["t_s"].iloc[-1]))
            & (rows >= int(run.row0)))
    t = t_run[rows[keep]]
    rows = rows[keep]
    if len(t) < 2:
        return None
    names = list(blend["platforms"])
    dt = np.diff(t, append=t[-1])
    bad = _bad(truth, run, rows, t, names)
    W = {g: np.asarray(w, float)[:, keep] for g, w in blend["weights"].items()}
    C = {g: np.asarray(c, bool)[:, keep] for g, c in blend["convicted"].items()}
    exposed = {p: np.zeros(len(t), bool) for p in names}
    healthy_conv = {p: np.zeros(len(t), bool) for p in names}
    convicted = {p: np.zeros(len(t), bool) for p in names}
    for i, p in enumerate(names):
        for g in GROUPS:
            exposed[p] |= bad[p][g] & (W[g][i] > EXPOSED_WEIGHT)
            healthy_conv[p] |= C[g][i] & ~bad[p][g]
            convicted[p] |= C[g][i]
    span = float(dt.sum())
    out = {"platforms": {p: {"healthy_convicted_share": float(dt[healthy_conv[p]].sum()) / span,
                             "exposed_s": _runs(exposed[p], dt)[0]} for p in names},
           "faults": []}
    rej = getattr(run, "rejections", None) or {}
    for f in (getattr(run, "info", None) or {}).get("faults", []):
        t0 = float(f["start_s"])
        t1 = t0 + (f["duration_s"] if f.get("duration_s") is not None else math.inf)
        win = (t >= t0) & (t < t1 + AFTER_S)
        rec = {**f, "platforms": {}}
        for p in names:
            total, longest = _runs(exposed[p] & win, dt)
            hit = np.flatnonzero(convicted[p] & win)
            rec["platforms"][p] = {"exposed_s": total, "longest_exposure_s": longest,
                                   "convicted_after_s": float(t[hit[0]] - t0) if hit.size else None}
        hit_by = _affected(f, names)
        rec["affected"] = hit_by
        rec["longest_exposure_s"] = max((rec["platforms"][p]["longest_exposure_s"] for p in hit_by),
                                        default=0.0)
        kind = SOURCE_KIND.get(f["kind"])
        if kind is not None:
            tr = np.asarray(rej.get("ekf", {}).get(kind, []), float)
            tr = tr[(tr >= t0) & (tr < t1)]
            rec["source_rejected_after_s"] = float(tr[0] - t0) if tr.size else None
        out["faults"].append(rec)
    return out
