"""P1, the self-damped platform: acceleration-damped leveling with adaptive smoothing.

No external aid.  Per horizontal channel the apparent acceleration a~ (the computed
velocity's rate over a block, in the computed frame) is, in the book's single-channel
model (appendix C),

    z = a~ = dV' + a_true,        dV' = -g Phi + B

the acceleration *error* dV' plus the true acceleration, which is the measurement
noise.  An adaptive scalar Kalman filter estimates e = dV' (random walk, process noise
q) from z with a noise variance that adapts to the detected maneuver level:

    R_k = r_min + m_k,    m_k = max(nu_k^2, a m_{k-1} + (1 - a) nu_k^2),  a = exp(-dt/tau_m)

(nu = z - e_prior: fast attack, slow release), so in smooth flight the filter is a
first-order lag of ``smoothing_tau_s`` on a~ and in a turn its gain collapses and e
holds: the platform coasts as P0 instead of erecting to the apparent vertical.  The
damping law is the PI of :func:`testbed.nav.damping.self_damped` on e:

    w_c = kp e + ki xi,   xi' = e

placing the tilt loop at omega_n = 1/(zeta tau_s).  ``q`` follows from the lag wanted:
the steady gain K of the random-walk filter at R = r_min satisfies K^2/(1-K) = q dt / r_min,
K = 1 - exp(-dt / smoothing_tau_s).

The velocity is slaved (see the damping model): P1 is a level reference; it claims no
velocity or position accuracy (NaN sigma).  Predicted level 1-sigma:
sqrt((B/g)^2 + P_e/g^2 + (sigma_w / omega_n)^2).
"""

from __future__ import annotations

import math

import numpy as np

from testbed.nav import damping
from testbed.nav.platforms.base import CHANNELS, Block, Platform
from testbed.nav.platforms.schuler import ctx_bias_sigma


class SelfDampedPlatform(Platform):
    """P1.  tau_s [s], zeta [-]: the PI loop; smoothing_tau_s [s]: the smooth-flight lag;
    accel_floor_mps2: sqrt(r_min), the true acceleration's floor in smooth flight
    (turbulence); release_tau_s: how fast the maneuver level decays; nominal_dt_s: the
    tick the filter is tuned for."""

    name = "self_damped"

    def __init__(self, init, t_s, ctx, tau_s=120.0, zeta=0.7, smoothing_tau_s=5.0,
                 accel_floor_mps2=0.1, release_tau_s=10.0, nominal_dt_s=1.0):
        super().__init__(init, t_s, ctx)
        self.smoothing_tau_s = float(smoothing_tau_s)
        m = damping.self_damped(tau_s, zeta, lat_rad=init.lat_rad, alt_m=init.alt_m)
        self.kp = m.gains["kp_rad_s_per_m"]
        self.ki = m.gains["ki_rad_per_m"]
        self.omega_n = m.design["omega_n_radps"]
        self.g = m.g_mps2
        self.r_min = accel_floor_mps2 ** 2
        K = 1.0 - math.exp(-nominal_dt_s / self.smoothing_tau_s)
        self.q = self.r_min * K * K / (1.0 - K) / nominal_dt_s
        self.release_tau_s = release_tau_s
        # filter state per channel: e [m/s^2], P_e [(m/s^2)^2], maneuver level m, xi [m/s]
        self.e = np.zeros(2)
        self.P = np.full(2, self.r_min)
        self.m = np.zeros(2)
        self.xi = np.zeros(2)
        #: the filter's gain per tick (both channels), for the record
        self.gain_history = []

    def model(self, lat_rad=None, alt_m=None):
        """The python-control model of what this platform does in smooth flight."""
        return damping.self_damped(1.0 / (self.omega_n * self._zeta()), self._zeta(),
                                   lat_rad=self.init.lat_rad if lat_rad is None else lat_rad,
                                   alt_m=self.init.alt_m if alt_m is None else alt_m,
                                   smoothing_tau_s=self.smoothing_tau_s)

    def _zeta(self):
        return self.kp * self.g / (2.0 * self.omega_n)

    def end_block(self, blk: Block) -> None:
        dt = blk.dt_s
        if dt <= 0:
            return
        v = self.sol.v_n_mps
        a_app = (v[blk.b] - v[blk.a]) / dt
        decay = math.exp(-dt / self.release_tau_s)
        gains = np.empty(2)
        c = self.sd.corr
        for ch, (iv, it, s) in enumerate(CHANNELS):
            Pp = self.P[ch] + self.q * dt
            nu = a_app[iv] - self.e[ch]
            self.m[ch] = max(nu * nu, decay * self.m[ch] + (1.0 - decay) * nu * nu)
            R = self.r_min + self.m[ch]
            K = Pp / (Pp + R)
            self.e[ch] += K * nu
            self.P[ch] = (1.0 - K) * Pp
            gains[ch] = K
            self.xi[ch] += self.e[ch] * dt
            c[it] = s * (self.kp * self.e[ch] + self.ki * self.xi[ch])
        self.gain_history.append((float(blk.t_s[-1]), gains))

    def report(self, blk: Block) -> None:
        sg, sa = ctx_bias_sigma(self.ctx)
        yaw, acc = self.track_heading(blk)
        tilt = math.sqrt((sa / self.g) ** 2 + float(np.max(self.P)) / self.g ** 2
                         + (sg / self.omega_n) ** 2 + (yaw * acc / self.g) ** 2)
        nan = np.nan
        self.fill_sigma(blk, np.array([tilt, tilt, yaw, nan, nan, nan, nan, nan, nan]))
