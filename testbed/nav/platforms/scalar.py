"""Scalar adaptive estimation (the book's appendix B) as a GNSS-aided calculated platform.

Each observable component of the INS error is estimated by its own scalar filter, with its
own (scalar) measurement and a gain adapted to the current estimation error, and fed back
into the platform's own strapdown (closed loop).  No covariance matrix: nine independent
scalar recursions per GNSS epoch.

Error model (book form per horizontal channel, see :mod:`.base` for the mapping onto NED:
north channel (dV_N, Phi = eps_E), east channel (dV_E, Phi = -eps_N); eps the n-frame
attitude error, C_nb = (I + [eps x]) C_nb_true, psi = eps_D the heading error)::

    dV' = f_D Phi + psi h + B + a_c          h = -f_E (north), +f_N (east)
    Phi' = dV / R + w_dr + w_c               psi' = w_dr,D + w_c,D

f the n-frame specific force (f_D ~ -g; the book's -g Phi), B the accelerometer bias, w_dr
the residual gyro drift in n, a_c, w_c the platform's corrections (``Strapdown.corr``).
B is not separable from Phi at level: the platform estimates the *apparent* tilt
Phi - B/g and drives it to zero, so the true tilt settles at B/g (as the GNSS-damped P2).

Estimators, per GNSS fix k (valid time t_k, dt = t_k - t_{k-1}; z = V_ins - V_gnss and
dr = r_ins - r_gnss at the antenna at t_k, which compensates the receiver latency).
F = V_ins(t_k) - V_ins(t_{k-1}) - g dt is the integrated specific force in n over the
interval, H = (-F_E, F_N); D = the removal corrections the platform applied over it
(integral of ``corr``, known exactly).  Each filter, with state x, prior variance M,
measurement noise variance R and innovation nu:

    M = max(M_model, E),   E <- E + alpha (nu^2 - R - E),   alpha = min(1, dt / T_e)
    K = M / (M + R),       x <- x + K nu,                   P = (1 - K) M

M_model = P + Q dt propagates the variance with the model (Q from the IMU prior);
E, the running mean of nu^2 - R, is the estimate of the prior error variance the
innovations show (E[nu^2] = M + R).  The gain therefore follows the current estimation
error: it rises when the innovations exceed what the model predicts (start-up, a
scale-factor or misalignment error in a manoeuvre, after an outage) and falls back to the
model's figure otherwise.  For a random-walk state this recursion's fixed point is the
steady-state Kalman gain (K^2 R / (1 - K) = Q), which is the reason for the form.

1. velocity error, per channel: x = dV, measurement z,
   prediction dV^- = dV + Phi_bar F_D + psi_bar H + D_v (Phi_bar, psi_bar: interval means),
   R = sigma_vel^2, Q dt = F_D^2 P_Phi + |H|^2 P_psi + VRW^2 dt.
2. heading error (only when |F_h| / dt >= ``a_min_mps2``, else held): from the cross
   coupling dV' ~ psi h, the least-squares projection of the velocity innovations,
   nu_psi = (H . nu_v) / |H|^2, R = S_v / |H|^2 (S_v the velocity innovation variance);
   the explained part K_psi nu_psi H is removed from nu_v before step 3.
3. apparent tilt, per channel: observable through the velocity-error rate dV' = f_D Phi:
   nu_Phi = nu_v / F_D (the tilt error the velocity innovation shows), R = S_v / F_D^2,
   Q = ARW^2 + P_w dt.
4. gyro drift, per channel (and heading): observable through the tilt rate: the tilt
   correction of step 3 per unit time is the measurement, nu_w = K_Phi nu_Phi / dt_u
   (dt_u = time since that tilt's previous update: dt, or the gap since the last
   heading update), R = K_Phi^2 R_Phi / dt_u^2, Q = 2 sigma_bi^2 / tau_b (the prior's
   bias instability).  The estimate is kept in the body frame, d_b += C_bn dw_n, so it
   follows the aircraft through turns (a gyro bias is body-fixed).
5. position error N, E (and D with ``gnss_height``): x = dr, prediction
   dr^- = dr + (dV_{k-1} + dV^-_k) dt / 2, R = sigma_pos^2, Q = P_v dt + q_pos.

Closed loop: after each epoch the tilt, heading and velocity estimates are removed over the
next block (one tick interval, ~1 s) at a constant rate through ``corr`` (a few hundredths
of a degree per second: no attitude steps), and the drift estimate is compensated
continuously, corr[0:3] = -C_nb d_b + removal rate (CHANNELS signs).  The position estimate
is applied directly to the strapdown's latitude, longitude (and height), previous-sample
entries shifted with them.  In outages only the drift compensation runs (held estimates);
the velocity and position corrections stop.  The vertical channel is the base class's baro
loop; GNSS height is an option (``gnss_height``).

Predicted accuracy (:meth:`ScalarPlatform.report`): the filters' variances, grown since the
last fix with the drift and velocity variances; level includes the accelerometer-bias
prior (B/g, which no GNSS-velocity scheme separates from tilt) and is rotated to roll and
pitch by the heading.  v_D and D: the baro loop's, measured against GNSS (running mean of
the squared INS - GNSS difference minus the receiver variance).
"""

