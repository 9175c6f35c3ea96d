"""Applying a factory calibration to raw IMU increments (book ch. 4: before the navigation
algorithm uses them, the raw indications are corrected with the biases, scale factors and
installation errors of the factory calibration).  The navigator does this once, before
alignment, when its configuration holds a calibration (:mod:`testbed.calibration` estimates
one and writes its file); the in-run bias subtraction that follows, block by block, is the
kernel :func:`testbed.kernels.compensation.compensate`.

The sensor model (:mod:`testbed.sensors.imu`) produces, per output interval of length dt,
from the true increments dth, dv (eq. 7.1 on the interval-mean rate and specific force)

    dv_m  = (I + S) dv + alpha dt
    dth_m = (I + M + G(a)) dth + beta dt,   G(a)_ij = sum_k beta_ijk a_k,  a = dv / dt

so the compensation inverts that, **exactly** (not to first order): first the accelerometer,
dv = (I + S)^-1 (dv_m - alpha dt), then, with a = dv/dt from the compensated increment,
dth = (I + M + G(a))^-1 (dth_m - beta dt), a 3x3 solve per sample.  Why exact: the
first-order form dv ~ dv_m - alpha dt - S dv_m leaves S^2 dv, which for an uncalibrated
MEMS (S ~ 1 % scale factor and 10 mrad misalignment, ``book-mems``) is ~1e-4 g at 1 g, about
as large as what a good calibration leaves; the exact solve costs a few milliseconds per
100k samples.  With the true coefficients and no other error term the compensated stream
equals the true increments to rounding; with the other terms on, it is the truth plus
(I + S)^-1 (or (I + M + G)^-1) applied to the turn-on bias, in-run drift, noise and
quantization, which is what calibration cannot remove (and, for the gyros, beta_ijk times
the accelerometers' share of that error, through a: second order, ~1e-4 of it).

Coefficients the calibration does not give (null estimates, absent names) are taken as 0:
left in the stream.  Row 0 is the epoch (no interval, no increment) and is passed through;
``dt`` of row k is t_k - t_{k-1} (the sensor model applies the bias over the nominal
interval, the same when the times are not jittered).  Every other column is passed through.
"""

from __future__ import annotations

import numpy as np

from testbed.errors import InputError, check_times
from testbed.io.schema import DTHETA_COLS, DV_COLS


def apply_calibration(imu, calibration):
    """The IMU stream ``imu`` (DataFrame: t_s, dth*_rad, dv*_mps, ...) compensated with
    ``calibration`` (:class:`~testbed.calibration.calfile.Calibration`, or anything with its
    ``arrays()``); a new DataFrame.

    Pure and vectorized: no state, no loop over samples.
    """
    missing = [c for c in ["t_s"] + DTHETA_COLS + DV_COLS if c not in imu.columns]
    if missing:
        raise InputError(f"IMU stream: missing columns {', '.join(missing)} (allowed: the IMU schema, "
                         f"t_s, {', '.join(DTHETA_COLS + DV_COLS)})")
    t = imu["t_s"].to_numpy(dtype=float)
    check_times(t, "IMU stream", min_rows=0)
    p = calibration.arrays()
    dth = imu[DTHETA_COLS].to_numpy(dtype=float)
    dv = imu[DV_COLS].to_numpy(dtype=float)
    out = imu.copy()
    if len(t) < 2:
        return out
    dt = np.diff(t)[:, None]
    dv_c = np.linalg.solve(np.eye(3) + p["accel_matrix"], (dv[1:] - p["accel_bias_mps2"] * dt).T).T
    rhs = dth[1:] - p["gyro_bias_radps"] * dt
    G = p["gyro_g_rad_per_mps2"]
    if np.any(G):
        Mn = np.eye(3) + p["gyro_matrix"] + np.einsum("ijk,nk->nij", G, dv_c / dt)
        dth_c = np.linalg.solve(Mn, rhs[..., None])[..., 0]
    else:
        dth_c = np.linalg.solve(np.eye(3) + p["gyro_matrix"], rhs.T).T
    out.loc[out.index[1:], DTHETA_COLS] = dth_c
    out.loc[out.index[1:], DV_COLS] = dv_c
    return out
