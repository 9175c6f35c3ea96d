"""``testbed calibrate GRADE [--procedure P] [--seed N] [--out FILE] [--json]``.

Simulates a factory calibration of one part of an IMU grade and prints, per eq. 7.1
coefficient, the part's true (repeatable) value, the estimate, its sigma and the residual;
``--out`` writes the calibration file (:mod:`testbed.calibration.calfile`) that the
compensation reads.
"""

from __future__ import annotations

import argparse
import json
import math

from testbed.calibration.table import PROCEDURES
from testbed.cli.base import EXIT_OK, out_file
from testbed.earth import G0_MPS2
from testbed.errors import InputError
from testbed.sensors.grades import load_grade
from testbed.tomlcheck import MAX_SEED

#: Printed units per coefficient kind: (label, factor from SI).
_SHOW = {"accel bias": ("mg", 1e3 / G0_MPS2), "gyro bias": ("deg/h", 180.0 / math.pi * 3600.0),
         "scale_factor": ("ppm", 1e6), "misalignment": ("mrad", 1e3),
         "g_sensitivity": ("mrad/g", 1e3 * G0_MPS2)}
_STATUS = {"not separable": "not separable", "too weak": "too weak", "held at 0": "held at 0"}


def _add_arguments(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("grade", metavar="GRADE", help="IMU grade (book-mems, consumer-mems, industrial-mems, "
                    "tactical, perfect) or a grade .toml file")
    sp.add_argument("--procedure", choices=PROCEDURES, default="full",
                    help="six-position or twelve-position (static faces), rate-table (constant rates "
                         "about each axis, both ways), full (twelve-position + rate-table; default)")
    sp.add_argument("--seed", metavar="N", type=int, default=1,
                    help="the part: its eq. 7.1 coefficients are those of `testbed run --seed N` "
                         "(and `testbed sense --unit-seed N`); default 1, testbed run's default. The "
                         "calibration run's own turn-on bias and noise come from a seed derived from N")
    sp.add_argument("--out", metavar="FILE", help="write the calibration file (JSON) here")
    sp.add_argument("--json", action="store_true",
                    help='print {"grade", "procedure", "coefficients": [{"name", "unit", "true", '
                         '"estimate", "sigma", ...}], ...}')


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``testbed calibrate`` to ``testbed``'s subparsers (its function is set by
    :func:`testbed.cli.build_parser`)."""
    sp = sub.add_parser("calibrate", help="simulate a factory calibration of an IMU grade (eq. 7.1 "
                                          "coefficients with sigmas); print true, estimate, residual")
    _add_arguments(sp)
    return sp


def _show(c) -> tuple[str, float]:
    from testbed.calibration.coefficients import BY_NAME
    cf = BY_NAME[c.name]
    return _SHOW[f"{cf.sensor} bias" if cf.kind == "bias" else cf.kind]


def _num(v, f: float, width: int = 12) -> str:
    return f"{'-':>{width}}" if v is None else f"{format(v * f, '.5g'):>{width}}"


def format_result(r) -> str:
    """The text table of a :class:`~testbed.calibration.estimate.CalibrationResult`."""
    lines = [f"calibration of {r.grade} part unit_seed={r.unit_seed}: {r.procedure}, {r.duration_s:.0f} s at "
             f"{r.rate_hz:g} Hz, latitude {math.degrees(r.lat_rad):.3f} deg, height {r.alt_m:g} m "
             f"(g {r.gravity_mps2:.5f} m/s^2), calibration run seed {r.seed}",
             "",
             f"{'coefficient':<12}{'unit':>7}{'true':>12}{'estimate':>12}{'sigma':>12}{'residual':>12}"
             f"{'res/sigma':>10}{'turn-on':>12}  status"]
    weak, tied, held = [], [], []
    for c in r.coefficients:
        unit, f = _show(c)
        if c.observable:
            z = f"{c.residual / c.sigma:>+10.2f}" if c.sigma else f"{'-':>10}"
            status = "estimated"
        else:
            z = f"{'':>10}"
            status = next(v for k, v in _STATUS.items() if c.reason.startswith(k))
            {"too weak": weak, "not separable": tied, "held at 0": held}[status].append(c)
        lines.append(f"{c.name:<12}{unit:>7}{_num(c.true, f)}{_num(c.estimate, f)}{_num(c.sigma, f)}"
                     f"{_num(c.residual, f)}{z}{_num(c.run_to_run, f)}  {status}")
    lines.append("")
    lines.append("residual = estimate - true, true = the part's repeatable value.  A bias estimate also holds "
                 "the calibration run's turn-on bias (column turn-on) and in-run drift, which no factory "
                 "calibration removes: its sigma adds the grade's run-to-run spread.")
    if weak:
        lines.append("too weak (sigma from the data not below the grade's spread, so compensating would add "
                     "error): " + ", ".join(f"{c.name} ({c.sigma_data * _show(c)[1]:.3g} vs {c.prior * _show(c)[1]:.3g} "
                                            f"{_show(c)[0]})" for c in weak))
    if tied:
        lines.append("not separable (the procedure fixes only combinations of them): "
                     + ", ".join(c.name for c in tied))
    if held:
        lines.append("held at 0 (the grade has no such term): " + ", ".join(c.name for c in held))
    lines.append("fit chi^2/dof per axis (about 1 +- sqrt(2/dof) when the noise model holds): "
                 + ", ".join(f"{f.sensor} {f.axis} {f.chi2_per_dof:.2f} (dof {f.dof})" for f in r.fits))
    return "\n".join(lines)


def cmd_calibrate(a) -> int:
    """Calibrate part ``--seed`` of ``GRADE`` with ``--procedure``; print, and write ``--out``."""
    from testbed.calibration.calfile import write_calibration
    from testbed.calibration.estimate import calibrate

    if not 0 <= a.seed <= MAX_SEED:
        raise InputError(f"--seed: {a.seed} is out of range (allowed: 0 <= N <= 2^63-1)")
    grade = load_grade(a.grade)
    if a.out:
        out_file(a.out, "--out")
    r = calibrate(grade, a.procedure, unit_seed=a.seed)
    path = write_calibration(r.calibration(), a.out) if a.out else None
    if a.json:
        d = r.as_json()
        if path:
            d["file"] = str(path)
        print(json.dumps(d, indent=1, allow_nan=False))
    else:
        print(format_result(r))
        if path:
            print(f"wrote {path}")
    return EXIT_OK

