"""What the stream reads: a run directory, as :func:`testbed.pipeline.write_run` leaves it, or
a replay directory of ``testbed replay`` (:mod:`testbed.stream.replay_dir`: the log's
reference as vehicle 2).

Read-only and validated up front, so that a directory missing a file or a column fails with a
:class:`~testbed.errors.InputError` naming it before anything is sent (not halfway through a
real-time stream).  Nothing is recomputed: the stream shows exactly what the run saw and what
its navigator produced.
"""

from __future__ import annotations

import json
from pathlib import Path

from testbed.errors import InputError
from testbed.io.rundir import read_truth
from testbed.stream.replay_dir import is_replay_dir, load_replay_dir
from testbed.stream.rundata import COLUMNS, NAV_COLS, RunData, check_nav, nav_metadata, read_parquet

#: The columns of each table (:data:`testbed.stream.rundata.COLUMNS`), by the name the fuzz
#: tests read.
_COLUMNS = COLUMNS
__all__ = ["REQUIRED_FILES", "NAV_COLS", "RunData", "load_run", "check_nav", "nav_metadata"]

#: Files a run directory must hold for the stream (``testbed run MISSION --out DIR``).
REQUIRED_FILES = ("truth.parquet", "run.json", "nav.parquet", "imu.parquet", "gnss.parquet",
                  "baro.parquet", "airspeed.parquet")


def load_run(run_dir) -> RunData:
    """Read a run directory (or a replay directory) for streaming; :class:`InputError`
    naming what is missing."""
    d = Path(run_dir)
    if not d.is_dir():
        raise InputError(f"{d}: not a directory (allowed: a run directory from `testbed run "
                         f"MISSION --out DIR`, a replay directory from `testbed replay LOG --out DIR`, "
                         f"or a mission .toml file)")
    if is_replay_dir(d):
        return load_replay_dir(d)
    missing = [f for f in REQUIRED_FILES if not (d / f).is_file()]
    if missing:
        raise InputError(f"{d}: missing {', '.join(missing)} (a run directory from `testbed run "
                         f"MISSION --out DIR` holds them; stream the mission file to run it first)")
    truth, meta = read_truth(d)
    nav = read_parquet(d / "nav.parquet", ["t_s"])
    nav_meta = nav_metadata(d / "nav.parquet")
    tables = {f: read_parquet(d / f, COLUMNS[f]) for f in ("imu.parquet", "gnss.parquet",
                                                           "baro.parquet", "airspeed.parquet")}
    mag = read_parquet(d / "mag.parquet", COLUMNS["mag.parquet"]) if (d / "mag.parquet").is_file() else None
    errors = {}
    if (d / "errors.json").is_file():
        try:
            errors = json.loads((d / "errors.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:       # unreadable, not UTF-8, not JSON
            raise InputError(f"{d / 'errors.json'}: invalid JSON: {e}") from None
        if not isinstance(errors, dict):
            raise InputError(f"{d / 'errors.json'}: expected a JSON object, got {type(errors).__name__}")

    for name, df in (("gnss.parquet", tables["gnss.parquet"]), ("baro.parquet", tables["baro.parquet"]),
                     ("airspeed.parquet", tables["airspeed.parquet"])):
        if len(df) == 0:
            raise InputError(f"{d / name}: no samples")
    platforms, stride = check_nav(d, nav, nav_meta, tables["imu.parquet"])
    return RunData(d, truth, meta, nav, nav_meta, tables["imu.parquet"], tables["gnss.parquet"],
                   tables["baro.parquet"], tables["airspeed.parquet"], mag, errors, platforms, stride)