from __future__ import annotations

import math

import numpy as np

from testbed import earth
from testbed.kernels import strapdown as K
from testbed.nav.platforms.base import CHANNELS, Block, Platform
from testbed.nav.platforms.schuler import ctx_bias_sigma
from testbed.rotations import dcm_from_quat


class ScalarPlatform(Platform):
    """Appendix-B scalar adaptive estimation, closed loop on the platform's strapdown.

    Parameters (keyword, via ``NavConfig.params["scalar"]``)
    ----------
    t_ewma_s : window of the innovation statistics E [s]
    a_min_mps2 : horizontal specific force that enables the heading filter [m/s^2]
    q_scale : multiplies every model process noise Q
    gnss_height : also correct the height from GNSS (default: baro loop only)
    q_pos_m2ps : position random-walk floor [m^2/s]
    """

    name = "scalar"

    def __init__(self, init, t_s, ctx, t_ewma_s: float = 20.0, a_min_mps2: float = 1.5,
                 q_scale: float = 1.0, gnss_height: bool = False, q_pos_m2ps: float = 0.01):
        super().__init__(init, t_s, ctx)
        self.t_ewma = float(t_ewma_s)
        self.a_min = float(a_min_mps2)
        self.gnss_height = bool(gnss_height)
        t0 = float(t_s[init.row])
        g_n = earth.gravity_j2_n(init.lat_rad, init.alt_m)
        self.g = float(g_n[2])
        R_N, R_E = earth.radii(init.lat_rad)
        self.R = math.sqrt(R_N * R_E) + init.alt_m
        # --- noise model from the prior ---
        sg, sa = ctx_bias_sigma(ctx)
        pr = ctx.prior
        grade = getattr(ctx.config, "grade", None)
        arw = getattr(getattr(grade, "gyro", None), "random_walk", 0.0) or 1e-4
        vrw = getattr(getattr(grade, "accel", None), "random_walk", 0.0) or 1e-3
        bi = max(pr.gyro_bias_instability_radps, 1e-6)
        tau_b = max(pr.gyro_bias_tau_s, 1.0)
        self.q_phi = q_scale * arw ** 2                     # rad^2/s
        self.q_w = q_scale * 2.0 * bi ** 2 / tau_b           # (rad/s)^2/s
        self.q_v = q_scale * vrw ** 2                        # (m/s)^2/s
        self.q_p = q_scale * q_pos_m2ps
        self.tilt_b = math.hypot(sa / self.g, pr.accel_misalignment_rad)  # B/g, unseparated
        # --- states (book form per channel: index 0 north, 1 east) ---
        tilt0 = float(np.hypot(*init.sigma_rpy_rad[:2]) / math.sqrt(2.0))
        sv = np.asarray(init.sigma_v_n_mps, float)
        sp = np.asarray(init.sigma_pos_ned_m, float)
        self.v = [0.0, 0.0]
        self.Pv = [float(sv[0]) ** 2, float(sv[1]) ** 2]
        self.phi = [0.0, 0.0]
        self.Pphi = [tilt0 ** 2, tilt0 ** 2]
        self.Pw = [sg ** 2, sg ** 2]
        self.psi = 0.0
        self.Ppsi = float(init.sigma_rpy_rad[2]) ** 2
        self.PwD = sg ** 2
        self.d_b = np.zeros(3)                               # body-frame drift estimate, rad/s
        self.p = [0.0, 0.0, 0.0]
        self.Pp = [float(x) ** 2 for x in sp]
        # innovation statistics E (running mean of nu^2 - R)
        self.Ev = [0.0, 0.0]
        self.Ephi = [0.0, 0.0]
        self.Ew = [0.0, 0.0]
        self.Epsi = 0.0
        self.EwD = 0.0
        self.Ep = [0.0, 0.0, 0.0]
        self.vd2 = float(sv[2]) ** 2                         # vD: baro loop vs GNSS
        self.d2 = float(sp[2]) ** 2
        # timing
        self.t_prev = t0
        self.t_psi = t0
        self.v_ins_prev = np.asarray(init.v_n_mps, float).copy()
        # removal corrections: rate (6,) held over the current block; cumulative integral
        # at block boundaries (t, (6,) list) for the predictions
        self.rate = [0.0] * 6
        self.cum = [(t0, [0.0] * 6)]
        self.tau = 1.0
        self.n_fix = 0
        self.info = {"psi_updates": 0}

    # -- helpers ------------------------------------------------------------------------
    def _cum_at(self, t):
        """Integral of the removal corrections from the start to t (6 list)."""
        cum = self.cum
        for j in range(len(cum) - 1, 0, -1):
            t0, c0 = cum[j - 1]
            t1, c1 = cum[j]
            if t >= t0 or j == 1:
                w = 0.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
                return [a + w * (b - a) for a, b in zip(c0, c1)]
        return list(cum[0][1])

    def _set_corr(self):
        """corr = removal rate + drift compensation -C_nb d_b (current attitude)."""
        C = dcm_from_quat(self.sd.state[K.S_QW:K.S_QZ + 1])
        dn = C @ self.d_b
        c = self.sd.corr
        r = self.rate
        c[0] = r[0] - dn[0]
        c[1] = r[1] - dn[1]
        c[2] = r[2] - dn[2]
        c[3] = r[3]
        c[4] = r[4]
        c[5] = r[5]

    def _ewma(self, E, x, a):
        return E + a * (x - E)

    # -- the interface ------------------------------------------------------------------
    def end_block(self, blk: Block) -> None:
        t_a, t_b = float(blk.t_s[0]), float(blk.t_s[-1])
        c_prev = self.cum[-1][1]
        d = t_b - t_a
        self.cum.append((t_b, [c + r * d for c, r in zip(c_prev, self.rate)]))
        if len(self.cum) > 8:
            del self.cum[0]
        self.tau += 0.1 * (min(max(d, 0.05), 5.0) - self.tau)
        # the removal lasts one block; an aid in this tick sets the next one
        self.rate = [0.0] * 6
        self._set_corr()

    def aid(self, fixes: list, blk: Block) -> None:
        for fx in fixes:
            self._update(fx, blk)
        self._plan(blk)

    def _update(self, fx, blk: Block) -> None:
        ts = fx.t_s
        dt = ts - self.t_prev
        if dt <= 1e-6:
            return
        dr, z, C = self.antenna_at(fx, blk)
        v_ins = self.nav_at(ts, blk)[3]
        c1 = self._cum_at(ts)
        c0 = self._cum_at(self.t_prev)
        D = [a - b for a, b in zip(c1, c0)]
        F = v_ins - self.v_ins_prev
        FN = float(F[0]) - D[3]
        FE = float(F[1]) - D[4]
        FD = float(F[2]) - D[5] - self.g * dt
        H = (-FE, FN)
        alpha = min(1.0, dt / self.t_ewma)
        g = self.g
        sv = fx.sigma_vel_ned_mps
        # --- predictions ---
        psi_m = self.psi + D[2]
        psi_bar = 0.5 * (self.psi + psi_m)
        Mpsi = self.Ppsi + self.PwD * dt * dt + self.q_phi * dt
        nu = [0.0, 0.0]
        v_m = [0.0, 0.0]
        phi_m = [0.0, 0.0]
        Mv = [0.0, 0.0]
        Mphi = [0.0, 0.0]
        Rv = [0.0, 0.0]
        for c, (va, ta, s) in enumerate(CHANNELS):
            phi_m[c] = self.phi[c] + self.v[c] * dt / self.R + s * D[ta]
            v_m[c] = (self.v[c] + 0.5 * (self.phi[c] + phi_m[c]) * FD + psi_bar * H[c]
                      + D[3 + va])
            Mphi[c] = self.Pphi[c] + self.Pw[c] * dt * dt + self.q_phi * dt
            Mv[c] = self.Pv[c] + FD * FD * self.Pphi[c] + H[c] * H[c] * self.Ppsi + self.q_v * dt
            Rv[c] = float(sv[va]) ** 2
            nu[c] = float(z[va]) - v_m[c]
            self.Ev[c] = self._ewma(self.Ev[c], nu[c] * nu[c] - Rv[c], alpha)
            Mv[c] = max(Mv[c], self.Ev[c])
        Sv = [Mv[0] + Rv[0], Mv[1] + Rv[1]]
        dw_n = [0.0, 0.0, 0.0]
        # --- heading from the cross coupling, in horizontal acceleration only ---
        H2 = H[0] * H[0] + H[1] * H[1]
        if H2 >= (self.a_min * dt) ** 2:
            npsi = (H[0] * nu[0] + H[1] * nu[1]) / H2
            Rpsi = 0.5 * (Sv[0] + Sv[1]) / H2
            self.Epsi = self._ewma(self.Epsi, npsi * npsi - Rpsi, alpha)
            Mpsi = max(Mpsi, self.Epsi)
            Kp = Mpsi / (Mpsi + Rpsi)
            corr_psi = Kp * npsi
            psi_m += corr_psi
            self.Ppsi = (1.0 - Kp) * Mpsi
            nu[0] -= corr_psi * H[0]
            nu[1] -= corr_psi * H[1]
            # heading drift from the heading-correction rate
            du = max(ts - self.t_psi, dt)
            nwd = corr_psi / du
            Rwd = Kp * Kp * Rpsi / (du * du)
            self.EwD = self._ewma(self.EwD, nwd * nwd - Rwd, alpha)
            Mwd = max(self.PwD + self.q_w * du, self.EwD)
            Kw = Mwd / (Mwd + Rwd)
            dw_n[2] = Kw * nwd
            self.PwD = (1.0 - Kw) * Mwd
            self.t_psi = ts
            self.info["psi_updates"] += 1
        else:
            self.Ppsi = Mpsi
        self.psi = psi_m
        # --- tilt, drift and velocity per channel ---
        for c, (va, ta, s) in enumerate(CHANNELS):
            nphi = nu[c] / FD
            Rphi = Sv[c] / (FD * FD)
            self.Ephi[c] = self._ewma(self.Ephi[c], nphi * nphi - Rphi, alpha)
            M = max(Mphi[c], self.Ephi[c])
            Kf = M / (M + Rphi)
            corr_phi = Kf * nphi
            self.phi[c] = phi_m[c] + corr_phi
            self.Pphi[c] = (1.0 - Kf) * M
            nw = corr_phi / dt
            Rw = Kf * Kf * Rphi / (dt * dt)
            self.Ew[c] = self._ewma(self.Ew[c], nw * nw - Rw, alpha)
            Mw = max(self.Pw[c] + self.q_w * dt, self.Ew[c])
            Kw = Mw / (Mw + Rw)
            dw_n[ta] += s * Kw * nw
            self.Pw[c] = (1.0 - Kw) * Mw
            # velocity: its own gain on the full innovation
            nv = float(z[va]) - v_m[c]
            Kv = Mv[c] / (Mv[c] + Rv[c])
            v_post = v_m[c] + Kv * nv
            self.Pv[c] = (1.0 - Kv) * Mv[c]
            # position N, E
            pm = self.p[va] + 0.5 * (self.v[c] + v_m[c]) * dt
            self._pos(va, pm, float(dr[va]), float(fx.sigma_pos_ned_m[va]) ** 2,
                      self.Pv[c] * dt + self.q_p * dt, alpha)
            self.v[c] = v_post
        self.d_b += C.T @ np.array(dw_n)
        # --- vertical: baro loop; statistics, optional GNSS height ---
        Rd = float(fx.sigma_vel_ned_mps[2]) ** 2
        self.vd2 = self._ewma(self.vd2, max(float(z[2]) ** 2 - Rd, 1e-4), alpha)
        Rp = float(fx.sigma_pos_ned_m[2]) ** 2
        if self.gnss_height:
            self._pos(2, self.p[2], float(dr[2]), Rp, self.q_p * dt + self.vd2 * dt * dt, alpha)
        else:
            self.d2 = self._ewma(self.d2, max(float(dr[2]) ** 2 - Rp, 0.01), alpha)
        self.t_prev = ts
        self.v_ins_prev = v_ins
        self.n_fix += 1

    def _pos(self, i, pm, z, R, Q, alpha):
        nu = z - pm
        self.Ep[i] = self._ewma(self.Ep[i], nu * nu - R, alpha)
        M = max(self.Pp[i] + Q, self.Ep[i])
        Kp = M / (M + R)
        self.p[i] = pm + Kp * nu
        self.Pp[i] = (1.0 - Kp) * M

    def _plan(self, blk: Block) -> None:
        """Removal over the next block and the direct position correction."""
        tb = float(blk.t_s[-1])
        cb = self.cum[-1][1]
        ct = self._cum_at(self.t_prev)
        D = [a - b for a, b in zip(cb, ct)]     # removal already applied since the fix
        tau = self.tau
        r = [0.0] * 6
        for c, (va, ta, s) in enumerate(CHANNELS):
            r[ta] = -s * (self.phi[c] + s * D[ta]) / tau
            r[3 + va] = -(self.v[c] + D[3 + va]) / tau
        r[2] = -(self.psi + D[2]) / tau
        self.rate = r
        # position: straight into the state (previous-sample entries with it)
        st = self.sd.state
        lat, h = st[K.S_LAT], st[K.S_H]
        R_N, R_E = earth.radii(lat)
        dlat = -self.p[0] / (R_N + h)
        st[K.S_LAT] += dlat
        st[K.S_LAT_PREV] += dlat
        st[K.S_LON] -= self.p[1] / ((R_E + h) * math.cos(lat))
        self.p[0] = self.p[1] = 0.0
        if self.gnss_height:
            st[K.S_H] += self.p[2]
            st[K.S_H_PREV] += self.p[2]
            self.p[2] = 0.0
        self._set_corr()

    def report(self, blk: Block) -> None:
        dt = max(float(blk.t_s[-1]) - self.t_prev, 0.0)
        g = self.g
        var_ch = [self.Pphi[c] + self.Pw[c] * dt * dt + self.q_phi * dt + self.tilt_b ** 2
                  for c in range(2)]
        var_n, var_e = var_ch[1], var_ch[0]          # eps_N = -Phi_E, eps_E = Phi_N
        q = self.sd.state[K.S_QW:K.S_QZ + 1]
        yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] ** 2 + q[3] ** 2))
        cy, sy = math.cos(yaw), math.sin(yaw)
        roll = math.sqrt(cy * cy * var_n + sy * sy * var_e)
        pitch = math.sqrt(sy * sy * var_n + cy * cy * var_e)
        yaw_s = math.sqrt(self.Ppsi + self.PwD * dt * dt + self.q_phi * dt)
        vel = [math.sqrt(self.Pv[c] + g * g * (self.Pphi[c] * dt * dt + 0.25 * self.Pw[c] * dt ** 4)
                         + self.q_v * dt) for c in range(2)]
        pos = [math.sqrt(self.Pp[c] + self.Pv[c] * dt * dt + self.q_p * dt) for c in range(2)]
        pd = math.sqrt(self.Pp[2] if self.gnss_height else self.d2)
        self.fill_sigma(blk, (roll, pitch, yaw_s, vel[0], vel[1], math.sqrt(self.vd2),
                              pos[0], pos[1], pd))
