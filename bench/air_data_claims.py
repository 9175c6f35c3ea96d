"""Issue 13's outage, wind and air-start claims, measured: not a test, a report.

    python bench/air_data_claims.py [--seeds 1-20] [--claim-seeds 1-5] [--workers 2] [--json OUT]

Scoring seeds only (tune on 100-199).  The mission is smooth-cruise (c172x) in a steady
10 m/s wind blowing toward the east ([wind] east_mps = 10, written to a temporary mission
file): a crosswind on its first, northbound leg from the air start (a ~10 degree crab), so
the wind is learned while GNSS is present only after the first turn.  Per grade
(industrial-mems, book-mems):

* ``outage_120``: a 120 s outage on the straight leg 918-1278 s (1000:120), every seed of
  ``--seeds``: the master's and the ``ekf``'s horizontal drift at 60 and 120 s (percentiles
  over the seeds), and the level RMS over the outage of the master, of the ``ekf`` and of the
  ``ekf`` without air data (the same run with ``air_data=False``);
* ``outage_300``: a 300 s outage in cruise on the same leg (960:300), industrial-mems, the
  ``--claim-seeds``: the master's horizontal drift at 300 s; ``outage_300_mag`` the same with
  the magnetometer (the heading held through the outage);
* ``wind`` and ``air_start``: no outage, with and without the magnetometer (``--mag``), the
  ``--claim-seeds``: the ``ekf``'s wind error in steady flight (score.json ``wind``), and the
  master's heading RMS over the first leg (before the first turn, 0-360 s) and the whole run.

The claims (issue 13): level RMS in the 120 s outage >= 30 % below the ekf-without-air-data's
for both grades; drift at 120 s <= 50 m with industrial-mems; drift at 300 s <= 300 m; wind
RMS <= 1 m/s in steady flight; heading RMS <= 1 deg from the air start with 10 m/s crosswind.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("TESTBED_CACHE_DIR", str(REPO / ".testbed-cache"))

GRADES = ("industrial-mems", "book-mems")
OUT_120 = (1000.0, 120.0)
OUT_300 = (960.0, 300.0)
FIRST_LEG_S = (0.0, 360.0)
WIND = "\n[wind]\nnorth_mps = 0.0\neast_mps = 10.0\n"


def windy_mission(dirpath: Path) -> Path:
    """smooth-cruise with a 10 m/s wind toward the east, as a mission file in ``dirpath``."""
    text = (REPO / "missions" / "smooth-cruise.toml").read_text()
    text = text.replace('name = "smooth-cruise"', 'name = "smooth-cruise-crosswind"', 1)
    # the [wind] table goes before the first segment (after [start])
    k = text.index("[[segments]]")
    p = dirpath / "smooth-cruise-crosswind.toml"
    p.write_text(text[:k] + WIND.lstrip("\n") + "\n" + text[k:])
    return p


def parse_seeds(s: str) -> list[int]:
    out = []
    for part in s.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def _drift_level(truth, run, start_s, dur_s, after_s, platforms):
    """{platform: {"drift_<T>": horizontal drift [m] T s after the outage start (the score's
    :func:`~testbed.scoring.reference.outage_drift`), "level_rms_deg": sqrt(mean(droll^2 +
    dpitch^2)) over the outage}} from the run's errors."""
    from testbed.scoring.errors import component_errors
    from testbed.scoring.reference import outage_drift, run_errors
    T, E = run_errors(truth, run)
    t = T["t_s"].to_numpy(float)
    s = (t >= start_s) & (t < start_s + dur_s)
    out = {}
    for p in platforms:
        dr = outage_drift(E[p], [(start_s, dur_s)], after_s=after_s)
        d = {f"drift_{a:g}": (None if not np.isfinite(h) else float(h))
             for a, h in zip(dr["after_s"], dr["drift_h_m"])}
        ce = component_errors(E[p])
        d["level_rms_deg"] = math.degrees(math.sqrt(float(np.mean(ce[s, 0] ** 2 + ce[s, 1] ** 2))))
        out[p] = d
    return out


def one(job):
    """One run: (kind, grade, seed, mission path) -> a result row."""
    kind, grade, seed, mpath = job
    from testbed.pipeline import run_mission
    from testbed.scoring.errors import component_errors
    from testbed.scoring.reference import run_errors
    row = {"kind": kind, "grade": grade, "seed": seed}
    if kind in ("outage_120", "outage_120_no_air"):
        r = run_mission(mpath, imu=grade, seed=seed, outages=[f"{OUT_120[0]:g}:{OUT_120[1]:g}"],
                        air_data=kind == "outage_120")
        row.update(_drift_level(r.truth, r.run, *OUT_120, (60.0, 120.0), ("master", "ekf")))
    elif kind in ("outage_300", "outage_300_mag"):
        r = run_mission(mpath, imu=grade, seed=seed, outages=[f"{OUT_300[0]:g}:{OUT_300[1]:g}"],
                        mag=kind == "outage_300_mag")
        row.update(_drift_level(r.truth, r.run, *OUT_300, (60.0, 120.0, 300.0), ("master", "ekf")))
    else:                                   # "clean" and "clean_mag"
        r = run_mission(mpath, imu=grade, seed=seed, mag=kind == "clean_mag")
        row["wind"] = (r.score.get("wind") or {}).get("ekf")
        T, E = run_errors(r.truth, r.run)
        t = T["t_s"].to_numpy(float)
        leg = (t >= FIRST_LEG_S[0]) & (t < FIRST_LEG_S[1])
        for p in ("master", "ekf"):
            h = component_errors(E[p])[:, 2]
            row[p] = {"heading_rms_first_leg_deg": math.degrees(math.sqrt(float(np.mean(h[leg] ** 2)))),
                      "heading_rms_deg": math.degrees(math.sqrt(float(np.mean(h ** 2))))}
    return row


