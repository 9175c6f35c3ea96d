"""``testbed run MISSION``: fly (cached), sense, navigate with every platform and the
master, score; print the per-mode error table (``testbed demo`` is this on the demo mission)."""

from __future__ import annotations

import argparse
from pathlib import Path

from testbed.cli.base import (EXIT_OK, all_platforms_arg, default_run_dir, json_text, out_dir, outage_args,
                              plot_format_arg, progress, seed_arg)
from testbed.errors import InputError


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed run`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("run", help="fly (cached), sense, navigate with every platform and the master, "
                                    "score; print the per-mode error table")
    sp.add_argument("mission", metavar="MISSION", help="mission file (TOML) or the name of a shipped mission, e.g. maneuvering")
    sp.add_argument("--aircraft", metavar="A", help="airframe (overrides the mission's): c172x, tb-uav, tb-aero")
    sp.add_argument("--imu", metavar="GRADE", default="book-mems",
                    help="IMU grade: book-mems (default), consumer-mems, industrial-mems, tactical, perfect, "
                         "or a .toml")
    sp.add_argument("--gnss", metavar="SPEC", default="single",
                    help="GNSS receiver: single (default), sbas, rtk, satellites, satellites-gps "
                         "(satellite level: pseudoranges, airframe masking, the receiver's own fix), or a .toml")
    sp.add_argument("--outage", metavar="START:DURATION", action="append",
                    help="GNSS outage, s (repeatable; added to the mission's [[gnss_outages]])")
    sp.add_argument("--seed", metavar="N", type=seed_arg, default=1,
                    help="run seed: sensors, and turbulence if the mission has any (default 1)")
    sp.add_argument("--out", metavar="DIR",
                    help="run directory (default runs/<mission>-<imu>-s<seed>)")
    sp.add_argument("--json", action="store_true", help="print score.json's object")
    sp.add_argument("--calibration", metavar="FILE",
                    help="factory calibration (testbed calibrate --out FILE, or a procedure name: "
                         "six-position, twelve-position, rate-table, full): the navigator "
                         "compensates the raw increments with it")
    sp.add_argument("--unit-seed", metavar="N", type=seed_arg,
                    help="the IMU part (its eq. 7.1 coefficients; default: the calibration's "
                         "part, else --seed)")
    sp.add_argument("--nav-rate", metavar="HZ",
                    help="rows per second of nav.parquet: the IMU rate divided by a whole number, or "
                         "full (every IMU row) (default 10, or the highest rate below it that divides "
                         "the IMU rate; the scores use the full-rate solution)")
    plot_format_arg(sp)
    all_platforms_arg(sp)
    sp.add_argument("--mag", action="store_true",
                    help="the aircraft carries a magnetometer (mag.parquet): the ekf takes heading "
                         "from it, with its hard iron as states, and gnss_damped and scalar from "
                         "the shared compass")
    sp.add_argument("--no-air-data", action="store_true",
                    help="the navigator leaves the airspeed stream unused (default: the ekf's "
                         "true-airspeed updates, once the wind is known)")
    sp.add_argument("--fault", metavar="KIND,key=value,...", action="append",
                    help="inject a fault (repeatable; added to the mission's [[faults]]): "
                         "gyro_step (axis x|y|z, size in bias instabilities, default 10; "
                         "target imu or a platform name), airspeed_frozen, mag_disturbance "
                         "(axis, size uT, default 20; needs --mag); each with start_s and "
                         "optional duration_s, e.g. gyro_step,axis=z,start_s=300")
    return sp


def _nav_rate_arg(text, mission: str, aircraft, imu: str):
    """--nav-rate HZ|full -> write_run's nav_rate_hz ("default" when not given), a rate checked
    against the run's IMU rate before anything is flown."""
    from testbed.pipeline import nav_stride
    if text is None or str(text).strip() == "full":
        return "default" if text is None else None
    try:
        rate = float(text)
    except ValueError:
        raise InputError(f"--nav-rate: {text!r} is not a rate (allowed: HZ, the IMU rate divided by a "
                         f"whole number, or full)") from None
    from testbed.flight.missions import load_mission
    from testbed.sensors.grades import load_grade
    imu_rate = load_grade(imu).output_rate_hz or load_mission(mission, aircraft).imu_rate_hz
    nav_stride(imu_rate, rate)
    return rate


def run_and_print(mission: str, aircraft, imu: str, gnss: str, outage, seed: int, out, as_json: bool,
                  calibration=None, unit_seed=None, nav_rate=None, plot_format: str = "png",
                  all_platforms: bool = False, mag: bool = False, air_data: bool = True,
                  faults=()) -> int:
    """Run ``mission`` (:func:`testbed.pipeline.run_mission`), write the run directory
    (``out``, default :func:`~testbed.cli.base.default_run_dir`) and print the per-mode table
    (``as_json``: score.json's object); the exit code."""
    from testbed.pipeline import run_mission, write_run
    from testbed.scoring import format_score
    from testbed.sensors.faults import parse_faults

    outages = outage_args(outage or [])
    nav_rate_hz = _nav_rate_arg(nav_rate, mission, aircraft, imu)
    out = Path(out) if out else default_run_dir(mission, imu, seed)
    r = run_mission(mission, aircraft=aircraft, imu=imu, gnss=gnss, outages=outages, seed=seed,
                    progress=progress(True),
                    calibration=calibration, unit_seed=unit_seed, mag=mag, air_data=air_data,
                    faults=parse_faults(list(faults or []), source="--fault"),
                    before_flight=lambda: out_dir(out, "--out"))
    paths = write_run(r, out, nav_rate_hz=nav_rate_hz, plot_format=plot_format, all_platforms=all_platforms)
    if as_json:
        print(json_text(r.score, indent=2))
        return EXIT_OK
    print(format_score(r.score))
    if r.config.calibration is not None:
        c = r.config.calibration
        n = sum(e.estimate is not None for e in c.coefficients.values())
        print(f"IMU part {r.sensor_errors['imu']['unit_seed']} compensated with its {c.procedure} "
              f"calibration ({n} of {len(c.coefficients)} eq. 7.1 coefficients estimated)")
    how = "from the truth cache" if r.from_cache else f"flown in {r.wall_s['fly']:.1f} s"
    print(f"truth {how}; navigated in {r.wall_s['navigate']:.1f} s"
          + (f"; platforms not available: {', '.join(r.skipped_platforms)}" if r.skipped_platforms else ""))
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK


def cmd_run(a) -> int:
    """Fly (cached), sense, navigate, score; print the per-mode table or the JSON."""
    return run_and_print(a.mission, a.aircraft, a.imu, a.gnss, a.outage, a.seed, a.out, a.json,
                         a.calibration, a.unit_seed, a.nav_rate, a.plot_format, a.all_platforms,
                         mag=getattr(a, "mag", False), air_data=not getattr(a, "no_air_data", False),
                         faults=getattr(a, "fault", None) or ())
