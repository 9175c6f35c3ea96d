"""``testbed allan GRADE``: the Allan deviation of a static IMU of a grade, measured against
its spec."""

from __future__ import annotations

import argparse

from testbed.cli.base import EXIT_OK, json_text, number_arg, out_dir, plot_format_arg, seed_arg


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed allan`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("allan", help="Allan deviation of a static IMU of a grade, measured against its spec")
    sp.add_argument("grade", metavar="GRADE", help="IMU grade (book-mems, consumer-mems, industrial-mems, "
                    "tactical, perfect) or a grade .toml file")
    sp.add_argument("--hours", type=number_arg("hours", 0.01, 48), default=2.0,
                    help="static record length, 0.01..48 h (default 2)")
    sp.add_argument("--seed", metavar="N", type=seed_arg, default=1,
                    help="sensor seed (default 1, as testbed run and sense)")
    sp.add_argument("--out", metavar="DIR", default="runs/allan", help="output directory (default runs/allan)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    plot_format_arg(sp)
    return sp


def cmd_allan(a) -> int:
    from testbed.io.rundir import atomic_output
    from testbed.sensors.allan import plot_allan
    from testbed.sensors.allan_check import allan_check, format_checks
    from testbed.sensors.grades import load_grade

    grade = load_grade(a.grade)
    out = out_dir(a.out, "--out")
    r = allan_check(grade, hours=a.hours, seed=a.seed)
    with atomic_output(out / "imu.parquet", "wb") as f:
        r["imu"].to_parquet(f, index=False)
    curves = {}
    for sensor in ("gyro", "accel"):
        taus, adev = r["curves"][sensor]
        for k, ax in enumerate("xyz"):
            curves[f"{sensor} {ax}"] = (taus, adev[:, k])
    specs = {s: {"N": getattr(grade, s).random_walk, "B": getattr(grade, s).bias_instability,
                 "K": getattr(grade, s).rate_random_walk} for s in ("gyro", "accel")}
    plot_allan(curves, specs, out / f"allan.{a.plot_format}",
               title=f"Allan deviation, static {grade.name} IMU, {a.hours:g} h (seed {a.seed})")
    if a.json:
        print(json_text({k: r[k] for k in ("grade", "hours", "seed", "rate_hz", "checks")}, indent=2))
    else:
        print(format_checks(r))
        print(f"\nwrote {out / f'allan.{a.plot_format}'}, {out / 'imu.parquet'}")
    return EXIT_OK
