"""P2, the platform damped by GNSS velocity: third-order velocity damping.

Per horizontal channel, with dv = V_ins - V_gnss at the antenna (lever arm applied),
formed at the fix's valid time ``t_s`` (so the receiver latency is compensated: the
INS solution at that epoch is read back from the block, not the current one):

    velocity correction   a_c = -K1 dv                     [m/s^2]
    platform correction   w_c = (K2 dv + K3 xi) / R,  xi' = dv   [rad/s]

held over the next block (the strapdown applies them at every sample: no steps).  In
the book's single-channel model this closes at
s^3 + K1 s^2 + nu^2 (1 + K2) s + nu^2 K3 = (s + p)(s^2 + 2 zeta omega_n s + omega_n^2)
(:func:`testbed.nav.damping.gnss_damped`): tilt -> B/g, and the integral xi recovers the
gyro drift (K3 xi / R -> -w).  A weak position loop (time constant ``pos_tau_s``) keeps
the position on GNSS; it does not enter the tilt loop.  In an outage the velocity and
position corrections stop and the integral's drift estimate is held: P2 coasts as P0
with its last drift correction.  The heading, which the law does not observe, follows the shared
GNSS-velocity heading reference with a first-order loop while that is confident
(:meth:`GnssDampedPlatform._heading_loop`).

Predicted accuracy: aided, the steady-state tilt and velocity sigma of the damping
model driven by the receiver's white velocity noise (continuous Lyapunov equation), the
bias term B/g and the position sigma of the fixes; in an outage, free-inertial growth
from there (:func:`testbed.nav.platforms.schuler.free_inertial_sigma`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from testbed import earth
from testbed.kernels import strapdown as K
from testbed.nav import damping
from testbed.nav.platforms.base import CHANNELS, GNSS_TIMEOUT_S, Block, Platform, sigma_row
from testbed.nav.platforms.schuler import ctx_bias_sigma, free_inertial_sigma
from testbed.rotations import yaw_from_quat


class GnssDampedPlatform(Platform):
    """P2.  omega_n [rad/s], zeta [-], p [rad/s] place the roots; pos_tau_s [s] the position
    loop; outage_after_s [s]: no fix for this long means an outage (corrections stop)."""

    name = "gnss_damped"

    def __init__(self, init, t_s, ctx, omega_n=0.05, zeta=0.7, p=None, pos_tau_s=20.0,
                 outage_after_s=GNSS_TIMEOUT_S, heading_tau_s=20.0, heading_ref_trust_rad=math.radians(10.0),
                 reset_radius_m=30.0, reset_after_s=5.0):
        super().__init__(init, t_s, ctx)
        lat = init.lat_rad
        self.model = damping.gnss_damped(omega_n, zeta, p, lat_rad=lat, alt_m=init.alt_m)
        g = self.model.gains
        self.K1, self.K2, self.K3 = g["K1_per_s"], g["K2"], g["K3_per_s"]
        R_N, R_E = earth.radii(lat)
        self.R = math.sqrt(R_N * R_E) + init.alt_m
        self.xi = np.zeros(2)              # int(dv) dt per channel [m]
        self.k_pos = 1.0 / pos_tau_s
        self.outage_after_s = outage_after_s
        self.t_last_fix = -np.inf
        self.last_pos_sigma = np.asarray(init.sigma_pos_ned_m, float)
        self.aided_sigma = None
        self.outage_start = None
        self._sv = None
        self.heading_tau_s = float(heading_tau_s)
        self.reset_radius_m = float(reset_radius_m)
        self.reset_after_s = float(reset_after_s)
        self._far_since = None
        self._last_reset_t = -math.inf
        self.events: list[tuple[float, str]] = []
        self.heading_trust = float(heading_ref_trust_rad)

    def _gnss_vel_sigma(self) -> float:
        """Horizontal receiver velocity 1-sigma [m/s], the mean of N and E (the run's figure:
        formed once, not in every report)."""
        if self._sv is None:
            self._sv = float(np.mean(self.ctx.gnss_vel_sigma_mps[:2]))
        return self._sv

    def _steady_sigma(self, fix_interval_s: float) -> np.ndarray:
        """(tilt [rad], velocity [m/s]) 1-sigma from white GNSS velocity noise, aided."""
        sys = self.model.sys
        A = np.asarray(sys.A, float)
        b = np.asarray(sys.B, float)[:, 3:4]
        sv = self._gnss_vel_sigma()
        X = solve_continuous_lyapunov(A, -(b @ b.T) * sv ** 2 * fix_interval_s)
        return np.sqrt(max(X[1, 1], 0.0)), np.sqrt(max(X[0, 0], 0.0))

    def aid(self, fixes, blk: Block) -> None:
        for fix in fixes:
            dr, dv, _ = self.antenna_at(fix, blk)
            dt_fix = min(fix.t_s - self.t_last_fix, 1.0)
            self.t_last_fix = fix.t_s
            c = self.sd.corr
            for ch, (iv, it, s) in enumerate(CHANNELS):
                self.xi[ch] += dv[iv] * dt_fix
                c[it] = s * (self.K2 * dv[iv] + self.K3 * self.xi[ch]) / self.R
                c[3 + iv] = -self.K1 * dv[iv]
            if not self._glitch_reset(fix, dr, dv):
                self._correct_position(dr, dt_fix)
            self.last_pos_sigma = fix.sigma_pos_ned_m
            if self.aided_sigma is None:
                self.aided_sigma = self._steady_sigma(max(dt_fix, 0.05))
            self.outage_start = None
        self._heading_loop(blk)

    def _heading_loop(self, blk: Block, gnss: bool = True) -> None:
        """The law damps the level only; the heading, unobserved by it, would wander with the
        gyro (153 deg in a 4 h racetrack).  A first-order loop (``heading_tau_s``) onto the
        shared GNSS-velocity heading reference (:mod:`testbed.nav.yaw_gsf`) while that is
        confident (after each turn) bounds it; the n-frame yaw command goes to corr[2].  With a
        magnetometer the shared compass is the reference where it is the better one, and the
        only one in an outage (``gnss`` False)."""
        c = self.sd.corr
        c[2] = 0.0
        ref = self.heading_reference(blk, self.heading_trust, gnss=gnss)
        if ref is None:
            return
        yaw_r, sig_r = ref
        yaw = yaw_from_quat(self.sol.q_nb[blk.b])
        err = math.remainder(yaw - yaw_r, 2.0 * math.pi)
        c[2] = -err / self.heading_tau_s
        self.yaw_sigma = min(self.yaw_sigma, math.hypot(sig_r, abs(err)))

    def _glitch_reset(self, fix, dr, dv) -> bool:
        """ArduPilot EKF3's glitch radius: a horizontal position error beyond
        ``reset_radius_m`` at every fix for ``reset_after_s`` with a 3D fix is no longer
        something the damping will pull in soon; the position and velocity jump onto the fix
        (the level and the integral are kept)."""
        if float(np.hypot(dr[0], dr[1])) <= self.reset_radius_m or fix.fix_type < 3:
            self._far_since = None
            return False
        if self._far_since is None:
            self._far_since = fix.t_s
        if fix.t_s - self._far_since < self.reset_after_s:
            return False
        self.sd.shift_position_ned(-np.array([dr[0], dr[1], 0.0]))
        self.sd.shift_velocity(-np.array([dv[0], dv[1], 0.0]))
        self.events.append((float(fix.t_s), f"position reset by {float(np.hypot(dr[0], dr[1])):.0f} m"))
        self._last_reset_t = float(fix.t_s)
        self._far_since = None
        return True

    def _correct_position(self, dr, dt_s):
        """Move the position by -k dr dt (horizontal; the baro loop owns the height)."""
        st = self.sd.state
        lat, h = st[K.S_LAT], st[K.S_H]
        R_N, R_E = earth.radii(lat)
        k = self.k_pos * dt_s
        dlat = -k * dr[0] / (R_N + h)
        dlon = -k * dr[1] / ((R_E + h) * math.cos(lat))
        st[K.S_LAT] += dlat
        st[K.S_LAT_PREV] += dlat
        st[K.S_LON] += dlon

    def end_block(self, blk: Block) -> None:
        t_end = float(blk.t_s[-1])
        if t_end - self.t_last_fix > self.outage_after_s:
            # outage: hold the integral's drift correction, stop the rest
            c = self.sd.corr
            for ch, (iv, it, s) in enumerate(CHANNELS):
                c[it] = s * self.K3 * self.xi[ch] / self.R
                c[3 + iv] = 0.0
            c[2] = 0.0
            if getattr(self.ctx, "compass", None) is not None:
                self._heading_loop(blk, gnss=False)
            if self.outage_start is None:
                self.outage_start = self.t_last_fix

    def report(self, blk: Block) -> None:
        sg, sa = ctx_bias_sigma(self.ctx)
        g = self.model.g_mps2
        tilt_n, vel_n = self.aided_sigma if self.aided_sigma is not None else (
            float(np.max(self.init.sigma_rpy_rad[:2])), float(np.max(self.init.sigma_v_n_mps)))
        # heading: unobserved by the law; it grows with the shared gyro uncertainty, and
        # turns it into a level error in accelerations (track_heading)
        yaw, acc = self.track_heading(blk)
        tilt = math.sqrt(tilt_n ** 2 + (sa / g) ** 2 + (yaw * acc / g) ** 2)
        # the same force error psi a, integrated by the velocity loop (time constant 1/K1)
        vel = math.sqrt(vel_n ** 2 + self._gnss_vel_sigma() ** 2
                        + (yaw * acc / self.K1) ** 2)
        # the weak position loop integrates the velocity error over its time constant
        pos = np.hypot(np.asarray(self.last_pos_sigma, float), vel / self.k_pos)
        sig = sigma_row(tilt, tilt, yaw, vel, pos)
        if self.outage_start is not None:
            sig = free_inertial_sigma(self.init, self.ctx, float(blk.t_s[-1]) - self.outage_start,
                                      tilt0=tilt, yaw0=yaw, vel0=np.full(3, vel), pos0=pos)
        self.fill_sigma(blk, sig)
        # a reset says the state was lost: for the master, for 30 s
        if float(blk.t_s[-1]) - self._last_reset_t < 30.0:
            self.health[blk.a + 1:blk.b + 1] = 2
