"""The platform interface every calculated platform and estimator implements.

A *platform* is one navigation solution computed from the shared compensated
increments (:class:`~testbed.nav.navigator.Compensation`) through its own
:class:`~testbed.nav.strapdown.Strapdown`, with its own control law.  The
navigator (:mod:`testbed.nav.navigator`) drives every platform the same way:

1. :meth:`Platform.advance` integrates one block of samples (rows ``a..b`` of the run;
   row ``a`` is the current epoch, already in the output) and writes rows ``a..b`` of
   :attr:`Platform.sol`; the platform applies whatever corrections its law holds over the
   block (``Strapdown.corr``) and updates its law at the block's end (:meth:`Platform.end_block`);
2. :meth:`Platform.aid` then hands it the GNSS fixes that became available in the block
   (each at its *valid* time ``t_s``; the platform reads its own solution at that time
   from :attr:`sol`, which compensates the receiver latency), and the baro height;
3. :meth:`Platform.report` writes the predicted accuracy over the block.

Sign convention of the damping laws (derived in :mod:`testbed.nav.damping`): the book's
single-channel model dV' = -g Phi + B, Phi' = dV/R + w_dr + w_c holds in NED for the
pair (dV_N, eps_E) with Phi = eps_E and for (dV_E, eps_N) with Phi = -eps_N, where eps is
the n-frame attitude error of the computed frame, C_nb = (I + [eps x]) C_nb_true.  The
kernel's correction ``corr[0:3]`` enters like a drift in eps, so a law's book-form command
w_c goes to ``corr[1]`` (east axis) for the north channel and ``-w_c`` to ``corr[0]`` for
the east channel: :data:`CHANNELS`.

Predicted accuracy, per row: :attr:`Platform.sigma` (n, 9), columns :data:`SIGMA_COLS`
(roll, pitch, yaw [rad], v_N, v_E, v_D [m/s], N, E, D position [m]; indices :data:`ROLL` ..
:data:`PD`), 1-sigma; NaN where a platform makes no claim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from testbed.kernels.aiding import antenna_error_at
from testbed.nav.alignment import InitState
from testbed.nav.strapdown import NavSolution
from testbed.rotations import yaw_from_quat

#: (velocity axis, tilt axis, sign s): Phi = s * eps[tilt axis]; the law's w_c goes to
#: corr[tilt axis] as s * w_c.  North channel first.
CHANNELS = ((0, 1, +1.0), (1, 0, -1.0))

#: Third-order baro loop of the vertical channel, roots at (s + 0.1)^3: k1 = 3p [1/s],
#: k2 = 3p^2 [1/s^2], k3 = p^3 [1/s^3].  A 10 s loop: fast enough to hold the unstable
#: vertical channel against MEMS accelerometer bias, slow enough to smooth baro noise.
BARO_P_RADPS = 0.1
BARO_GAINS = (3 * BARO_P_RADPS, 3 * BARO_P_RADPS ** 2, BARO_P_RADPS ** 3)

#: No GNSS fix for this long [s] means the aiding is lost: the default of the navigator's
#: outage call (NavConfig.gnss_timeout_s, Platform.aiding_lost), the master's GNSS
#: availability (MasterConfig.gnss_timeout_s) and P2's outage (outage_after_s); 2.5 fix
#: intervals of a 1 Hz receiver
GNSS_TIMEOUT_S = 2.5

#: The columns of a predicted 1-sigma row (:attr:`Platform.sigma`, what the master reads
#: and forms; ``P.sigma_<col>`` in nav.parquet), in their one order: Euler roll, pitch, yaw
#: [rad], v_N, v_E, v_D [m/s], N, E, D position [m].  The master's offsets from its
#: reference platform have the same columns.
SIGMA_COLS = ("roll_rad", "pitch_rad", "yaw_rad", "vn_mps", "ve_mps", "vd_mps",
              "n_m", "e_m", "d_m")
#: the index of each column of :data:`SIGMA_COLS`
ROLL, PITCH, YAW, VN, VE, VD, PN, PE, PD = range(len(SIGMA_COLS))
N_SIGMA = len(SIGMA_COLS)
#: the columns' groups: the Euler attitude, the level (roll, pitch), the heading, the NED
#: velocity, the NED position
ATTITUDE = slice(ROLL, YAW + 1)
LEVEL = slice(ROLL, PITCH + 1)
HEADING = slice(YAW, YAW + 1)
VELOCITY = slice(VN, VD + 1)
POSITION = slice(PN, PD + 1)
#: the sigma rows' type: a claim of accuracy needs no more than 7 digits, and at 9 columns
#: per platform per IMU row it is the navigator's largest store after the solutions
SIGMA_DTYPE = np.float32


def sigma_row(roll_rad, pitch_rad, yaw_rad, vel_ned_mps=np.nan, pos_ned_m=np.nan) -> np.ndarray:
    """A predicted 1-sigma row in :data:`SIGMA_COLS` order (float64, (N_SIGMA,)): roll, pitch,
    yaw [rad]; velocity [m/s] and position [m] each per NED axis (3,) or one figure for all
    three (NaN, the default: no claim)."""
    s = np.empty(N_SIGMA)
    s[ROLL], s[PITCH], s[YAW] = roll_rad, pitch_rad, yaw_rad
    s[VELOCITY] = vel_ned_mps
    s[POSITION] = pos_ned_m
    return s


@dataclass
class Fix:
    """One GNSS fix, at the epoch it is valid for (``t_s``), available at ``t_avail_s``."""
    t_s: float
    t_avail_s: float
    lat_rad: float
    lon_rad: float
    alt_m: float
    v_n_mps: np.ndarray          # (3,) NED, antenna
    sigma_pos_ned_m: np.ndarray  # (3,) receiver-reported 1-sigma
    sigma_vel_ned_mps: np.ndarray  # (3,) 1-sigma (the navigator's figure for the receiver)
    fix_type: int = 3            # 2 2D, 3 3D, 4 DGNSS, 5 RTK float, 6 RTK fixed (3 if unknown)


@dataclass
class Block:
    """Rows a..b of the run (row a = the current epoch, already integrated)."""
    a: int
    b: int
    t_s: np.ndarray
    dtheta_rad: np.ndarray
    dv_mps: np.ndarray
    baro_alt_m: np.ndarray       # baro height (offset applied) per row, NaN where no sample
    #: measured true airspeed [m/s] per row, NaN where no sample; None: no airspeed sensor
    tas_mps: np.ndarray | None = None
    #: magnetometer reading, body FRD [uT] per row (NaN rows where no sample); None: none
    mag_uT: np.ndarray | None = None

    @property
    def dt_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


class Platform:
    """Base class: a strapdown with the baro-damped vertical channel and no horizontal law.

    Parameters
    ----------
    init : the start state
    t_s : the run's sample times [s] (n,); outputs have n rows, NaN before ``init.row``
    ctx : the navigator's shared context (:class:`testbed.nav.navigator.Context`):
        compensation (shared sensor-error estimates), GNSS lever arm, priors
    """

    name = "base"
    has_covariance = False
    uses_baro_loop = True

    def __init__(self, init: InitState, t_s: np.ndarray, ctx):
        n = len(t_s)
        self.ctx = ctx
        self.t = t_s
        self.sd = init.strapdown(ctx.gravity,
                                 baro_gains=BARO_GAINS if self.uses_baro_loop else None)
        nan = np.full
        self.sol = NavSolution(t_s, nan(n, np.nan), nan(n, np.nan), nan(n, np.nan),
                               nan((n, 3), np.nan), nan((n, 4), np.nan))
        self.sigma = np.full((n, N_SIGMA), np.nan, dtype=SIGMA_DTYPE)
        #: per row: 0 consistent, 1 inconsistent, 2 reset recently (a filter's own monitor;
        #: 0 for a law that has none): the master leaves a platform that says it is not well
        self.health = np.zeros(n, np.int8)
        self.row0 = init.row
        self.init = init
        #: heading 1-sigma of a platform whose heading no law corrects [rad]: the alignment's
        #: plus the shared gyro-bias uncertainty integrated as a constant error (sum of
        #: sigma_g(t) dt, fully correlated), see :meth:`track_heading`
        self.yaw_sigma = float(init.sigma_rpy_rad[2])
        #: horizontal acceleration magnitude [m/s^2], peak-held and released over ``accel_lp_s``
        self.accel_h_lp = 0.0

    accel_lp_s = 20.0

    def track_heading(self, blk: Block) -> tuple[float, float]:
        """Advance :attr:`yaw_sigma` and :attr:`accel_h_lp` over the block; returns them.

        A heading error psi turns a horizontal acceleration a into a horizontal specific-force
        error psi a, which a level loop reads as a tilt psi a / g: the coupling term of the
        predicted level sigma (``yaw_sigma * accel_h_lp / g``)."""
        dt = blk.dt_s
        s = getattr(self.ctx, "bias_sigma", None)
        sz = getattr(self.ctx, "gyro_bias_sigma_b_radps", None)
        sg = (float(sz[2]) if sz is not None else s[0] if s is not None
              else self.ctx.prior.gyro_bias_radps)
        self.yaw_sigma = min(self.yaw_sigma + sg * dt, math.pi)
        if dt > 0:
            v = self.sol.v_n_mps
            a = float(np.hypot(*(v[blk.b, :2] - v[blk.a, :2]))) / dt
            k = min(dt / self.accel_lp_s, 1.0)
            # fast attack, slow release: the loop's tilt outlives the acceleration
            self.accel_h_lp = a if a > self.accel_h_lp else self.accel_h_lp + k * (a - self.accel_h_lp)
        return self.yaw_sigma, self.accel_h_lp

    # -- the interface -----------------------------------------------------------------
    def advance(self, blk: Block) -> None:
        """Integrate rows blk.a..blk.b with the corrections the law holds, then update it."""
        self.sd.run(blk.t_s, blk.dtheta_rad, blk.dv_mps, baro_alt_m=blk.baro_alt_m,
                    out=self.sol, out_offset=blk.a, validated=True)
        self.end_block(blk)

    def end_block(self, blk: Block) -> None:
        """The law's update from the block just integrated (default: none)."""

    def aid(self, fixes: list, blk: Block) -> None:
        """GNSS fixes that became available during the block (default: ignored)."""

    def report(self, blk: Block) -> None:
        """Write :attr:`sigma` rows of the block (default: no claim)."""

    def aiding_lost(self, platforms: dict, blk: Block) -> None:
        """GNSS has just been lost (no fix for the navigator's timeout): a hook for a
        platform that takes over from the aided ones (default: nothing)."""

    # -- helpers ------------------------------------------------------------------------
    def state_nav(self):
        """Current (lat [rad], lat, h [m], v_n [m/s] (3,), q_nb (4,)) of the strapdown."""
        s = self.sd.state
        return s[0], s[1], s[2], s[3:6].copy(), s[6:10].copy()

    def antenna_at(self, fix: Fix, blk: Block):
        """The platform's position error and velocity error at the antenna against a fix:
        (dr_ned_m (3,), dv_ned_mps (3,), C_nb) = INS - GNSS at fix.t_s, lever arm applied
        (position and velocity linear between the rows around t_s, attitude of the nearer)."""
        s = self.sol
        return antenna_error_at(self.t, blk.a, blk.b, s.lat_rad, s.lon_rad, s.alt_m, s.v_n_mps,
                                s.q_nb, fix.t_s, self.ctx.lever_arm_b_m, self.ctx.dtheta_rad,
                                fix.lat_rad, fix.lon_rad, fix.alt_m, fix.v_n_mps)

    def confident_reference(self, blk: Block, trust_rad: float):
        """(yaw [rad], its 1-sigma [rad]) of the shared GNSS-velocity heading reference
        (``ctx.yaw_ref``, :mod:`testbed.nav.yaw_gsf`) at the block's last row when its sigma
        is below ``trust_rad``; None when there is none or it is not confident."""
        ref = getattr(self.ctx, "yaw_ref", None)
        if ref is None:
            return None
        yaw_r, sig_r = ref.heading_at(blk.b)
        if not (math.isfinite(yaw_r) and sig_r < trust_rad):
            return None
        return yaw_r, sig_r

    def heading_reference(self, blk: Block, trust_rad: float, gnss: bool = True):
        """(yaw [rad], its 1-sigma [rad]) at the block's last row: the better of the shared
        GNSS-velocity reference (:meth:`confident_reference`) and, with a magnetometer, the
        shared compass (``ctx.compass``, :mod:`testbed.nav.compass`) read with this
        platform's own attitude; each only when its sigma is below ``trust_rad``.  None
        when neither is.  For the platforms that have no heading aid of their own (the
        ``ekf`` fuses the magnetometer itself and uses :meth:`confident_reference`).
        ``gnss`` False: the compass alone (in an outage)."""
        best = self.confident_reference(blk, trust_rad) if gnss else None
        cmp = getattr(self.ctx, "compass", None)
        if cmp is None:
            return best
        tilt = float(np.nanmax(self.sigma[blk.a, LEVEL])) if blk.a > self.row0 else math.nan
        if not math.isfinite(tilt):
            tilt = float(max(self.init.sigma_rpy_rad[:2]))
        got = cmp.reference(blk, self.sol.q_nb[blk.a:blk.b + 1], tilt)
        if got is None:
            return best
        psi, sig = got
        if sig >= trust_rad or (best is not None and best[1] <= sig):
            return best
        yaw = yaw_from_quat(self.sol.q_nb[blk.b])
        return math.remainder(yaw - psi, 2.0 * math.pi), sig

    def fill_sigma(self, blk: Block, sig9) -> None:
        """Hold one 1-sigma row (:data:`SIGMA_COLS`, :func:`sigma_row`) over the block's rows
        (a+1..b)."""
        self.sigma[blk.a + 1:blk.b + 1] = sig9
