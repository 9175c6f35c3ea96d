"""This process's memo of the truths it last read from the truth cache (:mod:`.cache`).

A campaign worker runs many sensor seeds on one flight, and re-reading its Parquet each time
cost ~0.1 s of a ~1 s run.  An entry is keyed by the cache entry's file identity (path,
mtime, size), so a replaced entry is read again; callers get copies (:func:`recall`), so
nothing they do reaches the memo.
"""

from __future__ import annotations

import copy

import pandas as pd

from testbed.flight.cache import cache_root, truth_key

#: truths held (the oldest is dropped first)
MEMO_SIZE = 2
#: no memo beyond this [bytes] (about 25 min at 200 Hz): without copy-on-write a copy is a
#: second truth in memory, and a long flight's truth is let go while it navigates
#: (:func:`testbed.pipeline.run_mission`)
MEMO_MAX_B = 100e6

_MEMO: dict = {}


def truth_bytes(truth: pd.DataFrame) -> int:
    """Memory [bytes] of a truth table's columns (shallow: no index, no object contents)."""
    return int(truth.memory_usage(index=False, deep=False).sum())


def _copy_on_write() -> bool:
    """Whether pandas copies on write (always from pandas 3; an option in 2.x)."""
    if int(pd.__version__.split(".")[0]) >= 3:
        return True
    return pd.get_option("mode.copy_on_write") is True


def _isolated(df: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``df`` that nothing done to it can change ``df`` through: a shallow one
    (no data copied) under copy-on-write, whose arrays are read-only views, else a deep one."""
    return df.copy(deep=not _copy_on_write())


def _memo_key(mission, imu_rate_hz, seed):
    """(truth file, mtime_ns, size) of the flight's cache entry, None when it is not there."""
    rate = float(imu_rate_hz or mission.imu_rate_hz)
    f = cache_root() / "truth" / truth_key(mission, rate, seed) / "truth.parquet"
    try:
        st = f.stat()
    except OSError:
        return None
    return (str(f), st.st_mtime_ns, st.st_size)


def recall(mission, imu_rate_hz, seed):
    """(truth, meta) copies of the flight's truth as this process last read it from the cache
    (the entry unchanged since), else None."""
    key = _memo_key(mission, imu_rate_hz, seed)
    if key not in _MEMO:
        return None
    truth, meta = _MEMO[key]
    return _isolated(truth), copy.deepcopy(meta)


def remember(mission, imu_rate_hz, seed, truth: pd.DataFrame, meta: dict) -> None:
    """Hold a copy of a truth just read from the cache entry of the flight (not one that was
    flown, nor one larger than :data:`MEMO_MAX_B`)."""
    key = _memo_key(mission, imu_rate_hz, seed)
    if key is None or truth_bytes(truth) > MEMO_MAX_B:
        return
    while len(_MEMO) >= MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[key] = (_isolated(truth), copy.deepcopy(meta))
