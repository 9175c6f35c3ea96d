"""``testbed allan``: a static IMU of a grade, its Allan deviation, measured against the spec.

The static stream is the grade's full model (every term on) at rest, level, at 45 deg
latitude.  Earth rate and gravity are constant, so they do not enter the Allan
deviation; nor do the constant bias and the (constant-input) scale-factor errors.
The noise terms are measured by a weighted fit of the Allan variance with the
model's own terms (white noise, Gauss-Markov with the grade's correlation time,
rate random walk, quantization): :func:`testbed.sensors.allan.fit_noise_terms`.
"""

from __future__ import annotations

import numpy as np

from testbed.earth import G0_MPS2
from testbed.errors import InputError
from testbed.io.schema import DTHETA_COLS, DV_COLS
from testbed.rotations import DEG
from testbed.sensors import allan
from testbed.sensors.grades import Grade
from testbed.sensors.imu import simulate_imu
from testbed.sensors.static import static_truth

RATE_HZ = 100.0

# term -> (sensor, fitted key, factor from SI to the reported unit, unit, spec attribute)
TERMS = {
    "gyro_arw": ("gyro", "N", 60.0 / DEG, "deg/sqrt(h)", "random_walk"),
    "gyro_bias_instability": ("gyro", "B", 3600.0 / DEG, "deg/h", "bias_instability"),
    "gyro_rrw": ("gyro", "K", 3600.0 * 60.0 / DEG, "deg/h/sqrt(h)", "rate_random_walk"),
    "accel_vrw": ("accel", "N", 60.0, "m/s/sqrt(h)", "random_walk"),
    "accel_bias_instability": ("accel", "B", 1e6 / G0_MPS2, "ug", "bias_instability"),
    "accel_rrw": ("accel", "K", 3600.0 * 60.0, "m/s/h/sqrt(h)", "rate_random_walk"),
}


def allan_check(grade: Grade, hours: float = 2.0, seed: int = 0, rate_hz: float = RATE_HZ) -> dict:
    """Simulate, compute and fit.  Returns {"grade", "hours", "checks", "curves", "imu"}.

    ``checks``: [{"term", "unit", "spec", "measured", "axes": [x, y, z], "rel_err"}] for the
    terms the grade specifies; ``curves``: {"gyro": (taus_s, adev (m, 3)), "accel": ...} in SI
    (rad/s, m/s^2); ``imu``: the static IMU stream (DataFrame).
    """
    truth = static_truth(hours, rate_hz)
    run = simulate_imu(truth, grade, seed=seed)
    dt = 1.0 / rate_hz
    curves, fits = {}, {}
    for sensor, cols, spec in (("gyro", DTHETA_COLS, grade.gyro), ("accel", DV_COLS, grade.accel)):
        inc = run.imu[cols].to_numpy()[1:]
        taus, adev, ncl = allan.overlapping_adev(inc, dt)
        curves[sensor] = (taus, adev)
        model = ["N", "B"] + (["K"] if spec.rate_random_walk > 0 else []) + (["Q"] if spec.lsb > 0 else [])
        if spec.bias_instability <= 0:
            model.remove("B")
        if not any(getattr(spec, a) > 0 for s_, _, _, _, a in TERMS.values() if s_ == sensor):
            fits[sensor] = None          # no noise term to measure (the "perfect" grade)
            continue
        try:
            fits[sensor] = [allan.fit_noise_terms(taus, adev[:, k], ncl, model=tuple(model),
                                                  T=spec.bias_tau_s if spec.bias_model == "gauss-markov" else None)
                            for k in range(3)]
        except ValueError as e:          # too few usable ADEV points: the record is too short
            raise InputError(f"hours: {hours:g} h is too short to measure the {sensor} noise terms of "
                             f"{grade.name} ({e}) (allowed: a longer record)") from None
    checks = []
    for term, (sensor, key, factor, unit, attr) in TERMS.items():
        spec_si = getattr(getattr(grade, sensor), attr)
        if spec_si <= 0:
            continue
        axes = [float(f[key] * factor) for f in fits[sensor]]
        spec_v = float(spec_si * factor)
        meas = float(np.mean(axes))
        checks.append({"term": term, "unit": unit, "spec": spec_v, "measured": meas, "axes": axes,
                       "rel_err": meas / spec_v - 1.0})
    return {"grade": grade.name, "hours": float(hours), "seed": int(seed), "rate_hz": rate_hz,
            "checks": checks, "curves": curves, "imu": run.imu}


def format_checks(r: dict) -> str:
    lines = [f"Allan deviation of a static {r['grade']} IMU, {r['hours']:g} h at {r['rate_hz']:g} Hz "
             f"(seed {r['seed']}):", "",
             f"{'term':<24}{'unit':<15}{'spec':>12}{'measured':>12}{'error':>9}   x / y / z"]
    for c in r["checks"]:
        ax = " / ".join(f"{a:.4g}" for a in c["axes"])
        lines.append(f"{c['term']:<24}{c['unit']:<15}{c['spec']:>12.4g}{c['measured']:>12.4g}"
                     f"{100 * c['rel_err']:>8.1f}%   {ax}")
    return "\n".join(lines)
