"""Injected faults against the master (issue 13 point 5): per run, how long a platform whose
error left its 3 sigma kept weight in the master, when the fault detector convicted the
faulted platform, when the ekf's gate first refused a faulted aiding source, and how often
a healthy platform was convicted (testbed.scoring.faults).

    python bench/faults.py [--missions maneuvering,smooth-cruise] [--imu book-mems,industrial-mems]
                           [--seeds 100,101] [--start-s 300] [--workers 2] [--json OUT]

Each (mission, grade, seed) is run once without a fault and once per fault case, on the same
draws (a fault changes no draw).  The claims: every fault's longest exposure at most 10 s;
no run convicts a healthy platform for more than 1 % of its time.  Tune on seeds 100-199,
report on 1-5.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: (case name, faults, extra outages, magnetometer); START is replaced by --start-s
CASES = (
    ("none", [], [], False),
    ("mag", [], [], True),
    ("outage", [], ["START:120"], False),
    ("gyro-z-imu", ["gyro_step,axis=z,start_s=START"], [], False),
    ("gyro-z-ekf", ["gyro_step,axis=z,start_s=START,target=ekf"], [], False),
    ("gyro-x-ekf", ["gyro_step,axis=x,start_s=START,target=ekf"], [], False),
    ("gyro-x-gnss_damped", ["gyro_step,axis=x,start_s=START,target=gnss_damped"], [], False),
    ("airspeed-frozen-outage", ["airspeed_frozen,start_s=START"], ["START:120"], False),
    ("mag-disturbance", ["mag_disturbance,start_s=START"], [], True),
)


def run_case(mission, imu, seed, case, start_s):
    from testbed.pipeline import run_mission
    name, faults, outages, mag = next(c for c in CASES if c[0] == case)
    sub = lambda xs: [x.replace("START", f"{start_s:g}") for x in xs]  # noqa: E731
    try:
        r = run_mission(mission, imu=imu, seed=seed, faults=sub(faults), outages=sub(outages), mag=mag)
    except Exception as e:                      # recorded: the bench goes on
        return {"mission": mission, "imu": imu, "seed": seed, "case": name, "error": str(e)}
    fd = r.score["fault_detection"] or {"platforms": {}, "faults": []}
    row = {"mission": mission, "imu": imu, "seed": seed, "case": name,
           "healthy_convicted_share_max": max((d["healthy_convicted_share"]
                                               for d in fd["platforms"].values()), default=0.0),
           "exposed_s": {p: d["exposed_s"] for p, d in fd["platforms"].items()}}
    for f in fd["faults"]:
        row["longest_exposure_s"] = f["longest_exposure_s"]
        tgt = f["target"]
        if tgt != "imu":
            row["target_convicted_after_s"] = f["platforms"][tgt]["convicted_after_s"]
        if "source_rejected_after_s" in f:
            row["source_rejected_after_s"] = f["source_rejected_after_s"]
    ek = r.run.info["filters"].get("ekf", {})
    row["ekf_refusals"] = {k: ek.get(f"{k}_rejected", 0) for k in ("airspeed", "mag")}
    m = r.score["overall"]["master"]
    row["master"] = {k: m.get(k) for k in ("roll_rms_deg", "pitch_rms_deg", "heading_rms_deg",
                                           "pos_h_rms_m")}
    return row


def _fmt(x, spec=".1f"):
    return "-" if x is None else format(x, spec)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", default="maneuvering")
    ap.add_argument("--imu", default="book-mems,industrial-mems")
    ap.add_argument("--seeds", default="100,101")
    ap.add_argument("--cases", default=",".join(c[0] for c in CASES))
    ap.add_argument("--start-s", type=float, default=300.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", metavar="OUT")
    a = ap.parse_args(argv)
    jobs = [(m, g, int(s), c, a.start_s) for m in a.missions.split(",") for g in a.imu.split(",")
            for s in a.seeds.split(",") for c in a.cases.split(",")]
    with ProcessPoolExecutor(max_workers=a.workers) as pool:
        rows = list(pool.map(run_case, *zip(*jobs)))
    print(f"{'mission':14s} {'imu':16s} {'seed':>4s} {'case':24s} {'longest exp s':>13s} "
          f"{'target conv s':>13s} {'source rej s':>12s} {'healthy conv':>12s} "
          f"{'M roll/pitch/hdg deg':>22s} {'M pos m':>8s}")
    for r in rows:
        if "error" in r:
            print(f"{r['mission']:14s} {r['imu']:16s} {r['seed']:4d} {r['case']:24s} FAILED: {r['error']}")
            continue
        m = r["master"]
        att = "/".join(_fmt(m[k], ".2f") for k in ("roll_rms_deg", "pitch_rms_deg", "heading_rms_deg"))
        print(f"{r['mission']:14s} {r['imu']:16s} {r['seed']:4d} {r['case']:24s} "
              f"{_fmt(r.get('longest_exposure_s')):>13s} {_fmt(r.get('target_convicted_after_s')):>13s} "
              f"{_fmt(r.get('source_rejected_after_s')):>12s} {r['healthy_convicted_share_max']:12.4f} "
              f"{att:>22s} {_fmt(m['pos_h_rms_m'], '.2f'):>8s}")
    has_fault = {c[0]: bool(c[1]) for c in CASES}
    faulted = [r for r in rows if has_fault[r["case"]] and "error" not in r]
    clean = [r for r in rows if not has_fault[r["case"]] and "error" not in r]
    met = sum((r.get("longest_exposure_s") or 0.0) <= 10.0 for r in faulted)
    print(f"faulted runs with the longest exposure <= 10 s: {met}/{len(faulted)}; "
          f"runs convicting a healthy platform > 1 % of the time: "
          f"{sum(r['healthy_convicted_share_max'] > 0.01 for r in rows if 'error' not in r)}/{len(rows)} "
          f"({len(clean)} without a fault)")
    refused = [r for r in clean if any(r["ekf_refusals"].values())]
    print(f"runs without a fault whose ekf refused its airspeed or magnetometer: {len(refused)}/{len(clean)}"
          + "".join(f"\n  {r['mission']} {r['imu']} {r['seed']} {r['case']}: {r['ekf_refusals']}"
                    for r in refused))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
