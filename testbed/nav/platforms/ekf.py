"""The conventional loosely coupled INS/GNSS error-state Kalman filter, closed loop, as a platform.

State (:mod:`testbed.kernels.ekf` layout), all errors INS - truth: position error dr NED
[m], velocity error dv NED [m/s], attitude error eps in n [rad] with C_nb_computed =
(I + [eps x]) C_nb_true (the convention of :mod:`.base` and of the scoring), residual gyro
bias [rad/s] and accelerometer bias [m/s^2] in b, baro height error (baro - truth) [m]:
16 states; + 3 GNSS position error states (``gnss_error_states=True``, default); + the gyro
error matrix (``gyro_errors="matrix"``, default: 9 states, scale factors and misalignments;
``"scale"``: the 3 scale factors; ``"bias"``: none) + 3 accelerometer scale factors
(``accel_scale=True``, default); for a fixed wing 2 wind states (north, east [m/s]), and
with an airspeed stream 2 airspeed-sensor states (scale factor, offset [m/s]).

Why the gyro error matrix by default: an uncalibrated MEMS gyro's scale factor and
misalignment (1 % and 10 mrad for ``book-mems``) turn a long orbit at 15 deg/s into an
apparent bias of 0.2 deg/s.  A filter that holds only biases learns that apparent bias in
the orbit, believes it, and leaves the orbit with a heading that drifts at 0.2 deg/s while
its sigma says 0.05: the overconfidence that let one long straight and a steep turn lock
the filter out of GNSS.  With the matrix as states a steady orbit cannot separate bias from
scale factor, the covariance says so, and the heading sigma grows honestly afterwards.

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
  to the in-run sigma within a few tau whether or not the bias was observed;
* the sensor errors the state does not hold (the accelerometer misalignment; the gyro
  misalignment with ``"scale"``; everything with ``"bias"``) as noise in proportion to the
  motion: attitude variance k_g^2 |dtheta| x 0.5 rad per sub-step, velocity variance
  (k_a |a|)^2 x 0.5 s dt, a the non-gravitational acceleration.

Measurements at each tick: for each fix (:meth:`aid`) INS - GNSS at the antenna at the
fix's *valid* time (:meth:`.base.Platform.antenna_at`, lever arm applied), H with the
lever-arm attitude coupling, and with the GNSS error states -I on them (a Gauss-Markov share
``gnss_corr_frac`` of the receiver's reported sigma, ``gnss_corr_tau_s``; the white rest in
R).  Latency: the measurement is formed at ``fix.t_s`` from the stored solution and applied
at the tick, the correction commands applied in that interval added back.  Baro: the
block's last sample, h_ins(t - baro_lag_s) - h_baro = -dr_D - b_baro.

Air data (a fixed wing, ``ctx.airspeed``): at each tick, airborne, above the sideslip row's
speed and once the wind is known (``airspeed_wind_sigma_mps``), the true airspeed: the INS's |v - w| through the sensor's scale factor and offset less the
mean reading of the block's last ``airspeed_window_s``; its variance follows its innovations
(gusts) as the sideslip's does.  With GNSS it learns the wind along the track (the sideslip
the wind across it) and the sensor's errors; in an outage the two air-data rows hold the
velocity to the wind's uncertainty: dead reckoning on air data (smooth-cruise, c172x, seed
101, 120 s outage at 600 s: 19 m against 117 m without, industrial-mems).

Before the first turn of an air start neither the crosswind nor the heading is known (the
air alignment takes the GNSS track, so a crab is in the heading): there the sideslip row is
left out, the heading coupling waits for a measured acceleration, and the *crab row* learns
the vertical gyro drift from the change of heading minus track between steady fixes
(:meth:`EkfPlatform._crab_row`, ``crab_*``): the heading is held, its drift is not let run.

Gating and recovery (the filter that never loses itself):

* **Gates on the innovation vector**: position (3 dof), velocity (3 dof) and baro (1 dof)
  each pass when nu^T S^-1 nu is below the chi-square quantile whose tail probability is
  that of a ``gate_sigma`` two-sided normal gate (5: 5.7e-7; 3 dof: 33.3).  A group that
  passes is applied as sequential scalar updates, Joseph form.
* **Reset after rejection** (PX4 EKF2's reset after rejection, ArduPilot EKF3's glitch
  radius): a group rejected at every fix for ``reset_after_s`` while the receiver reports a
  3D fix is reset to the fix: the state takes the innovation whole, the group's covariance
  becomes the fix's, its cross covariances are cleared; the heading and bias variances are
  raised (whatever drove the filter off is not what its covariance said).
* **Heading from the yaw reference** (:class:`testbed.nav.yaw_gsf.YawGsf`, in ``ctx.yaw_ref``):
  when the reference is confident (sigma below ``yaw_ref_trust_rad``) and the filter's
  heading differs from it by more than 3 sigma of both (and ``yaw_reset_min_rad``) for
  ``yaw_reset_after_s``, the heading is reset to the reference's with its variance; the
  next rejected position / velocity group is then reset at once.  Also, whatever the
  trouble, when the filter's own heading sigma exceeds ``yaw_lost_ratio`` times the
  reference's and ``yaw_lost_rad`` (it does not know its heading, the reference does): a
  filter tens of degrees off enters the first turn outside its linear model and writes the
  heading error into the level.  A reset raises the variance of the gyro bias about the
  vertical only (the one that turns the heading).
* **Divergence monitor**: the normalized innovation squared of the GNSS groups, summed
  over ``nis_window_s``, against its chi-square 99.9 % bound: above it the filter is
  *inconsistent*: its covariance is scaled by the excess (at most 10x, once per window) so
  its sigma says what its innovations show.

:attr:`health` per row: 0 consistent, 1 inconsistent (the monitor), 2 reset in the last
``nis_window_s`` (a state that was lost).  The master reads it.

Closed loop: after the update the bias estimates go to the *shared* compensation
(``ctx.comp.add``, which every platform's next block sees) and their states are zeroed; only
a consistent filter publishes (an inconsistent one keeps its bias corrections to itself,
applied to its own increments, until it is consistent again), so a filter that has lost
itself cannot take the other platforms with it.  ``ctx.bias_sigma`` gets the mean bias
1-sigmas; the sensor-error matrices go to this platform's own increment correction; the baro
and GNSS errors stay states.  Position is corrected in the strapdown state at once.  With
``spread_corrections=True`` (default) velocity and attitude are removed over the *next*
block through the kernel's platform commands (w_c = -eps / T, a_c = -dv / T,
T = max(block, ``spread_s``)), which the propagation carries as a known input: no steps in
velocity or attitude; resets are applied at once.

Reported accuracy: :attr:`sigma` per block from the second moment of the INS error
(P + x x^T, x the correction still pending), the larger of the block's start and end;
roll/pitch from the horizontal attitude block rotated to the heading, yaw from eps_D.
:meth:`covariance_record` gives at each tick the nav block of P + x x^T after the update,
for NEES against INS - truth.
"""

from __future__ import annotations

import functools
import math
from collections import deque

import numpy as np

from testbed.earth import G0_MPS2
from testbed.kernels import ekf as K
from testbed.nav.platforms.base import GNSS_TIMEOUT_S, Block, Platform, sigma_row
from testbed.nav.receiver_noise import VelocityNoise
from testbed.nav.source_health import InnovationMonitor, frozen
from testbed.rotations import DEG, cross3, wrap_pi_remainder, yaw_from_quat

#: defaults without a grade: industrial-MEMS-like noise densities
DEFAULT_ARW_RAD_SQRTS = 0.3 * DEG / 60.0          # 0.3 deg/sqrt(h)
DEFAULT_VRW_MPS_SQRTS = 0.05 / 60.0               # 0.05 m/s/sqrt(h)
DEFAULT_ACCEL_INRUN_MPS2 = 2e-4                   # ~20 ug
DEFAULT_ACCEL_TAU_S = 300.0
DEFAULT_GYRO_BIAS_RADPS = 0.5 * DEG               # initial sigmas where ctx gives none
DEFAULT_ACCEL_BIAS_MPS2 = 10e-3 * G0_MPS2         # 10 mg
#: the smallest bias 1-sigmas a grade may claim (a perfect IMU still has a filter)
BIAS_FLOOR_RADPS = 0.001 * DEG / 3600.0           # 0.001 deg/h
BIAS_FLOOR_MPS2 = 1e-6 * G0_MPS2                  # 1 ug

GYRO_ERRORS = ("bias", "scale", "matrix")
#: health codes per row (:attr:`EkfPlatform.health`)
HEALTHY, INCONSISTENT, RESET = 0, 1, 2

#: info counter per measurement kind: (rejected, used)
_INFO_KEYS = {k: (f"{k}_rejected", f"{k}_used")
              for k in ("gnss_pos", "gnss_vel", "baro", "sideslip", "airspeed", "mag", "crab")}


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _sigma9(M, yaw):
    """1-sigma row (:func:`~testbed.nav.platforms.base.sigma_row`) from the nav block of a
    second-moment matrix (states r NED 0:3, v NED 3:6, attitude 6:9): roll / pitch from the
    horizontal attitude block rotated to the heading."""
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, s], [-s, c]])          # (N, E) -> (forward, right)
    Ph = R @ M[6:8, 6:8] @ R.T
    d = np.diag(M)
    return np.sqrt(np.maximum(sigma_row(Ph[0, 0], Ph[1, 1], d[8], d[3:6], d[0:3]), 0.0))


@functools.lru_cache(maxsize=None)
def chi2_monitor_bound(dof: int) -> float:
    """The divergence monitor's bound: the chi-square 99.9 % point for ``dof`` (cached: the
    monitor asks at every tick, and scipy's isf costs ~0.5 ms)."""
    from scipy.stats import chi2
    return float(chi2.isf(1e-3, int(dof)))


def chi2_gate(gate_sigma: float, dof: int) -> float:
    """The chi-square threshold on nu^T S^-1 nu for ``dof`` components with the false-alarm
    probability of a ``gate_sigma`` two-sided normal gate (inf for an open gate)."""
    from scipy.stats import chi2, norm
    p = 2.0 * norm.sf(float(gate_sigma))
    return float(chi2.isf(p, dof)) if p > 0.0 else math.inf


class EkfPlatform(Platform):
    """Loosely coupled closed-loop error-state EKF with gated updates and recovery.

    Parameters (keyword, via ``NavConfig.params["ekf"]``)
    ----------
    gyro_errors : "matrix" (default: 9 error-matrix states), "scale" (3), "bias" (none)
    accel_scale : hold the 3 accelerometer scale factors
    error_states : "consider" (default): the gyro error matrix and accelerometer scale
        factors are Schmidt consider states (their uncertainty in P, honestly coupled to the
        rest, never estimated); "estimate": estimated and fed back
    scale_factors : legacy switch: True = ``gyro_errors="scale", accel_scale=True``, estimated;
        False = neither (None: use the two above)
    gnss_error_states : hold the GNSS position error as 3 Gauss-Markov states, with
        ``gnss_corr_frac`` of the receiver's reported sigma, correlation ``gnss_corr_tau_s`` [s]
    dt_sub_s : covariance propagation sub-step [s]
    gate_sigma : the innovation gates' false-alarm probability, as a two-sided normal gate
        of this many sigma (applied as chi-square on each measurement vector)
    reset_after_s : a group rejected at every fix for this long [s] is reset to the fix
    yaw_ref_trust_rad, yaw_reset_min_rad, yaw_reset_after_s : the heading reset rule
    nis_window_s : the divergence monitor's window [s]
    spread_corrections : remove velocity / attitude corrections over the next block (at least
        ``spread_s`` [s]) instead of resetting them at the tick
    baro_sigma_m : baro measurement 1-sigma [m]; baro_bias_sigma_m : initial baro-error 1-sigma;
        baro_lag_s : the baro's lag (INS height taken that much earlier) [s]
    baro_drift_m, baro_drift_tau_s : the baro error's random walk, sigma over tau
    crab_ambiguity_mps : with GNSS, while both the crosswind's sigma and the heading's (times
        the air speed) exceed this [m/s] (an air start before its first turn), the sideslip
        row is left out and the crab row learns the gyro drift (:meth:`_crab_row`)
    crab_walk_deg_rts : random walk of the crab (heading minus track) on a straight
        [deg/sqrt(s)]; crab_v_min_mps, crab_a_track_mps2, crab_rate_gate_dps : the crab row
        needs this ground speed, at most this GNSS horizontal acceleration (a speed change
        moves the crab in a wind) and this body rate
    crab_in_climb : the crab row also while the sideslip row is off for a climb or descent
        (|v_D| > ``sideslip_max_vz_mps``) with GNSS, from ``crab_climb_settle_s`` [s] into it:
        on a straight nothing else observes the heading there
    vel_noise_adapt : learn the receiver's velocity noise from the filter's own innovations
        (:mod:`testbed.nav.receiver_noise`) when the navigator's figure is the stream's estimate
        (``NavConfig.gnss_vel_sigma_mps`` None), over the last ``vel_noise_window`` fix pairs
        once ``vel_noise_min_count`` are in; never above the navigator's figure.  The velocity
        rows, the heading-coupling gate and the crab row take it
    q_scale : factor on every process-noise density (tuning)
    bias_process : "random-walk" (default) or "gauss-markov" (see the module docstring)
    sideslip_max_vz_mps : no zero-sideslip update beyond this vertical speed [m/s] (a climb's
        P-factor sideslip) ... except in a GNSS outage (no fix for ``NavConfig.gnss_timeout_s``), where
        it holds the lateral velocity with its claim widened by ``sideslip_climb_sigma_mps``
        [m/s], a bias counted once per ``sideslip_climb_tau_s`` [s] (0: the old rule; tuned on
        seeds 100-104, 60 s climb outages: book-mems 60 s drift median 123 -> 60 m, max 275 ->
        155, industrial-mems 19 -> 18 m)
    sideslip_gust_length_m : the lateral gusts' length scale [m] (MIL-F-8785C above 2000 ft,
        1750 ft, the turbulence JSBSim flies): the sideslip row's adapted variance
        (:meth:`_adapted_r`) beyond the calm figure and that running mean's own 2-sigma
        spread (what the turbulence adds) is correlated over L / airspeed, and counts as a
        white measurement of that variance times 2 L / (airspeed dt) (0: as white)
    nees_model : carry the estimation error's transition over each tick, for the NEES
        correlation the filter's own model predicts (:meth:`covariance_record`, "nees_cov";
        the per-run ANEES band of :func:`testbed.scoring.covariance_nees`)
    """

    name = "ekf"
    has_covariance = True
    uses_baro_loop = False
    #: whether the filter's velocity fixes are the receiver's (the velocity-noise estimate)
    _adapts_vel_noise = True

    def __init__(self, init, t_s, ctx, gyro_errors: str = "matrix", accel_scale: bool = True,
                 scale_factors: bool | None = None, error_states: str = "consider",
                 gnss_error_states: bool = True,
                 gnss_corr_frac: float = 0.5, gnss_corr_tau_s: float = 600.0,
                 dt_sub_s: float = 0.1, gate_sigma: float = 5.0, reset_after_s: float = 5.0,
                 yaw_ref_trust_rad: float = 10.0 * DEG, yaw_reset_min_rad: float = 5.0 * DEG,
                 yaw_reset_after_s: float = 2.0, nis_window_s: float = 30.0,
                 spread_corrections: bool = True, spread_s: float = 1.0,
                 baro_sigma_m: float = 0.5, baro_bias_sigma_m: float = 20.0, baro_lag_s: float = 0.1,
                 baro_drift_m: float = 1.0, baro_drift_tau_s: float = 600.0,
                 q_scale: float = 1.0, bias_process: str = "random-walk",
                 accel_bias_stab_s: float = 3600.0, gyro_bias_stab_s: float = 14400.0,
                 bias_freeze_yaw_rad: float = 20.0 * DEG, bias_freeze_after_reset_s: float = 10.0,
                 bias_bound_sigma: float = 5.0, wind_states: bool | None = None,
                 sideslip_sigma_mps: float = 1.0, wind_sigma_mps: float = 10.0,
                 wind_walk_mps_per_sqrt_s: float = 0.05, sideslip_min_speed_mps: float = 10.0,
                 yaw_accel_floor_mps2: float = 0.5, sideslip_adapt_s: float = 30.0,
                 sideslip_max_vz_mps: float = 1.5, sideslip_climb_sigma_mps: float = 2.0,
                 sideslip_climb_tau_s: float = 30.0, sideslip_gust_length_m: float = 533.0,
                 yaw_lost_rad: float = 15.0 * DEG,
                 yaw_lost_ratio: float = 3.0, airspeed_sigma_mps: float = 0.5,
                 airspeed_scale_sigma: float = 0.05, airspeed_bias_sigma_mps: float = 1.0,
                 airspeed_window_s: float = 0.25, mag_sigma_uT: float = 8.0,
                 mag_hard_iron_sigma_uT: float = 10.0, mag_window_s: float = 0.25,
                 mag_linear_deg: float = 40.0, airspeed_wind_sigma_mps: float = 2.0,
                 mag_monitor: bool = True, mag_fault_floor_uT: float = 2.0,
                 mag_relearn_s: float = 20.0, airspeed_stale_s: float = 1.0,
                 crab_ambiguity_mps: float = 3.0, crab_walk_deg_rts: float = 0.05,
                 crab_v_min_mps: float = 10.0, crab_a_track_mps2: float = 0.3,
                 crab_rate_gate_dps: float = 3.0, crab_in_climb: bool = True,
                 crab_climb_settle_s: float = 30.0, vel_noise_adapt: bool = True,
                 vel_noise_window: int = 300, vel_noise_min_count: int = 60,
                 nees_model: bool = True):
        super().__init__(init, t_s, ctx)
        if scale_factors is not None:
            gyro_errors, accel_scale = ("scale", True) if scale_factors else ("bias", False)
            error_states = "estimate"
        if gyro_errors not in GYRO_ERRORS:
            raise ValueError(f"ekf: gyro_errors '{gyro_errors}' unknown (allowed: {', '.join(GYRO_ERRORS)})")
        if bias_process not in ("random-walk", "gauss-markov"):
            raise ValueError(f"ekf: bias_process '{bias_process}' unknown (allowed: random-walk, gauss-markov)")
        n = K.NX
        self.i_gp = -1
        if gnss_error_states:
            self.i_gp, n = n, n + 3
        self.n_sg = {"bias": 0, "scale": 3, "matrix": 9}[gyro_errors]
        self.i_sg = -1
        if self.n_sg:
            self.i_sg, n = n, n + self.n_sg
        self.i_sa = -1
        if accel_scale:
            self.i_sa, n = n, n + 3
        if wind_states is None:     # a fixed wing flies along its x axis: sideslip ~ 0
            wind_states = getattr(ctx.config, "vehicle", "fixed-wing") == "fixed-wing"
        self.i_w = -1
        if wind_states:
            self.i_w, n = n, n + 2
        # the airspeed sensor's scale factor and offset (tas_meas = (1 + k) tas + b), with
        # the wind states and an airspeed stream
        self.i_as = -1
        if wind_states and getattr(ctx, "airspeed", False):
            self.i_as, n = n, n + 2
        # the magnetometer's hard iron (body [uT]), with a magnetometer stream
        self.mag_field = getattr(ctx, "mag_field_n_uT", None)
        self.i_hi = -1
        if self.mag_field is not None:
            self.i_hi, n = n, n + 3
        self.n = n
        self.gyro_errors = gyro_errors
        if error_states not in ("estimate", "consider"):
            raise ValueError(f"ekf: error_states '{error_states}' unknown (allowed: estimate, consider)")
        #: 1 for an estimated state, 0 for a consider state (in P, never corrected)
        self.est = np.ones(n)
        if error_states == "consider":
            for i0, k in ((self.i_sg, self.n_sg), (self.i_sa, 3)):
                if i0 >= 0:
                    self.est[i0:i0 + k] = 0.0
        self.gnss_frac = float(gnss_corr_frac) if gnss_error_states else 0.0
        self.gnss_tau = float(gnss_corr_tau_s)
        self._gnss_init = False
        self.dt_sub_s = float(dt_sub_s)
        self.gate_sigma = float(gate_sigma)
        self._gates = {d: chi2_gate(gate_sigma, d) for d in (1, 3)}
        self.reset_after_s = float(reset_after_s)
        self.yaw_ref_trust = float(yaw_ref_trust_rad)
        self.yaw_reset_min = float(yaw_reset_min_rad)
        self.yaw_reset_after_s = float(yaw_reset_after_s)
        self.yaw_lost_rad = float(yaw_lost_rad)
        self.yaw_lost_ratio = float(yaw_lost_ratio)
        self.nis_window_s = float(nis_window_s)
        self.bias_freeze_yaw = float(bias_freeze_yaw_rad)
        self.bias_freeze_after_reset_s = float(bias_freeze_after_reset_s)
        self.bias_bound_sigma = float(bias_bound_sigma)
        self.sideslip_r = float(sideslip_sigma_mps) ** 2
        self.sideslip_adapt_s = float(sideslip_adapt_s)
        self.sideslip_gust_l = float(sideslip_gust_length_m)
        self.sideslip_max_vz = float(sideslip_max_vz_mps)
        self.sideslip_climb_sigma = float(sideslip_climb_sigma_mps or 0.0)
        self.sideslip_climb_tau = float(sideslip_climb_tau_s)
        # the navigator's rule for "aiding lost" (NavConfig.gnss_timeout_s), one home
        self.gnss_timeout_s = float(getattr(ctx.config, "gnss_timeout_s", GNSS_TIMEOUT_S))
        self._slip_e = self.sideslip_r
        self.tas_r = float(airspeed_sigma_mps) ** 2
        self._tas_e = self.tas_r
        self.tas_window = float(airspeed_window_s)
        self.tas_wind_var = float(airspeed_wind_sigma_mps) ** 2
        self.mag_r = float(mag_sigma_uT) ** 2
        self.mag_window = float(mag_window_s)
        self.mag_linear_rad = math.radians(mag_linear_deg)
        self._hi_var0 = float(mag_hard_iron_sigma_uT) ** 2
        #: aiding sources under an innovation monitor (refused and readmitted there)
        self._monitors = {}
        if mag_monitor and self.mag_field is not None:
            self._monitors["mag"] = InnovationMonitor(float(mag_fault_floor_uT) ** 2,
                                                      relearn_s=mag_relearn_s)
        self.tas_stale_s = float(airspeed_stale_s)
        self._tas_frozen = False
        #: hard-iron estimate, body [uT] (the hard-iron states' loop)
        self.hard_iron = np.zeros(3)
        #: airspeed scale factor and offset [m/s] estimates (the airspeed states' loop)
        self.tas_k = 0.0
        self.tas_b = 0.0
        self.yaw_a0 = float(yaw_accel_floor_mps2)
        # with the crab row, no heading coupling until two fixes have measured an acceleration
        # (the INS's own, _ins_coupling, still counts): after an air start's first block,
        # propagated with the full coupling of a tilt-error specific force, the next 7 velocity
        # fixes moved the heading 8.5 deg (3 deg on the first; 6 deg with the crab row on:
        # tuning battery, tb-aero, seed 101); ekf_tc keeps the old start
        self._yaw_coupling = 0.0 if crab_ambiguity_mps else 1.0
        self._last_vel = None                    # (t_s, v_n) of the last GNSS velocity
        self._psi_applied = 0.0                  # heading corrections applied so far [rad]
        self._crab_prev = None                   # (t_s, raw crab [rad], v_n) at the last steady fix
        self._crab_q = math.radians(crab_walk_deg_rts) ** 2
        self.crab_ambiguity = float(crab_ambiguity_mps)
        self.crab_v_min = float(crab_v_min_mps)
        self.crab_a_track = float(crab_a_track_mps2)
        self.crab_rate_gate = math.radians(crab_rate_gate_dps)
        self.crab_in_climb = bool(crab_in_climb)
        self.crab_climb_settle_s = float(crab_climb_settle_s)
        self._climb_since = None
        # the receiver's velocity noise from this filter's own innovations, when the
        # navigator's figure is the stream's estimate (a receiver's reported accuracy stays)
        self._vel_noise = (VelocityNoise(ctx.gnss_vel_sigma_mps, window=vel_noise_window,
                                         min_count=vel_noise_min_count,
                                         max_gap_s=self.gnss_timeout_s)
                           if vel_noise_adapt and self._adapts_vel_noise
                           and getattr(ctx, "gnss_vel_sigma_estimated", False) else None)
        self.sideslip_min_speed = float(sideslip_min_speed_mps)
        #: wind estimate N, E [m/s] (the wind states' closed loop) and whether the vehicle
        #: has been airborne (a ground start: 10 m above the start height)
        self.wind = np.zeros(2)
        self._wind_rec = []                      # (t_s, wind N, E, sigma N, E) per tick
        self._airborne = init.v_n_mps is not None and float(np.hypot(*init.v_n_mps[:2])) > 2 * sideslip_min_speed_mps
        self._ground_h = float(init.alt_m)
        self._has_lever = None
        self.spread = bool(spread_corrections)
        self.spread_s = float(spread_s)
        self.baro_r = float(baro_sigma_m) ** 2
        self.baro_lag_s = float(baro_lag_s)
        self.x = np.zeros(n)
        self.u = np.zeros(n)
        self.Qc = np.zeros(n)
        self.tau = np.zeros(n)
        self.k_man = np.zeros(2)
        self._bias_process = bias_process
        p0 = self._noise_model(q_scale, baro_drift_m, baro_drift_tau_s)
        # initial covariance
        s_rpy = np.asarray(init.sigma_rpy_rad, float)
        tilt = float(np.hypot(s_rpy[0], s_rpy[1]) / math.sqrt(2.0))
        bg, ba = ctx.bias_sigma if ctx.bias_sigma is not None else (ctx.prior.gyro_bias_radps,
                                                                     ctx.prior.accel_bias_mps2)
        # a zero figure means "not known" (ImuPrior's defaults) unless a grade says so (the
        # perfect grade): a MEMS-sized uncertainty, else the grade's with a physical floor
        if getattr(ctx.config, "grade", None) is None:
            self._bias0 = (bg if bg > 0.0 else DEFAULT_GYRO_BIAS_RADPS,
                           ba if ba > 0.0 else DEFAULT_ACCEL_BIAS_MPS2)
        else:
            self._bias0 = (max(bg, BIAS_FLOOR_RADPS), max(ba, BIAS_FLOOR_MPS2))
        d = np.zeros(n)
        d[K.I_R:K.I_R + 3] = np.asarray(init.sigma_pos_ned_m, float) ** 2
        d[K.I_V:K.I_V + 3] = np.asarray(init.sigma_v_n_mps, float) ** 2
        d[K.I_E:K.I_E + 3] = (tilt ** 2, tilt ** 2, s_rpy[2] ** 2)
        d[K.I_BG:K.I_BG + 3] = self._bias0[0] ** 2
        d[K.I_BA:K.I_BA + 3] = self._bias0[1] ** 2
        d[K.I_BB] = float(baro_bias_sigma_m) ** 2
        if self.i_gp >= 0:
            d[self.i_gp:self.i_gp + 3] = 1.0      # until the first fix gives its sigma
        if self.i_sg >= 0:
            if self.n_sg == 9:
                m = np.full(9, p0["mis_g"] ** 2)
                m[[0, 4, 8]] = p0["sf_g"] ** 2
                d[self.i_sg:self.i_sg + 9] = m
            else:
                d[self.i_sg:self.i_sg + 3] = p0["sf_g"] ** 2
        if self.i_sa >= 0:
            d[self.i_sa:self.i_sa + 3] = p0["sf_a"] ** 2
        if self.i_w >= 0:
            d[self.i_w:self.i_w + 2] = float(wind_sigma_mps) ** 2
            self.Qc[self.i_w:self.i_w + 2] = float(wind_walk_mps_per_sqrt_s) ** 2
        if self.i_as >= 0:
            d[self.i_as] = float(airspeed_scale_sigma) ** 2
            d[self.i_as + 1] = float(airspeed_bias_sigma_mps) ** 2
        if self.i_hi >= 0:
            d[self.i_hi:self.i_hi + 3] = float(mag_hard_iron_sigma_uT) ** 2
        self.P = np.diag(np.maximum(d, 1e-12))
        self._level_bias_correlation(init, p0)
        # stabilizing noise: the bias may drift by its prior sigma over *_stab_s
        self.Qc[K.I_BA:K.I_BA + 3] += np.diag(self.P)[K.I_BA:K.I_BA + 3] / float(accel_bias_stab_s)
        self.Qc[K.I_BG:K.I_BG + 3] += np.diag(self.P)[K.I_BG:K.I_BG + 3] / float(gyro_bias_stab_s)
        #: this platform's own sensor-error corrections: gyro error matrix (measured - true
        #: = M w) and accelerometer scale factors, applied to its increments
        self.M_g = np.zeros((3, 3))
        self.sf_a = np.zeros(3)
        #: bias corrections not yet published to the shared compensation (held while the
        #: filter is inconsistent), applied to this platform's own increments
        self.held_bg = np.zeros(3)
        self.held_ba = np.zeros(3)
        self._b_start = (ctx.comp.b_g.copy(), ctx.comp.b_a.copy())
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
        self._rec_t: list[float] = []
        self._rec_P: list[np.ndarray] = []
        self._init_nees_model(n, nees_model)
        self._rec_v: list[float] = []
        # recovery bookkeeping
        self._rej_since = {"gnss_pos": None, "gnss_vel": None}
        self._reset_next = False
        self._yaw_bad_since = None
        self._nis = deque()                    # (t_s, nis, dof) of the GNSS groups
        self._last_inflate_t = -math.inf
        self._last_reset_t = -math.inf
        self._last_vel_reject_t = -math.inf
        self._inconsistent = False
        self.health = np.zeros(len(t_s), np.int8)
        self.events: list[tuple[float, str]] = []
        #: tick times [s] of each rejected measurement, per kind (gnss_pos, airspeed, mag, ...)
        self.rejected_t: dict[str, list] = {}
        self.info = {"updates": 0, "gnss_pos_rejected": 0, "gnss_vel_rejected": 0,
                     "baro_rejected": 0, "gnss_pos_used": 0, "gnss_vel_used": 0, "baro_used": 0,
                     "sideslip_used": 0, "sideslip_rejected": 0,
                     "airspeed_used": 0, "airspeed_rejected": 0, "mag_used": 0, "mag_rejected": 0,
                     "crab_used": 0, "crab_rejected": 0,
                     "gnss_pos_resets": 0, "gnss_vel_resets": 0, "yaw_resets": 0,
                     "inflations": 0}

    # -- noise model ---------------------------------------------------------------------
    def _noise_model(self, q_scale, baro_drift_m, baro_drift_tau_s) -> dict:
        """Fill Qc, tau and k_man from the grade (or the prior); returns the sensor-error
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
            # the prior holds scale factor and misalignment as one figure: split evenly
            sf_g = mis_g = pr.gyro_scale_misalignment / math.sqrt(2.0)
            sf_a = mis_a = pr.accel_scale_misalignment / math.sqrt(2.0)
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
        if self.i_sg >= 0:
            Qc[self.i_sg:self.i_sg + self.n_sg] = 1e-14
        if self.i_sa >= 0:
            Qc[self.i_sa:self.i_sa + 3] = 1e-14
        # what the states do not hold, as noise in proportion to the motion
        k_g = {"bias": math.hypot(sf_g, mis_g), "scale": mis_g, "matrix": 0.0}[self.gyro_errors]
        k_a = mis_a if self.i_sa >= 0 else math.hypot(sf_a, mis_a)
        self.k_man[:] = (k_g, k_a)
        self.k_man *= math.sqrt(q_scale)
        if self._bias_process == "random-walk":
            tau[K.I_BG:K.I_BA + 3] = math.inf
        return {"sf_g": max(sf_g, 1e-6), "mis_g": max(mis_g, 1e-6), "sf_a": max(sf_a, 1e-6),
                "mis_a": mis_a}

    def _level_bias_correlation(self, init, p0) -> None:
        """When the alignment levelled with the biased accelerometers, its tilt error *is* the
        bias seen from the horizontal: C_c (f + b) = (0, 0, -g) gives eps_N = -(C b)_E / g,
        eps_E = (C b)_N / g.  Without that correlation the filter takes the velocity-aided
        sum g eps + b ~ 0 for knowledge of each, and believes a bias it never separated
        from the tilt (smooth-cruise, industrial-mems: a 6.7 mg y bias held at 2 mg with a
        1.2 mg sigma, the roll 0.3 deg off at 0.07 deg claimed).  The accelerometer
        misalignment times g (and the z scale factor times g when no state holds it) acts
        as a bias in level flight: in the bias variance too."""
        P = self.P
        g = G0_MPS2
        sb = P[K.I_BA, K.I_BA]
        var = np.array([sb + (p0["mis_a"] * g) ** 2, sb + (p0["mis_a"] * g) ** 2,
                        sb + (0.0 if self.i_sa >= 0 else (p0["sf_a"] * g) ** 2)])
        ba = slice(K.I_BA, K.I_BA + 3)
        P[ba, ba] = np.diag(var)
        if not init.level_from_accelerometers:
            # an attitude given (a log's own solution) owes nothing to these accelerometers:
            # tying its tilt to their bias made the filter sure that the two cancel, and the
            # velocity then wrote the mismatch into a gyro bias (a standing SITL quad started
            # on EKF2's 4.4 deg pitch with 2.7 deg in its accelerometers: +4.5 deg/s in the y
            # gyro in half a second, 13.7 deg of pitch against EKF2)
            return
        q = np.asarray(init.q_nb, float)
        C = np.empty((3, 3))
        K.dcm_into(q[0], q[1], q[2], q[3], C)
        L = np.stack([-C[1], C[0]]) / g          # (eps_N, eps_E) = L b
        cross = L * var                          # cov(eps_h, b) = L P_bb
        B = cross @ L.T                          # the bias-induced tilt covariance
        e = slice(K.I_E, K.I_E + 2)
        d = np.diag(P[e, e]) - np.diag(B)
        P[e, e] = B + np.diag(np.maximum(d, (1e-3 * DEG) ** 2))
        P[e, ba] = cross
        P[ba, e] = cross.T

    # -- the interface -------------------------------------------------------------------
    @property
    def sf_g(self) -> np.ndarray:
        """The gyro scale-factor estimates (the error matrix's diagonal)."""
        return np.diag(self.M_g).copy()

    def _own_increments(self, blk: Block):
        """The block's increments with this platform's own corrections (held biases, the
        sensor-error matrices) on top of the shared compensation."""
        dth, dv = blk.dtheta_rad, blk.dv_mps
        if self.held_bg.any() or self.held_ba.any():
            dt = np.diff(blk.t_s, prepend=blk.t_s[0])[:, None]
            dth = dth - self.held_bg * dt
            dv = dv - self.held_ba * dt
        if self.M_g.any():
            dth = np.linalg.solve(np.eye(3) + self.M_g, dth.T).T
        if self.sf_a.any():
            dv = dv / (1.0 + self.sf_a)
        return dth, dv

    def advance(self, blk: Block) -> None:
        T = blk.dt_s
        self.u[:] = 0.0
        if self.spread and T > 0.0:
            Ts = max(T, self.spread_s)    # short blocks (5 Hz GNSS): a share now, the rest later
            self.u[K.I_V:K.I_V + 3] = -self.x[K.I_V:K.I_V + 3] / Ts
            self.u[K.I_E:K.I_E + 3] = -self.x[K.I_E:K.I_E + 3] / Ts
        self.sd.corr[0:3] = self.u[K.I_E:K.I_E + 3]
        self.sd.corr[3:6] = self.u[K.I_V:K.I_V + 3]
        self._psi_applied += self.u[K.I_E + 2] * T
        dth, dv = self._own_increments(blk)
        self.sd.run(blk.t_s, dth, dv, out=self.sol, out_offset=blk.a, validated=True)
        self._propagate(blk, dth, dv)
        self._m2_end = self._second_moment()
        self.end_block(blk)

    #: the propagation kernel and the arguments it takes after the EKF's (a subclass with more
    #: states swaps them: testbed.nav.platforms.ekf_tc)
    _propagate_kernel = staticmethod(K.propagate)

    def _propagate_extra(self) -> tuple:
        return (self._psi_arg,)

    def _propagate(self, blk: Block, dth, dv) -> None:
        """The mean and covariance over the block's rows (:attr:`_propagate_kernel`,
        :func:`testbed.kernels.ekf.propagate`, on the solution the strapdown just wrote)."""
        sl = slice(blk.a, blk.b + 1)
        s = self.sol
        self._propagate_kernel(
            np.ascontiguousarray(blk.t_s), np.ascontiguousarray(dth), np.ascontiguousarray(dv),
            s.q_nb[sl], s.lat_rad[sl], s.alt_m[sl], s.v_n_mps[sl], self.x, self.P, self.Qc,
            self.tau, self.k_man, self.u, self.dt_sub_s, self.sd.gravity, self.i_sg, self.n_sg,
            self.i_sa, max(self._yaw_coupling, self._ins_coupling(blk)), *self._propagate_extra())

    def aid(self, fixes: list, blk: Block) -> None:
        self._observability_gate(fixes)
        self._update(fixes, blk)

    def _ins_coupling(self, blk: Block) -> float:
        """The heading-coupling scale of this block from the INS's own horizontal
        acceleration over it, less what 3 tilt sigmas could fake (3 g sigma_tilt): the GNSS
        gate (:meth:`_observability_gate`) sees an acceleration one fix late, and a speed
        change propagated with the coupling of the steady flight before it was explained
        by the next block's heading alone (tb-aero, a 1 m/s^2 speed change: a -15 deg
        heading error corrected by +34 deg, then held by a wrong crosswind at 3 deg sigma)."""
        T = blk.dt_s
        if T <= 0.0:
            return 0.0
        v = self.sol.v_n_mps
        a = float(np.hypot(*(v[blk.b, :2] - v[blk.a, :2]))) / T
        tilt = math.sqrt(max(self.P[K.I_E, K.I_E], self.P[K.I_E + 1, K.I_E + 1], 0.0))
        a = max(a - 3.0 * 9.81 * tilt, 0.0)
        return a * a / (a * a + self.yaw_a0 ** 2)

    def _observability_gate(self, fixes) -> None:
        """The heading's coupling into velocity for the next block, scaled by a^2 / (a^2 +
        a0^2), a the GNSS horizontal acceleration between fixes: in unaccelerated flight the
        INS's own horizontal specific force is its tilt error times g (0.2 deg: 0.03 m/s^2),
        and a filter that took it for the true force would gain heading information that is
        not there (an air start in a 17 m/s wind held its 16 deg crab at a 2 deg sigma
        within 20 s).  The scalar platform's gate, by another name.  a^2 is the squared
        velocity change less what the two fixes' velocity noise puts into it on its own
        (2 (sigma_N^2 + sigma_E^2)): differenced noise is not an acceleration (a standing
        copter's 10 Hz fixes at 0.11 m/s read as 1.5 m/s^2, and the filter learned a 1.9 deg/s
        z gyro bias from a heading that was not observable)."""
        for f in fixes:
            v = np.asarray(f.v_n_mps, float)
            if self._last_vel is not None and np.all(np.isfinite(v[:2])):
                dt = f.t_s - self._last_vel[0]
                if dt > 0:
                    sv = self._vel_sigma(f)[:2]
                    noise = 2.0 * float(np.sum(sv * sv)) if np.all(np.isfinite(sv)) else 0.0
                    dv2 = float(np.sum((v[:2] - self._last_vel[1][:2]) ** 2))
                    a2 = max(dv2 - noise, 0.0) / (dt * dt)
                    self._yaw_coupling = a2 / (a2 + self.yaw_a0 ** 2)
            if np.all(np.isfinite(v[:2])):
                self._last_vel = (f.t_s, v)

    # -- measurements --------------------------------------------------------------------
    def _fix_rows(self, fix, blk, t_tick, lever, has_lever):
        """[(kind, H (3, n), z (3,), r (3,))] for the fix's position and velocity."""
        sig_p = np.asarray(fix.sigma_pos_ned_m, float)
        if self.i_gp >= 0 and not self._gnss_init:
            # the correlated part of the receiver's error: a share of its reported sigma
            g = self.i_gp
            s2 = (self.gnss_frac * sig_p) ** 2
            self.P[g:g + 3, :] = 0.0
            self.P[:, g:g + 3] = 0.0
            self.P[g:g + 3, g:g + 3] = np.diag(s2)
            self._forget_error(slice(g, g + 3))
            self.Qc[g:g + 3] = 2.0 * s2 / self.gnss_tau
            self.tau[g:g + 3] = self.gnss_tau
            self._gnss_init = True
        dr, dvel, C = self.antenna_at(fix, blk)
        # the correction commands applied between the fix's valid time and the tick
        pend = self.u * (t_tick - fix.t_s)
        Hp, Hv = self._Hp0, self._Hv0
        if has_lever:
            Hp = Hp.copy()
            Hv = Hv.copy()
            # antenna = r + C l, v + C (w x l): d/d eps = -[(C l) x], -[(C (w x l)) x]
            w = self.ctx.body_rate_at(fix.t_s)
            Hp[:, K.I_E:K.I_E + 3] = -_skew(C @ lever)
            Hv[:, K.I_E:K.I_E + 3] = -_skew(C @ cross3(w, lever))
        return [("gnss_pos", Hp, dr + Hp @ pend, (1.0 - self.gnss_frac ** 2) * sig_p ** 2),
                ("gnss_vel", Hv, dvel + Hv @ pend, self._vel_sigma(fix) ** 2)]

    def _vel_sigma(self, fix) -> np.ndarray:
        """The fix's velocity 1-sigma (3,) [m/s]: the filter's own estimate of the receiver's
        noise (:mod:`testbed.nav.receiver_noise`) where it keeps one, else the navigator's."""
        if self._vel_noise is not None:
            return self._vel_noise.sigma_mps()
        return np.asarray(fix.sigma_vel_ned_mps, float)

    def _vel_noise_prior(self, groups, fixes):
        """Before the tick's updates: the velocity noise estimate's sample from the one fix's
        prior innovation; returns what :meth:`_vel_noise_posterior` needs, or None."""
        vn = self._vel_noise
        if vn is None or not fixes:
            return None
        if len(fixes) > 1:           # the second fix's innovation is not a prior one
            vn.broken()
            return None
        for kind, H, z, _r, fix in groups:
            if kind == "gnss_vel":
                vn.prior(fix.t_s, z - H @ self.x)
                return fix.t_s, H, z, self.info["gnss_vel_used"]
        return None

    def _vel_noise_posterior(self, t_fix, H, z, used0, t_tick) -> None:
        """After the tick's updates: the fix's residual, unless the fix was refused or a
        reset moved the state outside the model."""
        if self.info["gnss_vel_used"] == used0 or self._last_reset_t == t_tick:
            self._vel_noise.broken()
        else:
            self._vel_noise.posterior(t_fix, z - H @ self.x)
        self.info["gnss_vel_sigma_mps"] = self._vel_noise.sigma_mps().tolist()

    def _update(self, fixes: list, blk: Block) -> None:
        """GNSS fixes (may be none) and the block's last baro sample: gated group updates,
        the recovery rules, then the loop closure."""
        self._updated = True
        t_tick = float(blk.t_s[-1])
        lever = self.ctx.lever_arm_b_m
        has_lever = self._has_lever
        if has_lever is None:       # the installation's, fixed over the run
            has_lever = self._has_lever = bool(np.any(lever != 0.0))
        groups = []
        for fix in fixes:
            for kind, H, z, r in self._fix_rows(fix, blk, t_tick, lever, has_lever):
                groups.append((kind, H, z, r, fix))
        vel = self._vel_noise_prior(groups, fixes)
        hb = blk.baro_alt_m
        ok = np.flatnonzero(np.isfinite(hb[1:])) + 1
        if ok.size:
            k = int(ok[-1])
            tb = float(blk.t_s[k]) - self.baro_lag_s     # the lagged sensor's effective epoch
            pend = self.u * (t_tick - tb)
            h_ins = float(np.interp(tb, blk.t_s, self.sol.alt_m[blk.a:blk.b + 1]))
            # Hb @ pend: -pend_D - pend_baro
            z = np.array([(h_ins - hb[k]) + (-pend[K.I_R + 2] - pend[K.I_BB])])
            groups.append(("baro", self._Hb0, z, np.array([self.baro_r]), None))
        air = self._air_at(blk)
        for g in (self._sideslip_row(blk, air), self._airspeed_row(blk), self._mag_rows(blk, t_tick),
                  self._crab_row(fixes, blk, air)):
            if g is not None:
                groups.append(g)
        info = self.info
        if groups:
            info["updates"] += 1
        for kind, H, z, r, fix in groups:
            self._apply_group(kind, H, z, r, fix, t_tick)
        if fixes:
            self._check_heading(blk, t_tick)
            self._monitor(t_tick)
        if vel is not None:
            self._vel_noise_posterior(*vel, t_tick)
        self._close_loop(t_tick)
        self._rec_t.append(t_tick)
        # the second moment after the update: recorded, and the next block's start (report)
        self._m2_post = self._second_moment()
        self._rec_P.append(self._m2_post.copy())
        if self._psi is not None:
            self._record_nees_cov()

    def _init_nees_model(self, n: int, on: bool) -> None:
        """The NEES correlation of the filter's own model (:meth:`_record_nees_cov`) for ``n``
        states, from the start: the error's transition since the last tick (the identity;
        None when off, with a (0, 0) stand-in for the kernels), and the sums it carries."""
        self._psi = np.eye(n) if on else None
        self._psi_arg = self._psi if on else np.zeros((0, 0))
        self._corr_S = np.zeros((n, n))
        self._corr_G = np.zeros((n, n))

    def _record_nees_cov(self) -> None:
        """This tick's share of the NEES correlation the filter's model predicts, for the
        per-run ANEES band: v_k = sum over earlier ticks j of tr(W_k C_kj W_j C_kj^T), with
        C_kj = E[e_k e_j^T] = Psi_kj P_j the nav blocks of the estimation error's
        cross-covariance, W the inverse of the recorded second moment; for Gaussian errors
        Cov(NEES_k, NEES_j) = 2 tr(W_k C_kj W_j C_kj^T).  One run's epochs alone cannot show
        a correlation as long as the run (the receiver's 600 s error), the model can.
        Recursion: S_k = Psi (S_{k-1} + G_{k-1}) Psi^T, G_j = P_j[:, nav] W_j P_j[nav, :],
        v_k = tr(W_k S_k[nav, nav]), Psi the transition since the last tick."""
        self._rec_v.append(K.nees_cov_step(self._psi, self._corr_S, self._corr_G, self._m2_post,
                                           self.P, 9))

    def _forget_error(self, sl) -> None:
        """States ``sl`` were set anew (a reset, an initialization): their estimation error
        no longer follows from the one before."""
        if self._psi is not None:
            self._psi[sl, :] = 0.0

    def _air_at(self, blk: Block):
        """(C_nb, the INS's air velocity v - w [m/s], whether wind and heading are ambiguous)
        at the tick, shared by the sideslip and crab rows; None without wind states."""
        if self.i_w < 0:
            return None
        b = blk.b
        q = self.sol.q_nb[b]
        C = np.empty((3, 3))
        K.dcm_into(q[0], q[1], q[2], q[3], C)
        u = self.sol.v_n_mps[b] - np.array([self.wind[0], self.wind[1], 0.0])
        return C, u, self._wind_heading_ambiguous(C[:, 1], u, blk)

    def _gnss_lost(self, t_s: float) -> bool:
        """No GNSS velocity within the navigator's aiding timeout before ``t_s``."""
        t_last = self._last_vel[0] if self._last_vel is not None else -math.inf
        return t_s - t_last > self.gnss_timeout_s

    def _sideslip_row(self, blk: Block, air):
        """The synthetic sideslip measurement at the tick, or None: a fixed wing in flight
        moves through the air along its x axis, so the body-y component of the air velocity
        C_bn (v - w) is zero to within ``sideslip_sigma_mps`` (sideslip, turbulence).  With the
        wind states that makes the heading observable on a straight once a turn has fixed
        the wind: the GNSS-velocity yaw alignment of a fixed wing."""
        if air is None:
            return None
        b = blk.b
        C, u, ambiguous = air
        if not self._airborne:
            if self.sol.alt_m[b] - self._ground_h > 10.0:
                self._airborne = True
            else:
                return None
        if float(np.hypot(u[0], u[1])) < self.sideslip_min_speed:
            return None
        # a propeller aircraft climbing at full power flies with its P-factor sideslip (c172x:
        # 0.9 deg in a climb, 0.1-0.4 in level flight): no zero-sideslip claim while the
        # vertical speed says the power is far from cruise
        climbing = self._climbing(blk)
        if climbing:
            # ... except in a GNSS outage, where the sideslip is what holds the lateral
            # velocity: there its claim is widened by the P-factor sideslip instead
            if not self.sideslip_climb_sigma or not self._gnss_lost(float(blk.t_s[-1])):
                return None
        c = C[:, 1]                                  # the body y axis in n
        if ambiguous:
            return None
        H = np.zeros((1, self.n))
        H[0, K.I_V:K.I_V + 3] = c
        H[0, K.I_E:K.I_E + 3] = cross3(c, u)
        H[0, self.i_w:self.i_w + 2] = -c[:2]
        z = float(c @ u)
        # turbulence: the lateral gusts make the sideslip noisier (and correlated) than in
        # calm air
        self._slip_e, r = self._adapted_r(H[0], z, blk.dt_s, self._slip_e, self.sideslip_r)
        # the running mean's own 2-sigma spread over the calm figure: below it the excess is
        # chance, not turbulence (a calm maneuver's sideslip: r within 1.22 r_calm in 90 %)
        a = self._adapt_share(blk.dt_s)
        gust = r - self.sideslip_r * (1.0 + 2.0 * math.sqrt(2.0 * a / (2.0 - a)))
        if self.sideslip_gust_l > 0.0 and gust > 0.0:
            # the gusts' part is correlated over L / V: an update per tick with its variance
            # would count each gust many times over: heading and crosswind are told apart
            # by a few degrees of heading change, on gusts taken for white noise (c172x,
            # random-2049873757, turbulent, book-mems seed 100: heading beyond 3 sigma in
            # 19.7 % of the run, 9.2 % with this; RMS in turns 1.84 -> 1.32 deg,
            # maneuvers 1.43 -> 0.82, cruise 4.56 -> 4.95)
            tau = self.sideslip_gust_l / float(np.linalg.norm(u))
            r += gust * max(2.0 * tau / max(blk.dt_s, 1e-3) - 1.0, 0.0)
        if climbing:
            # the P-factor sideslip is a bias over the climb, not noise: an update per tick
            # with its variance would average it away, so its variance counts once per
            # ``sideslip_climb_tau_s``
            r += self.sideslip_climb_sigma ** 2 * max(self.sideslip_climb_tau / max(blk.dt_s, 1e-3), 1.0)
        return ("sideslip", H, np.array([z]), np.array([r]), None)

    def _climbing(self, blk: Block) -> bool:
        """A climb or descent at the tick (|v_D| > ``sideslip_max_vz_mps``): the P-factor
        sideslip's regime, where the sideslip row is off and the crab row takes over."""
        return abs(float(self.sol.v_n_mps[blk.b, 2])) > self.sideslip_max_vz

    def _wind_heading_ambiguous(self, c, u, blk) -> bool:
        """With GNSS, neither the crosswind nor the heading known to ``crab_ambiguity_mps``
        (an air start before its first turn; c the body y axis in n, u the air velocity
        [m/s]).  The sideslip row then ties two unknowns (10 m/s, 16 deg) together, and the
        filter, linearized about a wrong wind, moved its heading in steps of degrees that
        were as often away from the truth as toward it (tuning battery: an air start whose
        heading was 0.3 deg off went 5-11 deg off within 20 s of straight flight)."""
        if not self.crab_ambiguity or self._gnss_lost(float(blk.t_s[-1])):
            return False
        ch = c[:2]
        w = slice(self.i_w, self.i_w + 2)
        wv = float(ch @ self.P[w, w] @ ch)
        sp = float(np.hypot(u[0], u[1])) * math.sqrt(max(self.P[K.I_E + 2, K.I_E + 2], 0.0))
        return wv > self.crab_ambiguity ** 2 and sp > self.crab_ambiguity

    def _crab_row(self, fixes, blk: Block, air):
        """The gyro drift from the crab, or None: while the wind and heading are ambiguous
        (:meth:`_wind_heading_ambiguous`), the INS heading less the filter's own corrections
        minus the GNSS track, constant over a steady straight in a steady wind, changes
        between two fixes by the heading drift of the remaining gyro bias: z = d(crab) / dt =
        (C_nb x_bg)_D, of variance (2 sigma_track^2 + (q_crab + ARW^2) dt) / dt^2
        (sigma_track = the fix's horizontal velocity sigma over the ground speed).  The
        scalar platform's heading-drift measurement, as an EKF row: the heading is not
        observable there, its drift is, and the shared compensation takes the bias (an air
        start's free-inertial platforms drifted 0.16 deg/s until the first turn, after
        learning it 0.1 deg in 100 s)."""
        if air is None or not fixes:
            return None
        f = fixes[-1]
        if getattr(f, "v_n_mps", None) is None:     # a satellite epoch (ekf_tc): no track
            return None
        v = np.asarray(f.v_n_mps, float)
        vh = float(np.hypot(v[0], v[1]))
        C, _, ambiguous = air
        prev, self._crab_prev = self._crab_prev, None
        # a climb or descent turns the sideslip row off (its P-factor sideslip): with GNSS
        # the crab's drift is then the heading's only witness on a straight (tb-uav,
        # tuning seed: the heading went 27 deg off in a 280 s straight climb at the
        # 400 deg/h vertical-bias error left from the turns; scalar, which learns its
        # drift from the crab, stayed within 2.5 deg)
        t = float(blk.t_s[-1])
        climb = self.crab_in_climb and self._climbing(blk) and not self._gnss_lost(t)
        # ... once the climb is steady: entering it, the power change builds the P-factor
        # sideslip over tens of seconds, and that turns the crab (tuning: industrial-mems,
        # the first rows of a climb moved a good vertical bias 38 deg/h off; maneuvering,
        # book-mems: its rows 15-20 s into the climb read -0.3 deg/s (seed 1), and the master's
        # heading RMS over the run, 0.56-0.87 deg without the row (seeds 100-102), was
        # 0.94-0.99 with a 15 s settle and 0.65-0.74 with 30 s)
        if not climb:
            self._climb_since = None
        elif self._climb_since is None:
            self._climb_since = t
        climb = climb and t - self._climb_since >= self.crab_climb_settle_s
        if not (ambiguous or climb) or vh < self.crab_v_min or not np.all(np.isfinite(v[:2])):
            return None
        w = self.ctx.body_rate_at(f.t_s)
        if float(np.linalg.norm(w)) > self.crab_rate_gate:
            return None
        yaw = math.atan2(C[1, 0], C[0, 0])
        crab = yaw - self._psi_applied - math.atan2(v[1], v[0])
        self._crab_prev = (t, crab, v)
        if prev is None:
            return None
        dt = t - prev[0]
        if dt <= 0.0 or dt > 2.0 or float(np.hypot(*(v[:2] - prev[2][:2]))) > self.crab_a_track * dt:
            return None                          # a gap, or a speed change (it moves the crab)
        z = math.remainder(crab - prev[1], 2.0 * math.pi) / dt
        sv = self._vel_sigma(f)
        s_trk2 = float(sv[0] ** 2 + sv[1] ** 2) / (2.0 * vh * vh)
        r = (2.0 * s_trk2 + (self._crab_q + self.Qc[K.I_E + 2]) * dt) / (dt * dt)
        H = np.zeros((1, self.n))
        H[0, K.I_BG:K.I_BG + 3] = C[2, :]
        return ("crab", H, np.array([z]), np.array([r]), None)

    def _adapted_r(self, h, z, dt_s, e, r_calm):
        """(new running mean, variance) of a pseudo-measurement whose noise the weather
        sets: its variance follows what its innovations show (a running mean e of
        nu^2 - h P h^T over ``sideslip_adapt_s``), never below the calm figure ``r_calm``."""
        hph = float(h @ self.P @ h)
        nu = z - float(h @ self.x)
        a = self._adapt_share(dt_s)
        e += a * (nu * nu - hph - e)
        return e, max(r_calm, e)

    def _adapt_share(self, dt_s: float) -> float:
        """The running mean's weight of one step of ``dt_s`` [s] over ``sideslip_adapt_s``."""
        return min(1.0, max(dt_s, 0.0) / self.sideslip_adapt_s)

    def _airspeed_row(self, blk: Block):
        """The true-airspeed measurement at the tick, or None: the INS's air speed
        |v - w| (w = (w_N, w_E, 0), the wind states') through the sensor's scale factor and
        offset, less the mean reading over the block's last ``airspeed_window_s``.  With
        the sideslip row it observes the wind along and across the track while GNSS is
        there, and the velocity when it is not: dead reckoning on air data.  Airborne (as
        the sideslip row judges it), fast enough and with the wind known to
        ``airspeed_wind_sigma_mps``; unlike the sideslip, in climbs too (the speed does not
        care about the P-factor's sideslip)."""
        if self.i_as < 0 or blk.tas_mps is None or not self._airborne:
            return None
        if self._airspeed_frozen(blk):
            return None
        # only once the wind is known (a turn with GNSS has fixed it through the sideslip
        # row): on a straight the wind, the heading and the sensor's scale factor and
        # offset are not separable, and a filter linearized about a wrong wind finds
        # information there that is not (air start, turbulence: wind 14 m/s off, heading 20
        # deg off claiming 1 deg, for 150 s)
        w = slice(self.i_w, self.i_w + 2)
        if float(np.linalg.eigvalsh(self.P[w, w])[-1]) > self.tas_wind_var:
            return None
        tas = blk.tas_mps[1:]
        rows = np.flatnonzero(np.isfinite(tas) & (blk.t_s[1:] >= blk.t_s[-1] - self.tas_window)) + 1
        if rows.size == 0:
            return None
        rr = blk.a + rows
        u = self.sol.v_n_mps[rr] - np.array([self.wind[0], self.wind[1], 0.0])
        spd = np.linalg.norm(u, axis=1)
        s_ins = float(spd.mean())
        if s_ins < self.sideslip_min_speed:
            return None
        uh = (u / spd[:, None]).mean(axis=0)       # the unit air velocity over the rows
        kk = 1.0 + self.tas_k
        H = np.zeros((1, self.n))
        H[0, K.I_V:K.I_V + 3] = kk * uh
        H[0, self.i_w:self.i_w + 2] = -kk * uh[:2]
        H[0, self.i_as] = s_ins
        H[0, self.i_as + 1] = 1.0
        z = kk * s_ins + self.tas_b - float(blk.tas_mps[rows].mean())
        # gusts along the probe, as across it for the sideslip
        self._tas_e, r = self._adapted_r(H[0], z, blk.dt_s, self._tas_e, self.tas_r)
        return ("airspeed", H, np.array([z]), np.array([r]), None)

    def _airspeed_frozen(self, blk: Block) -> bool:
        """Whether the airspeed reading has stood bit-still over the block's last
        ``airspeed_stale_s`` (:func:`testbed.nav.source_health.frozen`): a stopped sensor or
        a blocked pitot whatever its value; counted and recorded as a rejection."""
        if self.tas_stale_s <= 0.0:
            return False
        t_tick = float(blk.t_s[-1])
        rows = np.flatnonzero(blk.t_s[1:] >= t_tick - self.tas_stale_s) + 1
        now = frozen(blk.tas_mps[rows])
        if now != self._tas_frozen:
            self.events.append((t_tick, "airspeed refused: reading frozen" if now
                                else "airspeed readmitted: reading moves again"))
            self._tas_frozen = now
        if now:
            self._count_rejection("airspeed", t_tick)
        return now

    def _mag_rows(self, blk: Block, t_tick: float):
        """The magnetometer at the tick, or None: the mean over the block's last
        ``mag_window_s`` of C_bn B_n + h (the INS's attitude, the assumed Earth field, the
        hard-iron estimate) less the reading, 3 rows.  Heading only: the attitude enters
        through eps_D alone (the soft iron and the field's local error would otherwise
        pass into the level, which the accelerometers and GNSS hold far better).  A filter
        whose heading sigma is over ``mag_linear_deg`` (outside the linear model) takes the
        magnetometer's heading instead when that is at least twice as good
        (:meth:`_mag_heading_reset`); below it the rows apply every tick, so the heading,
        the hard iron and the z gyro bias are learned together."""
        if self.i_hi < 0 or blk.mag_uT is None:
            return None
        m = blk.mag_uT[1:]
        rows = np.flatnonzero(np.isfinite(m[:, 0]) & (blk.t_s[1:] >= blk.t_s[-1] - self.mag_window)) + 1
        if rows.size == 0:
            return None
        B = self.mag_field
        Bx = np.array([[0.0, -B[2], B[1]], [B[2], 0.0, -B[0]], [-B[1], B[0], 0.0]])
        C = np.empty((3, 3))
        Hs = np.zeros((3, 3))
        pred = np.zeros(3)
        m_n = np.zeros(3)
        for k in rows:
            q = self.sol.q_nb[blk.a + k]
            K.dcm_into(q[0], q[1], q[2], q[3], C)
            pred += C.T @ B
            Hs += C.T @ Bx
            m_n += C @ (blk.mag_uT[k] - self.hard_iron)
        pred /= rows.size
        Hs /= rows.size
        m_n /= rows.size
        meas = blk.mag_uT[rows].mean(axis=0)
        if self.P[K.I_E + 2, K.I_E + 2] > self.mag_linear_rad ** 2:
            mon = self._monitors.get("mag")
            if mon is None or mon.refused_since is None:
                self._mag_heading_reset(m_n, t_tick)
            return None
        H = np.zeros((3, self.n))
        H[:, K.I_E + 2] = Hs[:, 2]
        H[:, self.i_hi:self.i_hi + 3] = np.eye(3)
        z = pred + self.hard_iron - meas
        return ("mag", H, z, np.full(3, self.mag_r), None)

    def _mag_heading_reset(self, m_n, t_tick: float) -> None:
        """Turn the strapdown about the vertical so the measured field's azimuth in n
        (hard iron removed) is the declination, when that heading's sigma (the hard iron's
        horizontal uncertainty and the reading's, over the horizontal field) is below half
        the filter's own."""
        B = self.mag_field
        bh = math.hypot(B[0], B[1])
        hi = slice(self.i_hi, self.i_hi + 3)
        s_mag = math.sqrt(max(np.trace(self.P[hi, hi]) / 3.0, 0.0) + self.mag_r) / bh
        e = K.I_E + 2
        if s_mag * 2.0 > math.sqrt(self.P[e, e]):
            return
        psi = wrap_pi_remainder(math.atan2(m_n[1], m_n[0]) - math.atan2(B[1], B[0]))
        self._reset_heading(psi, psi, s_mag ** 2, t_tick, " (magnetometer)")

    def _reset_heading(self, turn_rad, err_rad, var, t_tick: float, why: str = "") -> None:
        """Turn the strapdown about the vertical by -turn_rad (the heading error, pending
        correction included), the heading state to zero with variance ``var`` [rad^2] and
        no cross covariances, the vertical gyro bias's variance raised; logged as a reset
        of -err_rad (the error the filter stood for)."""
        e = K.I_E + 2
        self.sd.rotate_n(np.array([0.0, 0.0, -turn_rad]))
        self._crab_prev = None
        self.x[e] = 0.0
        self.P[e, :] = 0.0
        self.P[:, e] = 0.0
        self.P[e, e] = var
        self._forget_error(slice(e, e + 1))
        self._raise_heading_bias()
        self.info["yaw_resets"] += 1
        self.events.append((t_tick, f"heading reset by {math.degrees(-err_rad):+.1f} deg{why}"))
        self._last_reset_t = t_tick

    def _apply_group(self, kind, H, z, r, fix, t_tick) -> None:
        """Gate one measurement vector on its chi-square; apply it, or count the rejection
        and reset the group when it has been rejected for ``reset_after_s``."""
        H = np.ascontiguousarray(H)
        mon = self._monitors.get(kind)
        if mon is not None and not self._source_admitted(kind, mon, H, z, t_tick):
            return
        nis = K.nis_of(self.x, self.P, H, z, r)
        dof = len(z)
        if kind in self._rej_since:
            self._nis.append((t_tick, nis, dof))
        use_key = _INFO_KEYS[kind][1]
        if math.isfinite(nis) and nis <= self._gates[dof]:
            acc = np.zeros(dof, dtype=np.bool_)
            est = self._est_now(t_tick)
            if kind == "crab":
                # the crab's drift does not depend on the heading: the gyro bias learns from
                # it whatever the heading's uncertainty (frozen, the row only held the
                # heading, and the shared compensation never got the bias)
                est = est.copy()
                est[K.I_BG:K.I_BG + 3] = 1.0
            K.update(self.x, self.P, H, z, r, math.inf, acc, est, self._psi_arg)
            self.info[use_key] += 1
            if kind in self._rej_since:
                self._rej_since[kind] = None
            return
        self._count_rejection(kind, t_tick)
        if kind == "gnss_vel":
            self._last_vel_reject_t = t_tick
        if kind not in self._rej_since or not math.isfinite(nis):
            return
        since = self._rej_since[kind]
        if since is None:
            since = self._rej_since[kind] = t_tick
        good_fix = fix is not None and fix.fix_type >= 3
        if good_fix and (self._reset_next or t_tick - since >= self.reset_after_s):
            self._reset_group(kind, H, z, r, t_tick)
            self._rej_since[kind] = None

    def _source_admitted(self, kind, mon, H, z, t_tick) -> bool:
        """The source's innovation monitor (:mod:`testbed.nav.source_health`): whether
        this tick's rows may go to the gate; a refusal is counted and recorded as a
        rejection, and a source refused for the monitor's ``relearn_s`` has its error
        states re-learned (the magnetometer's hard iron) and is taken back."""
        if mon.relearn_due(t_tick):
            self._relearn_source(kind, t_tick)
            mon.readmit()
        was = mon.refused_since
        nu = z - H @ self.x
        hph = np.einsum("ij,jk,ik->i", H, self.P, H)
        if mon.admit(t_tick, nu, hph):
            if was is not None:
                self.events.append((t_tick, f"{kind} readmitted after {t_tick - was:.0f} s"))
            return True
        if was is None:
            self.events.append((t_tick, f"{kind} refused: innovations {mon.ratio(nu, hph):.0f}x "
                                        "their usual power"))
        self._count_rejection(kind, t_tick)
        return False

    def _count_rejection(self, kind, t_tick) -> None:
        """One refused measurement of ``kind`` at ``t_tick`` [s]: the info counter and the
        record of rejection times (the gate's and the source monitors' alike)."""
        self.info[_INFO_KEYS[kind][0]] += 1
        self.rejected_t.setdefault(kind, []).append(t_tick)

    def _relearn_source(self, kind, t_tick) -> None:
        """A source refused for long is not passing: its own error states start again
        from their prior, uncorrelated (a new hard iron is learned in the turns, the
        heading held meanwhile by what else aids it)."""
        if kind == "mag":
            hi = slice(self.i_hi, self.i_hi + 3)
            self.P[hi, :] = 0.0
            self.P[:, hi] = 0.0
            self.P[hi, hi] = np.eye(3) * self._hi_var0
            self.x[hi] = 0.0
            self.events.append((t_tick, "magnetometer's hard iron re-learned"))

    def _est_now(self, t_tick: float) -> np.ndarray:
        """The estimated-state mask for this tick: the heading-coupled biases become consider
        states while
        the heading is too uncertain for the linear model (``bias_freeze_yaw_rad``) or just
        after a reset: a filter that has lost its heading explains its innovations with
        whatever states are free, and would write tens of deg/s into the shared gyro bias."""
        if (self.P[K.I_E + 2, K.I_E + 2] > self.bias_freeze_yaw ** 2
                or t_tick - self._last_reset_t < self.bias_freeze_after_reset_s):
            est = self.est.copy()
            # the heading-coupled ones: the z gyro (heading rate) and the horizontal
            # accelerometers (turned into n by the heading); the x/y gyro biases and the z
            # accelerometer stay free: the level and the vertical need them
            est[K.I_BG + 2] = 0.0
            est[K.I_BA:K.I_BA + 2] = 0.0
            return est
        return self.est

    def _reset_group(self, kind, H, z, r, t_tick) -> None:
        """The group's states take the measurement whole (the INS moves onto the fix), its
        covariance becomes the fix's; heading and bias variances are raised."""
        i = K.I_R if kind == "gnss_pos" else K.I_V
        sl = slice(i, i + 3)
        # the innovation with the other states' contributions held: x_g = z - H_rest x_rest
        rest = H.copy()
        rest[:, sl] = 0.0
        self.x[sl] = z - rest @ self.x
        P = self.P
        P[sl, :] = 0.0
        P[:, sl] = 0.0
        P[sl, sl] = np.diag(r)
        self._forget_error(sl)
        if kind == "gnss_pos" and self.i_gp >= 0:
            # the new position error is the GNSS error state's error plus the white part
            g = slice(self.i_gp, self.i_gp + 3)
            P[sl, sl] += P[g, g]
            P[sl, g] = P[g, g]
            P[g, sl] = P[g, g]
            if self._psi is not None:
                self._psi[sl, :] = self._psi[g, :]
        self._raise_variance(K.I_E + 2, (30.0 * DEG) ** 2)
        self._raise_heading_bias()
        if kind == "gnss_vel":
            # at once, not spread: a reset is a step by nature
            dv = self.x[sl].copy()
            self.sd.shift_velocity(-dv)
            self.x[sl] = 0.0
        self.info[f"{kind}_resets"] += 1
        self.events.append((t_tick, f"{kind} reset"))
        self._last_reset_t = t_tick
        self._reset_next = False

    def _raise_heading_bias(self) -> None:
        """After a reset: the gyro bias about the vertical (the one that turns the heading,
        and the one a lost heading was explained with) goes back to its initial variance.
        Only that direction: raising all three let a steady banked turn right after a
        heading reset write ~1 deg/s into the x gyro (a rotation about the specific force,
        which the velocity does not see, held by that x bias), the level then 4-15 deg
        off for minutes with sigmas of 1 deg."""
        q = self.sd.state[6:10]
        C = np.empty((3, 3))
        K.dcm_into(q[0], q[1], q[2], q[3], C)
        u = C[2, :]                                  # n-down in b: row 2 of C_nb
        g = slice(K.I_BG, K.I_BG + 3)
        var = float(u @ self.P[g, g] @ u)
        add = self._bias0[0] ** 2 - var
        if add > 0.0:
            self.P[g, g] += add * np.outer(u, u)

    def _raise_variance(self, i, var) -> None:
        """Set P[i, i] to at least var, keeping the correlations (scaling row and column)."""
        p = self.P[i, i]
        if p >= var:
            return
        if p > 0.0:
            k = math.sqrt(var / p)
            self.P[i, :] *= k
            self.P[:, i] *= k
        else:
            self.P[i, i] = var

    def _check_heading(self, blk: Block, t_tick: float) -> None:
        """The heading reset rule against the shared yaw reference."""
        ref = self.confident_reference(blk, self.yaw_ref_trust)
        if ref is None:
            self._yaw_bad_since = None
            return
        yaw_r, sig_r = ref
        q = self.sol.q_nb[blk.b]
        # the heading the filter stands for: the stored one less its pending correction
        yaw_f = yaw_from_quat(q) - float(self.x[K.I_E + 2])
        d = wrap_pi_remainder(yaw_f - yaw_r)
        s_f = math.sqrt(max(self.P[K.I_E + 2, K.I_E + 2], 0.0))
        lim = max(3.0 * math.hypot(s_f, sig_r), self.yaw_reset_min)
        # and only when the filter shows it is in trouble (PX4 EKF2's "bad yaw": velocity
        # rejected or innovations inconsistent of late): a consistent filter's own heading is
        # not overruled by a reference that is confident after one turn
        trouble = self._inconsistent or t_tick - self._last_vel_reject_t <= 5.0
        # or when the filter does not know its heading and the reference does: a filter
        # whose heading sigma is tens of degrees is outside its linear model, and the first
        # turn would write the heading error into the level (the steady turn then hides
        # it: a rotation about the specific force is not seen by the velocity)
        lost = s_f > max(self.yaw_lost_ratio * sig_r, self.yaw_lost_rad) and abs(d) > self.yaw_reset_min
        if not lost and (abs(d) <= lim or not trouble):
            self._yaw_bad_since = None
            return
        if self._yaw_bad_since is None:
            self._yaw_bad_since = t_tick
        if t_tick - self._yaw_bad_since < self.yaw_reset_after_s:
            return
        # reset: turn the strapdown about the vertical onto the reference's heading; the
        # pending heading correction is part of what the reset replaces
        self._reset_heading(wrap_pi_remainder(yaw_from_quat(self.sd.state[6:10]) - yaw_r), d, sig_r ** 2, t_tick)
        self._yaw_bad_since = None
        self._reset_next = True

    def _window_nis(self, t_tick: float) -> tuple[bool, int, float]:
        """(enough to judge: at least 10 group updates, dof, sum of NIS) of the GNSS groups
        over the last ``nis_window_s``."""
        q = self._nis
        while q and q[0][0] < t_tick - self.nis_window_s:
            q.popleft()
        vals = [(v, d) for _, v, d in q if math.isfinite(v)]
        return len(vals) >= 10, sum(d for _, d in vals), sum(v for v, _ in vals)

    def _monitor(self, t_tick: float) -> None:
        """The divergence monitor: windowed NIS of the GNSS groups (:meth:`_window_nis`)
        against its chi-square 99.9 % bound; when above, the navigation covariance is inflated
        by the excess (at most once per window)."""
        enough, dof, tot = self._window_nis(t_tick)
        if not enough:
            self._inconsistent = False
            return
        self._inconsistent = tot > chi2_monitor_bound(dof)
        if self._inconsistent and t_tick - self._last_inflate_t >= self.nis_window_s:
            k = min(tot / dof, 10.0)
            nav = slice(0, 9)
            self.P[nav, :] *= math.sqrt(k)
            self.P[:, nav] *= math.sqrt(k)
            self._last_inflate_t = t_tick
            self.info["inflations"] += 1

    def report(self, blk: Block) -> None:
        if not self._updated:            # a tick without GNSS: the baro alone
            self._update([], blk)
        self._updated = False
        q = self.sol.q_nb[blk.b]
        yaw = yaw_from_quat(q)
        sig = np.maximum(_sigma9(self._m2_start, yaw), _sigma9(self._m2_end, yaw))
        self.fill_sigma(blk, sig)
        t = float(blk.t_s[-1])
        h = (RESET if t - self._last_reset_t < self.nis_window_s
             else INCONSISTENT if self._inconsistent else HEALTHY)
        self.health[blk.a + 1:blk.b + 1] = h
        # the next block starts from the state after this tick's update (x, P unchanged since)
        self._m2_start = self._m2_post
        if self.i_w >= 0:
            i = self.i_w
            self._wind_rec.append((t, self.wind[0] - self.x[i], self.wind[1] - self.x[i + 1],
                                   math.sqrt(self.P[i, i]), math.sqrt(self.P[i + 1, i + 1])))

    def wind_record(self) -> dict | None:
        """The wind estimate at every tick, or None without wind states: {"t_s": (m,) tick
        times [s], "wind_ne_mps": (m, 2) the mean horizontal wind N, E it blows toward
        [m/s], "sigma_ne_mps": (m, 2) their 1-sigma [m/s]}."""
        if self.i_w < 0:
            return None
        r = np.array(self._wind_rec, dtype=float).reshape(-1, 5)
        return {"t_s": r[:, 0], "wind_ne_mps": r[:, 1:3], "sigma_ne_mps": r[:, 3:5]}

    def covariance_record(self) -> dict:
        """{"t_s": (m,) tick times, "P": (m, 9, 9)}: second moment (P + x x^T) of the error
        [dr NED m, dv NED m/s, eps rad] of the stored solution at each aided tick; with
        ``nees_model``, "nees_cov": (m,) each tick's predicted NEES correlation with the
        ticks before it, sum_j<k Cov(NEES_k, NEES_j) / 2 (:meth:`_record_nees_cov`)."""
        out = {"t_s": np.array(self._rec_t), "P": np.array(self._rec_P).reshape(-1, 9, 9)}
        if self._psi is not None:
            out["nees_cov"] = np.array(self._rec_v)
        return out

    # -- closed loop ---------------------------------------------------------------------
    def _bound_biases(self) -> None:
        """Hold the total bias estimates (shared compensation + held) within
        ``bias_bound_sigma`` initial sigmas of where they started: beyond that the part has
        not that bias, the filter has lost itself."""
        for held, shared, b0, s0 in ((self.held_bg, self.ctx.comp.b_g, self._b_start[0], self._bias0[0]),
                                     (self.held_ba, self.ctx.comp.b_a, self._b_start[1], self._bias0[1])):
            lim = self.bias_bound_sigma * s0
            tot = shared + held - b0
            if max(abs(float(tot[0])), abs(float(tot[1])), abs(float(tot[2]))) <= lim:
                continue                # within the bound (every tick but a lost filter's)
            clipped = np.clip(tot, -lim, lim)
            if np.any(clipped != tot):
                held += clipped - tot
                self.info["bias_clamps"] = self.info.get("bias_clamps", 0) + 1

    def _second_moment(self) -> np.ndarray:
        """P + x x^T over the navigation block (r, v, attitude: states 0:9), the error's
        second moment about the stored solution: all the sigmas and records read."""
        x = self.x[:9]
        return self.P[:9, :9] + np.outer(x, x)

    def _close_loop(self, t_s: float) -> None:
        x = self.x
        # position: at once (dr = INS - truth: move by -dr)
        self.sd.shift_position_ned(-x[K.I_R:K.I_R + 3])
        x[K.I_R:K.I_R + 3] = 0.0
        if not self.spread:
            self.sd.shift_velocity(-x[K.I_V:K.I_V + 3])
            self.sd.rotate_n(-x[K.I_E:K.I_E + 3])
            self._psi_applied -= x[K.I_E + 2]
            x[K.I_V:K.I_E + 3] = 0.0
        # biases: into the shared compensation when the filter is consistent, else held
        self.held_bg += x[K.I_BG:K.I_BG + 3]
        self.held_ba += x[K.I_BA:K.I_BA + 3]
        x[K.I_BG:K.I_BA + 3] = 0.0
        self._bound_biases()
        if not self._inconsistent and t_s - self._last_reset_t >= self.nis_window_s:
            if self.held_bg.any() or self.held_ba.any():
                self.ctx.comp.add(t_s, self.held_bg, self.held_ba)
                self.held_bg[:] = 0.0
                self.held_ba[:] = 0.0
        if self.i_sg >= 0:
            g = x[self.i_sg:self.i_sg + self.n_sg]
            if self.n_sg == 9:
                self.M_g += g.reshape(3, 3)
            else:
                self.M_g[np.diag_indices(3)] += g
            g[:] = 0.0
        if self.i_sa >= 0:
            self.sf_a += x[self.i_sa:self.i_sa + 3]
            x[self.i_sa:self.i_sa + 3] = 0.0
        if self.i_w >= 0:
            self.wind -= x[self.i_w:self.i_w + 2]
            x[self.i_w:self.i_w + 2] = 0.0
        if self.i_as >= 0:
            self.tas_k -= float(x[self.i_as])
            self.tas_b -= float(x[self.i_as + 1])
            x[self.i_as:self.i_as + 2] = 0.0
        if self.i_hi >= 0:
            self.hard_iron -= x[self.i_hi:self.i_hi + 3]
            x[self.i_hi:self.i_hi + 3] = 0.0
        d = self.P.diagonal()
        sg = np.sqrt(d[K.I_BG:K.I_BG + 3])
        g0, g1, g2 = sg.tolist()
        a0, a1, a2 = np.sqrt(d[K.I_BA:K.I_BA + 3]).tolist()
        self.ctx.bias_sigma = ((g0 + g1 + g2) / 3, (a0 + a1 + a2) / 3)
        self.ctx.gyro_bias_sigma_b_radps = sg
