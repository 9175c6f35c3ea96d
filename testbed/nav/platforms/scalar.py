"""Scalar adaptive estimation (the book's appendix B) as a GNSS-aided calculated platform.

Each observable component of the INS error is estimated by its own scalar filter, with its
own measurement and a gain adapted to the current estimation error, and fed back into the
platform's own strapdown (closed loop).  No covariance matrix: every state keeps one scalar
variance; about ten scalar recursions per GNSS epoch, in plain Python floats.

Error model (the book's single channel, mapped onto NED as in :mod:`.base`: north channel
(dV_N, Phi = eps_E), east channel (dV_E, Phi = -eps_N); eps the n-frame attitude error,
C_nb = (I + [eps x]) C_nb_true; psi = eps_D the heading error)::

    dV' = f_D Phi + psi h + B + a_c       h = -f_E (north channel), +f_N (east channel)
    Phi' = dV / R + w_dr + w_c            psi' = w_dr,D + w_c,D

f the n-frame specific force (f_D ~ -g: the book's -g Phi), B the accelerometer bias, w_dr
the residual gyro drift in n, a_c and w_c this platform's corrections (``Strapdown.corr``).
B is not separable from Phi with GNSS velocity: the platform estimates the *apparent* tilt
Phi - B/g and drives it to zero, so the true tilt settles at B/g (as P2's does).

Per GNSS fix k (valid time t_k, dt = t_k - t_{k-1}): z = V_ins - V_gnss and dr = r_ins -
r_gnss at the antenna at t_k (:meth:`Platform.antenna_at`, which compensates the latency);
F = V_ins(t_k) - V_ins(t_{k-1}) - g dt the integrated specific force over the interval,
H = (-F_E, F_N); D the removal corrections applied over it (the integral of ``corr``, known).

The adaptive scalar filter (state x, prior variance M, measurement variance R, innovation nu)::

    E <- E + a (nu^2 - R - E)                 a = min(1, dt / T_e)      (T_e = ``t_ewma_s``)
    M  = max(M_model, E - c s_E)              s_E = sqrt(2a / (2 - a)) (M_model + R), c = 2
    K  = M / (M + R),   x <- x + K nu,   P = (1 - K) M

M_model = P + Q dt is the model's variance (Q from the IMU prior); E, the running mean of
nu^2 - R, estimates the prior error variance the innovations show (E[nu^2] = M + R), and
raises the gain only when it significantly exceeds the model's (s_E is E's own spread when
the model is right, so the threshold holds at any fix rate).  The gain follows the current
estimation error: up at start-up, in a manoeuvre that shows scale-factor and misalignment
errors, after an outage; back to the model's figure otherwise.  For a random-walk state the
recursion's fixed point is the steady-state Kalman gain, K^2 R / (1 - K) = Q.

1. Velocity error, per channel: measurement z;
   dV^- = dV + Phi_bar F_D + psi_bar H_c + D_v (interval means of the tilt and heading),
   R = sigma_vel^2, M_model = P_v + F_D^2 P_Phi + H_c^2 M_psi + VRW^2 dt.
2. Tilt (per channel) and heading, observable through the velocity-error rate: the two
   velocity innovations nu_c = F_D e_Phi,c + H_c e_psi + n_c, each component with its own
   scalar prior variance (adapted as above from nu_c / F_D, resp. H.nu / |H|^2), n_c of
   variance r_c = P_v + VRW^2 dt + R.  Gains M h^T S^-1 with the 2x2 S = h M h^T + diag(r);
   no cross covariances are kept.  The heading enters only while the GNSS horizontal
   acceleration |dV_gnss,h| / dt >= ``a_min_mps2`` (the cross coupling; GNSS, not the INS's
   F_h, which carries g times the tilt error); otherwise it is held.
   M_Phi = P_Phi + P_w dt^2 + ARW^2 dt + (s_g theta)^2, s_g the prior's gyro scale-factor
   and misalignment figure, theta the body rotation over the interval (likewise M_psi).
3. Gyro drift, observable through the tilt rate: the tilt correction of step 2 per unit time
   is the measurement, nu_w = K_Phi nu_Phi / dt, R = K^2 r / dt^2, gain capped at
   ``c_w`` K_Phi (1/4: critical damping of the tilt-drift loop); heading drift likewise from
   (a) the INS heading minus the GNSS track (the crab, constant on a straight leg in a steady
   wind) in steady straight flight, and (b) the heading corrections over the first
   ``psi_window_s`` of a heading-observable run that follows >= ``psi_gap_s`` without one,
   divided by the gap.  Drift is learned only in steady flight (body rate, drift estimate
   removed, below ``rate_gate_dps`` plus ``k_gate`` sigmas of that estimate, and no heading
   update for ``settle_s``): in a turn the error a z-gyro
   drift makes lies along the specific force, invisible until the turn rotates it, and the
   attitude the correction belongs to is no longer the current one.  The estimate is kept
   in the body frame, d_b += C_bn dw_n (a gyro bias is body-fixed), and not adapted from
   its innovations (its model variance alone: an innovation-adapted drift gain chases the
   scale-factor errors of every turn).
4. Position N, E (D with ``gnss_height``): measurement dr, dr^- = dr + (dV_{k-1} + dV^-_k)
   dt / 2, R = sigma_pos^2, M_model = P_p + (P_v dt + q_pos) dt.

Closed loop: after each fix the tilt, heading and velocity estimates are removed over the
next block at a constant rate through ``corr`` (tilt with the CHANNELS signs, at most
``max_att_rate_dps``; the rest stays in the estimate for the next block), and the drift
estimate is compensated continuously, corr[0:3] = removal - C_nb d_b, so the attitude
output has no steps.  The position estimate goes straight into the strapdown's latitude,
longitude (and height), the previous-sample entries shifted with them.  In outages only the
drift compensation runs (held estimates); velocity and position corrections stop.  The
vertical channel is the base class's baro loop; GNSS height is an option.  When the shared
compensation changes (the EKF's bias feedback), the estimates follow what it leaves: the
gyro change leaves d_b (the sum d_b + b_g, this platform's own drift estimate, is unchanged:
to first order its solution does not depend on the EKF's gyro feedback), the accelerometer
change C_nb db_a / g enters the apparent tilt (which the removal then takes out: with the
EKF running the level is no longer held at B/g).  The manoeuvre gate's body rate uses the
d_b the block was compensated with (the block's increments carry the old compensation):
with the synced one the EKF's first bias step (2.3 deg/s on book-mems) read as a rotation
and held the drift learning off (with the air start at 15 s that alone made the platform
diverge on book-mems with the EKF; the rate gate raised by the drift's sigma now covers such
a step early in a run as well).
Fixes closer than ``min_interval_s`` to the last one used are skipped (~1 Hz processing).

Predicted accuracy (:meth:`ScalarPlatform.report`, computed before the tick's aid, as the
block's rows were): the filters' variances grown since the last fix (tilt with P_w t^2,
velocity with g^2 P_Phi t^2, position with the velocity and tilt terms) plus the square of
the estimates still pending removal (the second moment of the output's error).  Heading:
its filter's variance at the last heading update, at least the floor that update's run
leaves unseen (:meth:`ScalarPlatform._psi_floor`), plus the heading drift since, summed as
a bias: s_wd = sum sqrt(P_wD) dt, so the error that accrued while the drift was unknown
stays when the drift is learned (the filter's prior M_psi uses it too; with P_wD t^2 it
forgot it: 7 deg 1-sigma for a 29 deg error before the first turn, book-mems smooth-cruise
seed 100 with the air start at 15 s).  Level adds the accelerometer-bias prior B/g, which no
GNSS-velocity scheme separates from tilt, and is rotated to roll and pitch by the heading.
Horizontal position is at least the receiver's reported sigma (its correlated part passes
any low-gain filter); v_D and D are the baro loop's, measured against GNSS (running mean of
the squared difference minus the receiver's variance).  Measured (seeds 100-102, c172x,
single-point GNSS, with and without the EKF's feedback): roll, pitch and heading inside
3 sigma >= 97.5 % of the rows on maneuvering and smooth-cruise for industrial-mems and
book-mems; RMS error / RMS sigma, pooled over the seeds, 0.3-1.3 (the heading of
industrial-mems maneuvering with the EKF 0.25: its drift sigma, summed over the long
straight legs, is pessimistic there).
"""