def _pct(xs, q):
    xs = [x for x in xs if x is not None]
    return float(np.percentile(xs, q)) if xs else float("nan")


def report(rows) -> None:
    by = {}
    for r in rows:
        by.setdefault((r["kind"], r["grade"]), []).append(r)
    print("120 s outage on the straight leg (1000:120), drift [m] percentiles 50/90/max over seeds; level RMS [deg] mean")
    for g in GRADES:
        a, b = by.get(("outage_120", g), []), by.get(("outage_120_no_air", g), [])
        if not a:
            continue
        for p in ("master", "ekf"):
            for T in ("60", "120"):
                xs = [r[p][f"drift_{T}"] for r in a]
                print(f"  {g:16s} {p:6s} drift {T:>3s} s: {_pct(xs, 50):7.1f} {_pct(xs, 90):7.1f} {max(xs):7.1f}")
        lm = np.mean([r["master"]["level_rms_deg"] for r in a])
        le = np.mean([r["ekf"]["level_rms_deg"] for r in a])
        ln = np.mean([r["ekf"]["level_rms_deg"] for r in b]) if b else float("nan")
        print(f"  {g:16s} level RMS: master {lm:.4f}, ekf {le:.4f}, ekf without air data {ln:.4f}: "
              f"master {100 * (1 - lm / ln):+.1f} % against it (claim >= 30 % below)")
        per = [(r["seed"], r["master"]["drift_120"]) for r in a]
        print(f"  {g:16s} master drift 120 s per seed: " + ", ".join(f"{s}:{d:.0f}" for s, d in per))
    for g in GRADES:
        for kind in ("outage_300", "outage_300_mag"):
            c = by.get((kind, g), [])
            if c:
                print(f"300 s outage (960:300){' --mag' if kind.endswith('mag') else ''}, {g}: "
                      "master drift at 300 s per seed: "
                      + ", ".join(f"{r['seed']}:{r['master']['drift_300']:.0f}" for r in c)
                      + " (ekf: " + ", ".join(f"{r['ekf']['drift_300']:.0f}" for r in c) + ")")
    for g in GRADES:
        for kind in ("clean", "clean_mag"):
            c = by.get((kind, g), [])
            if not c:
                continue
            w = [r["wind"] for r in c if r.get("wind")]
            print(f"{kind:9s} {g:16s} wind RMS per seed: "
                  + ", ".join(f"{x['rms_mps']:.2f}" if x.get("rms_mps") is not None else "-" for x in w)
                  + "  known share: " + ", ".join(f"{x['known_share']:.2f}" for x in w))
            print(f"{kind:9s} {g:16s} master heading RMS first leg / whole [deg]: "
                  + ", ".join(f"{r['master']['heading_rms_first_leg_deg']:.2f}/{r['master']['heading_rms_deg']:.2f}" for r in c))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1-20", help="the 120 s outage's seeds")
    ap.add_argument("--claim-seeds", default="1-5", help="the other claims' seeds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None)
    ap.add_argument("--table", default=None, help="print the report of a --json file, run nothing")
    a = ap.parse_args()
    if a.table:
        return report(json.loads(Path(a.table).read_text()))
    with tempfile.TemporaryDirectory() as d:
        m = str(windy_mission(Path(d)))
        from testbed.flight.missions import load_mission
        from testbed.pipeline import fly_truth
        fly_truth(load_mission(m), None, 0)          # flown once, before the workers read it
        jobs = [(k, g, s, m) for g in GRADES for s in parse_seeds(a.seeds)
                for k in ("outage_120", "outage_120_no_air")]
        cs = parse_seeds(a.claim_seeds)
        jobs += [(k, "industrial-mems", s, m) for s in cs for k in ("outage_300", "outage_300_mag")]
        jobs += [(k, g, s, m) for g in GRADES for s in cs for k in ("clean", "clean_mag")]
        rows = []
        with ProcessPoolExecutor(a.workers) as ex:
            for r in ex.map(one, jobs):
                rows.append(r)
                print(f"  {r['kind']} {r['grade']} seed {r['seed']}", file=sys.stderr, flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    report(rows)


if __name__ == "__main__":
    main()
