"""The conventional loosely coupled INS/GNSS error-state Kalman filter, closed loop, as a platform.

State (:mod:`testbed.kernels.ekf` layout), all errors INS - truth: position error dr NED
[m], velocity error dv NED [m/s], attitude error eps in n [rad] with C_nb_computed =
(I + [eps x]) C_nb_true (the convention of :mod:`.base` and of the scoring), residual gyro
bias [rad/s] and accelerometer bias [m/s^2] in b, baro height error (baro - truth) [m]:
16 states; + 3 GNSS position error states (``gnss_error_states=True``, default) + 6 gyro /
accelerometer scale factors (``scale_factors=True``).

Propagation (:func:`testbed.kernels.ekf.propagate`, per block): the strapdown integrates
the block *without* the baro loop (baro is a measurement here), then the mean and P are
propagated over the block's rows at sub-steps of ``dt_sub_s`` with F from the sub-step's
mean specific force in n (C_nb of the solution rows times dv / dt), the solution's
position and velocity, Phi = I + F dt + F^2 dt^2 / 2.  Noise from the IMU grade
(``ctx.config.grade``), else ``ctx.prior`` with default densities:

* ARW / VRW on attitude / velocity;
* biases: ``bias_process="random-walk"`` (default) drives them with the Gauss-Markov's
  white noise 2 sigma^2 / tau (+ rate random walk) but without its decay;
  ``"gauss-markov"`` adds the decay -b / tau.  The residual bias in closed loop is mostly
  the *constant* turn-on part the filter has not yet learned; a decaying model lets P fall
  to the in-run sigma (a few deg/h, ~14 ug) within a few tau whether or not the bias was
  observed, and the filter then trusts an unobserved heading / accelerometer bias (on the
  maneuvering test: yaw RMS 0.67 deg vs 0.17, v_D inside 3 sigma 68 % vs 100 %);
* the scale factors and misalignments the state does not hold (grade figures; with
  ``scale_factors`` the misalignment only) as noise in proportion to the motion:
  attitude variance k_g^2 |dtheta| x 0.5 rad per sub-step (coherent over half a radian
  turned), velocity variance (k_a |a|)^2 x 0.5 s dt, a the non-gravitational acceleration.

Measurements at each tick: for each fix (:meth:`aid`) INS - GNSS at the antenna at the
fix's *valid* time (:meth:`.base.Platform.antenna_at`, lever arm applied), H with the
lever-arm attitude coupling -[(C l) x] for position and -[(C (w x l)) x] for velocity and,
with the GNSS error states, -I on them (a Gauss-Markov share ``gnss_corr_frac`` of the
receiver's reported sigma, ``gnss_corr_tau_s``; the white rest in R): without them the
filter averages the slowly varying GNSS error down and claims 0.5 m where it is 1.5 m.
Latency: the measurement is formed at ``fix.t_s`` from the stored solution and applied
at the tick with the tick's P and state, i.e. the INS error is assumed constant over the
latency (0.11 s), apart from the known correction commands applied in that interval,
which are added back.  Baro: the block's last baro sample, h_ins(t - baro_lag_s) -
h_baro = -dr_D - b_baro (a tick without fixes still gets its baro update, in
:meth:`report`).  Every scalar component is gated at ``gate_sigma`` (5 sigma of its
innovation, |nu_i| > 5 sqrt(S_ii): rejected); used / rejected counts in :attr:`info`.
Sequential scalar updates, Joseph form (:func:`testbed.kernels.ekf.update`).

Closed loop: after the update the bias estimates go to the *shared* compensation
(``ctx.comp.add``, which every platform's next block sees) and their states are zeroed;
``ctx.bias_sigma`` gets the mean bias 1-sigmas; the scale factors (if estimated) go to
this platform's own increment correction; the baro and GNSS errors stay states.  Position
is corrected in the strapdown state at once (lat, lon, h and the kernel's "prev" entries
shifted alike, so the midpoint extrapolation sees no jump).  With
``spread_corrections=True`` (default) velocity and attitude are removed over the *next*
block through the kernel's platform commands (w_c = -eps / T, a_c = -dv / T,
T = max(block, ``spread_s``)), which the propagation carries as a known input: no steps in
velocity or attitude (1 s and 200 Hz: even a 10 deg correction is 0.05 deg per sample;
the convergence from a 5 deg heading error and a 0.2 deg/s bias stays below 0.01 deg per
sample), at the price of a one-block lag of the correction (no accuracy cost measured).
``spread_corrections=False``: every state is reset at the tick (C <- (I - [eps x]) C).

Reported accuracy: :attr:`sigma` per block from the second moment of the INS error
(P + x x^T, x the correction still pending), the larger of the block's start and end;
roll/pitch from the horizontal attitude block rotated to the heading, yaw from eps_D.
:meth:`covariance_record` gives at each tick the nav block of P + x x^T after the update
(the error of the stored solution row at the tick: corrected position, pending velocity /
attitude; E[e^T M^-1 e] = 9 for a consistent filter), for NEES against INS - truth.
"""

