"""P0, the Schuler-tuned undamped platform: w_c = 0.

The free strapdown (vertical channel baro-damped).  Immune to vehicle acceleration:
its level error is the Schuler oscillation driven by what the shared compensation leaves
of the gyro drift and accelerometer bias, tilt ~ B/g + w sin(nu t)/nu.  The universal
solution and the coast reference in outages.

Predicted accuracy: level 1-sigma sqrt(tilt0^2 + (B/g)^2 + (sigma_w min(t, 1/nu))^2) with
tilt0 the alignment's, sigma_w and B the shared estimates' uncertainty (the EKF's when it
runs, else the prior); heading grows by sigma_w dt each block; velocity and position with the
level error (g tilt t, g tilt t^2/2) on top of the alignment's, capped at the Schuler bound.
"""

from __future__ import annotations

import math

import numpy as np

from testbed.nav.platforms.base import YAW, Block, Platform, sigma_row

NU_RADPS = math.sqrt(9.81 / 6.371e6)


class SchulerPlatform(Platform):
    """P0: no horizontal law."""

    name = "schuler"

    def __init__(self, init, t_s, ctx):
        super().__init__(init, t_s, ctx)
        self.t0 = float(t_s[init.row])

    def report(self, blk: Block) -> None:
        sig = free_inertial_sigma(self.init, self.ctx, float(blk.t_s[-1]) - self.t0)
        # the heading integrates every block's residual z bias: the sum of the shared
        # compensation's sigma over the run so far (track_heading), as self_damped's, not
        # today's sigma times the whole run, which the compensation's learning shrinks under
        # an error already made (13.6 deg claimed, 47 deg off, after 217 s of a book-mems
        # air start: tuning seed 100, c172x)
        sig[YAW], _ = self.track_heading(blk)
        self.fill_sigma(blk, sig)


def free_inertial_sigma(init, ctx, dt_s: float, tilt0=None, yaw0=None, vel0=None, pos0=None):
    """1-sigma row (:func:`~testbed.nav.platforms.base.sigma_row`) of a free-inertial solution dt_s [s] after a state of known sigma.

    The gyro and accelerometer uncertainties are the shared compensation's
    (``ctx.bias_sigma()`` when available: the EKF's), else the prior's."""
    sg, sa = ctx_bias_sigma(ctx)
    g = 9.81
    tilt0 = float(np.hypot(*init.sigma_rpy_rad[:2]) / math.sqrt(2)) if tilt0 is None else tilt0
    yaw0 = float(init.sigma_rpy_rad[2]) if yaw0 is None else yaw0
    vel0 = np.asarray(init.sigma_v_n_mps, float) if vel0 is None else vel0
    pos0 = np.asarray(init.sigma_pos_ned_m, float) if pos0 is None else pos0
    ts = min(dt_s, 1.0 / NU_RADPS)
    tilt = math.sqrt(tilt0 ** 2 + (sa / g) ** 2 + (sg * ts) ** 2)
    yaw = math.hypot(yaw0, sg * dt_s)
    dv = g * math.hypot(tilt0 * ts, 0.5 * sg * ts * ts)
    vel = np.hypot(vel0, dv)
    pos = np.hypot(pos0 + vel0 * dt_s, dv * min(dt_s, 1.0 / NU_RADPS) * 0.5 + 0.0)
    return sigma_row(tilt, tilt, yaw, vel, pos)


def ctx_bias_sigma(ctx):
    """(gyro bias 1-sigma [rad/s], accelerometer bias 1-sigma [m/s^2]) the shared
    compensation leaves: the EKF's current figures if it reported them, else the prior."""
    s = getattr(ctx, "bias_sigma", None)
    if s is None:
        p = ctx.prior
        s = (p.gyro_bias_radps, p.accel_bias_mps2)
    return max(s[0], 1e-7), max(s[1], 1e-6)
