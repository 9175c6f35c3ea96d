"""``testbed summarize DIR``: the statistics of a campaign directory (tables, summary.json,
plots, report.html)."""

from __future__ import annotations

import argparse
import json

from testbed.cli.base import EXIT_OK, out_dir


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed summarize`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("summarize", help="statistics of a campaign directory: summary.json, summary.md, "
                                          "plots/ and a self-contained report.html")
    sp.add_argument("dir", metavar="DIR", help="campaign directory (testbed campaign --out DIR)")
    sp.add_argument("--json", action="store_true", help="print summary.json instead of the tables")
    sp.add_argument("--no-plots", action="store_true", help="tables only (faster)")
    return sp


def cmd_summarize(a) -> int:
    from testbed.campaign.summary import format_summary, load, write_summary

    load(a.dir)                       # no campaign there: say so before checking it is writable
    out_dir(a.dir, "DIR")
    paths = write_summary(a.dir, plots=not a.no_plots)
    text = paths["summary.json"].read_text()
    if a.json:
        print(text, end="" if text.endswith("\n") else "\n")
    else:
        print(format_summary(json.loads(text)))
        print(f"\nwrote {', '.join(sorted(k for k in paths if '/' not in k))} and "
              f"{sum('/' in k for k in paths)} plots in {a.dir}")
    return EXIT_OK