from __future__ import annotations

import math

import numpy as np

from testbed import earth
from testbed.kernels import ekf as K
from testbed.kernels import strapdown as KS
from testbed.nav.platforms.base import Block, Platform

DEG = math.pi / 180.0
#: defaults without a grade: industrial-MEMS-like noise densities
DEFAULT_ARW_RAD_SQRTS = 0.3 * DEG / 60.0          # 0.3 deg/sqrt(h)
DEFAULT_VRW_MPS_SQRTS = 0.05 / 60.0               # 0.05 m/s/sqrt(h)
DEFAULT_ACCEL_INRUN_MPS2 = 2e-4                   # ~20 ug
DEFAULT_ACCEL_TAU_S = 300.0
DEFAULT_GYRO_BIAS_RADPS = 0.5 * DEG               # initial sigmas where ctx gives none
DEFAULT_ACCEL_BIAS_MPS2 = 10e-3 * 9.80665         # 10 mg


#: info counter per measurement kind: (rejected, used)
_INFO_KEYS = {k: (f"{k}_rejected", f"{k}_used") for k in ("gnss_pos", "gnss_vel", "baro")}


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _sigma9(M, yaw):
    """1-sigma (9,) roll, pitch, yaw, v NED, r NED from the nav block of a second-moment
    matrix: roll / pitch from the horizontal attitude block rotated to the heading."""
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, s], [-s, c]])          # (N, E) -> (forward, right)
    Ph = R @ M[6:8, 6:8] @ R.T
    d = np.diag(M)
    return np.sqrt(np.maximum(np.array([Ph[0, 0], Ph[1, 1], d[8], d[3], d[4], d[5],
                                        d[0], d[1], d[2]]), 0.0))


