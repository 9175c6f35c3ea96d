"""The coefficients of the book's eq. 7.1: names, units, the grade's spread, the realized values.

Eq. 7.1 (book section 7.1), applied in the body frame b (FRD) per output interval,
with a the specific force [m/s^2] and w the inertial body rate [rad/s]:

    accelerometer  da_i = alpha_i + sum_j alpha_ij a_j
    gyro           dw_i = beta_i + sum_j beta_ij w_j + sum_{j != i} sum_k beta_ijk a_k w_j

alpha_i, beta_i are the repeatable biases; alpha_ii, beta_ii the scale-factor errors;
alpha_ij, beta_ij (i != j) the misalignments (installation errors); beta_ijk the gyro's
acceleration-dependent (g-sensitive) misalignments.  That is 3 x 4 = 12 accelerometer and
3 x (1 + 3 + 6) = 30 gyro coefficients, named as the book writes them (``alpha_x``,
``alpha_xy``, ``beta_z``, ``beta_xyz`` = beta_{x y z}: gyro x, rate axis y, acceleration
axis z).  :mod:`testbed.sensors.imu` draws exactly these per ``unit_seed``: its
``bias_fixed`` (alpha_i, beta_i), ``error_matrix`` (alpha_ij, beta_ij, diagonal = scale
factor) and ``g_misalignment_rad_per_mps2[i][j][k]`` (beta_ijk); everything else it adds
(turn-on bias, in-run instability, noise, quantization) is what calibration cannot remove.

Units are SI: alpha_i m/s^2, beta_i rad/s, alpha_ij and beta_ij dimensionless ("-"),
beta_ijk rad/(m/s^2) (a misalignment angle per unit specific force).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = "xyz"
SENSORS = ("accel", "gyro")
#: SI unit of each coefficient kind (JSON "unit").
UNITS = {("accel", "bias"): "m/s^2", ("gyro", "bias"): "rad/s", ("accel", "scale_factor"): "-",
         ("gyro", "scale_factor"): "-", ("accel", "misalignment"): "-", ("gyro", "misalignment"): "-",
         ("gyro", "g_sensitivity"): "rad/(m/s^2)"}


@dataclass(frozen=True)
class Coefficient:
    """One eq. 7.1 coefficient: sensor axis i, rate/force axis j, acceleration axis k."""
    name: str
    sensor: str          # "accel" | "gyro"
    kind: str            # "bias" | "scale_factor" | "misalignment" | "g_sensitivity"
    i: int
    j: int | None = None
    k: int | None = None

    @property
    def unit(self) -> str:
        return UNITS[(self.sensor, self.kind)]


def _build() -> tuple[Coefficient, ...]:
    out = []
    for sensor, letter in (("accel", "alpha"), ("gyro", "beta")):
        for i, ai in enumerate(AXES):
            out.append(Coefficient(f"{letter}_{ai}", sensor, "bias", i))
            for j, aj in enumerate(AXES):
                out.append(Coefficient(f"{letter}_{ai}{aj}", sensor,
                                       "scale_factor" if i == j else "misalignment", i, j))
            if sensor == "gyro":
                for j, aj in enumerate(AXES):
                    if j == i:
                        continue
                    for k, ak in enumerate(AXES):
                        out.append(Coefficient(f"beta_{ai}{aj}{ak}", sensor, "g_sensitivity", i, j, k))
    return tuple(out)


#: Every coefficient in eq. 7.1's order: accelerometers x, y, z, then gyros x, y, z.
COEFFICIENTS: tuple[Coefficient, ...] = _build()
BY_NAME: dict[str, Coefficient] = {c.name: c for c in COEFFICIENTS}
NAMES: tuple[str, ...] = tuple(c.name for c in COEFFICIENTS)


def axis_coefficients(sensor: str, i: int) -> list[Coefficient]:
    """The coefficients one sensor axis's error depends on (the columns of its design matrix)."""
    return [c for c in COEFFICIENTS if c.sensor == sensor and c.i == i]


def regressors(c: Coefficient, dth_rad: np.ndarray, dv_mps: np.ndarray, dt_s: float) -> np.ndarray:
    """Per-sample regressor of ``c`` (n,) in rate units: the error rate per unit coefficient.

    From the true increments, exactly as :func:`testbed.sensors.imu.simulate_imu` applies
    eq. 7.1 to them: w = dth/dt, a = dv/dt over each output interval.
    """
    n = len(dth_rad)
    if c.kind == "bias":
        return np.ones(n)
    inc = dv_mps if c.sensor == "accel" else dth_rad
    if c.kind in ("scale_factor", "misalignment"):
        return inc[:, c.j] / dt_s
    return (dth_rad[:, c.j] / dt_s) * (dv_mps[:, c.k] / dt_s)


def prior_sigma(c: Coefficient, grade) -> float:
    """The grade's 1-sigma spread of ``c`` over parts (what an uncalibrated unit may have)."""
    s = grade.accel if c.sensor == "accel" else grade.gyro
    return float({"bias": s.bias_fixed, "scale_factor": s.scale_factor, "misalignment": s.misalignment,
                  "g_sensitivity": s.g_misalignment}[c.kind])


def true_value(c: Coefficient, errors: dict) -> float:
    """The realized (repeatable) value of ``c`` in a :func:`simulate_imu` errors record."""
    e = errors[c.sensor]
    if c.kind == "bias":
        return float(e["bias_fixed"][c.i])
    if c.kind == "g_sensitivity":
        return float(e["g_misalignment_rad_per_mps2"][c.i][c.j][c.k])
    return float(e["error_matrix"][c.i][c.j])


def run_to_run(c: Coefficient, errors: dict) -> float | None:
    """This run's turn-on bias for a bias coefficient (None for the others)."""
    return float(errors[c.sensor]["bias_rtr"][c.i]) if c.kind == "bias" else None


def pack(values: dict[str, float | None]) -> dict[str, np.ndarray]:
    """Coefficient values (missing or None = 0) as the arrays the model uses.

    Returns accel_bias_mps2 (3,), accel_matrix (3, 3) (alpha_ij, diagonal alpha_ii),
    gyro_bias_radps (3,), gyro_matrix (3, 3), gyro_g_rad_per_mps2 (3, 3, 3) (beta_ijk,
    zero where j == i).
    """
    out = {"accel_bias_mps2": np.zeros(3), "accel_matrix": np.zeros((3, 3)),
           "gyro_bias_radps": np.zeros(3), "gyro_matrix": np.zeros((3, 3)),
           "gyro_g_rad_per_mps2": np.zeros((3, 3, 3))}
    for name, v in values.items():
        if v is None:
            continue
        c = BY_NAME[name]
        if c.kind == "bias":
            out[f"{c.sensor}_bias_{'mps2' if c.sensor == 'accel' else 'radps'}"][c.i] = v
        elif c.kind == "g_sensitivity":
            out["gyro_g_rad_per_mps2"][c.i, c.j, c.k] = v
        else:
            out[f"{c.sensor}_matrix"][c.i, c.j] = v
    return out