from __future__ import annotations

import math

import numpy as np

from testbed import earth
from testbed.kernels import strapdown as K
from testbed.nav.platforms.base import CHANNELS, YAW, Block, Platform, sigma_row
from testbed.nav.platforms.schuler import ctx_bias_sigma
from testbed.rotations import dcm_from_quat

#: a platform that reset its heading reports health 2 for this long [s] (as the ekf does)
RESET_HEALTH_S = 30.0


class ScalarPlatform(Platform):
    """Appendix-B scalar adaptive estimation, closed loop on the platform's strapdown.

    Parameters (keyword, via ``NavConfig.params["scalar"]``)
    ----------
    t_ewma_s : window T_e of the innovation statistics E [s]
    t_ewma_drift_s : the drift filters' window (None: no innovation adaptation, the model
        variance alone: the drift is the slowest state and the most easily misled)
    a_min_mps2 : horizontal specific force that enables the heading filter [m/s^2]
    rate_gate_dps : body rotation rate above which an interval is a manoeuvre [deg/s]
    k_gate : the rate gate is raised by k_gate times the drift estimate's sigma (the rate
        with the drift removed carries its error: an uncalibrated MEMS bias of 3 deg/s,
        above the gate, would otherwise read as a permanent manoeuvre and never be learned)
    settle_s : drift learning resumes this long after the last manoeuvre [s]
    c_w : drift gain cap as a fraction of its angle's gain (c_w = 1/4: critical damping
        of the angle-drift loop)
    yaw_ref_trust_deg, yaw_reset_min_deg, yaw_reset_after_s, yaw_lost_deg : the heading reset
        against the shared yaw reference (:meth:`_check_heading`)
    psi_window_s, psi_gap_s : heading-drift measurement: heading corrections over the first
        psi_window_s of a heading-observable run that follows at least psi_gap_s without one
    max_att_rate_dps : limit of the attitude removal rate [deg/s] (1 deg/s: 0.005 deg per
        sample at 200 Hz)
    q_scale : multiplies every model process noise Q
    q_pos_m2ps : position random-walk floor [m^2/s]
    gnss_height : also correct the height from GNSS (default: baro loop only)
    crab_walk_deg_rts : random walk of the crab (heading minus track) on a straight leg
        [deg/sqrt(s)]; v_min_mps, a_track_mps2 : the heading-minus-track filter runs above
        this ground speed and below this horizontal acceleration (a speed change moves the
        crab)
    c_sig : significance (in spreads of E) an innovation excess needs to raise a gain
    min_interval_s : a fix closer than this to the last one used is skipped (the filters'
        per-epoch figures are for ~1 s epochs; at 5 Hz every fix costs five times the
        Python for no measured gain)
    """

    name = "scalar"

    def __init__(self, init, t_s, ctx, t_ewma_s: float = 20.0, t_ewma_drift_s=None,
                 a_min_mps2: float = 1.5, rate_gate_dps: float = 3.0, settle_s: float = 10.0,
                 c_w: float = 0.25, psi_window_s: float = 5.0, psi_gap_s: float = 10.0,
                 max_att_rate_dps: float = 1.0, q_scale: float = 1.0, q_pos_m2ps: float = 0.01,
                 gnss_height: bool = False, crab_walk_deg_rts: float = 0.05,
                 v_min_mps: float = 10.0, a_track_mps2: float = 0.3, c_sig: float = 2.0,
                 min_interval_s: float = 0.9, k_gate: float = 2.0,
                 yaw_ref_trust_deg: float = 10.0, yaw_reset_min_deg: float = 5.0,
                 yaw_reset_after_s: float = 10.0, yaw_lost_deg: float = 15.0):
        super().__init__(init, t_s, ctx)
        self.k_gate = float(k_gate)
        self.t_ewma = float(t_ewma_s)
        self.t_ewma_w = math.inf if t_ewma_drift_s is None else float(t_ewma_drift_s)
        self.a_min = float(a_min_mps2)
        self.rate_gate = math.radians(rate_gate_dps)
        self.settle = float(settle_s)
        self.c_w = float(c_w)
        self.c_sig = float(c_sig)
        self.psi_window = float(psi_window_s)
        self.yaw_ref_trust = math.radians(yaw_ref_trust_deg)
        self.yaw_reset_min = math.radians(yaw_reset_min_deg)
        self.yaw_reset_after_s = float(yaw_reset_after_s)
        self.yaw_lost_rad = math.radians(yaw_lost_deg)
        self._yaw_bad_since = None
        self._last_reset_t = -math.inf
        self.events: list[tuple[float, str]] = []
        self.psi_gap = float(psi_gap_s)
        self.max_rate = math.radians(max_att_rate_dps)
        self.gnss_height = bool(gnss_height)
        self.q_crab = math.radians(crab_walk_deg_rts) ** 2
        self.v_min = float(v_min_mps)
        self.a_track = float(a_track_mps2)
        self.min_interval = float(min_interval_s)
        t0 = float(t_s[init.row])
        self.g = float(earth.gravity_j2_n(init.lat_rad, init.alt_m)[2])
        R_N, R_E = earth.radii(init.lat_rad)
        self.R = math.sqrt(R_N * R_E) + init.alt_m
        # --- model noise from the prior ---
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
        self.sf = max(pr.gyro_scale_misalignment, 1e-4)
        self._mis_a = pr.accel_misalignment_rad
        # --- states (book form per channel: index 0 north, 1 east) and variances ---
        tilt0 = float(np.hypot(*init.sigma_rpy_rad[:2]) / math.sqrt(2.0))
        sv = np.asarray(init.sigma_v_n_mps, float)
        sp = np.asarray(init.sigma_pos_ned_m, float)
        self.v = [0.0, 0.0]
        self.Pv = [float(sv[0]) ** 2, float(sv[1]) ** 2]
        self.phi = [0.0, 0.0]
        self.Pphi = [tilt0 ** 2, tilt0 ** 2]
        self.Pw = [sg ** 2, sg ** 2]
        self.psi = 0.0
        self.Ppsi = float(init.sigma_rpy_rad[2]) ** 2        # at the last heading update
        self.PwD = sg ** 2
        self._PwD0 = self.PwD
        # heading error the drift left since the last heading update, 1-sigma [rad]: the sum
        # of the drift sigma over time (fully correlated: a bias), so what accrued while the
        # drift was unknown stays when the drift is learned later
        self.s_wd = 0.0
        # what a heading-observable run leaves that the heading filter does not see (report
        # only, see _psi_floor): variance [rad^2], and the run's statistics
        self.psi_fl = 0.0
        self.run_h2 = self.run_rot = self.run_M = 0.0
        self.d_b = [0.0, 0.0, 0.0]                           # body-frame drift estimate, rad/s
        self.p = [0.0, 0.0, 0.0]
        self.Pp = [float(x) ** 2 for x in sp]
        self.rx2 = list(self.Pp)                             # receiver's variances, NED
        # innovation statistics E (running mean of nu^2 - R)
        self.Ev = [0.0, 0.0]
        self.Ephi = [0.0, 0.0]
        self.Ew = [0.0, 0.0]
        self.Epsi = 0.0
        self.Ep = [0.0, 0.0, 0.0]
        self.vd2 = float(sv[2]) ** 2                         # vD: baro loop vs GNSS
        self.d2 = float(sp[2]) ** 2
        # timing and gating
        self.t_prev = t0
        self.t_psi = t0                                      # last heading update
        self.t_man = t0 - self.settle                        # last manoeuvre
        self.sess = None                                     # heading-drift measurement
        self.chi = None                                      # heading - track filter
        self.v_prev = [float(x) for x in init.v_n_mps]
        self.vg_prev = None                                  # GNSS velocity at the last fix
        self.C_level = dcm_from_quat(np.asarray(init.q_nb, float)).tolist()
        # removal corrections: rate (6,) held over the current block; their integral at
        # block boundaries [(t, [6])], for the predictions
        self.rate = [0.0] * 6
        self.cum = [(t0, [0.0] * 6)]
        self.tau = 1.0
        self._bg = ctx.comp.b_g.copy()                       # shared compensation seen
        self._ba = ctx.comp.b_a.copy()
        self.info = {"fixes": 0, "psi_updates": 0, "drift_updates": 0, "psi_drift_updates": 0,
                     "yaw_resets": 0}

    # -- helpers ------------------------------------------------------------------------
    def _cum_at(self, t):
        """Integral of the removal corrections from the start to t (list of 6)."""
        cum = self.cum
        for j in range(len(cum) - 1, 0, -1):
            t0, c0 = cum[j - 1]
            t1, c1 = cum[j]
            if t >= t0 or j == 1:
                w = 0.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
                return [a + w * (b - a) for a, b in zip(c0, c1)]
        return list(cum[0][1])

    def _sync_compensation(self):
        """The shared compensation changed (the EKF's bias feedback, already applied to the
        next block's increments): this platform's estimates are of what it leaves, so the
        gyro part leaves the drift estimate, and the accelerometer part moves the apparent
        tilt (Phi - B/g: B smaller by dB_n, the apparent tilt larger by dB_n / g)."""
        comp = self.ctx.comp
        dg = (comp.b_g - self._bg).tolist()
        da = (comp.b_a - self._ba).tolist()
        if any(dg) or any(da):
            self._bg = comp.b_g.copy()
            self._ba = comp.b_a.copy()
            for j in range(3):
                self.d_b[j] -= dg[j]
            if any(da):
                # rows N, E of C_nb, as rotations.dcm_from_quat forms them (in floats: a numpy
                # call per block cost more than the rest of the sync)
                w, x, y, z = self.sd.state[K.S_QW:K.S_QZ + 1].tolist()
                C = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
                     (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)))
                for c, (va, ta, s) in enumerate(CHANNELS):
                    self.phi[c] += (C[va][0] * da[0] + C[va][1] * da[1] + C[va][2] * da[2]) / self.g

    def _add_drift(self, C, dw_n):
        """d_b += C_bn dw_n (C = C_nb as nested lists)."""
        d = self.d_b
        for j in range(3):
            d[j] += C[0][j] * dw_n[0] + C[1][j] * dw_n[1] + C[2][j] * dw_n[2]

    def _set_corr(self):
        """corr = removal rate + drift compensation -C_nb d_b (current attitude)."""
        w, x, y, z = self.sd.state[K.S_QW:K.S_QZ + 1].tolist()
        bx, by, bz = self.d_b
        # C_nb d_b = d + 2w (u x d) + 2 u x (u x d), u = (x, y, z)
        tx = 2.0 * (y * bz - z * by)
        ty = 2.0 * (z * bx - x * bz)
        tz = 2.0 * (x * by - y * bx)
        dn = (bx + w * tx + (y * tz - z * ty), by + w * ty + (z * tx - x * tz),
              bz + w * tz + (x * ty - y * tx))
        c, r = self.sd.corr, self.rate
        c[0] = r[0] - dn[0]
        c[1] = r[1] - dn[1]
        c[2] = r[2] - dn[2]
        c[3] = r[3]
        c[4] = r[4]
        c[5] = r[5]

    def _gain(self, M, R, E, nu, a):
        """The adaptive prior variance: E <- E + a (nu^2 - R - E); M <- max(M, E - c s_E),
        s_E = sqrt(a / (2 - a)) sqrt(2) (M + R) the spread of E when the model is right
        (so only a significant excess raises the gain, whatever the fix rate)."""
        E += a * (nu * nu - R - E)
        M = max(M, E - self.c_sig * math.sqrt(2.0 * a / (2.0 - a)) * (M + R))
        return M, E

    # -- the interface ------------------------------------------------------------------
    def end_block(self, blk: Block) -> None:
        t_a, t_b = float(blk.t_s[0]), float(blk.t_s[-1])
        d = t_b - t_a
        self.cum.append((t_b, [c + r * d for c, r in zip(self.cum[-1][1], self.rate)]))
        if len(self.cum) > 8:
            del self.cum[0]
        self.tau += 0.1 * (min(max(d, 0.05), 5.0) - self.tau)
        # a removal lasts one block; an aid at this tick plans the next one
        self.rate = [0.0] * 6
        # mean body rotation rate over the block, with the drift estimate the block was
        # compensated with (before the sync: the block's increments carry the old shared
        # compensation, and the synced d_b is for the next block's)
        w = blk.dtheta_rad[1:].sum(axis=0).tolist()
        T = max(d, 1e-9)
        db = self.d_b
        self.w_blk = math.sqrt((w[0] / T - db[0]) ** 2 + (w[1] / T - db[1]) ** 2
                               + (w[2] / T - db[2]) ** 2)
        self._sync_compensation()
        self._set_corr()
        self._sig = self._predicted_sigma(t_b)

    def aid(self, fixes: list, blk: Block) -> None:
        n = self.info["fixes"]
        for fx in fixes:
            self._update(fx, blk)
        if self.info["fixes"] > n:
            self._check_heading(blk)
            self._plan(blk)

    def _check_heading(self, blk: Block) -> None:
        """The heading reset against the shared GNSS-velocity yaw reference
        (:mod:`testbed.nav.yaw_gsf`): when the reference is confident (sigma below
        ``yaw_ref_trust_deg``) and the heading this platform stands for (the strapdown's less
        the pending estimate) differs from it by more than 3 sigma of both and
        ``yaw_reset_min_deg`` (or by ``yaw_reset_min_deg`` while this platform's heading
        sigma is over 3 times the reference's and ``yaw_lost_deg``) at every fix for
        ``yaw_reset_after_s``, the strapdown turns
        about the vertical onto the reference and the heading filter restarts from its
        sigma.  Why: the scalar heading filter sees the heading only through the
        horizontal acceleration, without cross covariances; a turn that starts far off can
        lock it onto a wrong heading that its variance calls good (the tuning battery: 16
        of 96 runs with scalar's heading over 10 deg and over 3 of its sigmas for > 30 s;
        c172x, book-mems: 170 deg off with a 4 deg sigma, the velocity 28 m/s off)."""
        ref = self.heading_reference(blk, self.yaw_ref_trust)
        if ref is None:
            self._yaw_bad_since = None
            return
        yaw_r, sig_r = ref
        D2 = self.cum[-1][1][2] - self._cum_at(self.t_prev)[2]
        pend = self.psi + D2
        w, x, y, z = self.sd.state[K.S_QW:K.S_QZ + 1].tolist()
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        d = math.remainder(yaw - pend - yaw_r, 2.0 * math.pi)
        sig = getattr(self, "_sig", None)
        s_f = float(sig[YAW]) if sig is not None else math.inf
        lim = max(3.0 * math.hypot(s_f, sig_r), self.yaw_reset_min)
        # or the platform's heading sigma says it does not know (its innovations raised it)
        # while the reference does: its own filter would take minutes and end off
        lost = s_f > max(3.0 * sig_r, self.yaw_lost_rad) and abs(d) > self.yaw_reset_min
        ts = float(blk.t_s[-1])
        if abs(d) <= lim and not lost:
            self._yaw_bad_since = None
            return
        if self._yaw_bad_since is None:
            self._yaw_bad_since = ts
        if ts - self._yaw_bad_since < self.yaw_reset_after_s:
            return
        # the whole heading error (the pending estimate included) goes at once: a reset
        turn = math.remainder(yaw - yaw_r, 2.0 * math.pi)
        self.sd.rotate_n(np.array([0.0, 0.0, -turn]))
        # the heading drift learned while lost goes with it: the drift about the vertical
        # back to the shared compensation's, with its prior variance
        C = dcm_from_quat(self.sd.state[K.S_QW:K.S_QZ + 1])
        u = C[2, :]                                   # n-down in b
        k = sum(a * b for a, b in zip(self.d_b, u.tolist()))
        self.d_b = [a - k * b for a, b in zip(self.d_b, u.tolist())]
        self.PwD = max(self.PwD, self._PwD0)
        self.psi = -D2
        self.Ppsi = sig_r * sig_r
        self.s_wd = 0.0
        self.psi_fl = 0.0
        self.run_h2 = self.run_rot = self.run_M = 0.0
        self.sess = None
        self.t_psi = ts
        self._yaw_bad_since = None
        self._last_reset_t = ts
        self.info["yaw_resets"] += 1
        self.events.append((ts, f"heading reset by {math.degrees(-turn):+.1f} deg"))

    def _update(self, fx, blk: Block) -> None:
        ts = fx.t_s
        dt = ts - self.t_prev
        if dt <= 1e-6 or dt < self.min_interval:
            return
        dr, z, C = self.antenna_at(fx, blk)
        dr = dr.tolist()
        vg = fx.v_n_mps.tolist()
        z = z.tolist()
        C = C.tolist()
        v_ins = [z[0] + vg[0], z[1] + vg[1], z[2] + vg[2]]   # INS, antenna, at t_s
        sv = fx.sigma_vel_ned_mps.tolist()
        sp = fx.sigma_pos_ned_m.tolist()
        c1 = self._cum_at(ts)
        c0 = self._cum_at(self.t_prev)
        D = [a - b for a, b in zip(c1, c0)]         # removal applied over the interval
        FN = v_ins[0] - self.v_prev[0] - D[3]
        FE = v_ins[1] - self.v_prev[1] - D[4]
        FD = v_ins[2] - self.v_prev[2] - D[5] - self.g * dt
        H = (-FE, FN)
        alpha = min(1.0, dt / self.t_ewma)
        alpha_w = min(1.0, dt / self.t_ewma_w)
        # the level is seen through f_D (lost near zero g: then held, like the heading)
        level = abs(FD) >= 0.2 * self.g * dt
        # the horizontal acceleration of the gates from GNSS: the INS's F_h carries g times
        # its tilt error, and an unlearned MEMS drift tilts the platform by degrees (which
        # then reads as a manoeuvre and keeps the drift unlearned)
        if self.vg_prev is not None:
            GN, GE = vg[0] - self.vg_prev[0], vg[1] - self.vg_prev[1]
        else:
            GN, GE = FN, FE
        use_psi = level and GN * GN + GE * GE >= (self.a_min * dt) ** 2
        # manoeuvre: horizontal acceleration or body rotation over the interval
        rot = self.w_blk * dt                       # body rotation over the interval
        # the body rate with the drift estimate removed still carries the drift's error: a
        # manoeuvre is a rate beyond the gate plus k_gate sigmas of it
        gate = self.rate_gate + self.k_gate * math.sqrt(self.Pw[0] + self.Pw[1] + self.PwD)
        if use_psi or self.w_blk > gate:
            self.t_man = ts
        else:
            self.C_level = C
        learn = ts - self.t_man >= self.settle
        # --- predictions ---
        psi_m = self.psi + D[2]
        psi_bar = 0.5 * (self.psi + psi_m)
        du = ts - self.t_psi
        # scale-factor / misalignment error of the rotation over the interval
        q_rot = (self.sf * rot) ** 2
        self.Ppsi += q_rot
        self.s_wd += math.sqrt(self.PwD) * dt
        Mpsi = self.Ppsi + self.s_wd * self.s_wd + self.q_phi * du
        nu = [0.0, 0.0]
        v_m = [0.0, 0.0]
        phi_m = [0.0, 0.0]
        Mv = [0.0, 0.0]
        Mphi = [0.0, 0.0]
        Rv = [0.0, 0.0]
        r = [0.0, 0.0]
        for c, (va, ta, s) in enumerate(CHANNELS):
            phi_m[c] = self.phi[c] + self.v[c] * dt / self.R + s * D[ta]
            v_m[c] = (self.v[c] + 0.5 * (self.phi[c] + phi_m[c]) * FD + psi_bar * H[c]
                      + D[3 + va])
            Rv[c] = sv[va] ** 2
            r[c] = self.Pv[c] + self.q_v * dt + Rv[c]      # innovation variance but attitude
            nu[c] = z[va] - v_m[c]
            Mv[c], self.Ev[c] = self._gain(
                self.Pv[c] + FD * FD * self.Pphi[c] + H[c] * H[c] * Mpsi + self.q_v * dt,
                Rv[c], self.Ev[c], nu[c], alpha)
            Mphi[c] = self.Pphi[c] + self.Pw[c] * dt * dt + self.q_phi * dt + q_rot
            if level:                                   # the tilt alone: nu / F_D
                Rphi = (r[c] + (H[c] * H[c] * Mpsi if use_psi else 0.0)) / (FD * FD)
                Mphi[c], self.Ephi[c] = self._gain(Mphi[c], Rphi, self.Ephi[c], nu[c] / FD,
                                                   alpha)
        # --- attitude: tilt N, E and heading from the two velocity innovations ---
        # nu_c = F_D e_phi_c + H_c e_psi + n_c, every component with its own scalar prior
        # variance (no cross terms); the heading only in horizontal acceleration
        if use_psi:
            h2 = H[0] * H[0] + H[1] * H[1]
            Rpsi = (0.5 * (r[0] + r[1]) + FD * FD * 0.5 * (Mphi[0] + Mphi[1])) / h2
            Mpsi, self.Epsi = self._gain(Mpsi, Rpsi, self.Epsi,
                                         (H[0] * nu[0] + H[1] * nu[1]) / h2, alpha)
            hp = H
        else:
            hp = (0.0, 0.0)
        s00 = FD * FD * Mphi[0] + hp[0] * hp[0] * Mpsi + r[0]
        s11 = FD * FD * Mphi[1] + hp[1] * hp[1] * Mpsi + r[1]
        s01 = hp[0] * hp[1] * Mpsi
        det = s00 * s11 - s01 * s01
        i00, i11, i01 = s11 / det, s00 / det, -s01 / det
        if not level:
            i00 = i11 = i01 = 0.0
        # gains M h^T S^-1, one row per state, a column per channel
        kk = ((FD * Mphi[0] * i00, FD * Mphi[0] * i01),
              (FD * Mphi[1] * i01, FD * Mphi[1] * i11))
        dw_n = [0.0, 0.0, 0.0]
        for c, (va, ta, s) in enumerate(CHANNELS):
            kc = kk[c]
            corr = kc[0] * nu[0] + kc[1] * nu[1]
            g_eff = kc[c] * FD                              # = 1 - P / M
            self.phi[c] = phi_m[c] + corr
            self.Pphi[c] = (1.0 - g_eff) * Mphi[c]
            # drift from the tilt-correction rate, in steady straight flight only
            Mw = self.Pw[c] + self.q_w * dt
            if learn:
                nw = corr / dt
                Rw = (kc[0] * kc[0] * r[0] + kc[1] * kc[1] * r[1]) / (dt * dt)
                Mw, self.Ew[c] = self._gain(Mw, Rw, self.Ew[c], nw, alpha_w)
                Kw = min(Mw / (Mw + Rw), self.c_w * g_eff)
                dw_n[ta] += s * Kw * nw
                Mw *= 1.0 - Kw
            self.Pw[c] = Mw
        if learn:
            self.info["drift_updates"] += 1
        if use_psi:
            kp = (Mpsi * (H[0] * i00 + H[1] * i01), Mpsi * (H[0] * i01 + H[1] * i11))
            corr = kp[0] * nu[0] + kp[1] * nu[1]
            g_eff = kp[0] * H[0] + kp[1] * H[1]
            psi_m += corr
            if du >= self.psi_gap and self.sess is None:
                # a heading-observable run after a gap: its first corrections measure the
                # heading drift accumulated over the gap
                self.sess = [self.t_psi, ts, 0.0, self.Ppsi]
            self.Ppsi = (1.0 - g_eff) * Mpsi
            self._psi_floor(h2, FD, rot, Mpsi)
            self.s_wd = 0.0
            self.t_psi = ts
            if self.sess is not None:
                self.sess[2] += corr
            self.info["psi_updates"] += 1
        self.psi = psi_m
        if self.sess is not None and (not use_psi or ts - self.sess[1] >= self.psi_window):
            self._psi_drift(ts)
        # heading drift in steady straight flight: the INS heading minus the GNSS track
        # (the crab, constant over a straight leg in a steady wind) drifts at the residual
        # heading drift
        vh = math.hypot(vg[0], vg[1])
        steady = GN * GN + GE * GE < (self.a_track * dt) ** 2     # speed change moves the crab
        if learn and steady and vh >= self.v_min:
            crab = math.atan2(C[1][0], C[0][0]) - math.atan2(vg[1], vg[0])
            if self.chi is None:
                self.chi = [crab, 2.0 * (sv[0] ** 2 + sv[1] ** 2) / (vh * vh), 0.0]
            else:
                chi, Pc, Ec = self.chi
                Rc = (sv[0] ** 2 + sv[1] ** 2) / (vh * vh)
                nc = math.remainder(crab - (chi + D[2]), 2.0 * math.pi)
                Mc, Ec = self._gain(Pc + self.q_crab * dt, Rc, Ec, nc, alpha)
                Kc = Mc / (Mc + Rc)
                self.chi = [chi + D[2] + Kc * nc, (1.0 - Kc) * Mc, Ec]
                nw = Kc * nc / dt
                Rw = Kc * Kc * Rc / (dt * dt)
                Mw = self.PwD + self.q_w * dt
                Kw = min(Mw / (Mw + Rw), self.c_w * Kc)
                dw_n[2] += Kw * nw
                self.PwD = (1.0 - Kw) * Mw
        else:
            self.chi = None
        self._add_drift(C, dw_n)
        # --- velocity (own gain on the full innovation), position N, E ---
        for c, (va, ta, s) in enumerate(CHANNELS):
            Kv = Mv[c] / (Mv[c] + Rv[c])
            v_post = v_m[c] + Kv * nu[c]
            self.Pv[c] = (1.0 - Kv) * Mv[c]
            pm = self.p[va] + 0.5 * (self.v[c] + v_m[c]) * dt
            self._pos(va, pm, dr[va], sp[va] ** 2,
                      (self.Pv[c] * dt + self.q_p) * dt, alpha)
            self.v[c] = v_post
        # --- vertical: the baro loop's; its statistics, optional GNSS height ---
        self.vd2 += alpha * (max(z[2] ** 2 - sv[2] ** 2, 1e-4) - self.vd2)
        Rp = sp[2] ** 2
        if self.gnss_height:
            self._pos(2, self.p[2], dr[2], Rp, (self.q_p + self.vd2 * dt) * dt, alpha)
        else:
            self.d2 += alpha * (max(dr[2] ** 2 - Rp, 0.01) - self.d2)
        self.rx2 = [sp[0] ** 2, sp[1] ** 2, sp[2] ** 2]
        self.t_prev = ts
        self.v_prev = v_ins
        self.vg_prev = vg
        self.info["fixes"] += 1

    def _psi_drift(self, ts):
        """Heading drift from the heading corrections that follow a gap (body z, level)."""
        t_gap, t_start, total, P_end = self.sess
        self.sess = None
        T = (t_start - t_gap) + 0.5 * (ts - t_start)
        m = total / T
        R = (P_end + self.Ppsi) / (T * T)
        M = self.PwD
        Kw = M / (M + R)
        self.PwD = (1.0 - Kw) * M
        # the gap was level flight: its n-down drift is the body z gyro's
        self._add_drift(self.C_level, [0.0, 0.0, Kw * m])
        self.info["psi_drift_updates"] += 1

    @property
    def tilt_b(self) -> float:
        """B/g, the apparent tilt the platform cannot separate [rad]: the shared compensation's
        *current* accelerometer-bias sigma (it falls as the ekf learns the bias: the prior's
        3 mg held for the whole run kept this platform's level sigma 8x its error), and the
        accelerometer misalignment."""
        return math.hypot(ctx_bias_sigma(self.ctx)[1] / self.g, self._mis_a)

    def _psi_floor(self, h2, FD, rot, Mpsi):
        """The heading error a heading-observable run leaves unseen by the heading filter
        (its variance assumes the tilt errors independent of the heading's; they are not):
        an apparent-tilt error e reads as a heading error e F_D / |H|, and the filter takes
        it for one.  Two such tilt errors the scalar model does not follow: the accelerometer
        error B/g (``tilt_b``), which a turn rotates in n, and the gyro scale-factor and
        misalignment error of the run's rotation (s_g theta, systematic, not a random walk),
        which enters the heading directly as well.  Kept as a floor of the reported
        heading variance (not of the filter's: a larger heading gain only passes more tilt
        error into the heading); the first term is at most the run's prior."""
        if self.t_psi < self.t_prev:                # a new heading-observable run
            self.run_h2, self.run_rot, self.run_M = h2, 0.0, Mpsi
        self.run_h2 = max(self.run_h2, h2)
        self.run_rot += rot
        amp = FD * FD / self.run_h2
        self.psi_fl = (min(self.tilt_b ** 2 * amp, self.run_M)
                       + (self.sf * self.run_rot) ** 2 * max(amp, 1.0))

    def _pos(self, i, pm, z, R, Q, alpha):
        nu = z - pm
        M, self.Ep[i] = self._gain(self.Pp[i] + Q, R, self.Ep[i], nu, alpha)
        Kp = M / (M + R)
        self.p[i] = pm + Kp * nu
        self.Pp[i] = (1.0 - Kp) * M

    def _plan(self, blk: Block) -> None:
        """Removal over the next block, the direct position correction, the new corr."""
        cb = self.cum[-1][1]
        ct = self._cum_at(self.t_prev)
        D = [a - b for a, b in zip(cb, ct)]     # removal applied since the fix
        tau = self.tau
        r = [0.0] * 6
        for c, (va, ta, s) in enumerate(CHANNELS):
            r[ta] = -s * (self.phi[c] + s * D[ta]) / tau
            r[3 + va] = -(self.v[c] + D[3 + va]) / tau
        r[2] = -(self.psi + D[2]) / tau
        # rate limit: a large estimate (the first heading fix after a long straight leg)
        # is removed over several blocks, the rest staying in the estimate
        w = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        if w > self.max_rate:
            f = self.max_rate / w
            r[0] *= f
            r[1] *= f
            r[2] *= f
        self.rate = r
        # position: straight into the state, the previous-sample entries with it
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
        # rows a+1..b were integrated before this tick's aid: their sigma is the one
        # end_block predicted
        self.fill_sigma(blk, self._sig)
        if float(blk.t_s[-1]) - self._last_reset_t < RESET_HEALTH_S:
            self.health[blk.a + 1:blk.b + 1] = 2      # reset of late: the master waits

    def _predicted_sigma(self, tb: float):
        """1-sigma row (:func:`~testbed.nav.platforms.base.sigma_row`) at time tb from the filters' variances, grown since the last fix."""
        dt = max(tb - self.t_prev, 0.0)
        du = max(tb - self.t_psi, 0.0)
        g = self.g
        # the estimates not yet removed are errors of the output too (second moment)
        D = [a - b for a, b in zip(self.cum[-1][1], self._cum_at(self.t_prev))]
        pend = [self.phi[c] + CHANNELS[c][2] * D[CHANNELS[c][1]] for c in range(2)]
        pend_psi = self.psi + D[2]
        s_wd = self.s_wd + math.sqrt(self.PwD) * dt
        var_psi = (max(self.Ppsi, self.psi_fl) + s_wd * s_wd + self.q_phi * du
                   + pend_psi * pend_psi)
        var_ch = [self.Pphi[c] + self.Pw[c] * dt * dt + self.q_phi * dt + self.tilt_b ** 2
                  + pend[c] * pend[c] for c in range(2)]
        var_n, var_e = var_ch[1], var_ch[0]          # eps_N = -Phi_E, eps_E = Phi_N
        w, x, y, z = self.sd.state[K.S_QW:K.S_QZ + 1].tolist()
        cy, sy = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z)     # C_nb[0, 0], [1, 0]
        n = math.hypot(cy, sy) or 1.0
        cy, sy = cy / n, sy / n                                          # cos, sin of yaw
        roll = math.sqrt(cy * cy * var_n + sy * sy * var_e)
        pitch = math.sqrt(sy * sy * var_n + cy * cy * var_e)
        yaw_s = math.sqrt(var_psi)
        vel = [math.sqrt(self.Pv[c] + g * g * (self.Pphi[c] * dt * dt + 0.25 * self.Pw[c] * dt ** 4)
                         + self.q_v * dt) for c in range(2)]
        pos = [math.sqrt(max(self.Pp[c], self.rx2[c]) + self.Pv[c] * dt * dt + self.q_p * dt
                         + g * g * (0.25 * self.Pphi[c] * dt ** 4 + self.Pw[c] * dt ** 6 / 36.0))
               for c in range(2)]
        pd = math.sqrt(max(self.Pp[2], self.rx2[2]) if self.gnss_height else self.d2)
        return sigma_row(roll, pitch, yaw_s, (vel[0], vel[1], math.sqrt(self.vd2)), (pos[0], pos[1], pd))
