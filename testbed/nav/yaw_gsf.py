"""A heading reference from GNSS velocity alone: the Gaussian-sum yaw estimator.

Why: a loosely coupled filter sees heading only through horizontal acceleration, and its
error model is linear in a small heading error.  After minutes of straight flight on a MEMS
gyro (an uncalibrated z bias of 0.2-1 deg/s) the heading can be tens of degrees off, and the
first steep turn then drives the filter outside its linear range: it rejects the fixes or
converges to a wrong heading.  This estimator cannot lose the heading that way, because it
never commits to one: N yaw hypotheses spread round the circle (ArduPilot EKF3's and PX4
EKF2's EKF-GSF yaw estimator, the anchors), each a 3-state EKF (v_N, v_E, yaw) driven by a
yaw-free AHRS, weighted by how well each predicts the GNSS velocity.  Any horizontal
acceleration (a turn, a speed change) makes the right hypothesis win within seconds; in
unaccelerated flight the weights stay put and the predicted sigma grows with the gyro's
uncertainty, as it should.

It is a shared, sensor-level reference (like :class:`~testbed.nav.navigator.Compensation`),
not a platform: the filters reset their heading from it when their own has been lost
(:meth:`YawGsf.heading_at`), and the master sees its sigma.

The AHRS: the compensated gyro increments, levelled toward the measured "up" (specific force
less the centripetal acceleration w x (V, 0, 0) of a vehicle flying along its x axis at the
GNSS speed V, weighted down away from 1 g) with gain ``tilt_gain``.  Its heading is
arbitrary: model i's heading is the AHRS's plus its offset delta_i.
"""

from __future__ import annotations

import math

import numpy as np

from testbed.kernels import yaw_gsf as K
from testbed.rotations import wrap_pi, yaw_from_quat

#: hypotheses: 12 spread 30 deg apart, each within +-15 deg of its linear range (a 3 s,
#: 180 deg, 70 deg-bank turn with 1 Hz fixes leaves no time for a wider one to converge)
N_MODELS = 12
#: a model's normalized innovation squared (2 dof) above which it is judged by its
#: likelihood only, not corrected (chi-square 2 dof, 1e-4)
MODEL_GATE = 18.4


