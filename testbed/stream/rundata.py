"""A run directory's tables as the stream reads them (:class:`RunData`), and their checks:
Parquet files read with the columns the stream needs, nav.parquet checked against the IMU's
rows.  Both kinds of source use them: a run directory (:mod:`testbed.stream.source`) and a
replay directory (:mod:`testbed.stream.replay_dir`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from testbed.errors import InputError, check_times

#: The columns the stream needs of each table of a run directory.
COLUMNS = {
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


def read_parquet(path: Path, columns=None) -> pd.DataFrame:
    """A Parquet table of a run directory; InputError when it cannot be read or lacks one of
    ``columns``."""
    import pyarrow as pa
    try:
        df = pd.read_parquet(path)
    except (OSError, pa.ArrowException, ValueError) as e:
        raise InputError(f"{path}: cannot read Parquet file: {e}") from None
    missing = [c for c in (columns or ()) if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    return df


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
    check_times(ti, str(d / "imu.parquet"))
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
