"""IMU error model: each term alone, against its defining statistics (fixed seeds)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from testbed.errors import InputError
from testbed.io.schema import DTHETA_COLS, DV_COLS, FORCE_COLS, RATE_COLS
from testbed.sensors.allan import GM_PEAK
from testbed.sensors.grades import list_grades, load_grade
from testbed.sensors.imu import TERMS, simulate_imu
from testbed.sensors.static import static_truth

ALL_BUT = lambda *keep: [t for t in TERMS if t not in keep]  # noqa: E731


def test_every_grade_loads():
    assert set(list_grades()) >= {"book-mems", "consumer-mems", "industrial-mems", "tactical", "perfect"}
    for g in list_grades():
        gr = load_grade(g)
        assert gr.name == g and gr.sources


def test_perfect_grade_passes_truth_through():
    tr = static_truth(0.01, 200.0)
    run = simulate_imu(tr, load_grade("perfect"), seed=3)
    assert np.array_equal(run.imu[DTHETA_COLS + DV_COLS].to_numpy(), tr[DTHETA_COLS + DV_COLS].to_numpy())
    assert np.array_equal(run.imu["t_s"].to_numpy(), tr["t_s"].to_numpy())


def test_calibration_terms_are_exact_linear_maps():
    """With only scale factor + misalignment on: output = (I + M) input, M as recorded."""
    rng = np.random.default_rng(0)
    tr = static_truth(0.001, 200.0)
    tr[DTHETA_COLS] = rng.normal(0, 1e-3, (len(tr), 3))
    tr[DV_COLS] = rng.normal(0, 5e-2, (len(tr), 3))
    tr.loc[0, DTHETA_COLS + DV_COLS] = 0.0
    g = load_grade("book-mems")
    run = simulate_imu(tr, g, seed=1, disabled=ALL_BUT("scale_factor", "misalignment"))
    for sensor, cols in (("gyro", DTHETA_COLS), ("accel", DV_COLS)):
        M = np.array(run.errors[sensor]["error_matrix"])
        x = tr[cols].to_numpy()[1:]
        assert np.allclose(run.imu[cols].to_numpy()[1:], x + x @ M.T, rtol=0, atol=1e-15)


def test_unit_coefficient_statistics_over_units():
    """Scale factors and misalignments drawn per unit seed with the grade's sigma."""
    g = load_grade("consumer-mems")
    tr = static_truth(0.0002, 100.0)
    sf, mis = [], []
    for unit in range(400):
        e = simulate_imu(tr, g, seed=0, unit_seed=unit).errors["gyro"]
        M = np.array(e["error_matrix"])
        sf.extend(np.diag(M))
        mis.extend(M[~np.eye(3, dtype=bool)])
    for x, sigma in ((np.array(sf), g.gyro.scale_factor), (np.array(mis), g.gyro.misalignment)):
        # sample std of n normals: relative standard error 1/sqrt(2(n-1)); 3 of them
        assert abs(x.std() / sigma - 1) < 3 / math.sqrt(2 * (len(x) - 1))
        assert abs(x.mean()) < 3 * sigma / math.sqrt(len(x))


def test_switching_one_term_off_leaves_the_others():
    tr = static_truth(0.05, 200.0)
    g = load_grade("industrial-mems")
    full = simulate_imu(tr, g, seed=7).imu
    no_q = simulate_imu(tr, g, seed=7, disabled=["quantization"]).imu
    no_q_no_arw = simulate_imu(tr, g, seed=7, disabled=["quantization", "random_walk"]).imu
    noise = (no_q[DTHETA_COLS] - no_q_no_arw[DTHETA_COLS]).to_numpy()[1:]
    # the difference is exactly the ARW term: white with sigma N sqrt(dt)
    sigma = g.gyro.random_walk * math.sqrt(1 / 200.0)
    n = noise.size
    assert abs(noise.std() / sigma - 1) < 3 / math.sqrt(2 * (n - 1))
    # quantization changes each increment by less than one LSB and the running sum by <= LSB/2
    d = (full[DTHETA_COLS] - no_q[DTHETA_COLS]).to_numpy()
    assert np.max(np.abs(np.cumsum(d, axis=0))) <= g.gyro.lsb / 2 + 1e-18


