"""IMU grades: the error figures of a class of parts, read from ``sensors/grades/<name>.toml``.

A grade gives, per sensor (``[gyro]``, ``[accel]``), the 1-sigma spread of every
coefficient of the book's eq. 7.1 (what factory calibration estimates: the
repeatable bias, scale factors, misalignments and, for gyros, the
acceleration-dependent misalignments beta_ijk) and the figures of the terms
calibration cannot remove (turn-on bias, in-run bias instability, random walks),
plus range, resolution and output rate.  Units are in the key names, in the
units datasheets use (deg/h, deg/sqrt(h), mg, ug, ppm, mrad); :class:`SensorSpec`
holds them converted to SI.

Schema (every key optional; absent = term off; every figure a finite number >= 0, ``range_*``
and ``bias_tau_s`` > 0, ``output_rate_hz`` 1..10000)::

    [grade]   name, description, sources (list of str), output_rate_hz
    [gyro]    range_dps, lsb_rad, bias_fixed_dps, bias_rtr_dps, bias_instability_dph,
              bias_tau_s, bias_model ("gauss-markov"|"random-walk"), arw_dpsh, rrw_dphsh,
              scale_factor_ppm, misalignment_mrad, g_misalignment_mrad_per_g
    [accel]   range_g, lsb_mps, bias_fixed_mg, bias_rtr_mg, bias_instability_ug,
              bias_tau_s, bias_model, vrw_mpsh, rrw_mpshsh, scale_factor_ppm,
              misalignment_mrad
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from testbed.earth import G0_MPS2
from testbed.errors import InputError
from testbed.rotations import DEG
from testbed.sensors.allan import GM_PEAK, gm_sigma_from_bias_instability  # noqa: F401 (GM_PEAK re-exported)
from testbed.tomlcheck import Table, read_top

GRADES_DIR = Path(__file__).resolve().parent / "grades"
# The ADEV peak of a first-order Gauss-Markov process is GM_PEAK x its sigma (at tau = 1.89 T):
# a spec bias instability B (flat-region ADEV / 0.664) is realized with sigma 0.664 B / GM_PEAK.
# Both constants live in testbed.sensors.allan, whose tests check GM_PEAK against the closed
# form; this module held GM_PEAK rounded to 0.6174 until 2026-12 (the realized in-run bias
# sigmas were then 5.8e-5 relatively smaller).
BIAS_MODELS = ("gauss-markov", "random-walk")


@dataclass(frozen=True)
class SensorSpec:
    """One sensor triad's error figures, SI (rad, rad/s for gyros; m/s, m/s^2 for accelerometers).

    All sigmas are 1-sigma per axis.  ``bias_instability`` is the datasheet figure B (unit/s):
    with bias_model "gauss-markov" the in-run bias is first-order Gauss-Markov with
    correlation time ``bias_tau_s`` and sigma 0.664 B / GM_PEAK
    (:func:`testbed.sensors.allan.gm_sigma_from_bias_instability`); with "random-walk" it is a
    random walk whose rate random walk coefficient is ``bias_instability / sqrt(bias_tau_s)``.
    """
    range: float = math.inf                 # rad/s or m/s^2
    lsb: float = 0.0                         # increment quantization step, rad or m/s
    bias_fixed: float = 0.0                  # repeatable bias (eq. 7.1), rad/s or m/s^2
    bias_rtr: float = 0.0                    # run-to-run (turn-on) bias
    bias_instability: float = 0.0            # B, rad/s or m/s^2
    bias_tau_s: float = 300.0
    bias_model: str = "gauss-markov"
    random_walk: float = 0.0                 # ARW rad/sqrt(s) or VRW m/s/sqrt(s)
    rate_random_walk: float = 0.0            # rad/s/sqrt(s) or m/s^2/sqrt(s)
    scale_factor: float = 0.0                # dimensionless
    misalignment: float = 0.0                # rad
    g_misalignment: float = 0.0              # gyro beta_ijk: rad per m/s^2

    @property
    def gm_sigma(self) -> float:
        """Stationary sigma of the Gauss-Markov in-run bias."""
        return gm_sigma_from_bias_instability(self.bias_instability)


@dataclass(frozen=True)
class Grade:
    name: str
    description: str
    sources: tuple[str, ...]
    gyro: SensorSpec
    accel: SensorSpec
    output_rate_hz: float | None = None     # None: the truth rate
    path: Path | None = field(default=None, compare=False)

    def spec_dict(self) -> dict:
        """The grade's figures in SI (for errors.json)."""
        import dataclasses
        d = {"name": self.name, "output_rate_hz": self.output_rate_hz}
        for k in ("gyro", "accel"):
            d[k] = {f: (None if (isinstance(v := getattr(getattr(self, k), f), float) and math.isinf(v)) else v)
                    for f in (x.name for x in dataclasses.fields(SensorSpec))}
        return d


