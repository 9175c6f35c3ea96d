"""``testbed sense RUN_DIR --imu GRADE``: corrupt a run's truth into the sensor streams."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from testbed.cli.base import EXIT_OK, MAX_LEVER_ARM_M, number_arg, out_dir, outage_args, seed_arg
from testbed.errors import InputError


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed sense`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("sense", help="corrupt a run's truth into IMU, GNSS, baro and airspeed streams")
    sp.add_argument("run_dir", metavar="RUN_DIR", help="run directory with truth.parquet (from testbed fly)")
    sp.add_argument("--imu", metavar="GRADE", required=True,
                    help="IMU grade: book-mems, consumer-mems, industrial-mems, tactical, perfect, or a .toml")
    sp.add_argument("--gnss", metavar="SPEC", default="single",
                    help="GNSS receiver: single (default, as testbed run), sbas, rtk, satellites, satellites-gps "
                         "(satellite level: pseudoranges, masking, the receiver's own fix), or a .toml")
    sp.add_argument("--seed", metavar="N", type=seed_arg, default=1, help="sensor seed (default 1, as testbed run)")
    sp.add_argument("--outage", metavar="START:DURATION", action="append",
                    help="GNSS outage, s (repeatable; added to the mission's [[gnss_outages]])")
    sp.add_argument("--imu-rate", metavar="HZ", type=number_arg("HZ", 0, 1000, lo_open=True, unit=" Hz"),
                    help="IMU output rate, 0 < HZ <= 1000 (divides the truth rate)")
    sp.add_argument("--mag", action="store_true", help="also simulate a magnetometer (mag.parquet)")
    sp.add_argument("--lever-arm", metavar="X,Y,Z", help="IMU position from the CG, body FRD, m")
    sp.add_argument("--disable", metavar="TERM", action="append",
                    help="switch one IMU error term off (repeatable): bias_fixed, scale_factor, "
                         "misalignment, g_misalignment, bias_rtr, bias_instability, random_walk, "
                         "rate_random_walk, quantization, saturation, lever_arm, jitter; "
                         "prefix gyro. or accel. for one sensor")
    sp.add_argument("--unit-seed", metavar="N", type=seed_arg,
                    help="seed of the part's eq. 7.1 coefficients (default: --seed)")
    sp.add_argument("--out", metavar="DIR", help="output directory (default: RUN_DIR)")
    return sp


def _vector3(text: str | None, option: str) -> tuple[float, float, float]:
    if text is None:
        return (0.0, 0.0, 0.0)
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    lim = MAX_LEVER_ARM_M
    if len(v) != 3:
        raise InputError(f"{option}: {text!r} is not a vector (allowed: X,Y,Z in m, body FRD)")
    if not all(math.isfinite(x) and abs(x) <= lim for x in v):
        raise InputError(f"{option}: {text!r} is out of range (allowed: X,Y,Z in m, body FRD, "
                         f"each finite and within +-{lim:g} m)")
    return v


def cmd_sense(a) -> int:
    from testbed.io.rundir import read_truth
    from testbed.sensors.gnss import check_outages
    from testbed.sensors.grades import load_grade
    from testbed.sensors.mag import MagSpec
    from testbed.sensors.sense import SensorSuite, gnss_spec, sense, write_streams

    truth, meta = read_truth(a.run_dir)
    t_span = (float(truth["t_s"].iloc[0]), float(truth["t_s"].iloc[-1]))
    outages = list(check_outages(outage_args(a.outage or []), *t_span, source="--outage"))
    mission_path = meta.get("mission_path")
    if isinstance(mission_path, str) and mission_path and Path(mission_path).is_file():
        from testbed.flight.missions import load_mission
        m = load_mission(mission_path, meta.get("aircraft") if isinstance(meta.get("aircraft"), str) else None)
        outages += list(check_outages(m.gnss_outages, *t_span, source=f"{mission_path}: gnss_outages"))
    spec = gnss_spec(a.gnss)
    sat_ctx = {}
    if getattr(spec, "kind", None) == "satellites":
        from testbed.sensors.gnss_sat.spec import load_antenna
        ac = meta.get("aircraft") if isinstance(meta.get("aircraft"), str) else None
        sat_ctx = {"gnss_antenna": load_antenna(ac), "gps_week": int(meta.get("gps_week", 2400)),
                   "gps_sow_s": float(meta.get("gps_sow_s", 302400.0))}
    suite = SensorSuite(imu=load_grade(a.imu), gnss=spec,
                        mag=MagSpec() if a.mag else None, imu_output_rate_hz=a.imu_rate,
                        imu_lever_arm_b_m=_vector3(a.lever_arm, "--lever-arm"),
                        imu_disabled=tuple(a.disable or ()), imu_unit_seed=a.unit_seed, **sat_ctx)
    out = out_dir(a.out or a.run_dir, "--out" if a.out else "RUN_DIR")
    streams, errors = sense(truth, suite, seed=a.seed, outages=outages)
    errors["run_dir"] = str(a.run_dir)
    paths = write_streams(out, streams, errors)
    g = streams["gnss"]
    n_fix = int((g["fix_type"] > 0).sum())
    sat = errors["imu"]["saturated_samples"]
    print(f"sensed {meta['mission']} on {meta['aircraft']} ({len(truth)} truth samples) with "
          f"IMU {suite.imu.name} at {errors['imu']['output_rate_hz']:g} Hz, GNSS {a.gnss} at "
          f"{suite.gnss.rate_hz:g} Hz (seed {a.seed})")
    print(f"  GNSS: {n_fix} fixes of {len(g)} epochs; outages "
          + (", ".join(f"{s:g}+{d:g} s" for s, d in g.attrs.get("outages", [])) or "none"))
    print(f"  IMU saturated samples: gyro {sat['gyro']}, accel {sat['accel']}")
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK
