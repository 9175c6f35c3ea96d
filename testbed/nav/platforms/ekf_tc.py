"""The tightly coupled INS/GNSS error-state Kalman filter (``ekf_tc``), closed loop, as a platform.

The loosely coupled :class:`~testbed.nav.platforms.ekf.EkfPlatform` with the receiver's
position/velocity fixes replaced by the per-satellite observations it was computed from
(``gnss_obs``, :mod:`testbed.sensors.gnss_sat.interface`): corrected pseudoranges and
pseudorange rates (Doppler).  Everything else is the EKF's, by inheritance: the state layout
of :mod:`testbed.kernels.ekf` and its propagation kernel, the baro and sideslip rows, the
chi-square gate, the heading reset from the yaw reference, the divergence monitor, the
closed loop, the reported sigmas and covariance record.

**Its own compensation.**  The EKF publishes its bias estimates to the shared compensation
every platform's increments get; two filters doing so would correct the same bias twice.
``ekf_tc`` closes its loop on a private copy (started from the shared one) and turns the
block's shared-compensated increments into its own (:meth:`EkfTcPlatform._own_increments`):
adding it changes no other platform's output.

State: the EKF's (``gnss_error_states=False`` by default: no receiver solution here) + at
the end, errors estimate - truth:

* receiver clock bias c b [m] and drift c d [m/s].  Their dynamics are not in the kernel's F
  (it leaves extra states constant): after each block's propagation the clock block is
  carried by Phi = [[1, T], [0, 1]] and the TCXO's process noise
  (:func:`~testbed.sensors.gnss_sat.interface.clock_q_m`, Allan coefficients ``clock_h0``,
  ``clock_h_2``); nav and clock are decoupled in F, so the two transitions in turn are exact;
* the Klobuchar scale error s (Gauss-Markov, ``iono_tau_s``): the broadcast model's residual
  common to the sky, s times each satellite's model delay, ``iono_common_share`` of the
  residual variance (``iono_residual_fraction`` of the model, IS-GPS-200's >= 50 % removed);
* ``bias_slots`` per-satellite pseudorange biases (Gauss-Markov, ``pr_bias_tau_s``): the rest
  of the iono residual, the troposphere's (``tropo_residual_fraction``), the signal in space
  (``sisre_sigma_m``).  A satellite takes a free slot when first used (prior: those
  variances) and gives it back after ``slot_release_s`` unseen; without a slot it is not used.

Why these states: the corrected pseudorange's error is mostly correlated over tens of
minutes; a filter that took it for white at 1 Hz would believe its epochs averaged it away
(measured with R = 4x the receiver's sigma^2 and no such states, maneuvering,
industrial-mems, seed 3: ANEES 213 against its 95 % band of 7-11).  What the
receiver's sigma holds beyond the correlated parts (code noise, multipath, correlated over
``pr_white_tau_s``) is R, as white noise of the same low-frequency power (variance times
2 tau / dt).

Measurements, per satellite tracked above ``elevation_mask_deg`` (not only the ones the
receiver used: this filter gates on its own), at the epoch's valid time t_s, applied at the
tick where the epoch became available (t_s + ``latency_s``), with the antenna at the lever arm
(position and velocity of the INS interpolated to t_s, attitude of the nearer row)::

    z_pr  = pr_hat  - pr_corr = -los_n . (dr - [(C l) x] eps) + db - (t_tick - t_s) dd
                                + I_j ds + dbeta_j + e
    z_prr = prr_hat - prr_corr = -los_n . (dv - [(C (w x l)) x] eps) + dd + e'

(``los_n`` the unit line of sight in NED, ``I_j`` the satellite's Klobuchar delay; ``*_hat``
from :func:`~testbed.sensors.gnss_sat.interface.predict` at the INS antenna with the clock,
scale and bias estimates).  Each is one scalar group through the EKF's chi-square gate
(1 dof): a satellite whose innovation fails is dropped alone.  In the EKF's info counters
``gnss_pos_*`` count pseudoranges and ``gnss_vel_*`` Dopplers.  The per-epoch arithmetic
(the antenna, the predictions, the rows, their gating and updates) and the propagation are
compiled (:mod:`testbed.kernels.ekf_tc`): with them the filter costs about what the loosely
coupled EKF does.

Fewer than 4 satellites: every satellite still updates what it observes (its line of sight,
the clock), so 1-3 satellites bound the drift along their lines of sight; the loosely coupled
EKF has no fix then.

The clock starts at the first epoch with a satellite: bias and drift are the median
residuals of the INS-predicted pseudoranges and rates (1-sigma ``clock_bias_sigma_m``,
``clock_drift_sigma_mps``).  :attr:`info` ``clock_t_s``, ``clock_bias_m``, ``clock_drift_mps``,
``clock_sigma_m``: the estimate at every tick with observations (lists); ``sats_min``: the
fewest satellites of an epoch; ``pr_no_slot``: pseudoranges left out for want of a slot.

**Reset after rejection, from the pseudoranges.**  The EKF's group reset assumes a position
fix (``fix_type`` 0 on the epochs keeps it off); here, when every pseudorange of the ticks
has been rejected for ``reset_after_s`` with at least 4 satellites tracked, the filter solves
the epoch's own single-point fix (least squares from the INS antenna: position and clock
from the pseudoranges, velocity and drift from the Dopplers) and resets onto it: the
strapdown shifted, the position, velocity and clock covariances those of the solution
(sigma^2 (G^T G)^-1), their cross covariances cleared, the heading and vertical gyro-bias
variances raised (:meth:`EkfTcPlatform._pseudorange_reset`).  The EKF's heading reset and
covariance inflation apply as well.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from testbed.kernels import ekf as K
from testbed.kernels import ekf_tc as KT
from testbed.nav.platforms.base import Block
from testbed.nav.platforms.ekf import EkfPlatform
from testbed.rotations import DEG
from testbed.sensors.gnss_sat.interface import ObsArrays, clock_q_m, obs_arrays, predict


class _Epoch:
    """One observation epoch handed through the EKF's update as its "fix" (``fix_type`` 0:
    the EKF's position/velocity group reset never applies to a satellite row)."""
    fix_type = 0

    def __init__(self, k: int, t_s: float):
        self.k = k
        self.t_s = t_s