class YawGsf:
    """The estimator over one run (rows = the run's IMU samples).

    Parameters
    ----------
    t_s : (n,) the run's sample times [s]
    row0 : the first navigated row; q_nb0 (4,) the start attitude (its level seeds the AHRS;
        its heading is only where the first hypothesis sits); v_n0 (3,) the start velocity [m/s]
    gyro_bias_sigma_radps : residual gyro bias 1-sigma [rad/s]: the hypotheses' heading
        sigma grows by it per second (a bias is constant); ``bias_sigma`` (callable -> rad/s
        or None) gives the current figure of the shared compensation block by block
    gyro_scale : gyro scale-factor/misalignment figure: heading variance per radian turned
    accel_noise_mps2 : horizontal acceleration error (the AHRS's tilt error times g and the
        accelerometer's errors), correlated over ``accel_corr_s`` [s]
    tilt_gain : the AHRS's levelling gain [1/s]; bias_gain : its integral's [1/s^2]
    """

    def __init__(self, t_s, row0, q_nb0, v_n0, gyro_bias_sigma_radps, gyro_scale=0.01,
                 accel_noise_mps2=0.5, accel_corr_s=5.0, tilt_gain=0.2, bias_gain=0.02,
                 g_mps2=9.81, n_models=N_MODELS, bias_sigma=None):
        n = len(t_s)
        self.t = t_s
        self.row0 = int(row0)
        self.g = float(g_mps2)
        self.q_a = np.asarray(q_nb0, float).copy()
        self.delta = np.array([math.remainder(2.0 * math.pi * i / n_models, 2.0 * math.pi)
                               for i in range(n_models)])
        self.v = np.tile(np.asarray(v_n0, float)[:2], (n_models, 1))
        half = math.pi / n_models
        self.P = np.zeros((n_models, 3, 3))
        self.P[:, 0, 0] = self.P[:, 1, 1] = 0.5 ** 2
        self.P[:, 2, 2] = half ** 2
        self.logw = np.zeros(n_models)
        self.q_v = float(accel_noise_mps2) ** 2 * float(accel_corr_s)
        self.sig_b = float(gyro_bias_sigma_radps)
        self.bias_sigma = bias_sigma
        self.k_turn = float(gyro_scale) ** 2 * 0.5
        self.tilt_gain = float(tilt_gain)
        self.bias_gain = float(bias_gain)
        self.b_ahrs = np.zeros(3)
        self.bias_max = 3.0 * float(gyro_bias_sigma_radps)
        self.speed = float(np.linalg.norm(v_n0))
        #: the AHRS heading [rad] and cumulative horizontal A-frame velocity increment [m/s]
        #: per row (the latter gives the models' velocity at a fix's own epoch)
        self.yaw_a = np.full(n, np.nan)
        self.dv_a = np.full((n, 2), np.nan)
        self.yaw_a[self.row0] = yaw_from_quat(self.q_a)
        self.dv_a[self.row0] = 0.0
        #: the estimate per row: heading [rad], 1-sigma [rad]
        self.yaw = np.full(n, np.nan)
        self.sigma = np.full(n, np.nan)
        self.mean, self.sig = K.estimate(self.delta, self.P, self.logw)
        self.fixes_used = 0

    def advance(self, blk) -> None:
        """Integrate the block's rows (the navigator's compensated increments)."""
        a, b = blk.a, blk.b
        if self.bias_sigma is not None:
            sb = self.bias_sigma()
            if sb is not None and math.isfinite(sb):
                self.sig_b = float(sb)
        cum = np.empty((b - a + 1, 2))
        ya = np.empty(b - a + 1)
        K.advance(np.ascontiguousarray(blk.t_s), np.ascontiguousarray(blk.dtheta_rad),
                  np.ascontiguousarray(blk.dv_mps), self.q_a, self.b_ahrs, self.delta, self.v,
                  self.P, self.q_v, self.sig_b, self.k_turn, self.tilt_gain, self.bias_gain,
                  self.bias_max, self.g, self.speed, cum, ya)
        self.dv_a[a + 1:b + 1] = self.dv_a[a] + cum[1:]
        self.yaw_a[a + 1:b + 1] = ya[1:]
        self.yaw[a + 1:b + 1] = wrap_pi(ya[1:] + self.mean)
        self.sigma[a + 1:b + 1] = self.sig

    def aid(self, fixes, blk) -> None:
        """Update with the horizontal GNSS velocity of each fix (at its valid epoch)."""
        b = blk.b
        for f in fixes:
            v = np.asarray(f.v_n_mps, float)
            if not np.all(np.isfinite(v[:2])):
                continue
            k = int(np.searchsorted(self.t, f.t_s))
            if k <= self.row0:
                continue
            k = min(k, b)
            w = (f.t_s - self.t[k - 1]) / (self.t[k] - self.t[k - 1])
            at = self.dv_a[k - 1] + w * (self.dv_a[k] - self.dv_a[k - 1])
            if not np.all(np.isfinite(at)):
                continue
            sA = self.dv_a[b] - at
            r = np.asarray(f.sigma_vel_ned_mps, float)[:2] ** 2
            K.update(float(v[0]), float(v[1]), float(r[0]), float(r[1]), float(sA[0]),
                     float(sA[1]), self.delta, self.v, self.P, self.logw, MODEL_GATE)
            self.speed = float(np.linalg.norm(v))
            self.fixes_used += 1
        if fixes:
            self.mean, self.sig = K.estimate(self.delta, self.P, self.logw)
            self.yaw[b] = wrap_pi(self.yaw_a[b] + self.mean)
            self.sigma[b] = self.sig

    def heading_at(self, row: int) -> tuple[float, float]:
        """(heading [rad], 1-sigma [rad]) of the estimate at a processed row."""
        return float(self.yaw[row]), float(self.sigma[row])

    @property
    def weights(self) -> np.ndarray:
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()
