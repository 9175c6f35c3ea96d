"""Flight run directory: ``truth.parquet`` + ``run.json``.

A run directory holds

``truth.parquet``
    One row per IMU sample, columns exactly :data:`testbed.io.schema.TRUTH_COLS`
    (units in :data:`testbed.io.schema.TRUTH_UNITS`, also stored in the Parquet
    schema as field metadata ``{"unit": ...}``).  Float columns are float64,
    ``segment`` int64, ``mode`` a dictionary-encoded string whose dictionary is
    :data:`~testbed.io.schema.MODES` in order (so the dictionary codes are the
    mode's integer codes).
``run.json``
    The run's metadata dict (mission, aircraft, imu_rate_hz, seed, gps_week,
    gps_sow_s = GPS seconds of week at ``t_s = 0``, segments, tracking, ...).

Every file is written to a temporary file in the same directory and moved into
place with :func:`os.replace`, so a reader never sees a half-written file.

:func:`read_truth` validates what it reads and raises
:class:`testbed.errors.InputError` naming the file, the column and the time
(``t_s``) of the first bad sample.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from testbed import __version__
from testbed.errors import InputError, check_times
from testbed.io.schema import MODES, TRUTH_COLS, TRUTH_FLOAT_COLS, TRUTH_UNITS

TRUTH_FILE = "truth.parquet"
META_FILE = "run.json"

_INT_COLS = ["segment"]
_MODE_TYPE = pa.dictionary(pa.int8(), pa.string())


# ---------------------------------------------------------------------------
# atomic output
# ---------------------------------------------------------------------------

@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, mode: str = "wb") -> Iterator[Any]:
    """Open a temporary file next to ``path``; on success move it onto ``path``.

    Yields an open file object (``mode`` "wb" or "w"; text mode writes UTF-8
    with ``\\n`` line ends).  The data are flushed and fsync'ed before
    :func:`os.replace`; on an exception the temporary file is removed and
    ``path`` is left untouched.  The file gets mode 0666 minus the umask, as open() would.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        kw = {} if "b" in mode else {"encoding": "utf-8", "newline": "\n"}
        with os.fdopen(fd, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        # mkstemp creates 0600; give the result the permissions a plain open() would
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"run.json: cannot serialise {type(obj).__name__}")