def list_grades() -> list[str]:
    """Names of the shipped grades."""
    return sorted(p.stem for p in GRADES_DIR.glob("*.toml"))


def _sensor(t: Table | None, gyro: bool) -> SensorSpec:
    if t is None:
        return SensorSpec()

    def num(key: str, factor: float = 1.0, **kw):
        """The field in SI (x factor); None (a problem recorded) when it is bad."""
        v = t.number(key, **kw)
        return None if v is None else v * factor
    if gyro:
        rng = num("range_dps", lo=0, lo_open=True)
        kw = dict(
            range=rng * DEG if rng else math.inf,
            lsb=num("lsb_rad", default=0.0, lo=0),
            bias_fixed=num("bias_fixed_dps", DEG, default=0.0, lo=0),
            bias_rtr=num("bias_rtr_dps", DEG, default=0.0, lo=0),
            bias_instability=num("bias_instability_dph", DEG / 3600, default=0.0, lo=0),
            random_walk=num("arw_dpsh", DEG / 60, default=0.0, lo=0),
            rate_random_walk=num("rrw_dphsh", DEG / 3600 / 60, default=0.0, lo=0),
            g_misalignment=num("g_misalignment_mrad_per_g", 1e-3 / G0_MPS2, default=0.0, lo=0),
        )
    else:
        rng = num("range_g", lo=0, lo_open=True)
        kw = dict(
            range=rng * G0_MPS2 if rng else math.inf,
            lsb=num("lsb_mps", default=0.0, lo=0),
            bias_fixed=num("bias_fixed_mg", 1e-3 * G0_MPS2, default=0.0, lo=0),
            bias_rtr=num("bias_rtr_mg", 1e-3 * G0_MPS2, default=0.0, lo=0),
            bias_instability=num("bias_instability_ug", 1e-6 * G0_MPS2, default=0.0, lo=0),
            random_walk=num("vrw_mpsh", 1 / 60, default=0.0, lo=0),
            rate_random_walk=num("rrw_mpshsh", 1 / 3600 / 60, default=0.0, lo=0),
        )
    kw.update(
        bias_tau_s=num("bias_tau_s", default=300.0, lo=0, lo_open=True),
        bias_model=t.string("bias_model", default="gauss-markov", choices=BIAS_MODELS),
        scale_factor=num("scale_factor_ppm", 1e-6, default=0.0, lo=0),
        misalignment=num("misalignment_mrad", 1e-3, default=0.0, lo=0),
    )
    t.finish()
    if any(v is None for v in kw.values()):
        return SensorSpec()
    return SensorSpec(**kw)


def load_grade(name_or_path: str | Path) -> Grade:
    """A shipped grade by name (``industrial-mems``) or a grade file by path.

    Raises InputError naming the file and field, or listing the shipped grades.
    """
    p = Path(name_or_path)
    if not (p.suffix == ".toml" and p.exists()):
        p = GRADES_DIR / f"{name_or_path}.toml"
        if not p.is_file():
            raise InputError(f"unknown IMU grade '{name_or_path}' (allowed: {', '.join(list_grades())}, "
                             f"or a path to a grade .toml file)")
    top = read_top(p)
    problems = top.problems
    g = top.table("grade", required=True)
    name = g.string("name", required=True) if g else None
    desc = g.string("description", default="") if g else ""
    sources = g._get("sources", False) if g else None
    rate = g.number("output_rate_hz", lo=1.0, hi=10000.0) if g else None
    if g:
        g.finish()
    gyro = _sensor(top.table("gyro"), gyro=True)
    accel = _sensor(top.table("accel"), gyro=False)
    top.finish()
    if len(problems):
        raise InputError(problems.lines)
    return Grade(name=name, description=desc or "", sources=tuple(sources or ()), gyro=gyro,
                 accel=accel, output_rate_hz=rate, path=p)
