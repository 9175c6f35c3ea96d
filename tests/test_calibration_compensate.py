"""Compensation of raw increments with a calibration (book ch. 4): with the true coefficients the
compensated stream is the truth plus only what calibration cannot remove."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from testbed.calibration.calfile import Calibration, CoefficientEstimate
from testbed.calibration.estimate import calibrate
from testbed.calibration.table import schedule, table_truth
from testbed.errors import InputError
from testbed.io.schema import DTHETA_COLS, DV_COLS
from testbed.nav.calibration import apply_calibration
from testbed.sensors.grades import load_grade
from testbed.sensors.imu import simulate_imu

#: What a factory calibration cannot remove (simulate_imu's terms).
NOT_CALIBRATABLE = ("bias_rtr", "bias_instability", "random_walk", "rate_random_walk", "quantization",
                    "saturation")


@functools.lru_cache(maxsize=None)
def _truth():
    """The full procedure's table motion: every axis turning at 90 deg/s, gravity on every axis."""
    return table_truth(schedule("full", 100.0))


def _run(disabled, grade="book-mems"):
    return simulate_imu(_truth(), load_grade(grade), seed=5, unit_seed=7, disabled=disabled)


def test_true_coefficients_give_back_the_truth():
    """Only eq. 7.1 on: compensated = truth to rounding (the inversion is exact, so no first-order
    residual: the raw error is up to 3.5e-3 m/s and 3.5e-4 rad per sample)."""
    tr = _truth()
    run = _run(NOT_CALIBRATABLE)
    c = apply_calibration(run.imu, Calibration.from_imu_errors(run.errors))
    for cols in (DTHETA_COLS, DV_COLS):
        raw = np.abs(run.imu[cols].to_numpy() - tr[cols].to_numpy()).max()
        err = np.abs(c[cols].to_numpy() - tr[cols].to_numpy()).max()
        assert raw > 1e-4 and err < 1e-12 * np.abs(tr[cols].to_numpy()).max() * 1e3
    assert c["sat_flags"].equals(run.imu["sat_flags"]) and c["t_s"].equals(run.imu["t_s"])


def test_only_the_non_calibratable_terms_are_left():
    """Turn-on bias and in-run drift on: compensated - truth = (I + S)^-1 (b - b_fixed) dt for the
    accelerometers, b the realized bias of every sample (simulate_imu's bias table); for the
    gyros (I + M + G(a^))^-1 [(b - b_fixed) dt + (G(a) - G(a^)) dth], a^ the compensated specific
    force, which still holds the accelerometers' non-calibratable error; to rounding."""
    tr = _truth()
    run = _run(("random_walk", "rate_random_walk", "quantization", "saturation"))
    cal = Calibration.from_imu_errors(run.errors)
    c = apply_calibration(run.imu, cal)
    p = cal.arrays()
    dt = 0.01
    b = run.bias.to_numpy()[1:, 1:]
    left_a = np.linalg.solve(np.eye(3) + p["accel_matrix"], ((b[:, 3:] - p["accel_bias_mps2"]) * dt).T).T
    G = p["gyro_g_rad_per_mps2"]
    a = tr[DV_COLS].to_numpy()[1:] / dt
    a_hat = c[DV_COLS].to_numpy()[1:] / dt
    th = tr[DTHETA_COLS].to_numpy()[1:]
    Mn = np.eye(3) + p["gyro_matrix"] + np.einsum("ijk,nk->nij", G, a_hat)
    leak = np.einsum("ijk,nk,nj->ni", G, a - a_hat, th)
    left_g = np.linalg.solve(Mn, ((b[:, :3] - p["gyro_bias_radps"]) * dt + leak)[..., None])[..., 0]
    for cols, left in ((DV_COLS, left_a), (DTHETA_COLS, left_g)):
        got = c[cols].to_numpy()[1:] - tr[cols].to_numpy()[1:]
        assert np.abs(left).max() > 1e-5
        assert np.abs(got - left).max() < 1e-9 * np.abs(left).max()


