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
first-order lag of ``smoothing_tau_s`` on a~ and in a turn its gain collapses.  Collapsed
is not zero: a 15-degree-bank turn of 30 s still leaked 0.17 m/s^2 into e (a 17 mrad tilt
after the turn), so an innovation beyond 3 smooth-flight sigmas is gated out and e holds
(:meth:`SelfDampedPlatform._smooth`): the platform coasts as P0 instead of erecting to the
apparent vertical, and takes an innovation that outlasts ``hold_max_s`` as an error.  The
damping law is the PI of :func:`testbed.nav.damping.self_damped` on e:

    w_c = kp e + ki xi,   xi' = min(1, K_k / K_smooth) e

placing the tilt loop at omega_n = 1/(zeta tau_s).  ``q`` follows from the lag wanted:
the steady gain K of the random-walk filter at R = r_min satisfies K^2/(1-K) = q dt / r_min,
K = 1 - exp(-dt / smoothing_tau_s).

The accelerometer bias B that P1 levels against is what the shared compensation leaves of
the part's: the compensation carries the ``ekf``'s bias estimates, learned while GNSS aids
it (:class:`testbed.nav.navigator.Compensation`), so P1's smooth-flight floor is the
residual's B/g, not the raw part's (``bench/p1_level_floor.py`` measures both).  Through
turns the ``ekf`` separates the horizontal bias from the tilt only as far as the gyro's
scale factor and misalignment (not estimated into the compensation) let it.

At the start of a GNSS outage P1 is re-seeded from the ``ekf`` (:meth:`aiding_lost`): the
multiplatform hand-over, so that the self-damped loop starts from the best level there is.

