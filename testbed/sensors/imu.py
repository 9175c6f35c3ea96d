"""MEMS IMU model: truth increments -> corrupted IMU increments (the book's eq. 7.1 and more).

Per output interval of length dt, with the interval-mean rate w = dth/dt and specific
force a = dv/dt at the IMU (after the lever arm), the errors added to the increments are

    gyro   d(dth)_i = (b_i + sum_j M_ij w_j + sum_{j!=i,k} G_ijk a_k w_j) dt + N_g sqrt(dt) n
    accel  d(dv)_i  = (a_bias_i + sum_j S_ij a_j) dt + N_a sqrt(dt) n

with M, S = scale factors (diagonal) + misalignments (off-diagonal) and G the gyro's
acceleration-dependent misalignments beta_ijk of eq. 7.1.  The bias is the sum of
the repeatable part (eq. 7.1's alpha_i, beta_i: what factory calibration estimates),
a run-to-run turn-on bias, the in-run instability (first-order Gauss-Markov,
exactly discretized, or a random walk) and the rate random walk.  The rate and
specific force then saturate at the range (flagged per axis in ``sat_flags``), and
the increments are quantized with the remainder carried (the cumulative sum is
quantized, as a part that integrates internally does).

Random draws: the eq. 7.1 coefficients come from ``unit_seed`` (the serial number of
the part), everything else from ``seed`` (the run); every term has its own stream,
so switching one off leaves the others' realizations unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from testbed.errors import InputError
from testbed.io.schema import DTHETA_COLS, DV_COLS, IMU_COLS, RATE_COLS  # noqa: F401 (IMU_COLS re-exported)
from testbed.sensors._common import gauss_markov
from testbed.sensors.grades import Grade, SensorSpec

#: Terms that can be switched off alone (prefix "gyro." or "accel." for one sensor).
TERMS = ("bias_fixed", "scale_factor", "misalignment", "g_misalignment", "bias_rtr",
         "bias_instability", "random_walk", "rate_random_walk", "quantization", "saturation",
         "lever_arm", "jitter")
_STREAMS = ("bias_fixed", "scale_factor", "misalignment", "g_misalignment", "bias_rtr",
            "bias_instability", "random_walk", "rate_random_walk", "jitter")
BIAS_COLS = ["t_s", "gyro_bias_x_radps", "gyro_bias_y_radps", "gyro_bias_z_radps",
             "accel_bias_x_mps2", "accel_bias_y_mps2", "accel_bias_z_mps2"]


@dataclass
class ImuRun:
    """A corrupted IMU stream and what corrupted it."""
    imu: "object"        # DataFrame IMU_COLS
    bias: "object"       # DataFrame BIAS_COLS: the realized total bias per output sample
    errors: dict         # realized parameters (JSON-ready), see errors_json


def _streams(seed: int, key: int) -> dict[str, np.random.Generator]:
    ss = np.random.SeedSequence(int(seed), spawn_key=(key,))
    return {name: np.random.default_rng(child) for name, child in zip(_STREAMS, ss.spawn(len(_STREAMS)))}


def _off(disabled: set[str], sensor: str, term: str) -> bool:
    return term in disabled or f"{sensor}.{term}" in disabled


def _error_matrix(spec: SensorSpec, rng_sf, rng_mis, off_sf: bool, off_mis: bool) -> np.ndarray:
    sf = rng_sf.standard_normal(3) * spec.scale_factor
    mis = rng_mis.standard_normal((3, 3)) * spec.misalignment
    M = np.zeros((3, 3))
    if not off_mis:
        M += mis - np.diag(np.diag(mis))
    if not off_sf:
        M += np.diag(sf)
    return M


def _inrun_bias(spec: SensorSpec, n: int, dt: float, rng_bi, rng_rrw, off_bi: bool,
                off_rrw: bool) -> np.ndarray:
    """(n, 3) in-run bias at the output samples: instability + rate random walk."""
    b = np.zeros((n, 3))
    if not off_bi and spec.bias_instability > 0 and spec.bias_model == "gauss-markov":
        # started in the stationary distribution one sample before the first output
        b += gauss_markov(rng_bi, n + 1, dt, np.full(3, spec.gm_sigma), spec.bias_tau_s)[1:]
    else:
        w_bi = rng_bi.standard_normal((n + 1, 3))
        if not off_bi and spec.bias_instability > 0:
            b += np.cumsum(spec.bias_instability / math.sqrt(spec.bias_tau_s) * math.sqrt(dt) * w_bi[1:],
                           axis=0)
    w_rrw = rng_rrw.standard_normal((n, 3))
    if not off_rrw and spec.rate_random_walk > 0:
        b += np.cumsum(spec.rate_random_walk * math.sqrt(dt) * w_rrw, axis=0)
    return b


def _quantize(x: np.ndarray, q: float) -> np.ndarray:
    """Quantize increments with the remainder carried: differences of the quantized cumulative sum."""
    c = np.cumsum(x, axis=0)
    qc = q * np.floor(c / q + 0.5)
    return np.diff(np.vstack([np.zeros((1, x.shape[1])), qc]), axis=0)


def simulate_imu(truth, grade: Grade, seed: int = 0, unit_seed: int | None = None,
                 lever_arm_b_m=(0.0, 0.0, 0.0), output_rate_hz: float | None = None,
                 jitter_s: float = 0.0, disabled=(), gyro_steps=()) -> ImuRun:
    """Corrupt the truth increments with a grade's errors.

    Parameters
    ----------
    truth : truth table (t_s, increments, inertial rates at the truth rate)
    grade : :class:`~testbed.sensors.grades.Grade`
    seed : run seed (turn-on bias, instability, noise, jitter)
    unit_seed : seed of the part's eq. 7.1 coefficients (default: ``seed``)
    lever_arm_b_m : IMU position relative to the centre of gravity, body FRD, m
    output_rate_hz : IMU output rate (default: the grade's, else the truth rate); must divide
        the truth rate; increments are summed over each output interval
    jitter_s : 1-sigma timestamp jitter of the reported sample times, s (<= 0.1 sample period)
    disabled : terms of :data:`TERMS` to switch off ("random_walk", "gyro.scale_factor", ...)
    gyro_steps : injected gyro faults, [(axis, rate [rad/s], start_s, end_s)]
        (:func:`testbed.sensors.faults.gyro_steps`): part of the bias over each increment
        that ends in [start_s, end_s), so saturation and quantization apply to them
    """
    import pandas as pd

    disabled = set(disabled)
    unknown = {d.split(".", 1)[-1] for d in disabled} - set(TERMS)
    if unknown or any(d.split(".", 1)[0] not in ("gyro", "accel") for d in disabled if "." in d):
        raise InputError(f"disabled terms: unknown {sorted(disabled - set(TERMS))} (allowed: "
                         f"{', '.join(TERMS)}, each optionally prefixed gyro. or accel.)")
    unit_seed = seed if unit_seed is None else unit_seed
    t = truth["t_s"].to_numpy()
    dt_truth = float(np.median(np.diff(t)))
    truth_rate = 1.0 / dt_truth
    rate = float(output_rate_hz or grade.output_rate_hz or truth_rate)
    m = truth_rate / rate
    if abs(m - round(m)) > 1e-6 or round(m) < 1:
        raise InputError(f"output_rate_hz: {rate:g} does not divide the truth rate {truth_rate:g} Hz "
                         f"(allowed: {truth_rate:g}/k for an integer k)")
    m = int(round(m))
    rate = round(truth_rate / m, 6)      # the median step is only good to rounding
    # one (n, 3) array each (a multi-column to_numpy builds a new one; dv is changed in place)
    dth = truth[DTHETA_COLS].to_numpy(dtype=float)
    dv = truth[DV_COLS].to_numpy(dtype=float, copy=True)
    lever = np.asarray(lever_arm_b_m, float)
    if not _off(disabled, "accel", "lever_arm") and np.any(lever != 0.0):
        # f_imu = f_cg + dw/dt x l + w x (w x l), integrated over each truth interval
        w = truth[RATE_COLS].to_numpy()
        cen = np.cross(w, np.cross(w, lever))
        dv[1:] += np.cross(w[1:] - w[:-1], lever) + 0.5 * (cen[1:] + cen[:-1]) * np.diff(t)[:, None]
    # sum truth increments over each output interval (row 0 of truth is the epoch)
    n = (len(t) - 1) // m
    sl = slice(1, 1 + n * m)
    if m > 1:           # (a sum over one sample is that sample: no copy at the truth rate)
        dth = dth[sl].reshape(n, m, 3).sum(axis=1)
        dv = dv[sl].reshape(n, m, 3).sum(axis=1)
    else:
        dth, dv = dth[sl], dv[sl]
    t_out = t[0:1 + n * m:m]
    dt = m * dt_truth

    u = _streams(unit_seed, 1)
    r = _streams(seed, 2)
    rec: dict = {"grade": grade.name, "seed": int(seed), "unit_seed": int(unit_seed),
                 "output_rate_hz": rate, "lever_arm_b_m": lever.tolist(),
                 "disabled": sorted(disabled), "spec": grade.spec_dict()}
    out = {}
    bias_series = {}
    for sensor, spec, inc in (("gyro", grade.gyro, dth), ("accel", grade.accel, dv)):
        off = lambda term: _off(disabled, sensor, term)  # noqa: E731
        b_fixed = u["bias_fixed"].standard_normal(3) * spec.bias_fixed * (not off("bias_fixed"))
        M = _error_matrix(spec, u["scale_factor"], u["misalignment"], off("scale_factor"), off("misalignment"))
        G = u["g_misalignment"].standard_normal((3, 3, 3)) * spec.g_misalignment
        for i in range(3):
            G[i, i, :] = 0.0
        if sensor == "accel" or off("g_misalignment"):
            G[:] = 0.0
        b_rtr = r["bias_rtr"].standard_normal(3) * spec.bias_rtr * (not off("bias_rtr"))
        b_in = _inrun_bias(spec, n, dt, r["bias_instability"], r["rate_random_walk"],
                           off("bias_instability"), off("rate_random_walk"))
        bias = b_fixed + b_rtr + b_in                         # (n, 3), unit/s
        if sensor == "gyro" and gyro_steps:
            from testbed.sensors.faults import add_gyro_steps
            add_gyro_steps(t_out[1:], bias, gyro_steps)
        meas = inc + bias * dt + inc @ M.T
        if sensor == "gyro":
            a_mean = dv / dt
            meas += np.einsum("ijk,nk,nj->ni", G, a_mean, inc)
        noise = r["random_walk"].standard_normal((n, 3)) * spec.random_walk * math.sqrt(dt)
        if not off("random_walk"):
            meas += noise
        sat = np.zeros((n, 3), bool)
        if not off("saturation") and math.isfinite(spec.range):
            lim = spec.range * dt
            sat = np.abs(meas) > lim
            meas = np.clip(meas, -lim, lim)
        if not off("quantization") and spec.lsb > 0:
            meas = _quantize(meas, spec.lsb)
        out[sensor] = (meas, sat)
        bias_series[sensor] = bias
        rec[sensor] = {
            "bias_fixed": b_fixed.tolist(), "bias_rtr": b_rtr.tolist(),
            "error_matrix": M.tolist(), "scale_factor": np.diag(M).tolist(),
            "bias_in_run_initial": b_in[0].tolist() if n else [0.0, 0.0, 0.0],
            "unit": "rad/s" if sensor == "gyro" else "m/s^2",
        }
        if sensor == "gyro":
            rec[sensor]["g_misalignment_rad_per_mps2"] = G.tolist()
    jit = r["jitter"].standard_normal(n + 1)
    t_rep = t_out.copy()
    if jitter_s > 0 and not _off(disabled, "gyro", "jitter"):
        if jitter_s > 0.1 * dt:
            raise InputError(f"jitter_s: {jitter_s:g} is out of range (allowed: 0 <= jitter_s <= "
                             f"{0.1 * dt:g}, a tenth of the sample period)")
        t_rep = t_out + jitter_s * jit
    rec["jitter_s"] = float(jitter_s)
    (g_meas, g_sat), (a_meas, a_sat) = out["gyro"], out["accel"]
    flags = np.zeros(n + 1, np.uint8)
    for k in range(3):
        flags[1:] |= (g_sat[:, k].astype(np.uint8) << k) | (a_sat[:, k].astype(np.uint8) << (k + 3))
    rec["saturated_samples"] = {"gyro": int(g_sat.any(axis=1).sum()), "accel": int(a_sat.any(axis=1).sum())}
    # one column at a time, row 0 the epoch (no increment, no bias): no (n, 6) intermediates
    imu = pd.DataFrame({"t_s": t_rep, **_columns(DTHETA_COLS + DV_COLS, (g_meas, a_meas), 0.0),
                        "sat_flags": flags}, copy=False)
    bias = pd.DataFrame({"t_s": t_out, **_columns(BIAS_COLS[1:], (bias_series["gyro"],
                                                                  bias_series["accel"]), np.nan)},
                        copy=False)
    return ImuRun(imu=imu, bias=bias, errors=rec)


def _columns(names, blocks, first: float) -> dict:
    """{name: (n + 1,) column}: the columns of the (n, 3) ``blocks`` in order, each after a
    first row ``first``."""
    out = {}
    cols = [b[:, i] for b in blocks for i in range(b.shape[1])]
    for name, c in zip(names, cols):
        x = np.empty(len(c) + 1)
        x[0] = first
        x[1:] = c
        out[name] = x
    return out
