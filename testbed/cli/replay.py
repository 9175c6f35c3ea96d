"""``testbed replay LOG``: the navigator on a recorded flight log, scored against the log's
reference (the autopilot's own solution or a truth file)."""

from __future__ import annotations

import argparse
from pathlib import Path

from testbed.cli.base import EXIT_OK, int_arg, json_text, number_arg, out_dir, progress_bar
from testbed.errors import InputError


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed replay`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("replay", help="run the multiplatform INS on a recorded flight log (ArduPilot .bin, "
                                       "PX4 .ulg, KF-GINS, CSV/Parquet) and score it against the autopilot's "
                                       "own solution or a truth file")
    sp.add_argument("log", metavar="LOG", help="flight log: an ArduPilot .bin, a PX4 .ulg, a KF-GINS data set "
                                               "(directory or its IMU file), a directory of CSV/Parquet streams")
    sp.add_argument("--format", choices=("auto", "ardupilot", "ulog", "kfgins", "csv", "parquet"), default="auto",
                    help="log format (default auto: from the content)")
    grp = sp.add_mutually_exclusive_group()
    grp.add_argument("--imu-grade", metavar="GRADE",
                     help="the IMU's grade for the filters' noise and initial uncertainty (default consumer-mems)")
    grp.add_argument("--imu-prior", metavar="FILE", help="JSON/TOML file of ImuPrior fields (SI) instead of a grade")
    sp.add_argument("--imu-instance", metavar="N", type=int_arg(0, 15),
                    help="IMU instance (ArduPilot IMU I, PX4 vehicle_imu multi id; default the first healthy)")
    sp.add_argument("--reference", metavar="FILE",
                    help="truth table to score against (Parquet, CSV, KF-GINS .nav, run directory): takes "
                         "precedence over the log's own solution")
    sp.add_argument("--start", metavar="S", type=number_arg("S", 0, 1e7, unit=" s"),
                    help="use the log from S seconds after its first IMU sample")
    sp.add_argument("--end", metavar="S", type=number_arg("S", 0, 1e7, unit=" s"), help="... up to S seconds")
    sp.add_argument("--vehicle", choices=("fixed-wing", "multirotor"),
                    help="vehicle class (default: from the log; multirotor drops the zero-sideslip constraint)")
    sp.add_argument("--align", choices=("auto", "ground", "air", "in-motion"), default="auto",
                    help="alignment: auto (the navigator's ground or air alignment, else in-motion with the "
                         "log's own attitude), ground, air, in-motion")
    sp.add_argument("--initial-heading", metavar="DEG|log", type=_heading_arg,
                    help="in-motion alignment with this initial heading (deg from north; log: the autopilot's), "
                         "level from the accelerometers")
    sp.add_argument("--initial-attitude", metavar="R,P,Y", dest="initial_attitude",
                    type=_triple_arg("--initial-attitude", ((-180, 180), (-90, 90), (-360, 360))),
                    help="in-motion alignment from this attitude (roll, pitch, yaw in deg; replaces the log's "
                         "own and --initial-heading)")
    sp.add_argument("--initial-position", metavar="LAT,LON,ALT", dest="initial_position",
                    type=_triple_arg("--initial-position", ((-90, 90), (-180, 180), (-1000, 1e5))),
                    help="initial position (deg, deg, m ellipsoidal) for the in-motion alignment, e.g. of a "
                         "log without GNSS")
    sp.add_argument("--align-threshold", metavar="NAME=VALUE", action="append", type=_threshold_arg,
                    help="change an alignment limit (repeatable; SI units as named): min_static_s, "
                         "max_static_s, min_speed_mps, level_window_s, max_track_change_rad, heading_window_s, "
                         "min_heading_s, max_rate_radps, window_s, and the quiet-window tests "
                         "static.NAME / steady.NAME with NAME gyro_norm_radps, accel_norm_mps2 (the |f| - g "
                         "test), gyro_std_radps, accel_std_mps2, gyro_step_radps, accel_step_mps2")
    sp.add_argument("--mag", choices=("auto", "on", "off"), default="auto",
                    help="the log's magnetometer for the ekf's heading, with the World Magnetic Model's field at "
                         "the first fix and the log's date (auto, the default: when the log has one and it reads "
                         "the Earth's field within a factor 2; on: insist, a field off by more scaled to the "
                         "model's; off: never)")
    sp.add_argument("--mag-declination-deg", metavar="DEG", dest="mag_declination",
                    type=number_arg("DEG", -180, 180, unit=" deg"),
                    help="magnetic declination (deg, east positive) instead of the model's, e.g. the "
                         "autopilot's COMPASS_DEC")
    sp.add_argument("--gnss-latency-s", "--gnss-latency", metavar="S", dest="gnss_latency",
                    type=number_arg("S", 0, 2, unit=" s"),
                    help="the fixes are valid S seconds before they are logged (default: the log's, e.g. "
                         "EKF2_GPS_DELAY, GPA.lag; else 0)")
    sp.add_argument("--out", metavar="DIR", help="run directory (default runs/replay-<log name>)")
    sp.add_argument("--json", action="store_true", help="print score.json's object")
    return sp


def _heading_arg(text: str):
    """--initial-heading: "log" or a number of degrees, -360 <= DEG <= 360 (argparse type)."""
    return "log" if text == "log" else number_arg("DEG", -360, 360, field="--initial-heading")(text)


def _triple_arg(name: str, limits):
    """An argparse type: three comma-separated finite numbers within ``limits`` ((lo, hi) each)."""
    def parse(text: str):
        parts = text.split(",")
        if len(parts) != 3:
            raise argparse.ArgumentTypeError(f"{name}: {text!r} is not three comma-separated numbers "
                                             f"(allowed: e.g. {','.join(str(lo) for lo, _ in limits)})")
        return tuple(number_arg("X", lo, hi, field=name)(x) for x, (lo, hi) in zip(parts, limits))
    parse.__name__ = "numbers"
    return parse


def _threshold_arg(text: str):
    """--align-threshold NAME=VALUE (argparse type): (NAME, value); names and ranges are
    checked by testbed.replay.align_kwargs."""
    name, eq, value = text.partition("=")
    if not eq or not name:
        raise argparse.ArgumentTypeError(f"--align-threshold: {text!r} is not NAME=VALUE (allowed: e.g. "
                                         f"min_static_s=10, static.accel_norm_mps2=0.3)")
    return name.strip(), number_arg("VALUE", field=f"--align-threshold {name.strip()}")(value)


def cmd_replay(a) -> int:
    """Replay a recorded flight log through the navigator; print the table against its reference."""
    from testbed.replay import format_replay, replay_log, write_replay

    out = Path(a.out) if a.out else Path("runs") / f"replay-{Path(a.log).stem}"
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a directory (allowed: a new or existing directory)")
    out_dir(out.parent, "--out")
    heading = a.initial_heading
    r = replay_log(a.log, fmt=a.format, imu_grade=a.imu_grade, imu_prior=a.imu_prior,
                   imu_instance=a.imu_instance, reference=a.reference, start_s=a.start, end_s=a.end,
                   vehicle=a.vehicle, align=a.align, initial_heading_deg=heading,
                   gnss_latency_s=a.gnss_latency, align_thresholds=dict(a.align_threshold or ()),
                   initial_attitude_deg=a.initial_attitude, initial_position=a.initial_position,
                   mag=a.mag, mag_declination_deg=a.mag_declination,
                   progress=progress_bar(None, True, "replaying")[0])
    paths = write_replay(r, out)
    if a.json:
        print(json_text(r.score, indent=2))
        return EXIT_OK
    print(format_replay(r))
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK
