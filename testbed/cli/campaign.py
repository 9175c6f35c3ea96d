"""``testbed campaign FILE --out DIR``: a Monte Carlo campaign into a resumable Parquet store."""

from __future__ import annotations

import argparse

from testbed.cli.base import EXIT_INTERRUPTED, EXIT_OK, json_text, number_arg, out_dir, workers_arg


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed campaign`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("campaign", help="run a Monte Carlo campaign file into a resumable Parquet store")
    sp.add_argument("file", metavar="FILE", help="campaign file (TOML), e.g. campaigns/example.toml")
    sp.add_argument("--out", metavar="DIR", required=True,
                    help="campaign directory (created; rerunning the command resumes it)")
    sp.add_argument("--engine", choices=["local", "dask"], default="local",
                    help="local: a process pool on this machine (default); dask: dask.distributed, "
                         "a LocalCluster or the cluster of --scheduler")
    sp.add_argument("--workers", metavar="N", type=workers_arg,
                    help="worker processes (default: all cores; with --scheduler: the cluster's)")
    sp.add_argument("--scheduler", metavar="ADDRESS",
                    help="an existing dask scheduler, e.g. tcp://host:8786 (with --engine dask)")
    sp.add_argument("--calibration", metavar="FILE",
                    help="a calibration file (testbed calibrate --out): every run flies its part, "
                         "compensated with it (replaces the file's [matrix] calibration axis)")
    sp.add_argument("--grace", metavar="S", type=number_arg("S", 0, 3600, unit=" s"), default=5.0,
                    help="seconds Ctrl-C lets the runs in flight finish before dropping them (default 5)")
    sp.add_argument("--json", action="store_true", help="print the summary as JSON")
    return sp


def cmd_campaign(a) -> int:
    from testbed.campaign.engines import run_campaign
    from testbed.campaign.spec import load_campaign

    c = load_campaign(a.file, calibration=a.calibration)
    out_dir(a.out, "--out")
    r = run_campaign(c, a.out, engine=a.engine, workers=a.workers, scheduler=a.scheduler,
                     progress=True, grace_s=a.grace)
    if a.json:
        print(json_text(r))
    elif r["interrupted"]:
        print(f"interrupted: {r['ok'] + r['failed']} stored, {r['dropped']} dropped, resume with the same "
              f"command ({r['not_started']} not started; "
              f"{r['skipped'] + r['ok'] + r['failed']} of {r['n_runs']} runs in {a.out}/results)")
    else:
        print(f"campaign {c.name}: {r['n_runs']} runs, {r['skipped']} already stored, "
              f"{r['ok']} ok, {r['failed']} failed (recorded with their error), "
              + (f"{r['lost']} lost to a dead worker (rerun to redo them), " if r.get("lost") else "")
              + f"{r['flights']} flights, {r['wall_s']:.1f} s -> {a.out}/results")
    return EXIT_INTERRUPTED if r["interrupted"] else EXIT_OK
