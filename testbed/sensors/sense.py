"""The sensor stage: a truth table -> IMU, GNSS, baro, airspeed (and magnetometer) streams.

One seed drives the whole stage: each sensor gets its own child of
``SeedSequence(seed)`` (the IMU its run and unit streams), so changing one sensor's
spec never changes another's realization, and the same truth + specs + seed give
bit-identical streams in any process.

Files written by :func:`write_streams` (``testbed sense``): ``imu.parquet``,
``gnss.parquet``, ``baro.parquet``, ``airspeed.parquet`` (``mag.parquet`` with a
magnetometer), ``imu_bias.parquet`` (the realized IMU bias per sample, for scoring
bias estimates) and ``errors.json`` (every realized error parameter).  With a satellite-level
GNSS spec (``satellites``, :mod:`testbed.sensors.gnss_sat`) also ``gnss_obs.parquet``, the
per-satellite observations (:mod:`testbed.io.gnss_obs`); ``gnss.parquet`` is then the
receiver's own solution.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from testbed.errors import InputError
from testbed.sensors.airspeed import AirspeedSpec, simulate_airspeed
from testbed.sensors.baro import BaroSpec, simulate_baro
from testbed.sensors.gnss import GNSS_SPECS, GnssSpec, simulate_gnss
from testbed.sensors.grades import Grade
from testbed.sensors.imu import simulate_imu
from testbed.sensors.mag import MagSpec, simulate_mag

_CHILD = {"gnss": 10, "baro": 11, "airspeed": 12, "mag": 13}


@dataclass
class SensorSuite:
    """What the aircraft carries.  ``mag`` None: no magnetometer."""
    imu: Grade
    gnss: GnssSpec = field(default_factory=lambda: GNSS_SPECS["sbas"])
    baro: BaroSpec = field(default_factory=BaroSpec)
    airspeed: AirspeedSpec = field(default_factory=AirspeedSpec)
    mag: MagSpec | None = None
    imu_lever_arm_b_m: tuple = (0.0, 0.0, 0.0)
    imu_output_rate_hz: float | None = None
    imu_disabled: tuple = ()            # IMU terms switched off (testbed.sensors.imu.TERMS)
    imu_unit_seed: int | None = None    # the part's eq. 7.1 coefficients (default: the seed)
    # satellite-level GNSS only: the airframe's antenna (gnss_sat.AntennaSpec; None: at the IMU)
    # and the mission's GPS time of t_s = 0
    gnss_antenna: object | None = None
    gps_week: int = 2400
    gps_sow_s: float = 302400.0
    #: injected faults (:class:`testbed.sensors.faults.Fault`); those on a platform
    #: (``target`` not ``imu``) are the navigator's to apply, not the sensors'
    faults: tuple = ()


def gnss_spec(name_or_path: str):
    """A named GNSS receiver (``sbas``, ``single``, ``rtk``; the satellite-level ``satellites``,
    ``satellites-gps``) or a TOML file with its fields (``preset = "satellites"``: a
    :class:`~testbed.sensors.gnss_sat.spec.SatGnssSpec`, else a :class:`GnssSpec`)."""
    from testbed.sensors.gnss_sat.spec import SAT_SPECS, SatGnssSpec
    if name_or_path in GNSS_SPECS:
        return GNSS_SPECS[name_or_path]
    if name_or_path in SAT_SPECS:
        return SAT_SPECS[name_or_path]
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.is_file():
        from testbed.tomlcheck import read_top
        raw = read_top(p).raw
        if raw.get("preset") in SAT_SPECS:
            return SatGnssSpec.from_dict(raw, source=str(p))
        return GnssSpec.from_dict(raw, source=str(p))
    raise InputError(f"unknown GNSS spec '{name_or_path}' (allowed: {', '.join([*GNSS_SPECS, *SAT_SPECS])}, "
                     f"or a path to a .toml file with GnssSpec fields)")


def _rng(seed: int, sensor: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(_CHILD[sensor],)))


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def sense(truth, suite: SensorSuite, seed: int = 0, outages=()) -> tuple[dict, dict]:
    """Simulate every sensor of ``suite`` on ``truth``.

    Returns (streams: {"imu", "imu_bias", "gnss", "baro", "airspeed"[, "mag"]} DataFrames,
    errors: JSON-ready dict of every realized error parameter; ``errors["faults"]`` the
    sensor faults injected, when any).  The faults never change a draw: a run with a fault
    and one without share every other error's realization.
    """
    from testbed.sensors.faults import apply_stream_faults, gyro_steps
    imu = simulate_imu(truth, suite.imu, seed=seed, unit_seed=suite.imu_unit_seed,
                       lever_arm_b_m=suite.imu_lever_arm_b_m, output_rate_hz=suite.imu_output_rate_hz,
                       disabled=suite.imu_disabled,
                       gyro_steps=gyro_steps(suite.faults, suite.imu.gyro.bias_instability))
    streams = {"imu": imu.imu, "imu_bias": imu.bias}
    if getattr(suite.gnss, "kind", None) == "satellites":
        from testbed.sensors.gnss_sat import simulate_satellite_gnss
        gnss, streams["gnss_obs"] = simulate_satellite_gnss(
            truth, suite.gnss, _rng(seed, "gnss"), outages=outages, antenna=suite.gnss_antenna,
            gps_week=suite.gps_week, gps_sow_s=suite.gps_sow_s)
    else:
        gnss = simulate_gnss(truth, suite.gnss, _rng(seed, "gnss"), outages=outages)
    streams["gnss"] = gnss
    streams["baro"] = simulate_baro(truth, suite.baro, _rng(seed, "baro"))
    streams["airspeed"] = simulate_airspeed(truth, suite.airspeed, _rng(seed, "airspeed"))
    errors = {"seed": int(seed), "imu": imu.errors,
              "gnss": {"spec": asdict(suite.gnss), **dict(gnss.attrs)},
              "baro": {"spec": asdict(suite.baro), **dict(streams["baro"].attrs)},
              "airspeed": {"spec": asdict(suite.airspeed), **dict(streams["airspeed"].attrs)}}
    if suite.mag is not None:
        streams["mag"] = simulate_mag(truth, suite.mag, _rng(seed, "mag"))
        errors["mag"] = {"spec": asdict(suite.mag), **dict(streams["mag"].attrs)}
    sensor_faults = [f for f in suite.faults if f.target == "imu"]
    if sensor_faults:
        recs = apply_stream_faults(streams, sensor_faults)
        steps = [f.record() for f in sensor_faults if f.kind == "gyro_step"]
        errors["faults"] = steps + recs
    return streams, _jsonable(errors)


def write_streams(out_dir: Path, streams: dict, errors: dict) -> list[Path]:
    """Write each stream as ``<name>.parquet`` and ``errors.json`` (atomically)."""
    from testbed.io.rundir import atomic_output

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, df in streams.items():
        p = out_dir / f"{name}.parquet"
        df = df.copy(deep=False)     # the same data, without the attrs (pandas would store them)
        df.attrs = {}
        with atomic_output(p, "wb") as f:
            df.to_parquet(f, index=False)
        paths.append(p)
    p = out_dir / "errors.json"
    with atomic_output(p, "w") as f:
        json.dump(errors, f, indent=1)
    paths.append(p)
    return paths
