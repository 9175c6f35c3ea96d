"""What every ``testbed`` command shares: the parser class (usage errors exit 2), the exit
codes, the option types with their ranges, output-path checks, progress on stderr, and the
steps two commands take alike (a checked mission flown or read from the cache, --outage).

Imports nothing heavy at the top (no pandas, numba, matplotlib, jsbsim): building the parser,
``testbed --help`` and a usage error load no pipeline stage.  The helpers that run a stage
import it where they run it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from testbed.errors import InputError
from testbed.io.outpath import out_dir, out_file
from testbed.jsontext import json_text
from testbed.plots import FIGURE_FORMATS
from testbed.resources import data_path
from testbed.tomlcheck import MAX_SEED, fmt, range_text

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED = 130
MAX_WORKERS = 256
#: Lever arms: the GNSS spec's bound (an IMU farther than this from the CG is a typo).
MAX_LEVER_ARM_M = 50.0

__all__ = ["EXIT_OK", "EXIT_CHECK_FAILED", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "MAX_WORKERS",
           "MAX_LEVER_ARM_M", "Parser", "int_arg", "seed_arg", "number_arg", "workers_arg", "json_text",
           "out_dir", "out_file", "mission_args", "plot_format_arg", "all_platforms_arg", "progress_bar",
           "progress", "load_truth", "default_run_dir", "outage_args", "repo_file"]


class Parser(argparse.ArgumentParser):
    """``testbed``'s parser and its commands': a usage error exits 2 with the usage line,
    no traceback."""

    def error(self, message):
        self.print_usage(sys.stderr)
        if message.endswith("expected one argument"):
            message += " (a value starting with '-' is given as OPTION=VALUE, e.g. --outage=-5:10)"
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


# ---------------------------------------------------------------- option types
def int_arg(lo: int, hi: int, hi_text: str | None = None):
    """An argparse type: an integer lo <= N <= hi (``hi_text`` shows hi in messages)."""
    allowed = f"{lo} <= N <= {hi_text or hi}"

    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed: {allowed})") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is out of range (allowed: {allowed})")
        return v
    parse.__name__ = "integer"
    return parse


#: A seed: numpy's SeedSequence takes any N >= 0; the store and the Parquet metadata keep
#: seeds as int64.
seed_arg = int_arg(0, MAX_SEED, "2^63-1")


def number_arg(key: str = "X", lo=None, hi=None, lo_open=False, unit: str = "", field: str | None = None):
    """An argparse type: a finite float in the range (``key`` names it in the allowed text,
    ``unit`` follows the value, ``field`` prefixes the problem: ``imu_rate_hz: 0 is out of
    range``).  NaN and inf are out of every range."""
    allowed = range_text(key, lo, hi, lo_open) if (lo, hi) != (None, None) else "a finite number"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: {allowed})") from None
        bad = (not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo))
               or (hi is not None and v > hi))
        if bad:
            raise argparse.ArgumentTypeError(f"{field + ': ' if field else ''}{fmt(v)}{unit} is out of "
                                             f"range (allowed: {allowed})")
        return v
    parse.__name__ = "number"
    return parse


workers_arg = int_arg(1, MAX_WORKERS)


# ------------------------------------------------------------- options two commands share
def mission_args(sp: argparse.ArgumentParser, rate: bool = True) -> None:
    """MISSION, --aircraft, --imu-rate (with ``rate``) and --seed (the turbulence seed) of
    ``fly`` and ``closure``."""
    sp.add_argument("mission", metavar="MISSION", help="mission file (TOML) or the name of a shipped mission, e.g. maneuvering")
    sp.add_argument("--aircraft", metavar="A", help="airframe (overrides the mission's): c172x, tb-uav, tb-aero")
    if rate:
        sp.add_argument("--imu-rate", metavar="HZ", help="truth/IMU rate, 50..1000 Hz",
                        type=number_arg("imu_rate_hz", 50, 1000, field="imu_rate_hz"))
    sp.add_argument("--seed", metavar="N", type=seed_arg, default=0,
                    help="turbulence seed, 0 <= N <= 2^63-1 (default 0)")


def plot_format_arg(sp: argparse.ArgumentParser) -> None:
    """--plot-format png|pdf|svg (``fly``, ``allan``, ``run``, ``demo``)."""
    sp.add_argument("--plot-format", choices=FIGURE_FORMATS, default="png",
                    help="figure files: png (default), or pdf / svg (vector, for a paper)")


def all_platforms_arg(sp: argparse.ArgumentParser) -> None:
    """--all-platforms (``run``, ``demo``): every platform in errors.png."""
    sp.add_argument("--all-platforms", action="store_true",
                    help="errors figure: every platform (default: the master and the two platforms "
                         "with the smallest overall horizontal RMS)")


def repo_file(rel: str) -> Path:
    """A shipped data file (``missions/maneuvering.toml``): :func:`testbed.resources.data_path`."""
    return data_path(rel)


# ------------------------------------------------------------- progress
def progress_bar(total_s: float | None, enabled: bool, desc: str):
    """(callback(sim_t_s), close()) for progress in simulated seconds on stderr: a tqdm bar
    on a terminal, else a line every few seconds (:mod:`testbed.progress`); no-op when
    disabled."""
    if not enabled:
        return None, (lambda: None)
    from testbed.progress import LineBar
    if not sys.stderr.isatty():
        line = LineBar(round(total_s) if total_s else None, desc, "sim s")

        def cb_line(t_s: float) -> None:
            if line.total is not None and t_s > line.total:
                line.total = round(t_s * 1.1)
            line.update(t_s - line.n)
        return cb_line, line.close
    from tqdm import tqdm                # only on a terminal
    bar = tqdm(total=round(total_s) if total_s else None, unit="sim s", desc=desc, leave=False, dynamic_ncols=True,
               bar_format="{desc}: {n:.0f}/{total_fmt} sim s [{elapsed}<{remaining}, {rate_fmt}]"
               if total_s else None)

    def cb(t_s: float) -> None:
        if bar.total is not None and t_s > bar.total:    # the estimate was short
            bar.total = round(t_s * 1.1)
        bar.update(t_s - bar.n)
    return cb, bar.close


def progress(enabled: bool):
    """A progress factory for :mod:`testbed.pipeline` (tqdm bars; None when disabled)."""
    return (lambda desc, total_s: progress_bar(total_s, True, desc)) if enabled else None


# ------------------------------------------------------------- shared steps
def load_truth(mission_path: str, aircraft: str | None, imu_rate: float | None, seed: int,
               show_progress: bool, use_cache: bool = True, out: str | None = None):
    """(mission, truth, meta, from_cache, out dir or None): the mission is checked, then
    ``out`` (``--out``) is created and proved writable, then it is flown (or read)."""
    from testbed.flight.missions import load_mission
    from testbed.pipeline import fly_truth        # the whole pipeline: only when a command runs
    mission = load_mission(mission_path, aircraft)
    where = out_dir(out, "--out") if out is not None else None
    truth, meta, cached = fly_truth(mission, imu_rate, seed, progress=progress(show_progress),
                                    use_cache=use_cache)
    return mission, truth, meta, cached, where


def default_run_dir(mission: str, imu: str, seed: int) -> Path:
    """``runs/<mission>-<imu>-s<seed>``: where ``testbed run`` writes without ``--out``."""
    return Path("runs") / f"{Path(mission).stem}-{Path(imu).stem}-s{seed}"


def outage_args(items) -> tuple:
    """--outage strings -> (start_s, duration_s) pairs; InputError naming a malformed one."""
    from testbed.sensors.gnss import parse_outages
    for text in items:
        try:
            _, _ = (float(x) for x in text.split(":"))
        except ValueError:
            raise InputError(f"--outage: {text!r} is not START:DURATION (allowed: two numbers "
                             f"in s, e.g. 300:60)") from None
    return parse_outages(list(items), source="--outage")
