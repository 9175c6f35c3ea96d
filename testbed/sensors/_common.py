"""Helpers shared by the sensor models (IMU, GNSS, baro, airspeed, magnetometer).

Epochs lie on the grid ``t_k = t0 + k / rate_hz`` from the first truth time
(:func:`epochs_s`); truth is interpolated linearly in time (:func:`truth_columns_at`; attitude by
normalized linear quaternion interpolation, :func:`quat_at`).  Randomness: one child
generator per error source, seeded from the run's generator in a fixed order
(:func:`child_rngs`); :func:`gauss_markov` is the exactly discretized first-order
Gauss-Markov process, started stationary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from testbed.errors import check_times
from testbed.io.schema import QUAT_COLS


def child_rngs(rng: np.random.Generator, names: Sequence[str]) -> dict[str, np.random.Generator]:
    """One generator per name, seeded in order from ``rng`` (advancing it by len(names) draws)."""
    seeds = rng.integers(0, 2**63, size=len(names), dtype=np.int64)
    return {k: np.random.default_rng(int(x)) for k, x in zip(names, seeds)}


def gauss_markov(rng: np.random.Generator, n: int, dt_s: float, sigma, tau_s: float) -> np.ndarray:
    """(n, len(sigma)) first-order Gauss-Markov samples, exact discretization, stationary start.

    Always draws n x len(sigma) normals (so the stream position never depends on sigma)."""
    sigma = np.atleast_1d(np.asarray(sigma, float))
    w = rng.standard_normal((n, sigma.size))
    if n == 0 or not np.any(sigma > 0):
        return np.zeros((n, sigma.size))
    phi = math.exp(-dt_s / tau_s)
    u = w * (sigma * math.sqrt(1.0 - phi * phi))
    u[0] = w[0] * sigma
    from scipy.signal import lfilter          # here: scipy.signal loads most of scipy
    return lfilter([1.0], [1.0, -phi], u, axis=0)


def truth_columns_at(truth: pd.DataFrame, t_s: np.ndarray, cols: Sequence[str]) -> np.ndarray:
    """(len(t_s), len(cols)) truth columns interpolated linearly in time (``np.interp`` per
    column, held at the end rows).  The sensors' sampling of truth; scoring's
    :func:`testbed.scoring.truth_at` is another interpolation (whole solutions, the truth rows
    themselves at row times, NaN outside the span): their roundings differ, so the sensor
    streams keep this one."""
    T = truth["t_s"].to_numpy(float)
    return np.stack([np.interp(t_s, T, truth[c].to_numpy(float)) for c in cols], axis=-1)


def quat_at(truth: pd.DataFrame, t_s: np.ndarray) -> np.ndarray:
    """(len(t_s), 4) q_nb at t_s: normalized linear interpolation on the shorter arc."""
    T = truth["t_s"].to_numpy(float)
    Q = truth[QUAT_COLS].to_numpy(float)
    i = np.clip(np.searchsorted(T, t_s, side="right") - 1, 0, len(T) - 2)
    a = ((t_s - T[i]) / (T[i + 1] - T[i]))[:, None]
    q1 = np.where((np.sum(Q[i] * Q[i + 1], axis=1) < 0)[:, None], -Q[i + 1], Q[i + 1])
    q = (1.0 - a) * Q[i] + a * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def epochs_s(truth: pd.DataFrame, rate_hz: float) -> np.ndarray:
    """Sensor epochs t0 + k / rate_hz within the truth's time span."""
    T = truth["t_s"].to_numpy(float)
    check_times(T, "truth")
    n = int(math.floor((T[-1] - T[0]) * rate_hz + 1e-9)) + 1
    return T[0] + np.arange(n) / rate_hz
