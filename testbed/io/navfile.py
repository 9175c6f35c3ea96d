"""The ``nav.parquet`` file of a run directory: one row per ``stride`` IMU samples of every
platform's solution and sigmas and the master's (``<platform>.<column>``: t_s and geodetic
positions float64, the rest float32, ``master.mode`` categorical; a wind-estimating filter's
``wind_n_mps``, ``wind_e_mps`` and their ``sigma_wind_*``, held from its last tick), written atomically with
its schema metadata (:func:`write_nav_parquet`); the rate rule of ``--nav-rate``
(:func:`nav_stride`).  ``testbed run`` and ``testbed replay`` write it; the stream reads it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

NAV_FILE = "nav.parquet"
#: Default rate of ``nav.parquet`` [Hz] (``testbed run --nav-rate``): the stream's default
#: navigation rate; scores are computed on the full-rate solution in memory, whatever this is.
DEFAULT_NAV_RATE_HZ = 10.0
#: ``nav.parquet`` columns kept in float64 (time, geodetic position: 1e-7 rad is 0.6 m); the
#: others are float32 (2.4e-7 rad in attitude, 4e-6 m/s at 60 m/s)
_NAV_WIDE = (".lat_rad", ".lon_rad", ".alt_m")


def nav_stride(imu_rate_hz: float, nav_rate_hz="default", option: str = "--nav-rate") -> int:
    """IMU samples per ``nav.parquet`` row for ``nav_rate_hz`` [Hz], which must be the IMU
    rate divided by a whole number (:class:`~testbed.errors.InputError` naming ``option``
    otherwise); None or ``"full"``: 1, every row; ``"default"``: :data:`DEFAULT_NAV_RATE_HZ`,
    or where that does not divide the IMU rate the highest rate below it that does."""
    from testbed.io.rundir import rate_divisor
    if isinstance(nav_rate_hz, str) and nav_rate_hz.strip() == "default":
        return max(1, math.ceil(float(imu_rate_hz) / DEFAULT_NAV_RATE_HZ - 1e-9))
    if nav_rate_hz is None or (isinstance(nav_rate_hz, str) and nav_rate_hz.strip() == "full"):
        return 1
    return rate_divisor(float(imu_rate_hz), float(nav_rate_hz), option)


def nav_table(run, stride: int = 1) -> pd.DataFrame:
    """The ``nav.parquet`` table of a :class:`~testbed.nav.navigator.NavRun` (see the module):
    IMU rows 0, ``stride``, 2 ``stride``, ... (each the full-rate row itself, nothing
    averaged), in the stored types (``t_s`` and geodetic positions float64, the rest
    float32, ``master.mode`` categorical).  Built column by column from the decimated rows,
    so a long run never holds a full-rate float64 copy of every solution."""
    from testbed.nav.platforms.base import SIGMA_COLS
    from testbed.rotations import euler_from_quat
    from testbed.scoring import score_platforms

    rows = slice(0, len(run.t_s), max(1, int(stride)))
    t = np.asarray(run.t_s, dtype=float)[rows]
    n = len(t)
    cols = {"t_s": np.array(t, dtype=float)}

    def put(name, x):
        typ = np.float64 if name.endswith(_NAV_WIDE) else np.float32
        cols[name] = np.asarray(x, dtype=float).astype(typ)    # via float64: the old file's values

    for p in score_platforms(run):
        s = run.solutions[p]
        q = np.asarray(s.q_nb, dtype=float)[rows]
        rpy = np.full((n, 3), np.nan)
        ok = np.isfinite(q).all(axis=1)
        if ok.any():
            rpy[ok] = np.column_stack(euler_from_quat(q[ok]))
        v = np.asarray(s.v_n_mps, dtype=float)[rows]
        for c, x in (("lat_rad", np.asarray(s.lat_rad)[rows]), ("lon_rad", np.asarray(s.lon_rad)[rows]),
                     ("alt_m", np.asarray(s.alt_m)[rows]),
                     ("vn_mps", v[:, 0]), ("ve_mps", v[:, 1]), ("vd_mps", v[:, 2]),
                     ("qw", q[:, 0]), ("qx", q[:, 1]), ("qy", q[:, 2]), ("qz", q[:, 3]),
                     ("roll_rad", rpy[:, 0]), ("pitch_rad", rpy[:, 1]), ("yaw_rad", rpy[:, 2])):
            put(f"{p}.{c}", x)
        sg = (run.sigmas or {}).get(p)
        sg = np.full((n, 9), np.nan) if sg is None else np.asarray(sg, dtype=float)[rows]
        for i, c in enumerate(SIGMA_COLS):
            put(f"{p}.sigma_{c}", sg[:, i])
        w = (getattr(run, "winds", None) or {}).get(p)
        if w is not None:
            # the estimate of the last tick at or before each row (NaN before the first)
            k = np.searchsorted(np.asarray(w["t_s"], float), t, side="right") - 1
            have = k >= 0
            for key, prefix in (("wind_ne_mps", "wind"), ("sigma_ne_mps", "sigma_wind")):
                for j, ax in enumerate(("n", "e")):
                    x = np.full(n, np.nan)
                    x[have] = np.asarray(w[key], float)[k[have], j]
                    put(f"{p}.{prefix}_{ax}_mps", x)
    if run.mode is not None:
        cols["master.mode"] = pd.Categorical(np.asarray(run.mode)[rows].astype(str))
    return pd.DataFrame(cols, copy=False)


def write_nav_parquet(path, run, metadata: dict, stride: int = 1, imu_rate_hz: float | None = None) -> Path:
    """Write ``nav.parquet`` (:func:`nav_table` of ``run`` at every ``stride``-th IMU row)
    atomically, with ``metadata`` (str -> str), ``testbed.table``, ``row0`` and, given the
    IMU rate [Hz], ``imu_rate_hz``, ``nav_rate_hz`` and ``nav_stride`` in its schema
    metadata; returns the path."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from testbed.io.rundir import atomic_output
    df = nav_table(run, stride)
    # floats byte-stream-split, which zstd then packs about 3x better
    floats = [c for c in df.columns if df[c].dtype.kind == "f"]
    table = pa.Table.from_pandas(df, preserve_index=False)
    del df
    meta = {"testbed.table": "nav", **metadata, "row0": str(int(run.row0))}
    if imu_rate_hz is not None:
        meta.update(imu_rate_hz=f"{imu_rate_hz:g}", nav_rate_hz=f"{imu_rate_hz / stride:g}",
                    nav_stride=str(int(stride)))
    table = table.replace_schema_metadata(meta)
    with atomic_output(Path(path), "wb") as f:
        pq.write_table(table, f, compression="zstd", use_byte_stream_split=floats,
                       use_dictionary=[c for c in table.column_names if c not in floats])
    return Path(path)