def rate_divisor(run_rate_hz: float, rate_hz: float, option: str) -> int:
    """N with ``rate_hz`` = ``run_rate_hz`` / N (a whole number of a run's IMU samples per
    output sample); :class:`InputError` naming ``option`` and the allowed rates."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"{option}: {rate_hz:g} Hz is out of range (allowed: > 0 Hz)")
    d = run_rate_hz / rate_hz
    k = round(d)
    if k < 1 or abs(d - k) > 1e-6 * d:
        ok = ", ".join(f"{run_rate_hz / j:g}" for j in range(1, 11) if (run_rate_hz / j) == round(run_rate_hz / j, 3))
        raise InputError(f"{option}: {rate_hz:g} Hz is not the run's IMU rate {run_rate_hz:g} Hz divided by "
                         f"a whole number (allowed: e.g. {ok} Hz)")
    return int(k)


def nominal_imu_rate_hz(errors: dict, t_s) -> float:
    """A run's nominal IMU rate [Hz]: ``errors.json``'s ``imu.output_rate_hz`` (what the
    sensor model was set to; its timestamps may jitter), else that of the median interval of
    the sample times ``t_s`` [s]."""
    try:
        r = float(errors["imu"]["output_rate_hz"])
        if math.isfinite(r) and r > 0:
            return r
    except (KeyError, TypeError, ValueError):
        pass
    return round(1.0 / float(np.median(np.diff(np.asarray(t_s, dtype=float)))), 6)


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------

def _fmt_t(t: float) -> str:
    return f"t_s={t:.6f} s"


def _check_truth(df: pd.DataFrame, source: str, exc: type[Exception], columns=TRUTH_COLS) -> None:
    """Raise ``exc`` naming ``source``, the column and t_s of the first bad sample (of the
    truth ``columns``, which hold ``t_s``)."""
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise exc(f"{source}: missing column(s) {', '.join(missing)}")
    n = len(df)
    if n == 0:
        raise exc(f"{source}: no samples")
    t = np.asarray(df["t_s"], dtype=np.float64)

    # non-finite values in float columns: report the earliest bad row
    first_row, bad_cols = n, []
    for c in (c for c in TRUTH_FLOAT_COLS if c in columns):
        try:
            x = np.asarray(df[c], dtype=np.float64)
        except (TypeError, ValueError):
            raise exc(f"{source}: column {c} is not numeric (dtype {df[c].dtype})") from None
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            k = int(bad[0])
            if k < first_row:
                first_row, bad_cols = k, [c]
            elif k == first_row:
                bad_cols.append(c)
    if bad_cols:
        k = first_row
        val = np.asarray(df[bad_cols[0]], dtype=np.float64)[k]
        where = _fmt_t(t[k]) if np.isfinite(t[k]) else (
            f"t_s=nan (after {_fmt_t(t[k - 1])})" if k > 0 else "t_s=nan (first sample)")
        raise exc(f"{source}: column {', '.join(bad_cols)} is {val} at {where}, row {k}")

    check_times(t, source, min_rows=0, exc=exc)

    if "segment" in columns and not pd.api.types.is_integer_dtype(df["segment"].dtype):
        raise exc(f"{source}: column segment must be integer, got dtype {df['segment'].dtype}")

    if "mode" not in columns or _mode_codes(df["mode"]) is not None:          # a categorical of known labels, none missing
        return
    mode = df["mode"].astype("object").to_numpy()
    bad = np.flatnonzero(~np.isin(mode, np.array(MODES, dtype=object)))
    if bad.size:
        k = int(bad[0])
        raise exc(f"{source}: column mode has unknown value {mode[k]!r} at {_fmt_t(t[k])}, "
                  f"row {k} (allowed: {', '.join(MODES)})")


# ---------------------------------------------------------------------------
# truth table <-> Arrow
# ---------------------------------------------------------------------------

def _field(name: str, typ: pa.DataType) -> pa.Field:
    return pa.field(name, typ, nullable=False, metadata={"unit": TRUTH_UNITS[name]})


def truth_schema() -> pa.Schema:
    """Arrow schema of ``truth.parquet`` (units as field metadata ``{"unit": ...}``)."""
    fields = [_field(c, pa.float64()) for c in TRUTH_FLOAT_COLS]
    fields += [_field("segment", pa.int64()), _field("mode", _MODE_TYPE)]
    return pa.schema(fields, metadata={"testbed.table": "truth",
                                       "testbed.version": __version__})


def _to_table(df: pd.DataFrame) -> pa.Table:
    schema = truth_schema()
    arrays = [pa.array(np.asarray(df[c], dtype=np.float64), type=pa.float64())
              for c in TRUTH_FLOAT_COLS]
    arrays.append(pa.array(np.asarray(df["segment"], dtype=np.int64), type=pa.int64()))
    codes = _mode_codes(df["mode"])
    if codes is None:
        codes = pd.Categorical(df["mode"].astype("object"), categories=list(MODES)).codes
    arrays.append(pa.DictionaryArray.from_arrays(
        pa.array(codes.astype(np.int8), type=pa.int8()), pa.array(list(MODES), type=pa.string())))
    return pa.Table.from_arrays(arrays, schema=schema)


def _from_table(table: pa.Table) -> pd.DataFrame:
    cols: dict[str, Any] = {}
    for c in TRUTH_FLOAT_COLS:
        cols[c] = table.column(c).to_numpy()
    cols["segment"] = table.column("segment").to_numpy()
    mode = table.column("mode")
    if pa.types.is_dictionary(mode.type):
        mode = mode.cast(pa.string())
    # object array here; read_truth makes it Categorical(MODES) once the values are checked
    cols["mode"] = np.asarray(mode.to_numpy(zero_copy_only=False), dtype=object)
    df = pd.DataFrame(cols)
    # float columns as float64, segment as int64 (lossless for any numeric file type)
    for c in TRUTH_FLOAT_COLS:
        if df[c].dtype != np.float64:
            df[c] = df[c].astype(np.float64)
    if pd.api.types.is_integer_dtype(df["segment"].dtype):
        df["segment"] = df["segment"].astype(np.int64)
    return df


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------

def read_meta(run_dir: str | os.PathLike) -> dict:
    """Read ``run_dir/run.json`` (a dict); :class:`InputError` if absent or invalid."""
    path = Path(run_dir) / META_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: not found (is {run_dir} a run directory?)") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read file: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a UTF-8 text file: {e}") from None
    try:
        meta = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise InputError(f"{path}: invalid JSON: {e}") from None
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    return meta


def read_truth(run_dir: str | os.PathLike, columns=None) -> tuple[pd.DataFrame, dict]:
    """Read and validate a run directory's truth table and metadata.

    Returns ``(df, meta)``: ``df`` has the columns of
    :data:`~testbed.io.schema.TRUTH_COLS` in that order (SI units as in
    :data:`~testbed.io.schema.TRUTH_UNITS`; floats float64, ``segment`` int64,
    ``mode`` a pandas Categorical with categories ``MODES``) and a RangeIndex;
    ``meta`` is the ``run.json`` dict.

    Raises :class:`testbed.errors.InputError` (naming the file, the column and
    the ``t_s`` of the first bad sample) on a missing file or column, a
    non-finite value in a float column, a ``t_s`` that does not strictly
    increase, a non-integer ``segment`` or a ``mode`` not in ``MODES``.

    ``columns``: only these of :data:`~testbed.io.schema.TRUTH_COLS` (in
    TRUTH_COLS order, ``t_s`` always), checked as above; the others are not read.
    """
    want = list(TRUTH_COLS) if columns is None else [c for c in TRUTH_COLS if c in set(columns) | {"t_s"}]
    if columns is not None and set(columns) - set(TRUTH_COLS):
        raise ValueError(f"read_truth: columns not in TRUTH_COLS: {sorted(set(columns) - set(TRUTH_COLS))}")
    run_dir = Path(run_dir)
    path = run_dir / TRUTH_FILE
    if not path.is_file():
        raise InputError(f"{path}: not found (is {run_dir} a run directory?)")
    try:
        pf = pq.ParquetFile(path)
        names = pf.schema_arrow.names
        missing = [c for c in TRUTH_COLS if c not in names]
        if missing:
            raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
        df = _read_stored(pf, want)
        table = pf.read(columns=TRUTH_COLS) if df is None else None
    except InputError:
        raise
    except (pa.ArrowException, OSError) as e:
        raise InputError(f"{path}: cannot read Parquet file: {e}") from None
    if df is not None:
        _check_truth(df, str(path), InputError, want)
        return df, read_meta(run_dir)
    for c in TRUTH_COLS:
        if table.column(c).null_count:
            k = int(np.flatnonzero(table.column(c).is_null().to_numpy(zero_copy_only=False))[0])
            t = table.column("t_s").to_numpy(zero_copy_only=False)[k]
            raise InputError(f"{path}: column {c} is null at {_fmt_t(float(t))}, row {k}")
    try:
        df = _from_table(table)
    except (pa.ArrowException, TypeError, ValueError) as e:
        raise InputError(f"{path}: cannot convert column types: {e}") from None
    _check_truth(df, str(path), InputError)
    df["mode"] = pd.Categorical(df["mode"], categories=list(MODES))
    return (df if columns is None else df[want]), read_meta(run_dir)


def _read_stored(pf: pq.ParquetFile, columns=TRUTH_COLS) -> pd.DataFrame | None:
    """The truth table of a file in the types :func:`write_truth` writes, read column by
    column (each column's Arrow memory is released before the next is read, so a long
    flight's table is in memory about once, not as Arrow table, arrays and frame at once);
    None for a file with other types or a null (the general path converts and reports)."""
    sch = pf.schema_arrow
    if (any(sch.field(c).type != pa.float64() for c in TRUTH_FLOAT_COLS)
            or sch.field("segment").type != pa.int64()):
        return None
    mt = sch.field("mode").type
    if not (pa.types.is_dictionary(mt) and pa.types.is_string(mt.value_type)):
        return None
    cols: dict[str, Any] = {}
    for c in columns:
        col = pf.read(columns=[c]).column(0)
        if col.null_count:
            return None
        if c == "mode":
            codes = []
            for chunk in col.chunks:
                names = chunk.dictionary.to_pylist()
                if not all(v in MODES for v in names):
                    return None            # an unknown label: the general path names it
                lut = np.array([MODES.index(v) for v in names] or [0], dtype=np.int8)
                codes.append(lut[chunk.indices.to_numpy(zero_copy_only=False)])
            codes = np.concatenate(codes) if codes else np.zeros(0, np.int8)
            cols[c] = pd.Categorical.from_codes(codes, categories=list(MODES))
        else:
            x = col.to_numpy()
            cols[c] = x if x.flags.writeable else x.copy()     # a frame whose values can be set
        del col
    return pd.DataFrame(cols, copy=False)


def _is_stored_form(df: pd.DataFrame) -> bool:
    """Whether ``df`` already has exactly the columns, types and index of :func:`read_truth`."""
    if list(df.columns) != list(TRUTH_COLS) or not (isinstance(df.index, pd.RangeIndex)
                                                     and df.index.start == 0 and df.index.step == 1):
        return False
    mode = df["mode"].dtype
    return (all(df[c].dtype == np.float64 for c in TRUTH_FLOAT_COLS) and df["segment"].dtype == np.int64
            and isinstance(mode, pd.CategoricalDtype) and list(mode.categories) == list(MODES)
            and not mode.ordered)


def _mode_codes(mode: pd.Series) -> np.ndarray | None:
    """int8 codes into :data:`MODES` of a categorical mode column over MODES labels with no
    missing row, without a string per row (None: not such a column)."""
    if not isinstance(mode.dtype, pd.CategoricalDtype):
        return None
    cats = list(mode.cat.categories)
    if not all(isinstance(c, str) and c in MODES for c in cats):
        return None
    codes = mode.cat.codes.to_numpy()
    if codes.size and codes.min() < 0:
        return None
    return np.array([MODES.index(c) for c in cats] or [0], dtype=np.int8)[codes]


def as_stored_truth(df: pd.DataFrame, copy: bool = True) -> pd.DataFrame:
    """``df`` exactly as :func:`read_truth` would return it after :func:`write_truth` (the
    same column types: ``mode`` Categorical over ``MODES``, ...), so that a freshly flown
    truth and a cached one are the same table and nothing downstream can tell them apart.

    A frame already in that form (a flight's: :func:`testbed.flight.fly.fly` builds it so) is
    returned as it is with ``copy`` False, else copied; any other is converted."""
    if _is_stored_form(df):
        return df.copy() if copy else df
    out = _from_table(_to_table(df[list(TRUTH_COLS)]))
    out["mode"] = pd.Categorical(out["mode"], categories=list(MODES))
    return out


def write_truth(run_dir: str | os.PathLike, df: pd.DataFrame, meta: dict) -> Path:
    """Write ``df`` to ``run_dir/truth.parquet`` and ``meta`` to ``run_dir/run.json``.

    ``df`` must hold every column of :data:`~testbed.io.schema.TRUTH_COLS`
    (SI units, see :data:`~testbed.io.schema.TRUTH_UNITS`; ``mode`` strings
    from ``MODES``, ``segment`` integers); the same checks as
    :func:`read_truth` apply (``ValueError`` here), so whatever is written can
    be read back.  Extra columns are refused (add them to the schema first).
    Both files are written atomically; the directory is created if needed.
    Returns the Parquet path.
    """
    run_dir = Path(run_dir)
    path = run_dir / TRUTH_FILE
    extra = [c for c in df.columns if c not in TRUTH_COLS]
    if extra:
        raise ValueError(f"{path}: columns not in testbed.io.schema.TRUTH_COLS: {', '.join(map(str, extra))}")
    _check_truth(df, str(path), ValueError)
    if not isinstance(meta, dict):
        raise ValueError(f"{run_dir / META_FILE}: meta must be a dict, got {type(meta).__name__}")
    table = _to_table(df)
    meta_text = json.dumps(meta, indent=2, default=_json_default) + "\n"
    run_dir.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, "wb") as f:
        pq.write_table(table, f, compression="zstd")
    with atomic_output(run_dir / META_FILE, "w") as f:
        f.write(meta_text)
    return path