The velocity is slaved (see the damping model): P1 is a level reference; it claims no
velocity or position accuracy (NaN sigma).  Predicted level 1-sigma:
sqrt((B/g)^2 + sigma_noise^2 + (P_e - P_smooth)/g^2 + sigma_drift^2 + (psi a / g)^2), with B
the shared accelerometer bias uncertainty, sigma_noise the loop's response to smooth-flight
acceleration noise (:func:`_noise_tilt_sigma`), P_e - P_smooth what a maneuver left unfollowed
(and what a gated coast added), sigma_drift the loop's steady response to the gyro's in-run
drift (:meth:`_drift_tilt_sigma`) and psi a / g the heading-error coupling
(:meth:`~testbed.nav.platforms.base.Platform.track_heading`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from testbed.kernels import strapdown as K
from testbed.nav import damping
from testbed.nav.platforms.base import CHANNELS, YAW, Block, Platform, sigma_row
from testbed.nav.platforms.schuler import ctx_bias_sigma


class SelfDampedPlatform(Platform):
    """P1.  tau_s [s], zeta [-]: the PI loop; smoothing_tau_s [s]: the smooth-flight lag;
    accel_floor_mps2: sqrt(r_min), the true acceleration's floor in smooth flight
    (turbulence); release_tau_s: how fast the maneuver level decays; nominal_dt_s: the
    tick the filter is tuned for; gate_sigma: the maneuver gate, in smooth-flight sigmas of
    the innovation (0 or None: no gate, the adaptive R alone); hold_max_s [s]: the longest
    the gate holds before the innovation counts as an error to take up (:meth:`_smooth`)."""

    name = "self_damped"

    def __init__(self, init, t_s, ctx, tau_s=60.0, zeta=0.7, smoothing_tau_s=5.0,
                 accel_floor_mps2=0.1, release_tau_s=10.0, nominal_dt_s=1.0, reseed=True,
                 gate_sigma=3.0, hold_max_s=60.0):
        super().__init__(init, t_s, ctx)
        self.smoothing_tau_s = float(smoothing_tau_s)
        #: the lag the python-control model carries: the filter's own plus one tick, the
        #: delay of forming a~ as a block mean (half a tick) and holding w_c over the next
        #: block (half a tick)
        self.model_lag_s = self.smoothing_tau_s + float(nominal_dt_s)
        self.tau_s, self.zeta = float(tau_s), float(zeta)
        self.r_min = accel_floor_mps2 ** 2
        K = 1.0 - math.exp(-nominal_dt_s / self.smoothing_tau_s)
        # gains placed on the sampled loop (lag and tick included), so that the platform as it
        # runs has the design's zeta and omega_n
        self.gains = _placed_gains(float(tau_s), float(zeta), float(nominal_dt_s), K,
                                   round(float(init.lat_rad), 3), round(float(init.alt_m), -1))
        m = damping.self_damped(tau_s, zeta, lat_rad=init.lat_rad, alt_m=init.alt_m)
        m = replace(m, gains=dict(self.gains))
        self.kp = self.gains["kp_rad_s_per_m"]
        self.ki = self.gains["ki_rad_per_m"]
        self.omega_n = m.design["omega_n_radps"]
        self.g = m.g_mps2
        self.q = self.r_min * K * K / (1.0 - K) / nominal_dt_s
        self.K_smooth = K                  # the steady smooth-flight gain
        self.nominal_dt_s = float(nominal_dt_s)
        self.release_tau_s = release_tau_s
        # filter state per channel: e [m/s^2], P_e [(m/s^2)^2], maneuver level m, xi [m/s]
        self.e = np.zeros(2)
        # start at the steady smooth-flight covariance (the gain is then K_smooth at once)
        self.P_smooth = K * self.r_min / (1.0 - K) - self.q * nominal_dt_s
        self.P = np.full(2, self.P_smooth)
        self.m = np.zeros(2)
        self.xi = np.zeros(2)
        self.drift_tilt_sigma = self._drift_tilt_sigma(ctx, m)
        self.noise_tilt_sigma = _noise_tilt_sigma(self.model().sys, self.r_min)
        #: the filter's gain per tick (both channels), for the record
        self.gain_history = []
        self.reseed = bool(reseed)
        self.gate_sigma = float(gate_sigma or 0.0)
        #: the gyro scale-factor/misalignment the compensation leaves (the prior's) [-]
        self.gyro_sm = float(getattr(ctx.prior, "gyro_scale_misalignment", 0.0) or 0.0)
        self.hold_max_s = float(hold_max_s)
        #: per channel, how long the maneuver gate has held [s]
        self.held_s = np.zeros(2)
        #: times [s] P1 was re-seeded from the ekf (outage starts)
        self.reseeds = []

    @staticmethod
    def _drift_tilt_sigma(ctx, m) -> float:
        """Steady level 1-sigma [rad] from the gyro's in-run drift (first-order Gauss-Markov,
        sigma and tau of the prior) through P1's tilt loop, Phi/w = s / (s^2 + g kp s +
        g (1/R + ki)) (the integral absorbs a constant drift; a wandering one leaves this)."""
        from scipy.linalg import solve_continuous_lyapunov
        p = ctx.prior
        sig, tau = p.gyro_bias_instability_radps, max(p.gyro_bias_tau_s, 1.0)
        if sig <= 0:
            return 0.0
        g, R = m.g_mps2, m.R_m
        kp, ki = m.gains["kp_rad_s_per_m"], m.gains["ki_rad_per_m"]
        w0sq, two_zw = g * (1.0 / R + ki), g * kp
        beta = 1.0 / tau
        # states: x1, x2 (canonical form of the loop, tilt = x2), w (the drift)
        A = np.array([[0.0, 1.0, 0.0], [-w0sq, -two_zw, 1.0], [0.0, 0.0, -beta]])
        G = np.array([[0.0], [0.0], [math.sqrt(2.0 * beta) * sig]])
        X = solve_continuous_lyapunov(A, -G @ G.T)
        return math.sqrt(max(X[1, 1], 0.0))

    def model(self, lat_rad=None, alt_m=None, discrete: bool = True):
        """The python-control model of what this platform does in smooth flight: the exact
        sampled-data loop at the nominal tick (:func:`testbed.nav.damping.self_damped_discrete`),
        or with ``discrete=False`` the continuous approximation with the lag ``model_lag_s``."""
        lat = self.init.lat_rad if lat_rad is None else lat_rad
        alt = self.init.alt_m if alt_m is None else alt_m
        if discrete:
            return damping.self_damped_discrete(self.tau_s, self.zeta, self.nominal_dt_s,
                                                self.K_smooth, lat_rad=lat, alt_m=alt,
                                                gains=self.gains)
        return damping.self_damped(self.tau_s, self.zeta, lat_rad=lat, alt_m=alt,
                                   smoothing_tau_s=self.model_lag_s)

    def end_block(self, blk: Block) -> None:
        dt = blk.dt_s
        if dt <= 0:
            return
        v = self.sol.v_n_mps
        a_app = (v[blk.b] - v[blk.a]) / dt
        # what a coast adds to e = -g Phi + B per tick: the gyro drift's tilt grows as
        # g sigma_w T, the gyro scale/misalignment tilts the platform by sigma_sm per radian
        # turned (neither is in the shared compensation)
        sg, _ = ctx_bias_sigma(self.ctx)
        turned = float(np.linalg.norm(blk.dtheta_rad[1:].sum(axis=0)))
        coast = ((self.g * sg) ** 2, (self.g * self.gyro_sm * turned) ** 2)
        gains = np.empty(2)
        c = self.sd.corr
        for ch, (iv, it, s) in enumerate(CHANNELS):
            gains[ch] = self._smooth(ch, float(a_app[iv]), dt, coast)
            c[it] = s * (self.kp * self.e[ch] + self.ki * self.xi[ch])
        self.gain_history.append((float(blk.t_s[-1]), gains))

    def _smooth(self, ch: int, z_mps2: float, dt: float, coast=(0.0, 0.0)) -> float:
        """One tick of channel ``ch``'s adaptive filter on the apparent acceleration z [m/s^2]
        over dt [s]; updates e, P, m and the integral xi, returns the gain.

        The maneuver gate: an innovation beyond ``gate_sigma`` smooth-flight sigmas
        (sqrt(P + r_min)) is true acceleration, not the acceleration error; the filter then
        holds (gain 0) instead of taking a little of it (the adaptive R alone let a 30 s,
        15-degree-bank turn into e: a 17 mrad tilt afterwards, settling over 4 minutes).
        While it holds, e follows its own model under the held command (the loop keeps
        levelling the error it knew: de/dt = -g kp e) and P grows by what the coast adds
        (``coast``: (g sigma_w)^2 per s^2 of the hold, (g sigma_sm turned)^2 per tick), so a
        coast long enough to matter opens the gate again.  After ``hold_max_s`` of holding the
        innovation is an error, not a maneuver: P is raised to it and the filter takes it
        up (no lock-out)."""
        e, P = self.e, self.P
        nu = z_mps2 - e[ch]
        decay = math.exp(-dt / self.release_tau_s)
        self.m[ch] = max(nu * nu, decay * self.m[ch] + (1.0 - decay) * nu * nu)
        R = self.r_min + self.m[ch]
        Pp = P[ch] + self.q * dt
        if self.gate_sigma and nu * nu > self.gate_sigma ** 2 * (Pp + self.r_min):
            if self.held_s[ch] < self.hold_max_s:
                T0 = self.held_s[ch]
                self.held_s[ch] = T0 + dt
                P[ch] = Pp + coast[0] * ((T0 + dt) ** 2 - T0 ** 2) + coast[1]
                e[ch] *= math.exp(-self.g * self.kp * dt)
                return 0.0
            Pp = max(Pp, nu * nu)
        self.held_s[ch] = 0.0
        K = Pp / (Pp + R)
        e[ch] += K * nu
        P[ch] = (1.0 - K) * Pp
        # integrate e only as far as the filter currently believes it (K / K_smooth): a
        # held estimate in a maneuver must not ramp the command up
        self.xi[ch] += min(K / self.K_smooth, 1.0) * e[ch] * dt
        return K

    def aiding_lost(self, platforms: dict, blk: Block) -> None:
        """Take over from the aided solution: at the start of an outage P1 is re-seeded with
        the ``ekf``'s attitude, velocity and position (the best state there is), keeping its
        integral (its drift compensation) and restarting its smoothing filter.  From there the
        self-damped loop bounds the level error that the coasting filter lets grow with the
        gyro's in-run drift.  Without an ``ekf`` (or ``reseed=False``) P1 stays as it is."""
        src = platforms.get("ekf")
        if src is None or not self.reseed:
            return
        st, so = self.sd.state, src.sd.state
        shift = so[:K.S_QZ + 1] - st[:K.S_QZ + 1]
        st[:K.S_QZ + 1] = so[:K.S_QZ + 1]
        for i_prev, i in ((K.S_VN_PREV, K.S_VN), (K.S_VE_PREV, K.S_VE), (K.S_VD_PREV, K.S_VD),
                          (K.S_LAT_PREV, K.S_LAT), (K.S_H_PREV, K.S_H)):
            st[i_prev] += shift[i]
        self.e[:] = 0.0
        self.m[:] = 0.0
        self.P[:] = self.P_smooth
        self.held_s[:] = 0.0
        # the heading is now the ekf's, and so is its uncertainty
        ys = src.sigma[blk.b, YAW]
        if np.isfinite(ys):
            self.yaw_sigma = float(ys)
        self.reseeds.append(float(blk.t_s[-1]))

    def report(self, blk: Block) -> None:
        sg, sa = ctx_bias_sigma(self.ctx)
        # the full acceleration, not only what the gate lets into e: a hold that runs out
        # takes up a long maneuver's acceleration, heading error and all (capped at the
        # gate's edge the sigma was overconfident: 83 % inside 3 sigma on a book-mems
        # battery run, and the master took P1's 10-degree maneuver level)
        yaw, acc = self.track_heading(blk)
        # P_e above its smooth-flight value: the acceleration error the filter has not been
        # able to follow (held through a maneuver), as a tilt
        held = max(float(np.max(self.P)) - self.P_smooth, 0.0) / self.g ** 2
        tilt = math.sqrt((sa / self.g) ** 2 + self.noise_tilt_sigma ** 2 + held
                         + self.drift_tilt_sigma ** 2 + (yaw * acc / self.g) ** 2)
        self.fill_sigma(blk, sigma_row(tilt, tilt, yaw))           # no velocity or position claim


@functools.lru_cache(maxsize=64)
def _placed_gains(tau_s, zeta, dt_s, K, lat_rad, alt_m) -> dict:
    """:func:`testbed.nav.damping.place_self_damped_discrete`, cached: the placement (a small
    least-squares solve) depends on the start only through g and R, so it takes the latitude
    to 1e-3 rad and the height to 10 m (a change of R by ~1e-6)."""
    return damping.place_self_damped_discrete(tau_s, zeta, dt_s, K, lat_rad=lat_rad, alt_m=alt_m)


def _noise_tilt_sigma(sys, r_min) -> float:
    """Steady level 1-sigma [rad] from smooth-flight true acceleration (white, variance r_min
    per tick) through the sampled loop ``sys`` (discrete Lyapunov equation)."""
    from scipy.linalg import solve_discrete_lyapunov
    A = np.asarray(sys.A, float)
    b = np.asarray(sys.B, float)[:, 2:3]           # true_accel
    # the loop's velocity mode (a pole at z = 1, the slaved velocity) does not reach the
    # tilt; keep the Lyapunov equation solvable by a hair of leakage on it
    X = solve_discrete_lyapunov(A * (1.0 - 1e-9), (b @ b.T) * r_min)
    return math.sqrt(max(X[1, 1], 0.0))
