"""``testbed regress``: the regression campaign run fresh against the committed baseline
(:func:`testbed.campaign.regress.run_regression`); exit 1 when a figure got worse."""

from __future__ import annotations

import argparse
import sys

from testbed.cli.base import EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_OK, json_text, repo_file, workers_arg


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed regress`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("regress", help="run the regression campaign fresh and compare its accuracy "
                                        "with the committed baseline (exit 1 when worse)")
    sp.add_argument("--baseline", metavar="FILE", default=str(repo_file("campaigns/regression-baseline.json")),
                    help="baseline figures (default campaigns/regression-baseline.json)")
    sp.add_argument("--update", action="store_true",
                    help="write the baseline from this run instead of comparing (after an intended change)")
    sp.add_argument("--campaign", metavar="FILE", default=str(repo_file("campaigns/regression.toml")),
                    help="regression campaign (default campaigns/regression.toml)")
    sp.add_argument("--out", metavar="DIR",
                    help="keep the campaign's results here (a new or empty directory; default: a "
                         "temporary one, removed)")
    sp.add_argument("--engine", choices=["local", "dask"], default="local", help="as testbed campaign")
    sp.add_argument("--workers", metavar="N", type=workers_arg, help="worker processes (default: all cores)")
    sp.add_argument("--json", action="store_true", help="print the comparison as JSON")
    return sp


def cmd_regress(a) -> int:
    """Run the regression campaign, print what got worse and better (or write the baseline)."""
    from testbed.campaign import regress

    rr = regress.run_regression(a.campaign, a.baseline, update=a.update, out=a.out, engine=a.engine,
                                workers=a.workers, progress=True)
    r = rr.summary
    if rr.interrupted:
        print(f"interrupted: {r['ok'] + r['failed']} runs stored, {r['dropped']} dropped; nothing compared",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if a.update:
        print(f"baseline {a.baseline}: {len(rr.baseline['figures'])} figures from {r['n_runs']} runs "
              f"({r['wall_s']:.0f} s)")
        return EXIT_OK
    cmp = rr.comparison
    if a.json:
        print(json_text({**regress.comparison_json(cmp), "campaign": r}))
    else:
        print(f"regression campaign {rr.campaign.name}: {r['n_runs']} runs ({r['ok']} ok, {r['failed']} failed) "
              f"in {r['wall_s']:.0f} s, against {a.baseline}")
        for _, row in rr.failed.iterrows():
            print(f"  failed run {row['run_id']}: {str(row['error']).splitlines()[0]}")
        print(regress.format_comparison(cmp))
        print("PASS" if cmp.passed else "FAIL: accuracy regressed (see WORSE above)")
    return EXIT_OK if cmp.passed else EXIT_CHECK_FAILED
