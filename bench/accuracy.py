"""The multiplatform accuracy claims (issue 4, point 7), measured: not a test, a report.

    python bench/accuracy.py [--seeds 1-5] [--json] [--mission M ...] [--imu G ...]

Scoring seeds are 1-5 (the default); tune only on 100-199 (``--seeds 100-119``).  Per
mission and grade, 1 Hz GNSS (``single``, sigma ~2.5 m white + 1.5 m Gauss-Markov), every
seed is flown (cached truth), sensed and navigated through :func:`testbed.pipeline.run_mission`.

Claims, each printed with its figures and verdict:

1. ``level_1p1``: in every truth mode, the master's roll and pitch RMS (mean over seeds)
   are at most 1.1 x the best single platform's (min over schuler, self_damped,
   gnss_damped, ekf, scalar of their seed means).
2. ``outage_30pct``: during a 120 s GNSS outage on a straight smooth leg (smooth-cruise:
   ``OUTAGES``; maneuvering has no smooth leg of 120 s, its longest straight is 40 s and its
   longest smooth stretch the 84 s descent, so the claim is not applicable there), the
   master's level-attitude RMS, sqrt(mean(droll^2 + dpitch^2)) over the outage, is at least
   30 % below the ekf's (seed means).
3. ``modes_90``: mode-detection accuracy (seed mean) >= 0.90.
4. ``ekf_nees``: the ekf's ANEES (mean over epochs and seeds, 9 dof: position, velocity,
   attitude) inside the chi-square 95 % band of the mean of S independent runs,
   chi2.ppf([0.025, 0.975], 9 S) / S (epochs within a run are correlated, so the runs, not
   the epochs, are the independent samples).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("TESTBED_CACHE_DIR", str(REPO / ".testbed-cache"))

SINGLE = ("schuler", "self_damped", "gnss_damped", "ekf", "scalar")
#: the 120 s outage per mission: on smooth-cruise's third straight leg (918-1278 s), 82 s
#: after the turn before it ends (the damped platforms have settled)
OUTAGES = {"smooth-cruise": (1000.0, 120.0)}


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def outage_level_rms_deg(res, start_s, dur_s) -> dict:
    """Level-attitude RMS [deg] per platform over [start, start + dur)."""
    from testbed.scoring import nav_errors
    tr, run = res.truth, res.run
    r0 = run.row0
    t = tr["t_s"].to_numpy()[r0:]
    k = (t >= start_s) & (t < start_s + dur_s)
    out = {}
    for p, s in run.solutions.items():
        e = nav_errors(tr.iloc[r0:].reset_index(drop=True), s.lat_rad[r0:], s.lon_rad[r0:],
                       s.alt_m[r0:], s.v_n_mps[r0:], s.q_nb[r0:])
        out[p] = float(np.degrees(np.sqrt(np.mean(e.rpy_rad[k, 0] ** 2 + e.rpy_rad[k, 1] ** 2))))
    return out


def evaluate(mission: str, imu: str, seeds: list[int]) -> dict:
    from scipy.stats import chi2
    from testbed.pipeline import run_mission

    name = Path(mission).stem
    outage = OUTAGES.get(name)
    scores, outage_rms = [], []
    for s in seeds:
        res = run_mission(mission, imu=imu, gnss="single", seed=s,
                          outages=[outage] if outage else ())
        scores.append(res.score)
        if outage:
            outage_rms.append(outage_level_rms_deg(res, *outage))
    modes = sorted(set().union(*[sc["modes"].keys() for sc in scores]))
    level = {}
    ok1 = True
    for m in modes:
        row = {}
        for axis in ("roll", "pitch"):
            mean = {p: float(np.mean([sc["modes"][m][p][f"{axis}_rms_deg"] for sc in scores
                                      if m in sc["modes"]])) for p in SINGLE + ("master",)}
            best = min(SINGLE, key=lambda p: mean[p])
            ratio = mean["master"] / mean[best]
            ok1 &= ratio <= 1.1
            row[axis] = {"master": mean["master"], "best": best, "best_rms": mean[best],
                         "ratio": ratio, "all": mean}
        level[m] = row
    out = {"mission": name, "imu": imu, "seeds": seeds, "level": level,
           "level_1p1": bool(ok1)}
    if outage:
        mm = float(np.mean([o["master"] for o in outage_rms]))
        me = float(np.mean([o["ekf"] for o in outage_rms]))
        out["outage"] = {"start_s": outage[0], "duration_s": outage[1], "master_deg": mm,
                         "ekf_deg": me, "reduction": 1.0 - mm / me,
                         "all": {p: float(np.mean([o[p] for o in outage_rms])) for p in outage_rms[0]}}
        out["outage_30pct"] = bool(1.0 - mm / me >= 0.30)
    else:
        out["outage_30pct"] = None
    acc = float(np.mean([sc["mode_detection"]["accuracy"] for sc in scores]))
    out["mode_accuracy"] = acc
    out["modes_90"] = bool(acc >= 0.90)
    S = len(seeds)
    anees = float(np.mean([sc["nees"]["ekf"] for sc in scores]))
    lo, hi = chi2.ppf([0.025, 0.975], 9 * S) / S
    out["ekf_nees"] = {"anees": anees, "lo": float(lo), "hi": float(hi),
                       "per_seed": [sc["nees"]["ekf"] for sc in scores]}
    out["ekf_nees_inside"] = bool(lo <= anees <= hi)
    return out


def _print(r: dict) -> None:
    print(f"\n== {r['mission']} / {r['imu']} / seeds {r['seeds'][0]}..{r['seeds'][-1]}")
    print(f"{'mode':10s} {'axis':5s} {'master':>8s} {'best':>12s} {'best_rms':>8s} {'ratio':>6s}   "
          + " ".join(f"{p:>11s}" for p in SINGLE))
    for m, row in r["level"].items():
        for axis, v in row.items():
            print(f"{m:10s} {axis:5s} {v['master']:8.3f} {v['best']:>12s} {v['best_rms']:8.3f} "
                  f"{v['ratio']:6.2f}   " + " ".join(f"{v['all'][p]:11.3f}" for p in SINGLE))
    print(f"claim 1 (master <= 1.1 x best in every mode): {'met' if r['level_1p1'] else 'NOT met'}")
    if r.get("outage"):
        o = r["outage"]
        print(f"claim 2 (outage {o['start_s']:.0f}+{o['duration_s']:.0f} s level RMS): master "
              f"{o['master_deg']:.3f} deg, ekf {o['ekf_deg']:.3f} deg, reduction "
              f"{100 * o['reduction']:.0f} % -> {'met' if r['outage_30pct'] else 'NOT met'}   "
              + ", ".join(f"{p} {v:.3f}" for p, v in o["all"].items()))
    else:
        print("claim 2: not applicable (no straight smooth leg of 120 s in this mission)")
    print(f"claim 3 (mode detection >= 90 %): {100 * r['mode_accuracy']:.1f} % -> "
          f"{'met' if r['modes_90'] else 'NOT met'}")
    n = r["ekf_nees"]
    print(f"claim 4 (ekf ANEES in chi2 95 % band): {n['anees']:.2f} in [{n['lo']:.2f}, {n['hi']:.2f}] -> "
          f"{'met' if r['ekf_nees_inside'] else 'NOT met'}   per seed "
          + ", ".join(f"{x:.1f}" for x in n["per_seed"]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="1-5")
    p.add_argument("--mission", nargs="*", default=["missions/maneuvering.toml", "missions/smooth-cruise.toml"])
    p.add_argument("--imu", nargs="*", default=["book-mems", "industrial-mems"])
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    seeds = _seeds(a.seeds)
    results = [evaluate(str(REPO / m) if not Path(m).is_absolute() else m, g, seeds)
               for m in a.mission for g in a.imu]
    if a.json:
        print(json.dumps(results, indent=1))
    else:
        for r in results:
            _print(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