class EkfPlatform(Platform):
    """Loosely coupled closed-loop error-state EKF (16 states; +3 GNSS errors; +6 scale factors).

    Parameters (keyword, via ``NavConfig.params["ekf"]``)
    ----------
    scale_factors : estimate gyro and accelerometer scale factors (6 more states)
    gnss_error_states : hold the GNSS position error as 3 Gauss-Markov states, with
        ``gnss_corr_frac`` of the receiver's reported sigma, correlation ``gnss_corr_tau_s`` [s]
    dt_sub_s : covariance propagation sub-step [s]
    gate_sigma : innovation gate per scalar component [sigma]
    spread_corrections : remove velocity / attitude corrections over the next block (at least
        ``spread_s`` [s]) instead of resetting them at the tick
    baro_sigma_m : baro measurement 1-sigma [m]; baro_bias_sigma_m : initial baro-error 1-sigma;
        baro_lag_s : the baro's lag (INS height taken that much earlier) [s]
    baro_drift_m, baro_drift_tau_s : the baro error's random walk, sigma over tau
    q_scale : factor on every process-noise density (tuning)
    bias_process : "random-walk" (default) or "gauss-markov" (see the module docstring)
    """

    name = "ekf"
    has_covariance = True
    uses_baro_loop = False

    def __init__(self, init, t_s, ctx, scale_factors: bool = False, gnss_error_states: bool = True,
                 gnss_corr_frac: float = 0.5, gnss_corr_tau_s: float = 300.0,
                 dt_sub_s: float = 0.1, gate_sigma: float = 5.0, spread_corrections: bool = True,
                 spread_s: float = 1.0,
                 baro_sigma_m: float = 0.5, baro_bias_sigma_m: float = 20.0, baro_lag_s: float = 0.1,
                 baro_drift_m: float = 1.0, baro_drift_tau_s: float = 600.0,
                 q_scale: float = 1.0, bias_process: str = "random-walk"):
        super().__init__(init, t_s, ctx)
        self.scale_factors = bool(scale_factors)
        n = K.NX
        self.i_gp = -1
        if gnss_error_states:
            self.i_gp, n = n, n + 3
        self.i_sf = -1
        if self.scale_factors:
            self.i_sf, n = n, n + 6
        self.n = n
        self.gnss_frac = float(gnss_corr_frac) if gnss_error_states else 0.0
        self.gnss_tau = float(gnss_corr_tau_s)
        self._gnss_init = False
        self.dt_sub_s = float(dt_sub_s)
        self.gate = float(gate_sigma)
        self._has_lever = None
        self.spread = bool(spread_corrections)
        self.spread_s = float(spread_s)
        self.baro_r = float(baro_sigma_m) ** 2
        self.baro_lag_s = float(baro_lag_s)
        n = self.n
        self.x = np.zeros(n)
        self.u = np.zeros(n)
        self.Qc = np.zeros(n)
        self.tau = np.zeros(n)
        self.k_man = np.zeros(2)
        if bias_process not in ("random-walk", "gauss-markov"):
            raise ValueError(f"ekf: bias_process '{bias_process}' unknown (allowed: random-walk, gauss-markov)")
        self._bias_process = bias_process
        p0 = self._noise_model(q_scale, baro_drift_m, baro_drift_tau_s)
        # initial covariance
        s_rpy = np.asarray(init.sigma_rpy_rad, float)
        tilt = float(np.hypot(s_rpy[0], s_rpy[1]) / math.sqrt(2.0))
        bg, ba = ctx.bias_sigma if ctx.bias_sigma is not None else (ctx.prior.gyro_bias_radps,
                                                                     ctx.prior.accel_bias_mps2)
        d = np.zeros(n)
        d[K.I_R:K.I_R + 3] = np.asarray(init.sigma_pos_ned_m, float) ** 2
        d[K.I_V:K.I_V + 3] = np.asarray(init.sigma_v_n_mps, float) ** 2
        d[K.I_E:K.I_E + 3] = (tilt ** 2, tilt ** 2, s_rpy[2] ** 2)
        # a zero figure means "not known" (ImuPrior's defaults): a MEMS-sized uncertainty
        d[K.I_BG:K.I_BG + 3] = (bg if bg > 0.0 else DEFAULT_GYRO_BIAS_RADPS) ** 2
        d[K.I_BA:K.I_BA + 3] = (ba if ba > 0.0 else DEFAULT_ACCEL_BIAS_MPS2) ** 2
        d[K.I_BB] = float(baro_bias_sigma_m) ** 2
        if self.i_gp >= 0:
            d[self.i_gp:self.i_gp + 3] = 1.0      # until the first fix gives its sigma
        if self.i_sf >= 0:
            d[self.i_sf:self.i_sf + 3] = p0["sf_g"] ** 2
            d[self.i_sf + 3:self.i_sf + 6] = p0["sf_a"] ** 2
        self.P = np.diag(np.maximum(d, 1e-12))
        self.sf_g = np.zeros(3)          # this platform's own scale-factor correction
        self.sf_a = np.zeros(3)
        self._m2_start = self._second_moment()
        self._m2_end = self._m2_start
        self._updated = False
        self._Hp0 = np.zeros((3, n))           # position rows, dr and (if held) e_gnss
        self._Hp0[:, K.I_R:K.I_R + 3] = np.eye(3)
        if self.i_gp >= 0:
            self._Hp0[:, self.i_gp:self.i_gp + 3] = -np.eye(3)
        self._Hv0 = np.zeros((3, n))           # velocity rows
        self._Hv0[:, K.I_V:K.I_V + 3] = np.eye(3)
        self._Hb0 = np.zeros((1, n))           # baro row: -dr_D - b_baro
        self._Hb0[0, K.I_R + 2] = -1.0
        self._Hb0[0, K.I_BB] = -1.0
        self._H_stack: dict[int, np.ndarray] = {}   # rows -> stacked H (no lever arm)
        self._rec_t: list[float] = []
        self._rec_P: list[np.ndarray] = []
        self.info = {"updates": 0, "gnss_pos_rejected": 0, "gnss_vel_rejected": 0,
                     "baro_rejected": 0, "gnss_pos_used": 0, "gnss_vel_used": 0, "baro_used": 0}

    # -- noise model ---------------------------------------------------------------------
    def _noise_model(self, q_scale, baro_drift_m, baro_drift_tau_s) -> dict:
        """Fill Qc, tau and k_man from the grade (or the prior); returns the scale-factor
        1-sigmas for the initial P."""
        grade = getattr(self.ctx.config, "grade", None)
        pr = self.ctx.prior
        if grade is not None:
            g, a = grade.gyro, grade.accel
            arw, vrw = g.random_walk, a.random_walk

            def inrun(s):
                if s.bias_model == "gauss-markov":
                    return s.gm_sigma, s.bias_tau_s, 2.0 * s.gm_sigma ** 2 / s.bias_tau_s
                # random walk: rate random walk B / sqrt(tau); no decay
                return s.bias_instability, math.inf, s.bias_instability ** 2 / s.bias_tau_s
            sg, tg, qg = inrun(g)
            sa, ta, qa = inrun(a)
            qg += g.rate_random_walk ** 2
            qa += a.rate_random_walk ** 2
            sf_g, mis_g = g.scale_factor, g.misalignment
            sf_a, mis_a = a.scale_factor, a.misalignment
        else:
            arw, vrw = DEFAULT_ARW_RAD_SQRTS, DEFAULT_VRW_MPS_SQRTS
            sg = pr.gyro_bias_instability_radps or 10.0 * DEG / 3600.0
            tg = pr.gyro_bias_tau_s or 100.0
            qg = 2.0 * sg ** 2 / tg
            sa, ta = DEFAULT_ACCEL_INRUN_MPS2, DEFAULT_ACCEL_TAU_S
            qa = 2.0 * sa ** 2 / ta
            sf_g, mis_g = pr.gyro_scale_misalignment, 0.0
            sf_a, mis_a = pr.accel_scale_misalignment, 0.0
        # floors: a perfect grade must not give a singular filter
        arw = max(arw, 1e-6)
        vrw = max(vrw, 1e-5)
        qg = max(qg, 1e-16)
        qa = max(qa, 1e-12)
        Qc, tau = self.Qc, self.tau
        Qc[K.I_V:K.I_V + 3] = vrw ** 2 * q_scale
        Qc[K.I_E:K.I_E + 3] = arw ** 2 * q_scale
        Qc[K.I_BG:K.I_BG + 3] = qg * q_scale
        Qc[K.I_BA:K.I_BA + 3] = qa * q_scale
        Qc[K.I_BB] = 2.0 * baro_drift_m ** 2 / baro_drift_tau_s
        tau[:] = math.inf
        tau[K.I_BG:K.I_BG + 3] = tg
        tau[K.I_BA:K.I_BA + 3] = ta
        if self.i_sf >= 0:
            Qc[self.i_sf:self.i_sf + 6] = 1e-14
            self.k_man[:] = (mis_g, mis_a)
        else:
            self.k_man[:] = (math.hypot(sf_g, mis_g), math.hypot(sf_a, mis_a))
        self.k_man *= math.sqrt(q_scale)
        if self._bias_process == "random-walk":
            tau[K.I_BG:K.I_BA + 3] = math.inf
        return {"sf_g": max(sf_g, 1e-6), "sf_a": max(sf_a, 1e-6)}

    # -- the interface -------------------------------------------------------------------
    def advance(self, blk: Block) -> None:
        T = blk.dt_s
        self.u[:] = 0.0
        if self.spread and T > 0.0:
            Ts = max(T, self.spread_s)    # short blocks (5 Hz GNSS): a share now, the rest later
            self.u[K.I_V:K.I_V + 3] = -self.x[K.I_V:K.I_V + 3] / Ts
            self.u[K.I_E:K.I_E + 3] = -self.x[K.I_E:K.I_E + 3] / Ts
        self.sd.corr[0:3] = self.u[K.I_E:K.I_E + 3]
        self.sd.corr[3:6] = self.u[K.I_V:K.I_V + 3]
        dth, dv = blk.dtheta_rad, blk.dv_mps
        if self.scale_factors and (self.sf_g.any() or self.sf_a.any()):
            dth = dth / (1.0 + self.sf_g)
            dv = dv / (1.0 + self.sf_a)
        self.sd.run(blk.t_s, dth, dv, out=self.sol, out_offset=blk.a, validated=True)
        sl = slice(blk.a, blk.b + 1)
        s = self.sol
        K.propagate(np.ascontiguousarray(blk.t_s), np.ascontiguousarray(dth),
                    np.ascontiguousarray(dv), s.q_nb[sl], s.lat_rad[sl], s.alt_m[sl],
                    s.v_n_mps[sl], self.x, self.P, self.Qc, self.tau, self.k_man, self.u,
                    self.dt_sub_s, self.sd.gravity, self.i_sf)
        self._m2_end = self._second_moment()
        self.end_block(blk)

    def aid(self, fixes: list, blk: Block) -> None:
        self._update(fixes, blk)

    def _update(self, fixes: list, blk: Block) -> None:
        """GNSS fixes (may be none) and the block's last baro sample; then the loop closure."""
        self._updated = True
        t_tick = float(blk.t_s[-1])
        rows_H, rows_z, rows_r, kinds = [], [], [], []
        lever = self.ctx.lever_arm_b_m
        has_lever = self._has_lever
        if has_lever is None:       # the installation's, fixed over the run
            has_lever = self._has_lever = bool(np.any(lever != 0.0))
        for fix in fixes:
            sig_p = np.asarray(fix.sigma_pos_ned_m, float)
            if self.i_gp >= 0 and not self._gnss_init:
                # the correlated part of the receiver's error: a share of its reported sigma
                g = self.i_gp
                s2 = (self.gnss_frac * sig_p) ** 2
                self.P[g:g + 3, :] = 0.0
                self.P[:, g:g + 3] = 0.0
                self.P[g:g + 3, g:g + 3] = np.diag(s2)
                self.Qc[g:g + 3] = 2.0 * s2 / self.gnss_tau
                self.tau[g:g + 3] = self.gnss_tau
                self._gnss_init = True
            dr, dvel, C = self.antenna_at(fix, blk)
            # the correction commands applied between the fix's valid time and the tick
            pend = self.u * (t_tick - fix.t_s)
            if has_lever:
                Hp = self._Hp0.copy()
                Hv = self._Hv0.copy()
                # antenna = r + C l, v + C (w x l): d/d eps = -[(C l) x], -[(C (w x l)) x]
                w = self.ctx.body_rate_at(fix.t_s)
                wxl = np.array([w[1] * lever[2] - w[2] * lever[1], w[2] * lever[0] - w[0] * lever[2],
                                w[0] * lever[1] - w[1] * lever[0]])
                Hp[:, K.I_E:K.I_E + 3] = -_skew(C @ lever)
                Hv[:, K.I_E:K.I_E + 3] = -_skew(C @ wxl)
                rows_z += [dr + Hp @ pend, dvel + Hv @ pend]
            else:
                # H of unit entries: H @ pend is the difference of the pending entries, the
                # same single rounding as the matrix product, without a matrix product
                Hp, Hv = self._Hp0, self._Hv0
                zp = pend[K.I_R:K.I_R + 3]
                if self.i_gp >= 0:
                    zp = zp - pend[self.i_gp:self.i_gp + 3]
                rows_z += [dr + zp, dvel + pend[K.I_V:K.I_V + 3]]
            rows_H += [Hp, Hv]
            rows_r += [(1.0 - self.gnss_frac ** 2) * sig_p ** 2,
                       np.asarray(fix.sigma_vel_ned_mps, float) ** 2]
            kinds += ["gnss_pos"] * 3 + ["gnss_vel"] * 3
        hb = blk.baro_alt_m
        ok = np.flatnonzero(np.isfinite(hb[1:])) + 1
        if ok.size:
            k = int(ok[-1])
            Hb = self._Hb0
            tb = float(blk.t_s[k]) - self.baro_lag_s     # the lagged sensor's effective epoch
            pend = self.u * (t_tick - tb)
            h_ins = float(np.interp(tb, blk.t_s, self.sol.alt_m[blk.a:blk.b + 1]))
            rows_H.append(Hb)
            # Hb @ pend: -pend_D - pend_baro (unit entries, as above)
            rows_z.append(np.array([(h_ins - hb[k]) + (-pend[K.I_R + 2] - pend[K.I_BB])]))
            rows_r.append(np.array([self.baro_r]))
            kinds.append("baro")
        if rows_H:
            if has_lever:
                H = np.ascontiguousarray(np.vstack(rows_H))
            else:
                # the same unit rows every tick with this many fixes: stacked once
                H = self._H_stack.get(len(rows_H))
                if H is None:
                    H = self._H_stack[len(rows_H)] = np.ascontiguousarray(np.vstack(rows_H))
            z = np.concatenate(rows_z)
            r = np.concatenate(rows_r)
            acc = np.zeros(len(z), dtype=np.bool_)
            K.update(self.x, self.P, H, z, r, self.gate, acc)
            info = self.info
            info["updates"] += 1
            for kind, a in zip(kinds, acc.tolist()):
                info[_INFO_KEYS[kind][a]] += 1
        self._close_loop(t_tick)
        self._rec_t.append(t_tick)
        # the second moment after the update: recorded, and the next block's start (report)
        self._m2_post = self._second_moment()
        self._rec_P.append(self._m2_post[:9, :9].copy())

    def report(self, blk: Block) -> None:
        if not self._updated:            # a tick without GNSS: the baro alone
            self._update([], blk)
        self._updated = False
        q = self.sol.q_nb[blk.b]
        yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] ** 2 + q[3] ** 2))
        sig = np.maximum(_sigma9(self._m2_start, yaw), _sigma9(self._m2_end, yaw))
        self.fill_sigma(blk, sig)
        # the next block starts from the state after this tick's update (x, P unchanged since)
        self._m2_start = self._m2_post

    def covariance_record(self) -> dict:
        """{"t_s": (m,) tick times, "P": (m, 9, 9)}: second moment (P + x x^T) of the error
        [dr NED m, dv NED m/s, eps rad] of the stored solution at each aided tick."""
        return {"t_s": np.array(self._rec_t),
                "P": np.array(self._rec_P).reshape(-1, 9, 9)}

    # -- closed loop ---------------------------------------------------------------------
    def _second_moment(self) -> np.ndarray:
        x = self.x
        return self.P + np.outer(x, x)

    def _close_loop(self, t_s: float) -> None:
        x = self.x
        st = self.sd.state
        # position: at once, with the kernel's previous-step entries shifted alike
        dr = x[K.I_R:K.I_R + 3].copy()
        lat, h = float(st[KS.S_LAT]), float(st[KS.S_H])
        sl2 = math.sin(lat) ** 2
        re = earth.A_M / math.sqrt(1.0 - earth.E2 * sl2)
        rn = re * (1.0 - earth.E2) / (1.0 - earth.E2 * sl2)
        dlat = dr[0] / (rn + h)
        st[KS.S_LAT] -= dlat
        st[KS.S_LAT_PREV] -= dlat
        st[KS.S_LON] -= dr[1] / ((re + h) * math.cos(lat))
        st[KS.S_H] += dr[2]                       # dr_D = -dh
        st[KS.S_H_PREV] += dr[2]
        x[K.I_R:K.I_R + 3] = 0.0
        if not self.spread:
            dv = x[K.I_V:K.I_V + 3]
            st[KS.S_VN:KS.S_VD + 1] -= dv
            st[KS.S_VN_PREV:KS.S_VD_PREV + 1] -= dv
            e = x[K.I_E:K.I_E + 3]
            # C <- (I - [eps x]) C: q <- q(-eps) (x) q
            th = float(np.linalg.norm(e))
            if th > 0.0:
                w = math.cos(0.5 * th)
                v = -math.sin(0.5 * th) / th * e
                q = st[KS.S_QW:KS.S_QZ + 1].copy()
                qn = np.array([w * q[0] - v @ q[1:],
                               *(w * q[1:] + q[0] * v + np.cross(v, q[1:]))])
                st[KS.S_QW:KS.S_QZ + 1] = qn / np.linalg.norm(qn)
            x[K.I_V:K.I_E + 3] = 0.0
        # biases into the shared compensation
        d_bg = x[K.I_BG:K.I_BG + 3].copy()
        d_ba = x[K.I_BA:K.I_BA + 3].copy()
        if d_bg.any() or d_ba.any():
            self.ctx.comp.add(t_s, d_bg, d_ba)
        x[K.I_BG:K.I_BA + 3] = 0.0
        if self.i_sf >= 0:
            f = self.i_sf
            self.sf_g += x[f:f + 3]
            self.sf_a += x[f + 3:f + 6]
            x[f:f + 6] = 0.0
        d = self.P.diagonal()
        sg = np.sqrt(d[K.I_BG:K.I_BG + 3])
        g0, g1, g2 = sg.tolist()
        a0, a1, a2 = np.sqrt(d[K.I_BA:K.I_BA + 3]).tolist()
        # the means of three, summed in numpy's order ((a + b) + c) / 3
        self.ctx.bias_sigma = ((g0 + g1 + g2) / 3, (a0 + a1 + a2) / 3)
        self.ctx.gyro_bias_sigma_b_radps = sg