class EkfTcPlatform(EkfPlatform):
    """Tightly coupled closed-loop error-state EKF on pseudoranges and Doppler.

    Parameters (keyword, via ``NavConfig.params["ekf_tc"]``)
    ----------
    obs : the ``gnss_obs`` table (DataFrame, :mod:`testbed.io.gnss_obs`) or its
        :class:`~testbed.sensors.gnss_sat.interface.ObsArrays` (required)
    latency_s : the receiver's delivery delay after an epoch's valid time [s]
    clock_h0, clock_h_2 : the receiver TCXO's Allan coefficients (white frequency [s],
        random-walk frequency [1/s]) the clock states' process noise is built from
    clock_bias_sigma_m, clock_drift_sigma_mps : the clock's 1-sigma at its start
    elevation_mask_deg : satellites below this local elevation are not used
    pr_sigma_scale, prr_sigma_scale : factors on the 1-sigma in R (the white rest of the
        pseudorange's sigma; the receiver's Doppler sigma, 3 cm/s at 47 dB-Hz: at 1x the filter
        took 15 Dopplers a second at their word, below what the INS error model's unmodeled
        terms allow, and lost its level (smooth-cruise, industrial-mems, seed 1); 3x holds)
    iono_residual_fraction, iono_common_share, iono_tau_s [s], tropo_residual_fraction,
    sisre_sigma_m [m], pr_bias_tau_s [s] : the correlated pseudorange error model (see the module)
    bias_slots, slot_release_s [s] : per-satellite bias states and when a slot is freed
    pr_white_tau_s : correlation time of the white rest (multipath) [s]
    other keywords : :class:`~testbed.nav.platforms.ekf.EkfPlatform`'s
    """

    name = "ekf_tc"
    _adapts_vel_noise = False       # Dopplers, not the receiver's velocity

    def __init__(self, init, t_s, ctx, obs=None, latency_s: float = 0.11,
                 clock_h0: float = 2e-19, clock_h_2: float = 2e-20,
                 clock_bias_sigma_m: float = 30.0, clock_drift_sigma_mps: float = 1.0,
                 elevation_mask_deg: float = 5.0, pr_sigma_scale: float = 1.0,
                 prr_sigma_scale: float = 3.0, iono_residual_fraction: float = 0.5,
                 iono_common_share: float = 0.64, iono_tau_s: float = 1800.0,
                 tropo_residual_fraction: float = 0.05, sisre_sigma_m: float = 0.6,
                 pr_bias_tau_s: float = 1800.0, bias_slots: int = 20,
                 slot_release_s: float = 60.0, pr_white_tau_s: float = 15.0, **ekf_params):
        if obs is None:
            raise ValueError("ekf_tc: needs the satellite observations (params obs=; a run with "
                             "--gnss satellites)")
        ekf_params.setdefault("gnss_error_states", False)
        # its update forms its own rows from the pseudoranges (no crab row, which needs the
        # receiver's track): the sideslip row and the heading coupling stay as they were
        ekf_params.setdefault("crab_ambiguity_mps", 0.0)
        # a private compensation: this filter's bias estimates stay its own (the EKF's feed the
        # shared one), so adding it changes no other platform (see _own_increments)
        self.shared = ctx.comp
        self._shared_k = 0                       # history entries of the shared one seen
        self._shared_used = (ctx.comp.b_g.copy(), ctx.comp.b_a.copy())
        ctx = dataclasses.replace(ctx, comp=type(ctx.comp)(ctx.comp.b_g, ctx.comp.b_a))
        super().__init__(init, t_s, ctx, **ekf_params)
        self.obs: ObsArrays = obs if isinstance(obs, ObsArrays) else obs_arrays(obs)
        self.t_avail = self.obs.t_s + float(latency_s)
        self._next = int(np.searchsorted(self.t_avail, t_s[init.row], side="right"))
        self.clock_h = (float(clock_h0), float(clock_h_2))
        self.clock0_sigma = (float(clock_bias_sigma_m), float(clock_drift_sigma_mps))
        self.el_mask = float(elevation_mask_deg) * DEG
        self.r_scale = (float(pr_sigma_scale) ** 2, float(prr_sigma_scale) ** 2)
        self.io_frac = (float(iono_residual_fraction), float(tropo_residual_fraction))
        self.sisre_var = float(sisre_sigma_m) ** 2
        self.io_share = float(iono_common_share)
        self.bias_tau = float(pr_bias_tau_s)
        self.slot_release_s = float(slot_release_s)
        # the "white" rest (multipath, correlated over pr_white_tau_s) as white noise of the
        # same low-frequency power: variance 2 tau / dt at the epoch interval dt
        dt_ep = float(np.median(np.diff(self.obs.t_s))) if len(self.obs.t_s) > 1 else 1.0
        self.white_k = max(1.0, 2.0 * float(pr_white_tau_s) / dt_ep)
        S = int(bias_slots)
        self._grow(3 + S)
        self.i_c = self.n - 3 - S
        self.i_io = self.i_c + 2
        self.i_s = self.i_c + 3
        #: the clock estimate [c b m, c d m/s] at the last tick; None until the first epoch
        self.clk = None
        #: the Klobuchar scale error estimate (the residual common to the sky, as a share
        #: of each satellite's model delay), a Gauss-Markov state
        self.io = 0.0
        sig_io = self.io_share ** 0.5 * self.io_frac[0]
        self.P[self.i_io, self.i_io] = sig_io ** 2
        self.Qc[self.i_io] = 2.0 * sig_io ** 2 / float(iono_tau_s)
        self.tau[self.i_io] = float(iono_tau_s)
        #: per-satellite pseudorange bias estimates [m] in S slots; slot -> satellite column
        #: (-1 free), last time used [s]
        self.beta = np.zeros(S)
        self.slot_sat = np.full(S, -1)
        self.slot_seen = np.full(S, -math.inf)
        self.slot_of = np.full(self.obs.tracked.shape[1], -1)    # satellite column -> slot
        for k in ("clock_t_s", "clock_bias_m", "clock_drift_mps", "clock_sigma_m"):
            self.info[k] = []
        self.info["sats_min"] = None
        self.info["pr_no_slot"] = 0
        self.info["pr_resets"] = 0
        self._pr_rej_since = None
        o = self.obs
        #: the satellites each epoch offers (tracked, finite, above the elevation mask)
        with np.errstate(invalid="ignore"):
            self._ok = (o.tracked & np.isfinite(o.pr_corr) & np.isfinite(o.prr_corr)
                        & np.isfinite(o.sigma_pr) & (o.el >= self.el_mask))
        # the divergence monitor's record (the EKF's deque of (t, nis, dof), here arrays:
        # every entry is one row, 1 dof; at most 2 rows per satellite and epoch)
        cap = 2 * int(self._ok.sum()) + 1
        self._nis = None
        self._nis_t = np.empty(cap)
        self._nis_v = np.empty(cap)
        self._nis_a = self._nis_b = 0
        # row scratch of apply_rows
        m = o.tracked.shape[1]
        self._row_nis = np.zeros(2 * m)

    def _grow(self, k: int) -> None:
        """Append ``k`` states (zero mean, no process noise in the kernel, unit variance until
        set) to every state-sized array the EKF built."""
        n0 = self.n
        n = n0 + k
        for a in ("x", "u", "Qc"):
            setattr(self, a, np.concatenate([getattr(self, a), np.zeros(k)]))
        self.tau = np.concatenate([self.tau, np.full(k, math.inf)])
        self.est = np.concatenate([self.est, np.ones(k)])
        P = np.zeros((n, n))
        P[:n0, :n0] = self.P
        P[n0:, n0:] = np.eye(k)
        self.P = P
        for a in ("_Hp0", "_Hv0", "_Hb0"):
            H = getattr(self, a)
            setattr(self, a, np.hstack([H, np.zeros((H.shape[0], k))]))
        self.n = n
        self._init_nees_model(n, self._psi is not None)     # grown with the states
        self._m2_start = self._second_moment()
        self._m2_end = self._m2_start

    # -- propagation ---------------------------------------------------------------------
    def _own_increments(self, blk: Block):
        """The block's increments with this filter's own bias estimates instead of the shared
        ones: the navigator compensated the block with the shared estimate of the block's
        start (history entries up to t_s[0]; the EKF's update at this tick comes after)."""
        h = self.shared.history
        t0 = float(blk.t_s[0])
        while self._shared_k < len(h) and h[self._shared_k][0] <= t0:
            self._shared_used = (h[self._shared_k][1], h[self._shared_k][2])
            self._shared_k += 1
        d_g = self._shared_used[0] - self.ctx.comp.b_g
        d_a = self._shared_used[1] - self.ctx.comp.b_a
        if d_g.any() or d_a.any():
            t = blk.t_s
            dt = np.empty((len(t), 1))           # np.diff(t, prepend=t[0]), without its cost
            dt[0] = 0.0
            np.subtract(t[1:], t[:-1], out=dt[1:, 0])
            blk = Block(blk.a, blk.b, t, blk.dtheta_rad + d_g * dt, blk.dv_mps + d_a * dt,
                        blk.baro_alt_m, blk.tas_mps, blk.mag_uT)
        return super()._own_increments(blk)

    #: the EKF's propagation with the clock, iono and bias states carried as the diagonal
    #: block they are (the first of them at i_c)
    _propagate_kernel = staticmethod(KT.propagate)

    def _propagate_extra(self) -> tuple:
        return (self.i_c, self._psi_arg)

    def advance(self, blk: Block) -> None:
        """The EKF's block (:meth:`~testbed.nav.platforms.ekf.EkfPlatform.advance`, through
        :meth:`_propagate`), then the clock's transition and noise."""
        super().advance(blk)
        T = blk.dt_s
        if T <= 0.0:
            return
        i = self.i_c
        c = slice(i, i + 2)
        Phi = np.array([[1.0, T], [0.0, 1.0]])
        P = self.P
        P[c, :] = Phi @ P[c, :]
        P[:, c] = P[:, c] @ Phi.T
        if self._psi is not None:
            self._psi[c, :] = Phi @ self._psi[c, :]
        P[c, c] += clock_q_m(T, *self.clock_h)
        self.x[i] += T * self.x[i + 1]
        if self.clk is not None:
            self.clk[0] += T * self.clk[1]
        # the Gauss-Markov states' estimates decay as the kernel decays their errors
        self.io *= math.exp(-T / self.tau[self.i_io])
        self.beta *= math.exp(-T / self.bias_tau)

    # -- measurements --------------------------------------------------------------------
    def aid(self, fixes: list, blk: Block) -> None:
        # the receiver's fixes are not measurements here; their velocities only feed the
        # heading-observability gate (as in the EKF)
        self._observability_gate(fixes)
        self._update(fixes, blk)

    def _update(self, fixes: list, blk: Block) -> None:
        t_b = float(blk.t_s[-1])
        j0 = self._next
        j1 = int(np.searchsorted(self.t_avail, t_b, side="right"))
        self._next = j1
        eps = [_Epoch(k, float(self.obs.t_s[k])) for k in range(j0, j1)]
        inf = self.info
        used0, rej0 = inf["gnss_pos_used"], inf["gnss_pos_rejected"]
        super()._update(eps, blk)
        if eps:
            used, rej = inf["gnss_pos_used"] - used0, inf["gnss_pos_rejected"] - rej0
            if used == 0 and rej >= 4:
                if self._pr_rej_since is None:
                    self._pr_rej_since = t_b
                if t_b - self._pr_rej_since >= self.reset_after_s:
                    self._pseudorange_reset(eps[-1], t_b)
                    self._pr_rej_since = None
            elif used > 0:
                self._pr_rej_since = None
        if eps and self.clk is not None:
            inf = self.info
            inf["clock_t_s"].append(t_b)
            inf["clock_bias_m"].append(float(self.clk[0]))
            inf["clock_drift_mps"].append(float(self.clk[1]))
            inf["clock_sigma_m"].append(math.sqrt(max(self.P[self.i_c, self.i_c], 0.0)))

    def _pseudorange_reset(self, ep, t_tick: float) -> None:
        """Reset onto the single-point solution of epoch ``ep`` (see the module): Gauss-Newton
        from the INS antenna for position and clock bias, then velocity and clock drift from
        the Dopplers at that position; nothing when fewer than 4 satellites or the solution
        does not converge."""
        o, k = self.obs, ep.k
        ok = (o.tracked[k] & np.isfinite(o.pr_corr[k]) & np.isfinite(o.prr_corr[k])
              & np.isfinite(o.sigma_pr[k]) & (o.el[k] >= self.el_mask))
        sel = np.flatnonzero(ok)
        if len(sel) < 4:
            return
        r_ins, v_ins, Cen, _, _ = self._antenna_state(ep.t_s, self.ctx.lever_arm_b_m)
        sp, sv = o.sat_pos[k, sel], o.sat_vel[k, sel]
        pr, prr = o.pr_corr[k, sel], o.prr_corr[k, sel]
        xr = np.r_[r_ins, 0.0 if self.clk is None else self.clk[0]]
        for _ in range(8):
            pr_hat, _, los = predict(sp, sv, xr[:3], v_ins)
            G = np.c_[-los, np.ones(len(sel))]
            dx = np.linalg.lstsq(G, pr - pr_hat - xr[3], rcond=None)[0]
            xr += dx
            if float(np.linalg.norm(dx)) < 1e-3:
                break
        else:
            return
        xv = np.r_[v_ins, 0.0 if self.clk is None else self.clk[1]]
        for _ in range(3):               # linear in v at a fixed position; twice for rounding
            _, prr_hat, los = predict(sp, sv, xr[:3], xv[:3])
            G = np.c_[-los, np.ones(len(sel))]
            xv += np.linalg.lstsq(G, prr - prr_hat - xv[3], rcond=None)[0]
        GtG = np.linalg.inv(G.T @ G)
        Qp = float(np.median(o.sigma_pr[k, sel])) ** 2 * GtG
        Qv = float(np.median(o.sigma_prr[k, sel])) ** 2 * GtG
        dr_n = Cen @ (r_ins - xr[:3])        # INS - solution, NED
        dv_n = Cen @ (v_ins - xv[:3])
        self.sd.shift_position_ned(-dr_n)
        self.sd.shift_velocity(-dv_n)
        i = self.i_c
        nav = [*range(K.I_R, K.I_R + 3), *range(K.I_V, K.I_V + 3), i, i + 1]
        P = self.P
        P[nav, :] = 0.0
        P[:, nav] = 0.0
        self._forget_error(nav)
        P[K.I_R:K.I_R + 3, K.I_R:K.I_R + 3] = Cen @ Qp[:3, :3] @ Cen.T
        P[K.I_V:K.I_V + 3, K.I_V:K.I_V + 3] = Cen @ Qv[:3, :3] @ Cen.T
        P[i, i] = Qp[3, 3]
        P[i + 1, i + 1] = Qv[3, 3]
        self.x[nav] = 0.0
        dt = t_tick - ep.t_s
        self.clk = np.array([xr[3] + dt * xv[3], xv[3]])
        self._raise_variance(K.I_E + 2, (30.0 * DEG) ** 2)
        self._raise_heading_bias()
        self.info["pr_resets"] += 1
        self.events.append((t_tick, f"position reset by {float(np.hypot(dr_n[0], dr_n[1])):.0f} m "
                                    f"(pseudoranges, {len(sel)} satellites)"))
        self._last_reset_t = t_tick

    def _antenna_state(self, t_s: float, lever):
        """(r ECEF [m], v ECEF [m/s], C_en, C_nb, w x l in b) of the INS antenna at t_s
        (:func:`testbed.kernels.ekf_tc.antenna_state`)."""
        s = self.sol
        r, v, wl = np.empty(3), np.empty(3), np.empty(3)
        Cen, C = np.empty((3, 3)), np.empty((3, 3))
        KT.antenna_state(self.t, self.row0, s.lat_rad, s.lon_rad, s.alt_m, s.v_n_mps, s.q_nb,
                         float(t_s), np.asarray(lever, float), self.ctx.t_s, self.ctx.dtheta_rad,
                         r, v, Cen, C, wl)
        return r, v, Cen, C, wl

    def _slots(self, sel, t_s: float, var_b) -> np.ndarray:
        """The bias slots of satellite columns ``sel`` (:meth:`_slot` each, in order; at once
        when every one has its slot already, the common case)."""
        slots = self.slot_of[sel]
        if (slots >= 0).all():
            self.slot_seen[slots] = t_s
            return slots
        return np.array([self._slot(int(j), t_s, float(vb)) for j, vb in zip(sel, var_b)])

    def _slot(self, j: int, t_s: float, var_b: float) -> int:
        """The bias slot of satellite column ``j`` (assigned, with its prior ``var_b`` [m^2],
        if it has none; slots unused for ``slot_release_s`` are freed first); -1 if all busy."""
        i = int(self.slot_of[j])
        if i < 0:
            for q in np.flatnonzero((self.slot_sat >= 0) & (self.slot_seen < t_s - self.slot_release_s)):
                self._free_slot(int(q))
            free = np.flatnonzero(self.slot_sat < 0)
            if free.size == 0:
                return -1
            i = int(free[0])
            k = self.i_s + i
            self.P[k, :] = 0.0
            self.P[:, k] = 0.0
            self.P[k, k] = var_b
            self._forget_error(slice(k, k + 1))
            self.Qc[k] = 2.0 * var_b / self.bias_tau
            self.tau[k] = self.bias_tau
            self.x[k] = 0.0
            self.beta[i] = 0.0
            self.slot_sat[i] = j
            self.slot_of[j] = i
        self.slot_seen[i] = t_s
        return i

    def _free_slot(self, i: int) -> None:
        k = self.i_s + i
        self.P[k, :] = 0.0
        self.P[:, k] = 0.0
        self.P[k, k] = 1.0
        self._forget_error(slice(k, k + 1))
        self.Qc[k] = 0.0
        self.tau[k] = math.inf
        self.x[k] = 0.0
        self.beta[i] = 0.0
        self.slot_of[self.slot_sat[i]] = -1
        self.slot_sat[i] = -1

    def _fix_rows(self, ep, blk, t_tick, lever, has_lever):
        """[("gnss_tc", rows, None, None)]: the epoch's pseudorange and Doppler rows (a
        pseudorange and a Doppler row per satellite, see the module), as the arguments of
        :func:`testbed.kernels.ekf_tc.apply_rows`; applied by :meth:`_apply_group`, each row
        a group of its own (the EKF's counters ``gnss_pos`` / ``gnss_vel``)."""
        o, k = self.obs, ep.k
        sel = np.flatnonzero(self._ok[k])
        ns = len(sel)
        self.info["sats_min"] = ns if self.info["sats_min"] is None else min(ns, self.info["sats_min"])
        if ns == 0:
            return []
        r, v, Cen, C, wl = self._antenna_state(ep.t_s, lever)
        dt = t_tick - ep.t_s
        i = self.i_c
        pr_hat, prr_hat = np.empty(ns), np.empty(ns)
        los_n, e_sp, e_sv = np.empty((ns, 3)), np.empty((ns, 3)), np.empty((ns, 3))
        KT.epoch_geometry(o.sat_pos[k], o.sat_vel[k], sel, r, v, Cen, C, np.asarray(lever, float),
                          wl, pr_hat, prr_hat, los_n, e_sp, e_sv)
        if self.clk is None:
            self.clk = np.array([float(np.median(o.pr_corr[k, sel] - pr_hat)),
                                 float(np.median(o.prr_corr[k, sel] - prr_hat))])
            c = slice(i, i + 2)
            self.P[c, :] = 0.0
            self.P[:, c] = 0.0
            self.P[c, c] = np.diag(np.square(self.clock0_sigma))
            self._forget_error(c)
            self.x[c] = 0.0
        # the clock estimate at t_s (the tick's, less its drift since)
        cb = self.clk[0] - dt * self.clk[1]
        iono = o.iono_m[k, sel]
        # the corrected pseudorange's correlated error: the model residuals and the signal
        # in space; the Klobuchar scale's common share is the iono state's, the rest each
        # satellite's bias; what the receiver's sigma has beyond that is white (code, multipath)
        v_io = (self.io_frac[0] * iono) ** 2
        v_corr = v_io + (self.io_frac[1] * o.tropo_m[k, sel]) ** 2 + self.sisre_var
        var_b = v_corr - self.io_share * v_io
        v_white = np.maximum(o.sigma_pr[k, sel] ** 2 - v_corr, 0.1 ** 2)
        slots = self._slots(sel, ep.t_s, var_b)
        if (slots < 0).any():
            self.info["pr_no_slot"] += int((slots < 0).sum())
        zp = pr_hat + cb + self.io * iono + self.beta[np.maximum(slots, 0)] * (slots >= 0) - o.pr_corr[k, sel]
        zd = prr_hat + self.clk[1] - o.prr_corr[k, sel]
        rows = (los_n, e_sp, e_sv, iono, slots, zp, zd,
                self.r_scale[0] * self.white_k * v_white, self.r_scale[1] * o.sigma_prr[k, sel] ** 2,
                self.u * dt, dt)
        return [("gnss_tc", rows, None, None)]

    def _apply_group(self, kind, H, z, r, fix, t_tick) -> None:
        """An epoch's rows (``kind`` "gnss_tc", ``H`` the rows of :meth:`_fix_rows`): each
        gated and applied alone, as the EKF's :meth:`_apply_group` does a 1-dof group (no
        group reset: this filter's is :meth:`_pseudorange_reset`); other kinds: the EKF's."""
        if kind != "gnss_tc":
            super()._apply_group(kind, H, z, r, fix, t_tick)
            return
        los_n, e_sp, e_sv, iono, slots, zp, zd, rp, rd, pend, dt = H
        frozen = t_tick - self._last_reset_t < self.bias_freeze_after_reset_s
        est_frozen = self.est.copy()
        est_frozen[K.I_BG + 2] = 0.0           # as _est_now
        est_frozen[K.I_BA:K.I_BA + 2] = 0.0
        since = np.array([np.nan if self._rej_since[k] is None else self._rej_since[k]
                          for k in ("gnss_pos", "gnss_vel")])
        tally = np.zeros(4, np.int64)
        nis = self._row_nis
        nr = KT.apply_rows(self.x, self.P, los_n, e_sp, e_sv, iono, slots.astype(np.int64), zp, zd,
                           rp, rd, pend, dt, self.i_c, self.i_io, self.i_s, self._gates[1], self.est,
                           est_frozen, self.bias_freeze_yaw ** 2, frozen, t_tick, since, tally, nis,
                           self._psi_arg)
        inf = self.info
        for key, s in zip(("gnss_pos", "gnss_vel"), since.tolist()):
            self._rej_since[key] = None if math.isnan(s) else s
        pos_used, pos_rej, vel_used, vel_rej = tally.tolist()
        inf["gnss_pos_used"] += pos_used
        inf["gnss_pos_rejected"] += pos_rej
        inf["gnss_vel_used"] += vel_used
        inf["gnss_vel_rejected"] += vel_rej
        if vel_rej:
            self._last_vel_reject_t = t_tick
        b = self._nis_b
        self._nis_t[b:b + nr] = t_tick
        self._nis_v[b:b + nr] = nis[:nr]
        self._nis_b = b + nr

    def _window_nis(self, t_tick: float) -> tuple[bool, int, float]:
        """(enough to judge: at least 10 dof, dof, sum of NIS) over the window on this
        filter's rows, summed by :func:`testbed.kernels.ekf_tc.window_nis`."""
        a, b = self._nis_a, self._nis_b
        a += int(np.searchsorted(self._nis_t[a:b], t_tick - self.nis_window_s, side="left"))
        self._nis_a = a
        dof, tot = KT.window_nis(self._nis_v, a, b)
        return dof >= 10, dof, tot

    def _close_loop(self, t_s: float) -> None:
        if self.clk is not None:
            i = self.i_c
            self.clk -= self.x[i:i + 2]
            self.x[i:i + 2] = 0.0
        self.io -= self.x[self.i_io]
        self.x[self.i_io] = 0.0
        s = slice(self.i_s, self.i_s + len(self.beta))
        self.beta -= self.x[s]
        self.x[s] = 0.0
        super()._close_loop(t_s)
