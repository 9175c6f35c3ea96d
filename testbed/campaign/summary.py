"""Campaign summaries (issue 5): statistics over the runs of a campaign store, and their files.

:func:`summarize` (:mod:`.summary_stats`) reads a campaign directory (:mod:`testbed.campaign.store`)
and returns the ``summary.json`` object; :func:`format_summary` (:mod:`.summary_tables`) renders
it as markdown tables (what ``testbed summarize`` prints); :func:`write_summary` writes
``summary.json``, ``summary.md``, ``plots/*.png`` (:mod:`.summary_plots`) and a self-contained
``report.html`` (:mod:`.report`).  This module is the one to import: it holds the files and
names the statistics and tables it writes (the names below are the package's API).
"""

from __future__ import annotations

import json
from pathlib import Path

from testbed.campaign import report, summary_plots
from testbed.campaign.summary_stats import (CELL_KEYS, FEW_RUNS, GROUP_KEYS, RMS_KEYS, SUMMARY_KEYS, axis_orders,
                                            describe, describe_columns, load, nees_summary, ok_rows, summarize,
                                            summarize_rows)
from testbed.campaign.summary_tables import (FEW, FEW_NOTE, Section, Table, any_few, few, format_summary, glance,
                                             glance_modes, mark, num, runs_cell, sections)
from testbed.io.rundir import atomic_output

SUMMARY_JSON, SUMMARY_MD, REPORT_HTML, PLOTS = "summary.json", "summary.md", "report.html", "plots"


def summary_json(summary: dict) -> str:
    """The ``summary.json`` text (also what ``testbed summarize --json`` prints)."""
    return json.dumps(summary, indent=1, allow_nan=False) + "\n"


def write_summary(out_dir, n_boot: int = 2000, seed: int = 0, plots: bool = True) -> dict[str, Path]:
    """Summarize the campaign in ``out_dir`` and write, each atomically, ``summary.json``,
    ``summary.md``, ``plots/*.png`` and ``report.html`` (the tables and plots in one file).
    Plots of an earlier summary that this one no longer draws are removed.  ``plots=False``
    skips the figures (the report then has tables only).

    Returns {"summary.json": path, "summary.md": path, "report.html": path,
    "plots/<name>.png": path, ...}; :class:`InputError` when ``out_dir`` holds no campaign.
    """
    d = Path(out_dir)
    manifest, df = load(d)
    summary = summarize_rows(manifest, df, n_boot, seed)
    written: dict[str, Path] = {}
    for name, text in ((SUMMARY_JSON, summary_json(summary)), (SUMMARY_MD, format_summary(summary))):
        with atomic_output(d / name, "w") as f:
            f.write(text)
        written[name] = d / name
    figures = summary_plots.figures(ok_rows(manifest, df), summary) if plots else []
    pdir = d / PLOTS
    for fig in figures:
        with atomic_output(pdir / fig.file, "wb") as f:
            f.write(fig.png)
        written[f"{PLOTS}/{fig.file}"] = pdir / fig.file
    if pdir.is_dir():
        for old in pdir.glob("*.png"):
            if old.name.startswith(summary_plots.PREFIXES) and f"{PLOTS}/{old.name}" not in written:
                old.unlink(missing_ok=True)
    with atomic_output(d / REPORT_HTML, "w") as f:
        f.write(report.render_html(summary, figures))
    written[REPORT_HTML] = d / REPORT_HTML
    return written


__all__ = ["CELL_KEYS", "FEW", "FEW_NOTE", "FEW_RUNS", "GROUP_KEYS", "RMS_KEYS", "SUMMARY_KEYS", "Section", "Table",
           "any_few", "axis_orders", "describe", "describe_columns", "few", "format_summary", "glance", "glance_modes",
           "load", "mark", "nees_summary", "num", "ok_rows", "runs_cell", "sections", "summarize", "summary_json",
           "write_summary"]
