"""``testbed export RUN_DIR --format F --out DIR``: a run directory in other tools' formats
(KF-GINS text, CSV, RINEX 3) or as a flight log (ArduPilot .bin, PX4 .ulg)."""

from __future__ import annotations

import argparse
from pathlib import Path

from testbed.cli.base import EXIT_OK, out_dir


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed export`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("export", help="export a run directory for external navigators (KF-GINS text, CSV, "
                                       "RINEX 3) or as a flight log (ArduPilot .bin, PX4 .ulg)")
    sp.add_argument("run_dir", metavar="RUN_DIR", help="run directory (testbed run --out DIR, or testbed sense)")
    sp.add_argument("--format", required=True, choices=("kfgins", "csv", "rinex", "ardupilot-bin", "ulog"),
                    help="kfgins (text: truth and sensed streams), csv, rinex (RINEX 3.04 obs + nav of a "
                         "--gnss satellites run), ardupilot-bin (run.bin) or ulog (run.ulg): the sensed run "
                         "as a flight log for testbed replay")
    sp.add_argument("--out", metavar="DIR", required=True, help="output directory (created)")
    return sp


def cmd_export(a) -> int:
    from testbed.io.export import export_run
    from testbed.io.rundir import TRUTH_FILE, read_meta

    if (Path(a.run_dir) / TRUTH_FILE).is_file():
        read_meta(a.run_dir)               # not a run directory: say so before creating --out
        out_dir(a.out, "--out")
    paths = export_run(a.run_dir, a.format, a.out)
    for p in paths:
        print(p)
    return EXIT_OK