def test_quantization_residual_is_within_one_lsb():
    """With quantization on as well, each compensated increment is within (1 + |S|) lsb of the
    truth (the carried remainder moves by under one lsb per sample) and the running sum within
    lsb/2 (1 + |S|): nothing accumulates."""
    tr = _truth()
    g = load_grade("book-mems")
    run = _run(tuple(t for t in NOT_CALIBRATABLE if t != "quantization"))
    c = apply_calibration(run.imu, Calibration.from_imu_errors(run.errors))
    for cols, lsb in ((DTHETA_COLS, g.gyro.lsb), (DV_COLS, g.accel.lsb)):
        d = c[cols].to_numpy() - tr[cols].to_numpy()
        assert np.abs(d).max() < 1.05 * lsb
        assert np.abs(np.cumsum(d, axis=0)).max() < 0.55 * lsb


def test_estimated_calibration_removes_the_repeatable_errors():
    """A full calibration of the part compensates another power-on of it (its own turn-on bias) on
    the table's motion: the error that varies with the motion (scale factors, misalignments,
    g-sensitivity: ~1e-3 m/s and 1e-4 rad per sample raw) falls below 3 % of it (measured
    0.5-1.8 % on three parts); what stays is nearly constant, the new turn-on bias less the
    calibration's bias estimate, which is why the navigator still estimates biases."""
    tr = _truth()
    g = load_grade("book-mems")
    for u in (7, 9):
        cal = calibrate(g, "full", unit_seed=u).calibration()
        run = simulate_imu(tr, g, seed=5, unit_seed=u, disabled=("random_walk", "quantization", "bias_instability"))
        c = apply_calibration(run.imu, cal)
        for cols in (DV_COLS, DTHETA_COLS):
            raw = run.imu[cols].to_numpy()[1:] - tr[cols].to_numpy()[1:]
            got = c[cols].to_numpy()[1:] - tr[cols].to_numpy()[1:]
            assert (got - got.mean(axis=0)).std(axis=0).max() < 0.03 * (raw - raw.mean(axis=0)).std(axis=0).max()


def test_missing_coefficients_are_not_compensated():
    """A calibration without gyro terms leaves the gyro stream as it was; nulls count as absent."""
    run = _run(NOT_CALIBRATABLE)
    coefs = {"alpha_x": CoefficientEstimate("alpha_x", "m/s^2", 0.5, 0.1),
             "beta_xx": CoefficientEstimate("beta_xx", "-", None, None, "too weak")}
    c = apply_calibration(run.imu, Calibration("book-mems", "six-position", "2026-01-01T00:00:00Z", coefs))
    assert np.array_equal(c[DTHETA_COLS].to_numpy(), run.imu[DTHETA_COLS].to_numpy())
    d = c[DV_COLS].to_numpy() - run.imu[DV_COLS].to_numpy()
    assert np.allclose(d[1:, 0], -0.5 * 0.01) and np.all(d[1:, 1:] == 0) and np.all(d[0] == 0)


def test_compensate_checks_its_input():
    run = _run(NOT_CALIBRATABLE)
    cal = Calibration.from_imu_errors(run.errors)
    with pytest.raises(InputError, match="missing columns dvz_mps"):
        apply_calibration(run.imu.drop(columns=["dvz_mps"]), cal)
    bad = run.imu.iloc[:10].copy()
    bad.loc[5, "t_s"] = bad.loc[4, "t_s"]
    with pytest.raises(InputError, match=r"t_s must increase: t\[5\]"):
        apply_calibration(bad, cal)


def test_the_readmes_name_is_the_same_function():
    """README's `testbed.calibration.compensate.compensate` is the navigator's apply_calibration."""
    from testbed.calibration.compensate import compensate
    assert compensate is apply_calibration
