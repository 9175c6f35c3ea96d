"""``testbed`` command line.  Thin: parse, call the stage, print, map errors to exit codes.

Exit codes: 0 success; 1 a check that failed, or an internal error; 2 bad input or usage
(a malformed mission, an unknown airframe, a mission the aircraft cannot fly, an option out
of range, an output path that cannot be written).

Errors: every foreseeable problem is one message on stderr naming the file, field or option
and what is allowed (``FILE: FIELD: PROBLEM (allowed: ...)``), exit 2.  Anything else is a
bug: one line ``testbed: internal error: TYPE: MESSAGE (details in LOG; --debug shows the
traceback)`` and exit 1, the traceback written to ``LOG`` under :func:`error_log_dir`
(``$TESTBED_CACHE_DIR/errors``, else ``~/.cache/testbed/errors``).  ``--debug`` (before or
after the command) prints the traceback instead.  Ctrl-C: "interrupted", exit 130.

Option ranges (checked at parse time, NaN and inf refused): seeds 0 <= N <= 2^63 - 1 (they
are stored as int64); ``fly``/``closure`` ``--imu-rate`` 50..1000 Hz; ``sense`` and
``stream`` rates 0 < HZ <= 1000; ``--lever-arm`` components within +-50 m; ``--outage``
START >= 0, DURATION > 0 (and checked against the flight where it is known);
``--workers`` 1..256; ``allan --hours`` 0.01..48; ``stream --speed`` 0..1000,
``--duration`` 0 < S <= 86400.  Output paths (``--out``, ``--tlog``, ``--baseline`` with
``--update``) are checked writable before any flight or campaign starts.

Layout: :mod:`testbed.cli.base` holds the parser class, the exit codes, the option types and
what several commands share; each command has its module (``testbed.cli.fly``, ...,
``testbed.cli.calibrate``) with its ``add_parser`` and its ``cmd_*`` function.  A command
module imports its pipeline stage inside the command, so building the parser (``--help``, a
usage error) loads none of them (no pandas, numba, matplotlib, jsbsim or dask).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from testbed import __version__
from testbed.cli import (allan, calibrate, campaign, closure, demo, export, fly, generate, regress, replay,
                         run, sense, stream, summarize)
from testbed.cli.allan import cmd_allan
from testbed.cli.base import (EXIT_BAD_INPUT, EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_OK, MAX_LEVER_ARM_M,
                              MAX_WORKERS, Parser, int_arg, json_text, number_arg, out_dir, out_file, seed_arg,
                              workers_arg)
from testbed.cli.calibrate import cmd_calibrate
from testbed.cli.campaign import cmd_campaign
from testbed.cli.closure import cmd_closure
from testbed.cli.demo import DEMO_NOTE, cmd_demo
from testbed.cli.export import cmd_export
from testbed.cli.fly import cmd_fly
from testbed.cli.generate import cmd_generate
from testbed.cli.regress import cmd_regress
from testbed.cli.replay import cmd_replay
from testbed.cli.run import cmd_run
from testbed.cli.sense import cmd_sense
from testbed.cli.stream import cmd_stream
from testbed.cli.summarize import cmd_summarize
from testbed.errors import InputError
from testbed.flight.guidance import FlightError

__all__ = ["main", "build_parser", "error_log_dir", "json_text", "DEMO_NOTE", "EXIT_OK", "EXIT_CHECK_FAILED",
           "EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "MAX_WORKERS", "MAX_LEVER_ARM_M", "MAX_ERROR_LOGS", "Parser",
           "int_arg", "seed_arg", "number_arg", "workers_arg", "out_dir", "out_file", "cmd_fly", "cmd_closure",
           "cmd_export", "cmd_sense", "cmd_allan", "cmd_run", "cmd_replay", "cmd_campaign", "cmd_summarize",
           "cmd_regress", "cmd_stream", "cmd_demo", "cmd_generate", "cmd_calibrate"]


def build_parser() -> argparse.ArgumentParser:
    """``testbed``'s parser: every command's subparser, in the order ``--help`` lists them,
    each calling this module's ``cmd_*`` (looked up when the parser is built)."""
    p = Parser(prog="testbed", description="Flight-dynamics-coupled INS testbed.")
    p.add_argument("--version", action="version", version=f"testbed {__version__}",
                   help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for module, func in ((fly, cmd_fly), (closure, cmd_closure), (export, cmd_export), (sense, cmd_sense),
                         (allan, cmd_allan), (run, cmd_run), (replay, cmd_replay), (campaign, cmd_campaign),
                         (summarize, cmd_summarize), (regress, cmd_regress), (stream, cmd_stream),
                         (demo, cmd_demo), (generate, cmd_generate), (calibrate, cmd_calibrate)):
        module.add_parser(sub).set_defaults(func=func)
    debug = dict(action="store_true", help="on an internal error, print the traceback (instead of "
                                           "one line and a log file)")
    p.add_argument("--debug", **debug)
    for sp in sub.choices.values():       # also after the command: testbed run M --debug
        sp.add_argument("--debug", default=argparse.SUPPRESS, **debug)
    return p


def error_log_dir() -> Path:
    """Where internal errors leave their traceback: ``errors/`` in the testbed's cache
    directory (``$TESTBED_CACHE_DIR``, else ``$XDG_CACHE_HOME/testbed``, else
    ``~/.cache/testbed``), as :func:`testbed.flight.cache.cache_root` finds it."""
    from testbed.flight.cache import cache_root
    return cache_root() / "errors"


#: How many error logs are kept (the oldest are removed beyond it).
MAX_ERROR_LOGS = 50



def _write_error_log(argv, exc: BaseException) -> str:
    """Write the traceback of ``exc`` (and the command line) to a new log file; its path, or
    why it could not be written."""
    import tempfile
    import time
    import traceback

    from testbed import __version__
    text = (f"testbed {__version__}, python {sys.version.split()[0]}, pid {os.getpid()}\n"
            f"cwd: {os.getcwd()}\nargv: {json.dumps(list(sys.argv[1:] if argv is None else argv))}\n\n"
            + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    now = time.time_ns()                 # the names sort in time order (pruning keeps the newest)
    prefix = f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime(now // 10**9))}.{now % 10**9:09d}-{os.getpid()}-"
    try:
        d = error_log_dir()
    except Exception:                   # the cache module itself is what broke
        d = Path(tempfile.gettempdir()) / "testbed-errors"
    for where in (d, Path(tempfile.gettempdir()) / "testbed-errors"):
        try:
            where.mkdir(parents=True, exist_ok=True)
            fd, path = tempfile.mkstemp(prefix=prefix, suffix=".log", dir=where)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            for old in sorted(where.glob("*.log"))[:-MAX_ERROR_LOGS]:     # oldest first
                old.unlink(missing_ok=True)
            return path
        except OSError:
            continue
    return "nowhere: the log could not be written"



def main(argv: list[str] | None = None) -> int:
    """``testbed ARGV``: the exit code (see the module for the error handling)."""
    parser = build_parser()
    a = parser.parse_args(argv)
    debug = bool(getattr(a, "debug", False))
    if not getattr(a, "func", None):
        parser.print_help(sys.stderr)
        print(f"{parser.prog}: error: give a command", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return a.func(a)
    except (InputError, FlightError) as e:
        if debug:
            import traceback
            traceback.print_exc()
        print(f"{'flight failed' if isinstance(e, FlightError) else 'error'}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:
        if debug:
            raise
        if isinstance(e, OSError) and e.filename is not None:
            # a file the command reads or writes, not a bug (a full disk, a read-only place, a
            # directory where a file belongs): output paths are checked up front, this is the net
            where = e.filename if e.filename2 is None else f"{e.filename} -> {e.filename2}"
            print(f"error: {where}: {e.strerror or e}", file=sys.stderr)
            return EXIT_BAD_INPUT
        where = _write_error_log(argv, e)
        first = (str(e).strip().splitlines() or [""])[0]
        first = first if len(first) <= 300 else first[:297] + "..."
        print(f"testbed: internal error: {type(e).__name__}: {first} (details in {where}; "
              f"--debug shows the traceback)", file=sys.stderr)
        return EXIT_CHECK_FAILED
