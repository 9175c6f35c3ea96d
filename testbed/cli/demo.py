"""``testbed demo``: ``testbed run`` on the demo mission (maneuvering, c172x, book-mems,
single GNSS, seed 1)."""

from __future__ import annotations

import argparse

from testbed.cli.base import all_platforms_arg, plot_format_arg, repo_file, seed_arg
from testbed.cli.run import run_and_print


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed demo`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("demo", help="testbed run missions/maneuvering.toml (c172x, book-mems, single "
                                     "GNSS, seed 1) and print the per-mode error table")
    sp.add_argument("--mission", default=str(repo_file("missions/maneuvering.toml")), help=argparse.SUPPRESS)
    sp.add_argument("--aircraft", metavar="A", help="airframe (default: the mission's)")
    sp.add_argument("--seed", type=seed_arg, default=1, help="run seed (default 1)")
    sp.add_argument("--out", metavar="DIR", default="runs/demo", help="run directory (default runs/demo)")
    plot_format_arg(sp)
    all_platforms_arg(sp)
    return sp


def cmd_demo(a) -> int:
    """``testbed run`` on the demo mission (c172x, book-mems, single GNSS, seed 1)."""
    rc = run_and_print(a.mission, a.aircraft, "book-mems", "single", [], a.seed, a.out, False,
                       plot_format=a.plot_format, all_platforms=a.all_platforms)
    print(DEMO_NOTE)
    return rc


#: the demo's last line: why two platforms' errors are kilometres (they are meant to be)
DEMO_NOTE = ("note: schuler (free inertial) and self_damped take no GNSS position, so a MEMS IMU's "
             "biases grow their position errors to kilometres; gnss_damped, ekf, scalar and the "
             "master are the aided ones")