def test_gauss_markov_in_run_bias_statistics():
    """Stationary sigma 0.664 B / GM_PEAK and autocorrelation exp(-1) at one correlation time."""
    g = load_grade("book-mems")
    tr = static_truth(4.0, 10.0)                    # 4 h at 10 Hz: 144 correlation times
    run = simulate_imu(tr, g, seed=11, disabled=ALL_BUT("bias_instability"))
    b = run.bias["gyro_bias_x_radps"].to_numpy()[1:]
    sigma = 0.664 * g.gyro.bias_instability / GM_PEAK
    tau_n = int(g.gyro.bias_tau_s * 10.0)
    n_eff = len(b) / (2 * tau_n)                    # independent samples of a GM process
    assert abs(b.std() / sigma - 1) < 3 / math.sqrt(2 * n_eff)
    x = b - b.mean()
    rho = np.dot(x[:-tau_n], x[tau_n:]) / np.dot(x, x)
    assert abs(rho - math.exp(-1)) < 3 / math.sqrt(n_eff)


def test_rate_random_walk_growth():
    """Bias variance grows as K^2 t (over 200 independent runs)."""
    import dataclasses
    g = load_grade("book-mems")
    g = dataclasses.replace(g, gyro=dataclasses.replace(g.gyro, rate_random_walk=1e-4))
    tr = static_truth(0.1, 10.0)
    ends = [simulate_imu(tr, g, seed=s, disabled=ALL_BUT("rate_random_walk")).bias["gyro_bias_z_radps"].iloc[-1]
            for s in range(200)]
    var = 1e-8 * 360.0
    assert abs(np.var(ends) / var - 1) < 3 * math.sqrt(2 / 199)


def test_saturation_flags_and_clips():
    tr = static_truth(0.01, 200.0)
    g = load_grade("book-mems")                     # 300 deg/s, 8 g
    w = math.radians(400.0)
    tr.loc[1:, "dthx_rad"] = w / 200.0
    tr.loc[1:, "dvz_mps"] = -10 * 9.80665 / 200.0
    run = simulate_imu(tr, g, seed=0, disabled=ALL_BUT("saturation"))
    assert np.all(run.imu["sat_flags"].to_numpy()[1:] == (1 | (1 << 5)))
    assert np.allclose(run.imu["dthx_rad"].to_numpy()[1:], math.radians(300.0) / 200.0)
    assert np.allclose(run.imu["dvz_mps"].to_numpy()[1:], -8 * 9.80665 / 200.0)
    assert run.errors["saturated_samples"]["gyro"] == len(tr) - 1


def test_lever_arm_centripetal():
    """Constant yaw rate w about z, IMU 1 m forward of the CG: specific force -w^2 l."""
    tr = static_truth(0.01, 200.0)
    w = 2.0
    tr[RATE_COLS] = [0.0, 0.0, w]
    tr[DTHETA_COLS] = [0.0, 0.0, w / 200.0]
    tr[DV_COLS] = 0.0
    tr[FORCE_COLS] = 0.0
    tr.loc[0, DTHETA_COLS] = 0.0
    run = simulate_imu(tr, load_grade("perfect"), lever_arm_b_m=(1.0, 0.0, 0.0))
    assert np.allclose(run.imu["dvx_mps"].to_numpy()[1:], -w * w / 200.0, rtol=1e-12)


def test_output_rate_sums_increments():
    tr = static_truth(0.02, 200.0)
    run = simulate_imu(tr, load_grade("perfect"), output_rate_hz=50.0)
    assert np.allclose(np.diff(run.imu["t_s"]), 0.02)
    assert np.allclose(run.imu["dthz_rad"].to_numpy()[1:], 4 * tr["dthz_rad"].iloc[1])
    with pytest.raises(InputError, match="output_rate_hz: 70 does not divide"):
        simulate_imu(tr, load_grade("perfect"), output_rate_hz=70.0)


def test_jitter_and_determinism():
    tr = static_truth(0.02, 200.0)
    g = load_grade("consumer-mems")
    a = simulate_imu(tr, g, seed=5, jitter_s=1e-4)
    b = simulate_imu(tr, g, seed=5, jitter_s=1e-4)
    c = simulate_imu(tr, g, seed=6, jitter_s=1e-4)
    assert a.imu.equals(b.imu) and a.errors == b.errors
    assert not a.imu.equals(c.imu)
    j = a.imu["t_s"].to_numpy() - tr["t_s"].to_numpy()
    assert 0 < j.std() < 2e-4 and np.all(np.diff(a.imu["t_s"]) > 0)


def test_bad_disabled_term():
    with pytest.raises(InputError, match="disabled terms"):
        simulate_imu(static_truth(0.001), load_grade("perfect"), disabled=["bias_wobble"])


def test_unknown_grade_lists_choices():
    with pytest.raises(InputError, match="unknown IMU grade 'navy'.*industrial-mems"):
        load_grade("navy")
