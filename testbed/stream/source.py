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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.errors import InputError

#: Files a run directory must hold for the stream (``testbed run MISSION --out DIR``).
REQUIRED_FILES = ("truth.parquet", "run.json", "nav.parquet", "imu.parquet", "gnss.parquet",
                  "baro.parquet", "airspeed.parquet")
_COLUMNS = {
    "imu.parquet": ("t_s", "dthx_rad", "dthy_rad", "dthz_rad", "dvx_mps", "dvy_mps", "dvz_mps"),
    "gnss.parquet": ("t_s", "lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps",
                     "fix_type", "num_sats", "hdop", "vdop", "sigma_n_m", "sigma_e_m", "sigma_d_m"),
    "baro.parquet": ("t_s", "baro_alt_m", "pressure_pa"),
    "airspeed.parquet": ("t_s", "tas_mps"),
    "mag.parquet": ("t_s", "mx_uT", "my_uT", "mz_uT"),
}
#: Per-platform columns of nav.parquet the stream uses (``<platform>.<col>``).
NAV_COLS = ("lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps", "qw", "qx", "qy", "qz",
            "roll_rad", "pitch_rad", "yaw_rad")


@dataclass
class RunData:
    """A run directory's tables (SI units, as written by the pipeline)."""
    run_dir: Path
    truth: pd.DataFrame
    meta: dict                 # run.json
    nav: pd.DataFrame          # nav.parquet
    nav_meta: dict             # nav.parquet schema metadata (mission, imu, gnss, seed, row0)
    imu: pd.DataFrame
    gnss: pd.DataFrame
    baro: pd.DataFrame
    airspeed: pd.DataFrame
    mag: pd.DataFrame | None   # mag.parquet when the run was sensed with a magnetometer
    errors: dict               # errors.json ({} when absent)
    platforms: tuple           # solutions in nav.parquet, master first when present
    nav_stride: int = 1        # IMU samples per nav.parquet row (its schema's nav_stride)
    truth_name: str = "truth"  # vehicle 2's name: "truth", or a replay's reference
    mav_type: int = 1          # HEARTBEAT type: MAV_TYPE_FIXED_WING (a replayed multirotor: QUADROTOR, 2)

    @property
    def imu_rate_hz(self) -> float:
        """The IMU's nominal output rate [Hz] (:func:`testbed.io.rundir.nominal_imu_rate_hz`)."""
        from testbed.io.rundir import nominal_imu_rate_hz
        return nominal_imu_rate_hz(self.errors, self.imu["t_s"].to_numpy(float))


def _parquet(path: Path, columns=None) -> pd.DataFrame:
    import pyarrow as pa
    try:
        df = pd.read_parquet(path)
    except (OSError, pa.ArrowException, ValueError) as e:
        raise InputError(f"{path}: cannot read Parquet file: {e}") from None
    missing = [c for c in (columns or ()) if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    return df


def load_run(run_dir) -> RunData:
    """Read a run directory (or a replay directory) for streaming; :class:`InputError`
    naming what is missing."""
    from testbed.io.rundir import read_truth
    from testbed.stream.replay_dir import is_replay_dir, load_replay_dir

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
    nav = _parquet(d / "nav.parquet", ["t_s"])
    nav_meta = nav_metadata(d / "nav.parquet")
    tables = {f: _parquet(d / f, _COLUMNS[f]) for f in ("imu.parquet", "gnss.parquet",
                                                        "baro.parquet", "airspeed.parquet")}
    mag = _parquet(d / "mag.parquet", _COLUMNS["mag.parquet"]) if (d / "mag.parquet").is_file() else None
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


def nav_metadata(path: Path) -> dict:
    """nav.parquet's schema metadata (mission, imu, gnss, seed, nav_stride, ...) as text."""
    import pyarrow.parquet as pq
    try:
        raw = pq.read_schema(path).metadata or {}
    except OSError as e:
        raise InputError(f"{path}: cannot read its schema: {e}") from None
    return {k.decode(): v.decode() for k, v in raw.items() if not k.startswith(b"pandas")}


def check_nav(d: Path, nav: pd.DataFrame, nav_meta: dict, imu: pd.DataFrame) -> tuple[tuple, int]:
    """(platforms, nav stride) of nav.parquet, checked against imu.parquet: one row per
    stride IMU samples from the first, every platform's columns, a master solution."""
    ti, tn = imu["t_s"].to_numpy(float), nav["t_s"].to_numpy(float)
    if len(ti) < 2 or not np.all(np.diff(ti) > 0):
        raise InputError(f"{d / 'imu.parquet'}: column t_s needs two or more increasing times")
    stride = _nav_stride(d / "nav.parquet", nav_meta)
    if len(tn) != len(ti[::stride]) or not np.array_equal(tn, ti[::stride]):
        every = "one row per IMU sample" if stride == 1 else f"one row per {stride} IMU samples (its nav_stride)"
        raise InputError(f"{d / 'nav.parquet'}: t_s is not the IMU's ({len(tn)} rows, imu.parquet "
                         f"has {len(ti)}): the navigation solution must be {every}, from the first")
    names = [c[: -len(".lat_rad")] for c in nav.columns if c.endswith(".lat_rad")]
    platforms = tuple(sorted(names, key=lambda p: (p != "master", names.index(p))))
    for p in platforms:
        cols = [f"{p}.{c}" for c in NAV_COLS if f"{p}.{c}" not in nav.columns]
        if cols:
            raise InputError(f"{d / 'nav.parquet'}: missing column(s) {', '.join(cols)}")
    if "master" not in platforms:
        raise InputError(f"{d / 'nav.parquet'}: no master solution (columns master.lat_rad, ...): "
                         f"the stream's vehicle 1 is the master filter")
    return platforms, stride


def _nav_stride(path: Path, nav_meta: dict) -> int:
    """IMU samples per row of ``nav.parquet`` from its schema metadata (1 when it has none:
    a file written before the rate was recorded holds every row)."""
    text = nav_meta.get("nav_stride", "1")
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise InputError(f"{path}: schema metadata nav_stride: {text!r} is not a whole number of IMU "
                         f"samples per row (allowed: 1, 2, ...)")
    return k
