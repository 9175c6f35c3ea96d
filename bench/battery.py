"""The random-mission battery (issue 12, point 3): robustness of the navigator over many
generated missions, measured per run by :mod:`testbed.campaign.battery`.

Default: 100 generated missions (8-30 min, seeds from base seed 2026 as a campaign's
``random:100`` draws them) on every airframe, plus the committed missions on every airframe
that can fly them, x ``book-mems`` and ``industrial-mems`` x sensor seeds 1 and 2 (reporting
seeds: not the 100-199 tuning range), single-point GNSS.  Prints the summary table and
writes the JSON (summary and per-run rows) to ``--json FILE``.

    python bench/battery.py                              # the full battery (hours on 2 cores)
    python bench/battery.py --missions 10 --minutes 3-8 --no-committed   # a quick one
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def run(groups, workers: int, progress: bool = True, partial=None) -> list[dict]:
    """Every group's rows, over a process pool (1 worker: in this process); ``partial``:
    called with the rows so far after each group (the bench writes them, so an interrupted
    battery leaves its finished runs)."""
    from testbed.campaign.battery import run_group
    rows = []
    t0 = time.perf_counter()

    def done(k, new):
        rows.extend(new)
        if progress:
            _progress(k + 1, len(groups), rows, t0)
        if partial is not None:
            partial(rows)
    if workers == 1:
        for k, g in enumerate(groups):
            done(k, run_group(*g))
        return rows
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(run_group, *g) for g in groups]
        for k, f in enumerate(as_completed(futs)):
            done(k, f.result())
    return rows


def _progress(k, n, rows, t0):
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"\r{k}/{n} flights, {len(rows)} runs ({failed} failed), {time.perf_counter() - t0:.0f} s",
          end="", file=sys.stderr, flush=True)


def format_summary(s: dict, rows: list[dict]) -> str:
    from testbed.campaign.battery import AIDED, HEADING_ERR_DEG, LEVEL_ERR_DEG, LOCKOUT_S, RATIO_MAX
    lines = [f"runs {s['runs']}: ok {s['ok']}, failed {s['failed']}",
             f"lock-out runs (an aided platform > 50 m horizontal for > {LOCKOUT_S:.0f} s with "
             f"GNSS; goal 0): {s['lockout_runs']}",
             "  per platform: " + ", ".join(f"{p} {s['lockout_runs_per_platform'][p]}" for p in AIDED),
             f"hidden attitude failures (level > {LEVEL_ERR_DEG:.0f} deg, or heading > "
             f"{HEADING_ERR_DEG:.0f} deg and > 3 sigma, for > {LOCKOUT_S:.0f} s with GNSS; goal 0): "
             f"{s['attitude_failure_runs']}",
             "  per platform: " + ", ".join(f"{p} {s['attitude_failure_runs_per_platform'][p]}" for p in AIDED),
             f"EKF ANEES inside the 95 % band (goal >= 95 %): "
             + (f"{100 * s['anees_in_band_share']:.1f} % of {s['anees_runs']} runs "
                f"({s.get('anees_above_band_runs', 'n/a')} above it, "
                f"{s.get('anees_below_band_runs', 'n/a')} below)"
                if s["anees_in_band_share"] is not None else "no EKF figures"),
             f"runs with a master/best ratio > {RATIO_MAX} (goal 0): {s['ratio_failure_runs']}"
             + (f" (median worst ratio {s['median_max_ratio']:.2f})"
                if s.get("median_max_ratio") is not None else ""),
             f"runs with a master/ekf ratio > {RATIO_MAX} (the blend losing to its own "
             f"reference): {s.get('ekf_ratio_failure_runs', 'n/a')}"]
    if s["ratio_failures_by_mode_metric"]:
        lines.append("  by mode/metric: " + ", ".join(f"{k} {v}" for k, v in
                                                      s["ratio_failures_by_mode_metric"].items()))
    # per airframe x grade
    lines.append("")
    lines.append(f"{'aircraft':<9} {'imu':<16} {'runs':>5} {'failed':>6} {'lockout':>7} "
                 f"{'attitude':>8} {'ANEES in':>8} {'ratio>1.2':>9} {'med ANEES':>9}")
    keys = sorted({(r["aircraft"], r["imu"]) for r in rows})
    for ac, g in keys:
        rr = [r for r in rows if (r["aircraft"], r["imu"]) == (ac, g)]
        ok = [r for r in rr if r["status"] == "ok"]
        an = [r["anees"] for r in ok if r.get("anees") and r["anees"]["anees"] is not None]
        med = sorted(a["anees"] for a in an)[len(an) // 2] if an else math.nan
        lines.append(f"{ac:<9} {g:<16} {len(rr):>5} {len(rr) - len(ok):>6} "
                     f"{sum(r['lockout'] for r in ok):>7} "
                     f"{sum(bool(r.get('attitude_failure')) for r in ok):>8} "
                     f"{(sum(a['inside'] for a in an) / len(an) if an else math.nan):>8.0%} "
                     f"{sum(bool(r['ratio_failures']) for r in ok):>9} {med:>9.3g}")
    if s.get("sigma_honesty"):
        lines.append("")
        lines.append("predicted sigma honesty, pooled: share within 3 sigma (RMS error/sigma) per "
                     "platform, component and detected class/GNSS")
        for p, per in sorted(s["sigma_honesty"].items()):
            for cell, comps in sorted(per.items()):
                lines.append(f"  {p:<12} {cell:<16} " + " ".join(
                    f"{c} {v['inside_3sigma']:.0%} ({v['rms_z']:.2g})" for c, v in comps.items()))
    for f in s["failed_runs"][:20]:
        lines.append(f"failed: {f['mission']} {f['aircraft']} {f['imu']} s{f['seed']}: "
                     f"{f['error'][:200]}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", type=int, default=100, help="generated missions per airframe (100)")
    ap.add_argument("--minutes", default="8-30", help="their planned duration range LO-HI (8-30)")
    ap.add_argument("--aircraft", default=None, help="comma-separated airframes (default: all)")
    ap.add_argument("--imu", default="book-mems,industrial-mems", help="comma-separated grades")
    ap.add_argument("--seeds", default="1,2", help="comma-separated sensor seeds (1,2)")
    ap.add_argument("--base-seed", type=int, default=2026, help="mission seeds' base (2026)")
    ap.add_argument("--no-committed", action="store_true", help="leave out missions/*.toml")
    ap.add_argument("--independent-draws", action="store_true",
                    help="each run its own sensor seed (from --seeds, the mission and the airframe): "
                         "otherwise every mission of a seed shares one IMU unit and receiver-error path")
    ap.add_argument("--mag", action="store_true",
                    help="the aircraft carry a magnetometer (the ekf's heading rows, the shared compass)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", metavar="FILE", default="runs/battery.json",
                    help="summary and rows (default runs/battery.json)")
    a = ap.parse_args(argv)
    from testbed.flight.airframes import list_airframes
    lo, hi = (float(x) for x in a.minutes.split("-"))
    aircraft = a.aircraft.split(",") if a.aircraft else list_airframes()
    from testbed.campaign.battery import battery_groups
    groups = battery_groups(a.missions, (lo, hi), aircraft, a.imu.split(","),
                            [int(x) for x in a.seeds.split(",")], not a.no_committed, a.base_seed,
                            independent=a.independent_draws)
    if a.mag:
        groups = [(*g, "single", True) for g in groups]
    from testbed.campaign.battery import summarize
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)

    def write(rows, extra=None):
        rows = [{k: v for k, v in r.items() if k != "traceback"} for r in rows]
        doc = {"summary": {**summarize(rows), **(extra or {})}, "rows": rows}
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, indent=1, default=_json) + "\n")
        os.replace(tmp, out)
    t0 = time.perf_counter()
    rows = run(groups, a.workers, partial=write)
    wall = time.perf_counter() - t0
    print(file=sys.stderr)
    s = summarize(rows)
    s.update(wall_s=wall, missions_per_airframe=a.missions, minutes=[lo, hi], aircraft=aircraft,
             imu=a.imu.split(","), seeds=[int(x) for x in a.seeds.split(",")],
             base_seed=a.base_seed, committed=not a.no_committed, mag=a.mag,
             independent_draws=a.independent_draws)
    print(format_summary(s, rows))
    print(f"\nwall {wall:.0f} s for {len(rows)} runs ({len(groups)} flights)")
    write(rows, s)
    print(f"wrote {out}")
    return 0


def _json(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)


if __name__ == "__main__":
    raise SystemExit(main())
