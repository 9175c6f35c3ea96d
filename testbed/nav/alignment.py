"""Initialization and alignment of the strapdown INS from the sensor streams only.

Everything here reads recorded streams (the IMU and GNSS tables of
:mod:`testbed.io.schema`, optionally the baro), never the truth or the flight
stage, so it runs on logs as well as on simulated streams.

Why leveling + GNSS track, not gyrocompassing
---------------------------------------------
A gyrocompass finds north from the horizontal Earth rate ``Omega cos(lat)``
(5e-5 rad/s = 10 deg/h at 47 deg): heading error ~ gyro bias / (Omega cos lat).
An industrial MEMS gyro's turn-on bias (0.2 deg/s = 720 deg/h, the
``industrial-mems`` grade) is 70 times that rate, so it cannot gyrocompass at
all.  The accelerometers level well (tilt error ~ accelerometer bias / g), and
heading comes from the GNSS velocity once the vehicle moves (track), which is
the body heading only where the body moves along its x axis.

Procedures (:func:`align`)
--------------------------
``mode="ground"``
    1. The first static interval of at least ``min_static_s``
       (:func:`stationary_detector`, confirmed by GNSS speed ~ 0) gives roll and
       pitch from the mean specific force and the gyro bias from the mean rate
       minus the Earth rate resolved with that attitude.
    2. From the end of that interval (the *level epoch*) a
       :class:`~testbed.nav.strapdown.Strapdown` is run, bias-compensated, from the
       GNSS position at rest with zero velocity, through the start of the takeoff
       run, into the first steady straight stretch at speed (the *heading window*,
       normally still on the runway, where the wheels keep track = heading).
    3. The heading fix.  The initial heading at the level epoch is unknown, so the
       propagated attitude is that of a guessed initial heading.  An initial heading
       error is a rotation about the navigation-frame vertical at the level epoch;
       the strapdown carries it (almost) unchanged as a rotation about the n-frame
       vertical, so the fix is an Euler-yaw offset: the speed-weighted mean over the
       window of ``track - yaw_propagated``, applied as a left rotation Rz(d_psi) (the
       Euler yaw), never as a rotation about the body z axis (wrong whenever the body
       is pitched or rolled).  It is folded back into the initial heading at the level
       epoch and the strapdown re-run, until the offset vanishes (2-3 passes), rather
       than applied to the final attitude only: the initial heading also decides which
       part of the mean gyro output is Earth rate, and how the strapdown's Earth-rate
       compensation acts.  With a known (not estimated) gyro bias, a 90 deg initial
       heading error tilts the propagated attitude by ~sqrt(2) Omega cos(lat) dt
       (1.3 mrad over 18 s at 47 deg) that an end-only yaw fix leaves in place; with the
       bias estimated from the static window using the same wrong heading the two
       errors nearly cancel (the estimate absorbs the misresolved Earth rate; 0.01-0.03
       mrad left on the full-flight takeoff).  After the last pass the propagated state
       *is* the strapdown solution started with the heading consistent with the track,
       whatever the first guess.
    4. The returned state is at the last epoch of the heading window, the first
       epoch where every component is known: the propagated attitude, the GNSS
       position and velocity of that epoch (not the strapdown's, which drift with
       the uncompensated accelerometer bias from the level epoch on).

``mode="air"``
    The first steady straight-flight window (IMU: low rate, |f| ~ g, low
    variance, consistent mean; GNSS: at speed, track nearly constant).  Within
    it the specific force is averaged in the body frame of the window's middle
    epoch (the gyro, with its window mean removed, resolves the small attitude
    changes; removing the mean removes the unknown gyro bias), the mean
    kinematic acceleration (GNSS velocity change over the window) and the
    Coriolis term are removed, and the tilt is solved with the heading from the
    GNSS track (iterated).  No static window, so no gyro bias estimate.

Timing: GNSS fixes are used at ``t_s``, the epoch they are valid for, never at
``t_avail_s`` (the latency only matters to a real-time filter).

Accuracy (what the returned sigmas contain)
-------------------------------------------
Tilt: the accelerometer white noise over the window (measured from the data);
the a-priori accelerometer bias and misalignment (:class:`ImuPrior`): a bias B
tilts the level by B/g (:func:`level_error_from_bias`), 3 mg -> 3 mrad, which
is what the score shows for a MEMS part; the gyro drift over the propagation
(ground).  Heading: the GNSS velocity noise over the window (sigma_v / speed
per epoch, averaged), plus the track-vs-heading uncertainty (on the runway:
``ground_sideslip_sigma_rad``; in the air: sideslip plus crab from wind,
:func:`crab_angle_rad`).  Position and velocity: the GNSS sigmas.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from testbed import earth
from testbed.errors import InputError, check_times
from testbed.io.schema import DTHETA_COLS, DV_COLS
from testbed.nav.strapdown import Strapdown
from testbed.rotations import (dcm_from_quat, euler_from_quat, quat_from_euler, quat_mult,
                               quat_normalize, quat_rotate, rotvec_to_dcm, rotvec_to_quat,
                               wrap_pi_upper)

__all__ = ["Alignment", "AlignmentError", "DetectorThresholds", "ImuPrior", "InitState", "STATIC",
           "STEADY_FLIGHT", "align", "crab_angle_rad", "gnss_velocity_noise",
           "heading_from_gnss_track", "level_error_from_bias", "level_from_accel",
           "stationary_detector"]


class AlignmentError(InputError):
    """The streams do not allow the requested alignment (no static window, no motion, ...)."""


# ---------------------------------------------------------------------------
# 1. Leveling
# ---------------------------------------------------------------------------

def _level(f_b):
    """Roll and pitch [rad] of a body whose specific force is f_b (FRD, f ~ -g down)."""
    fx, fy, fz = f_b
    return math.atan2(-fy, -fz), math.atan2(fx, math.hypot(fy, fz))


def _level_sigma(roll, pitch, sig_f_b, g):
    """First-order (sigma_roll, sigma_pitch) [rad] from independent per-axis sigmas of f_b."""
    sx, sy, sz = sig_f_b
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    s_roll = math.sqrt((sz * sr) ** 2 + (sy * cr) ** 2) / (g * max(abs(cp), 1e-9))
    s_pitch = math.sqrt((sx * cp) ** 2 + sp * sp * ((sy * sr) ** 2 + (sz * cr) ** 2)) / g
    return np.array([s_roll, s_pitch])


def level_from_accel(dv_mps, dt_s):
    """Coarse leveling from the mean specific force over a window.

    Valid where the body is static or in steady unaccelerated flight, so that the
    mean specific force is the reaction to gravity, ``f_b = -C_bn g_n``.  For FRD
    body axes and ``C_nb = Rz(yaw) Ry(pitch) Rx(roll)`` that is
    ``f_b = g (sin(pitch), -sin(roll) cos(pitch), -cos(roll) cos(pitch))``, so::

        roll  = atan2(-f_y, -f_z)
        pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))

    (level: f = (0, 0, -g); nose up: f_x > 0; right wing down: f_y < 0.)  The
    level found is that of the sensed plumb line; the modelled gravity's north
    component (J2 deflection, up to 6.3e-6 rad, :func:`testbed.earth.gravity_j2_n`)
    is removed by :func:`align`, which knows the position and heading.

    Parameters
    ----------
    dv_mps : (n, 3) accelerometer increments of the window's rows [m/s] (row k over
        (t_{k-1}, t_k]; leave out a stream's row 0, which holds zeros)
    dt_s : the rows' interval lengths [s], scalar or (n,)

    Returns
    -------
    (roll_rad, pitch_rad, sigma_rad)
        ``sigma_rad = [sigma_roll, sigma_pitch]``: the 1-sigma error from the
        accelerometer noise over the window, from the measured per-axis scatter of
        the per-row specific force assuming white noise (sigma of the mean =
        std / sqrt(n); for a white VRW N [m/s/sqrt(s)] over T s this is
        N / (g sqrt(T))).  It does not contain the bias: an accelerometer bias B
        (or misalignment) tilts the result by B/g (:func:`level_error_from_bias`;
        3 mg -> 3 mrad), which no averaging removes and which is what the score
        will show for a MEMS IMU.
    """
    dv = np.asarray(dv_mps, float)
    if dv.ndim != 2 or dv.shape[1] != 3 or len(dv) < 2:
        raise ValueError(f"dv_mps must be (n >= 2, 3), got {dv.shape}")
    dt = np.broadcast_to(np.asarray(dt_s, float), (len(dv),))
    if not np.all(dt > 0):
        raise ValueError("dt_s must be > 0")
    f_mean = dv.sum(axis=0) / dt.sum()
    g = float(np.linalg.norm(f_mean))
    if g < 1.0:
        raise ValueError(f"mean specific force {g:.3f} m/s^2: not a static or level-flight window")
    roll, pitch = _level(f_mean)
    f_k = dv / dt[:, None]
    sig = f_k.std(axis=0, ddof=1) / math.sqrt(len(dv))
    return roll, pitch, _level_sigma(roll, pitch, sig, g)


def level_error_from_bias(bias_b_mps2, roll_rad, pitch_rad, g_mps2=earth.G0_MPS2):
    """First-order (d_roll, d_pitch) [rad] caused by an accelerometer bias in the leveling.

    From the derivatives of the leveling formulas at ``f_b = -C_bn g``::

        d_pitch = (B_x cos(pitch) + sin(pitch) (B_y sin(roll) + B_z cos(roll))) / g
        d_roll  = (B_z sin(roll) - B_y cos(roll)) / (g cos(pitch))

    Level body: ``d_pitch = B_x / g``, ``d_roll = -B_y / g``.  Exact to
    O((B/g)^2) (1e-7 rad for 1 mg).  A misalignment of the accelerometer triad
    acts the same way with B = M f.
    """
    bx, by, bz = np.asarray(bias_b_mps2, float)
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
    return (bz * sr - by * cr) / (g_mps2 * cp), (bx * cp + sp * (by * sr + bz * cr)) / g_mps2


# ---------------------------------------------------------------------------
# 2. Heading from the GNSS track
# ---------------------------------------------------------------------------

#: a receiver's user-equivalent range error [m, 1-sigma] for position sigmas from its DOPs
#: where it reports no accuracy (single-frequency, open sky: sigma_h = HDOP x 3 m / sqrt(2)
#: per axis, as the "single" preset's 2.9 m at HDOP 1.2)
DEFAULT_UERE_M = 3.0
#: position 1-sigma [m] (N, E, D) of a fix that reports neither accuracy nor DOPs
DEFAULT_GNSS_SIGMA_NED_M = (2.5, 2.5, 5.0)


def gnss_sigma_ned(gnss) -> tuple[np.ndarray, str]:
    """Position 1-sigma per fix (n, 3) [m] N, E, D, and where it came from.

    The receiver's ``sigma_*_m`` where finite; else from ``hdop``/``vdop`` times
    :data:`DEFAULT_UERE_M`; else :data:`DEFAULT_GNSS_SIGMA_NED_M`.  Never NaN: a stream
    without accuracy columns must not put NaN into an alignment or a covariance.  The
    source is "receiver", "dop", "default" or a "+"-joined mix."""
    n = len(gnss)
    cols = ("sigma_n_m", "sigma_e_m", "sigma_d_m")
    sig = np.stack([gnss[c].to_numpy(float) if c in gnss else np.full(n, np.nan) for c in cols],
                   axis=1)
    sig = np.where(sig > 0.0, sig, np.nan)
    used = set()
    if np.isfinite(sig).all():
        return sig, "receiver"
    if np.isfinite(sig).any():
        used.add("receiver")
    hd = gnss["hdop"].to_numpy(float) if "hdop" in gnss else np.full(n, np.nan)
    vd = gnss["vdop"].to_numpy(float) if "vdop" in gnss else np.full(n, np.nan)
    dop = np.stack([hd * DEFAULT_UERE_M / math.sqrt(2.0)] * 2 + [vd * DEFAULT_UERE_M], axis=1)
    dop = np.where(dop > 0.0, dop, np.nan)
    miss = ~np.isfinite(sig)
    if (miss & np.isfinite(dop)).any():
        used.add("dop")
    sig = np.where(miss, dop, sig)
    miss = ~np.isfinite(sig)
    if miss.any():
        used.add("default")
        sig = np.where(miss, np.asarray(DEFAULT_GNSS_SIGMA_NED_M, float), sig)
    return sig, "+".join(sorted(used))


def _gnss_arrays(gnss, t_min_s=-np.inf):
    """Valid fixes (fix_type > 0, finite) with t_s >= t_min_s as a dict of arrays."""
    t = gnss["t_s"].to_numpy(float)
    cols = ["lat_rad", "lon_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]
    missing = [c for c in ["t_s"] + cols if c not in gnss]
    if missing:
        raise InputError(f"gnss: missing columns {missing}")
    a = {c: gnss[c].to_numpy(float) for c in cols}
    ok = np.isfinite(t) & (t >= t_min_s)
    for c in cols:
        ok &= np.isfinite(a[c])
    if "fix_type" in gnss:
        ok &= gnss["fix_type"].to_numpy() > 0
    out = {c: a[c][ok] for c in cols}
    out["t_s"] = t[ok]
    sig, _ = gnss_sigma_ned(gnss)
    for i, c in enumerate(("sigma_n_m", "sigma_e_m", "sigma_d_m")):
        out[c] = sig[ok, i]
    out["v_n"] = np.stack([out["vn_mps"], out["ve_mps"], out["vd_mps"]], axis=1)
    out["speed"] = np.hypot(out["vn_mps"], out["ve_mps"])
    out["track"] = np.arctan2(out["ve_mps"], out["vn_mps"])
    return out


def gnss_velocity_noise(gnss):
    """Per-axis 1-sigma white noise of the GNSS velocity (N, E, D) [m/s], from the stream.

    The second difference of three consecutive, equally spaced epochs,
    ``v_{k+1} - 2 v_k + v_{k-1}``, has variance 6 sigma^2 for white noise, while a
    smooth motion contributes only jerk * dt^2 (mm/s at 5 Hz); the robust scale
    (1.4826 MAD) ignores the manoeuvre onsets and glitches.  Receivers that smooth
    their Doppler velocity make successive errors correlated, and this underestimates.
    """
    g = _gnss_arrays(gnss)
    t, v = g["t_s"], g["v_n"]
    if len(t) < 12:
        raise AlignmentError(f"gnss: {len(t)} valid fixes, need at least 12 to estimate the velocity noise")
    dt = np.diff(t)
    h = np.median(dt)
    even = (np.abs(dt[1:] - h) < 0.1 * h) & (np.abs(dt[:-1] - h) < 0.1 * h)
    d2 = (v[2:] - 2.0 * v[1:-1] + v[:-2])[even]
    if len(d2) < 10:
        raise AlignmentError("gnss: fewer than 10 evenly spaced epoch triples to estimate the velocity noise")
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(6.0)


def _cross_track_sigma(track, vel_sigma):
    """1-sigma of the velocity component across the track [m/s]."""
    return np.hypot(vel_sigma[0] * np.sin(track), vel_sigma[1] * np.cos(track))


def heading_from_gnss_track(gnss, t_s, min_speed_mps=10.0, vel_sigma_mps=None):
    """Heading from the GNSS velocity, ``atan2(v_e, v_n)``, once moving.

    Parameters
    ----------
    gnss : GNSS stream (t_s, vn_mps, ve_mps, ...); fixes used at their validity epoch ``t_s``
    t_s : time(s) wanted [s], scalar or array; each is matched to the nearest valid epoch
        within half the median epoch spacing
    min_speed_mps : below this horizontal speed the result is NaN
    vel_sigma_mps : per-axis (N, E, D) white velocity noise [m/s]; None: estimated from the
        stream (:func:`gnss_velocity_noise`)

    Returns
    -------
    (heading_rad, sigma_rad)
        Track in (-pi, pi] and its 1-sigma from the velocity noise, sigma_cross / speed with
        sigma_cross the velocity noise across the track (0.05 m/s at 20 m/s: 2.5 mrad); NaN
        where there is no fix or the speed is below ``min_speed_mps``.  Scalars for a scalar
        ``t_s``.

    Track is not heading
    --------------------
    The track is the direction of the ground velocity; the heading is that of the body x
    axis.  They differ by the sideslip and, in the air, by the crab that holds the track
    against a crosswind: with airspeed V along the heading and a wind w_x along / w_y
    across it, ``track - heading = atan2(w_y, V + w_x)`` (:func:`crab_angle_rad`), about
    w_y / V: 5 m/s of crosswind at 40 m/s leaves 7.1 deg, far beyond the velocity-noise
    sigma returned here.  On a runway the wheels hold the track to the heading (tyre slip,
    a fraction of a degree); in the air, without wind knowledge, add a crab sigma of
    sigma_wind / V.
    """
    g = _gnss_arrays(gnss)
    vs = gnss_velocity_noise(gnss) if vel_sigma_mps is None else np.broadcast_to(
        np.asarray(vel_sigma_mps, float), (3,))
    scalar = np.ndim(t_s) == 0
    tq = np.atleast_1d(np.asarray(t_s, float))
    tg = g["t_s"]
    if len(tg) == 0:
        out = np.full(tq.shape, np.nan)
        return (float(out[0]), float(out[0])) if scalar else (out, out.copy())
    tol = 0.5 * (np.median(np.diff(tg)) if len(tg) > 1 else 1.0)
    j = np.searchsorted(tg, tq)
    jl, jr = np.clip(j - 1, 0, len(tg) - 1), np.clip(j, 0, len(tg) - 1)
    j = np.where(np.abs(tg[jl] - tq) <= np.abs(tg[jr] - tq), jl, jr)
    ok = (np.abs(tg[j] - tq) <= tol) & (g["speed"][j] >= min_speed_mps)
    psi = np.where(ok, g["track"][j], np.nan)
    sig = np.where(ok, _cross_track_sigma(g["track"][j], vs) / np.maximum(g["speed"][j], 1e-9), np.nan)
    if scalar:
        return float(psi[0]), float(sig[0])
    return psi, sig


def crab_angle_rad(crosswind_mps, airspeed_mps, headwind_mps=0.0):
    """Track minus heading [rad] for a wind ``crosswind_mps`` across the heading (from the left,
    i.e. blowing towards the right wing, positive) and ``headwind_mps`` against it, at a true
    airspeed along the body x axis: ``atan2(w_cross, V - w_head)``.  The error a track-derived
    heading is left with (sideslip aside)."""
    return np.arctan2(crosswind_mps, np.asarray(airspeed_mps, float) - headwind_mps)


# ---------------------------------------------------------------------------
# 3. Stationary (and steady-flight) detection
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class DetectorThresholds:
    """Thresholds of :func:`stationary_detector`, per window (SI).

    A window is quiet when all hold:

    * ``| |w_mean| - Omega_ie | <= gyro_norm_radps``  (the mean rate is Earth rate, up to
      the gyro bias, which this must allow for: uncalibrated MEMS parts have 0.2-1 deg/s)
    * ``| |f_mean| - g | <= accel_norm_mps2``  (the mean specific force is gravity, up to
      the accelerometer bias)
    * the scatter (std, largest axis) of the ``sub_s`` block means of rate and specific
      force within the window is below ``gyro_std_radps`` / ``accel_std_mps2``.  Block
      means make the test independent of the sample rate: white noise of density N
      scatters by N / sqrt(sub_s) (industrial MEMS at 0.05 s: 4.5e-4 rad/s, 2.8e-3 m/s^2;
      consumer: 1.2e-3 rad/s, 1.0e-2 m/s^2), and engine vibration above 1 / (2 sub_s) is
      averaged out;

    and consecutive quiet windows belong to one interval while their means stay within
    ``gyro_step_radps`` / ``accel_step_mps2`` of the interval's running mean (a new
    interval starts otherwise).  The step test is what ends a static interval at the
    onset of a smooth, rotation-free acceleration (a takeoff run), which the per-window
    tests only see as |f| - g ~ a^2 / (2 g) (0.1 m/s^2 for 1.4 m/s^2): a constant
    acceleration at constant attitude is, to an IMU, a tilt.
    """
    gyro_norm_radps: float
    accel_norm_mps2: float
    gyro_std_radps: float
    accel_std_mps2: float
    gyro_step_radps: float
    accel_step_mps2: float
    sub_s: float = 0.05


#: At rest: covers MEMS gyro biases up to ~1 deg/s, accelerometer biases up to ~10 mg, and
#: consumer-grade noise with a margin of 3; any taxiing, engine run-up rocking or handling exceeds it.
STATIC = DetectorThresholds(gyro_norm_radps=0.02, accel_norm_mps2=0.1, gyro_std_radps=0.003,
                            accel_std_mps2=0.03, gyro_step_radps=0.002, accel_step_mps2=0.03)
#: Steady straight flight (5 s windows): no turn (a rate-one turn is 0.052 rad/s), no pull-up,
#: light turbulence and autopilot pitch oscillations allowed.
STEADY_FLIGHT = DetectorThresholds(gyro_norm_radps=0.025, accel_norm_mps2=0.4, gyro_std_radps=0.02,
                                   accel_std_mps2=0.5, gyro_step_radps=0.01, accel_step_mps2=0.3)


def _imu_arrays(imu):
    missing = [c for c in ["t_s"] + DTHETA_COLS + DV_COLS if c not in imu]
    if missing:
        raise InputError(f"imu: missing columns {missing}")
    t = imu["t_s"].to_numpy(float)
    check_times(t, "imu", min_rows=3)
    return t, imu[DTHETA_COLS].to_numpy(float), imu[DV_COLS].to_numpy(float)


def _quiet_intervals(t, dth, dv, first_row, window_s, th: DetectorThresholds, g_mps2,
                     min_duration_s):
    """Core of :func:`stationary_detector` on arrays; rows first_row.. are used."""
    rows = np.arange(max(first_row, 1), len(t))
    dts = np.diff(t)[rows - 1]
    h = float(np.median(dts))
    m = max(1, int(round(window_s / h)))
    sub = max(1, int(round(th.sub_s / h)))
    m = max(m // sub, 4) * sub
    nw = len(rows) // m
    if nw == 0:
        return np.zeros((0, 2))
    r = rows[: nw * m]
    dtw = dts[: nw * m].reshape(nw, m // sub, sub)
    W = dth[r].reshape(nw, m // sub, sub, 3)
    A = dv[r].reshape(nw, m // sub, sub, 3)
    T = dtw.sum(axis=(1, 2))
    w_mean = W.sum(axis=(1, 2)) / T[:, None]
    f_mean = A.sum(axis=(1, 2)) / T[:, None]
    Tb = dtw.sum(axis=2)[..., None]
    w_std = (W.sum(axis=2) / Tb).std(axis=1, ddof=1).max(axis=1)
    f_std = (A.sum(axis=2) / Tb).std(axis=1, ddof=1).max(axis=1)
    t0 = t[r[::m] - 1]
    t1 = t[r[m - 1::m]]
    quiet = ((np.abs(np.linalg.norm(w_mean, axis=1) - earth.OMEGA_IE_RADPS) <= th.gyro_norm_radps)
             & (np.abs(np.linalg.norm(f_mean, axis=1) - g_mps2) <= th.accel_norm_mps2)
             & (w_std <= th.gyro_std_radps) & (f_std <= th.accel_std_mps2)
             & (t1 - t0 <= 1.5 * m * h))           # no gap in the stream
    out = []
    start, f_ref, w_ref = None, np.zeros(3), np.zeros(3)    # current interval: first window, means
    for j in range(nw):
        if quiet[j] and start is not None:
            if (np.linalg.norm(f_mean[j] - f_ref) > th.accel_step_mps2
                    or np.linalg.norm(w_mean[j] - w_ref) > th.gyro_step_radps):
                out.append((t0[start], t1[j - 1]))
                start = None
            else:
                k = j - start + 1
                f_ref = f_ref + (f_mean[j] - f_ref) / k
                w_ref = w_ref + (w_mean[j] - w_ref) / k
        if quiet[j] and start is None:
            start, f_ref, w_ref = j, f_mean[j].copy(), w_mean[j].copy()
        elif not quiet[j] and start is not None:
            out.append((t0[start], t1[j - 1]))
            start = None
    if start is not None:
        out.append((t0[start], t1[nw - 1]))
    iv = np.array(out, float).reshape(-1, 2)
    return iv[iv[:, 1] - iv[:, 0] >= min_duration_s - 1e-9]


def stationary_detector(imu, window_s=1.0, thresholds: DetectorThresholds = STATIC,
                        g_mps2=None, min_duration_s=0.0, t_start_s=None):
    """Intervals where the IMU is static: gyro norm near Earth rate, |f| near g, low variance.

    The stream is cut into consecutive windows of ``window_s`` (a whole number of
    ``thresholds.sub_s`` blocks, at least 4); the tests and their default values are those
    of :class:`DetectorThresholds` / :data:`STATIC`.  An interval's edges are window
    edges, so they lie within one window of the true start and stop of the motion (the
    window holding a motion onset fails the scatter test).  Pass
    ``thresholds=STEADY_FLIGHT`` (and a longer window) to find steady straight flight.

    Parameters
    ----------
    imu : IMU stream (t_s, dth*_rad, dv*_mps); row k holds the increments over (t_{k-1}, t_k]
    window_s : window length [s]
    thresholds : :class:`DetectorThresholds`
    g_mps2 : local gravity magnitude [m/s^2]; None: standard gravity, earth.G0_MPS2 (the
        latitude spread, 9.78-9.83, then uses up to 0.026 of ``accel_norm_mps2``;
        :func:`align` passes the J2 value at the GNSS position)
    min_duration_s : shorter intervals are dropped
    t_start_s : rows before this time are ignored

    Returns
    -------
    ndarray (m, 2)
        ``[t_start_s, t_end_s]`` of each static interval, in time order.
    """
    t, dth, dv = _imu_arrays(imu)
    first = 1 if t_start_s is None else int(np.searchsorted(t, t_start_s, side="left")) + 1
    return _quiet_intervals(t, dth, dv, first, window_s, thresholds,
                            earth.G0_MPS2 if g_mps2 is None else float(g_mps2), min_duration_s)


# ---------------------------------------------------------------------------
# 4. Alignment
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ImuPrior:
    """A-priori IMU figures that the data of an alignment window cannot reveal (SI, 1-sigma
    per axis).  The defaults (zeros) make the returned sigmas count only what is measured.

    accel_bias_mps2 : total accelerometer bias (repeatable + turn-on + in-run); tilts the level by B/g
    accel_misalignment_rad : accelerometer triad misalignment; tilts the level by the same angle
    gyro_bias_instability_radps : in-run gyro bias wander (Gauss-Markov sigma) that the static
        window's bias estimate goes stale by
    gyro_bias_tau_s : its correlation time
    gyro_scale_misalignment : gyro scale-factor and misalignment error (dimensionless): the
        attitude error per radian rotated during the propagation
    gyro_bias_radps : total gyro bias (repeatable + turn-on + in-run) before any estimate,
        the navigator's initial uncertainty where no static window measured it
    accel_scale_misalignment : accelerometer scale-factor and misalignment (dimensionless)
    gyro_arw_rad_per_sqrt_s : gyro angle random walk [rad/sqrt(s)] (= rate noise density)
    accel_vrw_mps_per_sqrt_s : accelerometer velocity random walk [m/s/sqrt(s)]
    accel_bias_instability_mps2 : accelerometer in-run bias wander (1-sigma) [m/s^2]
    """
    accel_bias_mps2: float = 0.0
    accel_misalignment_rad: float = 0.0
    gyro_bias_instability_radps: float = 0.0
    gyro_bias_tau_s: float = 100.0
    gyro_scale_misalignment: float = 0.0
    gyro_bias_radps: float = 0.0
    accel_scale_misalignment: float = 0.0
    gyro_arw_rad_per_sqrt_s: float = 0.0
    accel_vrw_mps_per_sqrt_s: float = 0.0
    accel_bias_instability_mps2: float = 0.0

    @classmethod
    def from_grade(cls, grade) -> "ImuPrior":
        """From a :class:`testbed.sensors.grades.Grade` (read by attribute; no import here)."""
        a, gy = grade.accel, grade.gyro

        def inrun(s):
            return s.gm_sigma if s.bias_model == "gauss-markov" else s.bias_instability
        return cls(accel_bias_mps2=math.sqrt(a.bias_fixed ** 2 + a.bias_rtr ** 2 + inrun(a) ** 2),
                   accel_misalignment_rad=a.misalignment,
                   gyro_bias_instability_radps=inrun(gy), gyro_bias_tau_s=gy.bias_tau_s,
                   gyro_scale_misalignment=math.hypot(gy.scale_factor, gy.misalignment),
                   gyro_bias_radps=math.sqrt(gy.bias_fixed ** 2 + gy.bias_rtr ** 2 + inrun(gy) ** 2),
                   accel_scale_misalignment=math.hypot(a.scale_factor, a.misalignment),
                   gyro_arw_rad_per_sqrt_s=gy.random_walk, accel_vrw_mps_per_sqrt_s=a.random_walk,
                   accel_bias_instability_mps2=inrun(a))


@dataclass
class InitState:
    """The navigator's start: the state at IMU row ``row`` and its 1-sigma.

    A navigator continues from IMU row ``row + 1`` (:meth:`strapdown`).  Sigmas are
    1-sigma: ``sigma_rpy_rad`` of the Euler roll, pitch, yaw; ``sigma_v_n_mps`` and
    ``sigma_pos_ned_m`` per NED axis.  An :class:`Alignment` is one (with how it was found);
    a test or a log's own solution gives one directly.
    """
    row: int
    lat_rad: float
    lon_rad: float
    alt_m: float
    v_n_mps: np.ndarray
    q_nb: np.ndarray
    sigma_rpy_rad: np.ndarray
    sigma_v_n_mps: np.ndarray
    sigma_pos_ned_m: np.ndarray
    #: the level came from this IMU's accelerometers (so its tilt error is their bias seen
    #: from the horizontal); False when the attitude was given (a log's own solution)
    level_from_accelerometers: bool = True

    @property
    def euler_rad(self):
        """(roll, pitch, yaw) [rad] of q_nb."""
        return tuple(float(x) for x in euler_from_quat(self.q_nb))

    def strapdown(self, gravity: str = "j2", baro_gains=None) -> Strapdown:
        """A :class:`~testbed.nav.strapdown.Strapdown` started at this state (feed it the IMU
        rows from ``row`` on, row ``row`` being the block's current epoch; an
        :class:`Alignment`'s ``gyro_bias_b_radps * dt``, if set, is subtracted from the gyro
        increments by the caller)."""
        return Strapdown(self.lat_rad, self.lon_rad, self.alt_m, self.v_n_mps, self.q_nb,
                         gravity=gravity, baro_gains=baro_gains)


@dataclass(kw_only=True)
class Alignment(InitState):
    """An initial navigation state (:class:`InitState`), its predicted accuracy and how it
    was obtained.

    The state is at ``t_s`` = ``imu_t_s[row]`` (``imu_index``).  ``sigma_breakdown`` names
    the contributions to the sigmas (rad, per roll/pitch or yaw).
    """
    t_s: float
    mode: str
    method: str
    level_window_s: tuple
    heading_window_s: tuple
    gyro_bias_b_radps: np.ndarray | None = None
    baro_offset_m: float | None = None
    sigma_breakdown: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def imu_index(self) -> int:
        """The IMU row of the state (= ``row``)."""
        return self.row


def _gravity_n(lat, alt, gravity):
    if gravity == "j2":
        return earth.gravity_j2_n(lat, alt)
    if gravity == "normal":
        return earth.normal_gravity_n(lat, alt)
    raise ValueError(f"gravity model '{gravity}' unknown (allowed: j2, normal)")


def _tilt_to(q_nb, f_b, f_n, yaw_rad, n_iter=8):
    """q_nb with Euler yaw ``yaw_rad`` whose C_nb turns f_b onto the direction of f_n.

    Each pass applies the smallest n-frame rotation taking C_nb f_b onto f_n, then resets
    the Euler yaw; the coupling between the two is |f_n horizontal| / |f_n|, so a few passes
    converge to rounding."""
    h = np.asarray(f_n, float) / np.linalg.norm(f_n)
    r, p, _ = euler_from_quat(q_nb)
    q = quat_from_euler(r, p, yaw_rad)
    for _ in range(n_iter):
        u = quat_rotate(q, f_b)
        u = u / np.linalg.norm(u)
        ax = np.cross(u, h)
        s = np.linalg.norm(ax)
        if s < 1e-15:
            break
        q = quat_normalize(quat_mult(rotvec_to_quat(ax / s * math.atan2(s, float(u @ h))), q))
        r, p, _ = euler_from_quat(q)
        q = quat_from_euler(r, p, yaw_rad)
    return np.asarray(q, float)


def _nearest_row(t, te):
    i = int(np.clip(np.searchsorted(t, te), 1, len(t) - 1))
    return i - 1 if abs(t[i - 1] - te) <= abs(t[i] - te) else i


def _gnss_state(g, j, t_target, q_nb, w_nb_b, lever_b):
    """IMU position/velocity from GNSS fix j: lever arm removed, moved to t_target (< 1 IMU step)."""
    lat, lon, alt = g["lat_rad"][j], g["lon_rad"][j], g["alt_m"][j]
    v = g["v_n"][j].copy()
    lever = np.asarray(lever_b, float)
    C = dcm_from_quat(q_nb)
    dr = -(C @ lever)
    v = v - C @ np.cross(w_nb_b, lever)
    dr = dr + v * (t_target - g["t_s"][j])
    R_N, R_E = earth.radii(lat)
    return (float(lat + dr[0] / (R_N + alt)), float(lon + dr[1] / ((R_E + alt) * math.cos(lat))),
            float(alt - dr[2]), v)


def _baro_offset(baro, gnss_t, gnss_alt, t0, t1):
    if baro is None:
        return None
    tb = baro["t_s"].to_numpy(float)
    hb = baro["baro_alt_m"].to_numpy(float)
    kb = (tb >= t0) & (tb <= t1) & np.isfinite(hb)
    kg = (gnss_t >= t0) & (gnss_t <= t1)
    if not kb.any() or not kg.any():
        return None
    return float(np.mean(gnss_alt[kg]) - np.mean(hb[kb]))


def align(imu, gnss, baro=None, mode: str = "ground", t_align_s=None, *,
          prior: ImuPrior = ImuPrior(), window_s: float | None = None, min_static_s: float = 30.0,
          max_static_s: float = 120.0, min_speed_mps: float = 10.0, heading_window_s: float = 10.0,
          min_heading_s: float = 2.0, max_rate_radps: float = 0.02, level_window_s: float = 30.0,
          max_track_change_rad: float = 0.05, vel_sigma_mps=None, ground_sideslip_sigma_rad=0.003,
          air_sideslip_sigma_rad=0.03, wind_sigma_mps=10.0, gnss_lever_arm_b_m=(0.0, 0.0, 0.0),
          gravity: str = "j2", initial_q_nb=None, initial_heading_rad=None,
          initial_sigma_rpy_rad=None, position=None, static_thresholds: DetectorThresholds = STATIC,
          steady_thresholds: DetectorThresholds = STEADY_FLIGHT) -> Alignment:
    """Initial attitude, velocity and position from the IMU and GNSS streams.

    See the module docstring for the two procedures.

    Parameters
    ----------
    imu, gnss : the streams (:data:`testbed.io.schema.IMU_COLS`, :data:`~testbed.io.schema.GNSS_COLS`)
    baro : optional baro stream (t_s, baro_alt_m): ``baro_offset_m`` = GNSS height - baro
        altitude over the level window, for a baro-aided vertical channel
    mode : "ground" (static on the ground, then a takeoff run) or "air" (in flight)
    t_align_s : the navigator's start: data before it are not used (None: the streams' start)
    prior : :class:`ImuPrior`, a-priori sensor figures for the sigmas
    window_s : detector window [s]; None: 1 s (ground), 5 s (air)
    min_static_s, max_static_s : ground: the static interval must last at least min_static_s;
        the last max_static_s of it are used (minus one detector window at each end)
    min_speed_mps : heading epochs need this GNSS ground speed
    heading_window_s, min_heading_s : ground: the heading window is the first run of at least
        min_heading_s of steady motion (GNSS speed >= min_speed_mps, bias-compensated body rate
        below max_rate_radps) after the level epoch, cut to heading_window_s
    level_window_s, max_track_change_rad : air: the window length and its straightness limit
    vel_sigma_mps : GNSS velocity noise (N, E, D); None: estimated (:func:`gnss_velocity_noise`)
    ground_sideslip_sigma_rad : track-vs-heading sigma while rolling on wheels
    air_sideslip_sigma_rad, wind_sigma_mps : in the air: sideslip sigma and the horizontal wind
        uncertainty whose crab, wind / speed, adds to it
    gnss_lever_arm_b_m : GNSS antenna position from the IMU, body FRD [m]
    gravity : "j2" or "normal", as the navigator's
    initial_q_nb, initial_heading_rad, initial_sigma_rpy_rad, position : ``mode="in-motion"``
        only (:func:`_align_in_motion`): the attitude (q_nb, scalar first) or only the heading
        [rad] given by the user or taken from the log's own solution, their 1-sigma (roll,
        pitch, yaw) [rad], and (lat_rad, lon_rad, alt_m) where there is no GNSS fix
    static_thresholds, steady_thresholds : the quiet-window tests of the ground alignment's
        static interval and of the air alignment's steady straight window
        (:class:`DetectorThresholds`; default :data:`STATIC`, :data:`STEADY_FLIGHT`), e.g.
        a wider |f| - g test for motors idling before take-off

    Raises
    ------
    AlignmentError
        When the streams hold no usable window (the message says which condition failed).
    """
    if mode not in ("ground", "air", "in-motion"):
        raise ValueError(f"mode '{mode}' unknown (allowed: ground, air, in-motion)")
    t, dth, dv = _imu_arrays(imu)
    t_min = t[0] if t_align_s is None else float(t_align_s)
    g = _gnss_arrays(gnss, t_min)
    if mode == "in-motion":
        return _align_in_motion(t, dth, dv, g, t_min, window_s or 2.0, min_speed_mps,
                                initial_q_nb, initial_heading_rad, initial_sigma_rpy_rad, position,
                                prior=prior, lever=gnss_lever_arm_b_m,
                                vs=np.broadcast_to(np.asarray(0.3 if vel_sigma_mps is None else vel_sigma_mps,
                                                              float), (3,)).copy(),
                                gravity=gravity, baro=baro)
    if len(g["t_s"]) < 12:
        raise AlignmentError(f"gnss: {len(g['t_s'])} valid fixes after t = {t_min:g} s; need at least 12")
    vs = (gnss_velocity_noise(gnss) if vel_sigma_mps is None
          else np.broadcast_to(np.asarray(vel_sigma_mps, float), (3,)).copy())
    lat_ref, alt_ref = g["lat_rad"][0], g["alt_m"][0]
    g_n_ref = _gravity_n(lat_ref, alt_ref, gravity)
    g_mag = float(np.linalg.norm(g_n_ref))
    first_row = int(np.searchsorted(t, t_min, side="left")) + 1
    kw = dict(prior=prior, vs=vs, lever=gnss_lever_arm_b_m, gravity=gravity, baro=baro)
    if mode == "ground":
        return _align_ground(t, dth, dv, g, first_row, g_mag, window_s or 1.0, min_static_s,
                             max_static_s, min_speed_mps, heading_window_s, min_heading_s,
                             max_rate_radps, ground_sideslip_sigma_rad, air_sideslip_sigma_rad,
                             wind_sigma_mps, static=static_thresholds, **kw)
    return _align_air(t, dth, dv, g, first_row, g_mag, window_s or 5.0, level_window_s,
                      min_speed_mps, max_track_change_rad, air_sideslip_sigma_rad, wind_sigma_mps,
                      steady=steady_thresholds, **kw)


def _widened(th: DetectorThresholds, prior: ImuPrior, g_mag: float,
             window_s: float) -> DetectorThresholds:
    """The mean-rate and |f| - g tests widened by the prior's 3-sigma gyro-bias norm and
    accelerometer bias plus scale-factor error on g (an uncalibrated book-mems part: 1.9 deg/s
    and 0.3 m/s^2): those tests cannot tell a sensor error from motion, the scatter and step
    tests and the GNSS can."""
    k = 3.0 * math.sqrt(3.0)
    # the scatter of sub_s block means of white rate noise is arw / sqrt(sub_s); allow 3 x
    # (book-mems: 0.004 rad/s, above the consumer-grade default)
    std = max(th.gyro_std_radps, 3.0 * prior.gyro_arw_rad_per_sqrt_s / math.sqrt(th.sub_s))
    # a window mean against the interval's running mean: 3-sigma of the norm of three axes'
    # white-noise means over window_s
    step = max(th.gyro_step_radps, k * prior.gyro_arw_rad_per_sqrt_s / math.sqrt(window_s))
    # the accelerometer likewise, and its step also by the in-run bias wander over an
    # interval (book-mems: 4 mg, more than the 0.03 m/s^2 default step)
    a_std = max(th.accel_std_mps2, 3.0 * prior.accel_vrw_mps_per_sqrt_s / math.sqrt(th.sub_s))
    a_step = (max(th.accel_step_mps2, k * prior.accel_vrw_mps_per_sqrt_s / math.sqrt(window_s))
              + 3.0 * prior.accel_bias_instability_mps2)
    return replace(th, gyro_std_radps=std, gyro_step_radps=step, accel_std_mps2=a_std,
                   accel_step_mps2=a_step,
                   gyro_norm_radps=th.gyro_norm_radps + k * prior.gyro_bias_radps,
                   accel_norm_mps2=th.accel_norm_mps2 + k * prior.accel_bias_mps2
                   + 3.0 * prior.accel_scale_misalignment * g_mag)


def _tilt_prior(prior, g_mag):
    return math.hypot(prior.accel_bias_mps2 / g_mag, prior.accel_misalignment_rad)


def _align_ground(t, dth, dv, g, first_row, g_mag, window_s, min_static_s, max_static_s,
                  min_speed, heading_window_s, min_heading_s, max_rate, ground_slip, air_slip,
                  wind_sigma, *, prior, vs, lever, gravity, baro, static=STATIC):
    # --- 1. first static interval (IMU quiet, GNSS at rest) ---------------------------
    # at rest the mean rate is Earth rate plus the unknown gyro bias: widen that test by the
    # prior's 3-sigma bias norm (book-mems: 1.9 deg/s); the scatter and step tests and the
    # GNSS speed still tell rest from motion
    th = _widened(static, prior, g_mag, window_s)
    iv = _quiet_intervals(t, dth, dv, first_row, window_s, th, g_mag, min_static_s + 2 * window_s)
    static_speed = max(0.5, 5.0 * float(np.hypot(vs[0], vs[1])))
    chosen = None
    for t0, t1 in iv:
        k = (g["t_s"] >= t0) & (g["t_s"] <= t1)
        if k.sum() >= 2 and np.all(g["speed"][k] < static_speed):
            chosen = (t0, t1)
            break
    if chosen is None:
        found = ", ".join(f"[{a:.1f}, {b:.1f}]" for a, b in
                          _quiet_intervals(t, dth, dv, first_row, window_s, static, g_mag, 0.0)[:5])
        raise AlignmentError(
            f"ground alignment: no static interval of at least {min_static_s:g} s with the GNSS at "
            f"rest after t = {t[first_row - 1]:g} s (static intervals found: {found or 'none'}); "
            f"for an in-flight start use mode='air'")
    w1 = chosen[1] - window_s
    w0 = max(chosen[0] + window_s, w1 - max_static_s)
    i0 = int(np.searchsorted(t, w0, side="left"))            # window rows i0+1 .. iL
    iL = int(np.searchsorted(t, w1, side="right")) - 1
    rows = slice(i0 + 1, iL + 1)
    dts = np.diff(t)[i0:iL]
    T_w = float(dts.sum())
    f_mean = dv[rows].sum(axis=0) / T_w
    w_mean = dth[rows].sum(axis=0) / T_w
    roll, pitch, sig_level = level_from_accel(dv[rows], dts)
    w_k = dth[rows] / dts[:, None]
    sig_wmean = w_k.std(axis=0, ddof=1) / math.sqrt(len(dts))
    arw = float(np.mean(w_k.std(axis=0, ddof=1)) * math.sqrt(np.median(dts)))   # rad/sqrt(s)
    ks = (g["t_s"] >= chosen[0]) & (g["t_s"] <= chosen[1])
    lat0, lon0, alt0 = (float(np.mean(g[c][ks])) for c in ("lat_rad", "lon_rad", "alt_m"))
    g_n0 = _gravity_n(lat0, alt0, gravity)
    w_ie0 = earth.earth_rate_n(lat0)
    tL = float(t[iL])

    # --- 2. heading window: first steady run at speed after the level epoch -------------
    def bias_for(q):
        return w_mean - dcm_from_quat(q).T @ w_ie0

    jm = np.flatnonzero((g["t_s"] > tL) & (g["speed"] >= min_speed))
    if len(jm) == 0:
        raise AlignmentError(f"ground alignment: the GNSS speed never reaches {min_speed:g} m/s "
                             f"after the level epoch t = {tL:.2f} s")
    q_guess = quat_from_euler(roll, pitch, g["track"][jm[0]])
    b0 = bias_for(q_guess)
    cum = np.vstack([np.zeros(3), np.cumsum(dth[1:] - b0 * np.diff(t)[:, None], axis=0)])
    tg = g["t_s"]
    th_g = np.stack([np.interp(tg, t, cum[:, a]) for a in range(3)], axis=1)
    rate = np.full(len(tg), np.inf)
    rate[1:] = np.linalg.norm(np.diff(th_g, axis=0), axis=1) / np.diff(tg)
    gap = np.r_[False, np.diff(tg) > 1.5 * np.median(np.diff(tg))]
    good = (tg > tL) & (g["speed"] >= min_speed) & (rate <= max_rate) & ~gap & (tg <= t[-1])
    run = None
    j = jm[0]
    while j < len(tg):
        if not good[j]:
            j += 1
            continue
        k = j
        while k + 1 < len(tg) and good[k + 1] and tg[k + 1] - tg[j] <= heading_window_s + 1e-9:
            k += 1
        if tg[k] - tg[j] >= min_heading_s - 1e-9:
            run = (j, k)
            break
        j = k + 1
    if run is None:
        raise AlignmentError(f"ground alignment: no steady stretch of {min_heading_s:g} s at "
                             f">= {min_speed:g} m/s with body rate <= {max_rate:g} rad/s after "
                             f"t = {tL:.2f} s")
    jh = np.arange(run[0], run[1] + 1)
    iA = _nearest_row(t, tg[jh[-1]])
    sig_c = _cross_track_sigma(g["track"][jh], vs)
    wts = (g["speed"][jh] / sig_c) ** 2

    # --- 3. propagate from the level epoch, fold the heading offset back, repeat -----------
    psi0 = float(g["track"][jm[0]])
    tb = t[iL:iA + 1]
    dtb = np.diff(tb)
    for n_pass in range(1, 9):
        q0 = _tilt_to(quat_from_euler(roll, pitch, psi0), f_mean, -g_n0, psi0)
        b = bias_for(q0)
        dth_c = dth[iL:iA + 1].copy()
        dth_c[1:] -= b * dtb[:, None]
        sol = Strapdown(lat0, lon0, alt0, np.zeros(3), q0, gravity=gravity).run(tb, dth_c, dv[iL:iA + 1])
        yaw = np.unwrap(euler_from_quat(sol.q_nb)[2])
        d = wrap_pi_upper(g["track"][jh] - np.interp(tg[jh], tb, yaw))
        dpsi = float(np.sum(wts * d) / np.sum(wts))
        if abs(dpsi) < 1e-10:
            break
        psi0 = float(wrap_pi_upper(psi0 + dpsi))
    q_A = sol.q_nb[-1] / np.linalg.norm(sol.q_nb[-1])
    resid = wrap_pi_upper(d - dpsi)

    # --- 4. state at the last heading epoch, sigmas ------------------------------------------
    w_nb = (dth[iA] / (t[iA] - t[iA - 1])) - b
    lat, lon, alt, v = _gnss_state(g, jh[-1], t[iA], q_A, w_nb, lever)
    dt_prop = float(t[iA] - tL)
    on_ground = bool(np.all(np.abs(g["vd_mps"][jh]) < 0.5))
    pr = prior
    s_tilt_prior = _tilt_prior(pr, g_mag)
    s_track = 1.0 / math.sqrt(float(np.sum(wts)))
    mean_speed = float(np.mean(g["speed"][jh]))
    s_slip = ground_slip if on_ground else math.hypot(air_slip, wind_sigma / mean_speed)
    # gyro bias estimate: white noise of the window mean, Earth rate misresolved by the heading error
    s_bias = math.sqrt(float(np.mean(sig_wmean ** 2))
                       + (earth.OMEGA_IE_RADPS * math.cos(lat0) * math.hypot(s_track, s_slip)) ** 2)
    lag = 0.5 * (dt_prop + T_w)
    s_inrun = pr.gyro_bias_instability_radps * math.sqrt(2.0 * (1.0 - math.exp(-lag / pr.gyro_bias_tau_s)))
    net_rot = 2.0 * math.acos(min(1.0, abs(float(np.dot(sol.q_nb[0], q_A)))))
    s_prop = math.sqrt((s_bias * dt_prop) ** 2 + (s_inrun * dt_prop) ** 2 + arw ** 2 * dt_prop
                       + (pr.gyro_scale_misalignment * net_rot) ** 2)
    # level errors are fixed in the body: rotate roll/pitch parts with the heading change
    alpha = float(wrap_pi_upper(euler_from_quat(q_A)[2] - psi0))
    ca, sa = math.cos(alpha) ** 2, math.sin(alpha) ** 2
    s_lvl = np.array([math.sqrt(ca * sig_level[0] ** 2 + sa * sig_level[1] ** 2),
                      math.sqrt(sa * sig_level[0] ** 2 + ca * sig_level[1] ** 2)])
    s_rp = np.sqrt(s_lvl ** 2 + s_tilt_prior ** 2 + s_prop ** 2)
    t_c = float(np.sum(wts * tg[jh]) / np.sum(wts))
    s_yaw_drift = math.hypot(s_bias, s_inrun) * abs(t[iA] - t_c)
    s_yaw = math.sqrt(s_track ** 2 + s_slip ** 2 + s_yaw_drift ** 2)
    sig_pos = np.array([g["sigma_n_m"][jh[-1]], g["sigma_e_m"][jh[-1]], g["sigma_d_m"][jh[-1]]])
    return Alignment(
        t_s=float(t[iA]), row=int(iA), lat_rad=lat, lon_rad=lon, alt_m=alt, v_n_mps=v,
        q_nb=q_A, sigma_rpy_rad=np.array([s_rp[0], s_rp[1], s_yaw]), sigma_v_n_mps=vs.copy(),
        sigma_pos_ned_m=sig_pos, mode="ground",
        method=(f"level from {T_w:.1f} s static [{t[i0]:.2f}, {tL:.2f}] s, gyro bias from its mean "
                f"rate; strapdown {dt_prop:.1f} s to the heading window [{tg[jh[0]]:.2f}, "
                f"{tg[jh[-1]]:.2f}] s ({len(jh)} GNSS epochs, {'on the ground' if on_ground else 'airborne'}"
                f", {mean_speed:.1f} m/s mean), heading offset folded into the initial heading "
                f"({n_pass} strapdown passes); GNSS position/velocity at t_s"),
        level_window_s=(float(t[i0]), tL), heading_window_s=(float(tg[jh[0]]), float(tg[jh[-1]])),
        gyro_bias_b_radps=b, baro_offset_m=_baro_offset(baro, g["t_s"], g["alt_m"], chosen[0], chosen[1]),
        sigma_breakdown={"tilt_accel_noise": s_lvl, "tilt_accel_prior": s_tilt_prior,
                         "tilt_gyro_propagation": s_prop, "yaw_track_noise": s_track,
                         "yaw_track_vs_heading": s_slip, "yaw_gyro_drift": s_yaw_drift},
        info={"static_interval_s": tuple(float(x) for x in chosen), "level_epoch_s": tL,
              "propagation_s": dt_prop, "passes": n_pass, "on_ground": on_ground,
              "heading_residual_rms_rad": float(np.sqrt(np.mean(resid ** 2))),
              "initial_heading_rad": psi0, "gyro_arw_rad_per_sqrt_s": arw,
              "f_mean_b_mps2": f_mean})


#: the air alignment's successive widenings of the steady-flight scatter and step tests
STEADY_WIDENING = (1.0, 2.0, 4.0, 8.0)


def _align_air(t, dth, dv, g, first_row, g_mag, window_s, level_window_s, min_speed, max_turn,
               air_slip, wind_sigma, *, prior, vs, lever, gravity, baro, steady=STEADY_FLIGHT):
    # --- 1. first steady straight window at speed ----------------------------------------
    # the mean-rate test cannot tell an unknown gyro bias from a slow turn: widen it by the
    # prior's 3-sigma bias norm (1.9 deg/s for an uncalibrated book-mems part); the GNSS
    # track test below is what rejects turns, whatever the gyro
    th0 = _widened(steady, prior, g_mag, window_s)
    tg = g["t_s"]
    win = None
    # turbulence shakes the IMU past the steady-flight scatter and step tests while the
    # window's mean specific force (what the level comes from) is still good: retry with
    # those tests 2, 4 and 8 times wider; the scatter then shows in the level sigma (sig_f)
    for widen in STEADY_WIDENING:
        th = replace(th0, gyro_std_radps=widen * th0.gyro_std_radps,
                     accel_std_mps2=widen * th0.accel_std_mps2,
                     gyro_step_radps=widen * th0.gyro_step_radps,
                     accel_step_mps2=widen * th0.accel_step_mps2)
        iv = _quiet_intervals(t, dth, dv, first_row, window_s, th, g_mag, level_window_s)
        for a, b in iv:
            s = a
            while s + level_window_s <= b + 1e-9 and win is None:
                k = np.flatnonzero((tg >= s) & (tg <= s + level_window_s))
                if (len(k) >= 3 and np.all(g["speed"][k] >= min_speed)
                        and abs(float(wrap_pi_upper(g["track"][k[-1]] - g["track"][k[0]]))) <= max_turn
                        and np.all(np.diff(tg[k]) < 1.5 * np.median(np.diff(tg)))):
                    win = k
                s += window_s
            if win is not None:
                break
        if win is not None:
            break
    if win is None:
        raise AlignmentError(f"air alignment: no steady straight window of {level_window_s:g} s "
                             f"at >= {min_speed:g} m/s (track change <= {max_turn:g} rad) after "
                             f"t = {t[first_row - 1]:g} s ({len(iv)} steady IMU intervals)")
    ta, tb_ = float(tg[win[0]]), float(tg[win[-1]])
    ia, ib = _nearest_row(t, ta), _nearest_row(t, tb_)
    je = win[int(np.argmin(np.abs(tg[win] - 0.5 * (ta + tb_))))]
    ie = _nearest_row(t, tg[je])
    rows = np.arange(ia + 1, ib + 1)
    dts = t[rows] - t[rows - 1]
    T_w = float(dts.sum())
    w_mean = dth[rows].sum(axis=0) / T_w
    inc = dth[rows] - w_mean * dts[:, None]                 # detrended: bias and mean rate removed
    delta = np.cumsum(inc, axis=0)                           # at row ends, from t[ia]
    d_e = delta[ie - ia - 1] if ie > ia else np.zeros(3)
    d_mid = delta - 0.5 * inc - d_e                          # rotation b_e -> b_k, first order
    dvr = dv[rows] + np.cross(d_mid, dv[rows])
    f_e = dvr.sum(axis=0) / T_w
    sig_f = (dvr / dts[:, None]).std(axis=0, ddof=1) / math.sqrt(len(rows))
    # body rotation from b_e to each GNSS epoch of the window (for the heading)
    t_d, delta0 = np.r_[t[ia], t[rows]], np.vstack([np.zeros(3), delta])
    d_at = np.stack([np.interp(tg[win], t_d, delta0[:, a]) for a in range(3)], axis=1) - d_e
    # expected mean specific force in n: GNSS acceleration + Coriolis - gravity
    v_bar = g["v_n"][win].mean(axis=0)
    lat_m, alt_m = float(g["lat_rad"][je]), float(g["alt_m"][je])
    a_n = (g["v_n"][win[-1]] - g["v_n"][win[0]]) / (tb_ - ta)
    w_in = earth.earth_rate_n(lat_m)
    w_en = earth.transport_rate_n(lat_m, alt_m, v_bar[0], v_bar[1])
    f_n = a_n + np.cross(2.0 * w_in + w_en, v_bar) - _gravity_n(lat_m, alt_m, gravity)
    sig_c = _cross_track_sigma(g["track"][win], vs)
    wts = (g["speed"][win] / sig_c) ** 2
    roll, pitch = _level(f_e)
    psi = float(g["track"][je])
    for _ in range(6):
        q = _tilt_to(quat_from_euler(roll, pitch, psi), f_e, f_n, psi)
        q_k = quat_mult(np.broadcast_to(q, (len(win), 4)), rotvec_to_quat(d_at))
        dyaw = wrap_pi_upper(euler_from_quat(q_k)[2] - psi)
        d = wrap_pi_upper(g["track"][win] - dyaw - psi)
        dpsi = float(np.sum(wts * d) / np.sum(wts))
        psi = float(wrap_pi_upper(psi + dpsi))
        roll, pitch, _ = euler_from_quat(q)
        if abs(dpsi) < 1e-12:
            break
    q = _tilt_to(q, f_e, f_n, psi)
    w_nb = dth[ie] / (t[ie] - t[ie - 1]) - w_mean
    lat, lon, alt, v = _gnss_state(g, je, t[ie], q, w_nb, lever)
    r, p, _ = euler_from_quat(q)
    s_lvl = _level_sigma(float(r), float(p), sig_f, g_mag)
    s_tilt_prior = _tilt_prior(prior, g_mag)
    s_acc = math.sqrt(2.0) * float(np.max(vs)) / (tb_ - ta) / g_mag
    s_rp = np.sqrt(s_lvl ** 2 + s_tilt_prior ** 2 + s_acc ** 2)
    s_track = 1.0 / math.sqrt(float(np.sum(wts)))
    mean_speed = float(np.mean(g["speed"][win]))
    s_slip = math.hypot(air_slip, wind_sigma / mean_speed)
    s_yaw = math.hypot(s_track, s_slip)
    sig_pos = np.array([g["sigma_n_m"][je], g["sigma_e_m"][je], g["sigma_d_m"][je]])
    return Alignment(
        t_s=float(t[ie]), row=int(ie), lat_rad=lat, lon_rad=lon, alt_m=alt, v_n_mps=v,
        q_nb=np.asarray(q, float), sigma_rpy_rad=np.array([s_rp[0], s_rp[1], s_yaw]),
        sigma_v_n_mps=vs.copy(), sigma_pos_ned_m=sig_pos, mode="air",
        method=(f"level in steady straight flight [{ta:.2f}, {tb_:.2f}] s ({mean_speed:.1f} m/s): "
                f"specific force averaged in the body frame of t_s (detrended gyro), GNSS "
                f"acceleration and Coriolis removed; heading from {len(win)} GNSS track epochs; "
                f"GNSS position/velocity at t_s"),
        level_window_s=(ta, tb_), heading_window_s=(ta, tb_), gyro_bias_b_radps=None,
        baro_offset_m=_baro_offset(baro, g["t_s"], g["alt_m"], ta, tb_),
        sigma_breakdown={"tilt_accel_noise": s_lvl, "tilt_accel_prior": s_tilt_prior,
                         "tilt_accel_compensation": s_acc, "yaw_track_noise": s_track,
                         "yaw_track_vs_heading": s_slip},
        info={"mean_accel_n_mps2": a_n, "mean_speed_mps": mean_speed,
              "heading_residual_rms_rad": float(np.sqrt(np.mean(wrap_pi_upper(d - dpsi) ** 2))),
              "f_mean_b_mps2": f_e})


#: heading 1-sigma [rad] of a track-derived heading in the in-motion alignment: a multirotor
#: flies sideways as readily as forwards, a fixed wing crabs (:func:`crab_angle_rad`)
IN_MOTION_TRACK_SIGMA_RAD = math.radians(20.0)
#: roll/pitch and heading 1-sigma [rad] of an attitude given to the in-motion alignment
#: without its own sigma (an autopilot's AHRS on a MEMS IMU: about 1 deg level, 3 deg heading)
GIVEN_SIGMA_RPY_RAD = (math.radians(1.0), math.radians(1.0), math.radians(3.0))


def _align_in_motion(t, dth, dv, g, t_min, window_s, min_speed, q_given, heading_given,
                     sigma_given, position, *, prior, vs, lever, gravity, baro):
    """In-motion alignment, for a vehicle that never sits still or flies straight (motors
    idling before take-off, a hovering multirotor, a log that starts in the air).

    The epoch is the first valid GNSS fix at least ``window_s`` after ``t_min`` (without
    GNSS: ``t_min + window_s``).  Attitude: ``q_given`` as it is (the log's own solution or
    the user's); otherwise the level from the accelerometers over the ``window_s`` before
    the epoch, averaged in the body frame of the epoch (the gyro resolves the motion within
    the window, a turn included: unlike the air alignment's straight flight, its mean rate
    is motion, not bias; a MEMS bias turns the frame by a few 0.01 deg in the window) with
    the GNSS acceleration over the window and the Coriolis term removed (:func:`_tilt_to`), and the heading ``heading_given`` or, at
    >= ``min_speed`` m/s, the GNSS track.  Position and velocity: the fix at the epoch
    (lever arm removed); without GNSS ``position`` (lat, lon, alt) with zero velocity and
    sigmas of 1e4 m, 100 m/s (an attitude-only run).  No gyro bias estimate.
    """
    from testbed.rotations import quat_from_euler as qe
    has_fix = len(g["t_s"]) > 0
    if has_fix:
        k = np.flatnonzero(g["t_s"] >= t_min + window_s)
        if len(k) == 0:
            raise AlignmentError(f"in-motion alignment: no GNSS fix {window_s:g} s after t = {t_min:g} s")
        je = int(k[0])
        te = float(g["t_s"][je])
    else:
        if position is None:
            position = (0.0, 0.0, 0.0)
        te = t_min + window_s
    ie = _nearest_row(t, te)
    if ie <= 1 or t[ie] - t[0] < 0.5 * window_s:
        raise AlignmentError(f"in-motion alignment: the IMU does not cover {window_s:g} s before t = {te:g} s")
    ia = int(np.searchsorted(t, t[ie] - window_s))
    rows = np.arange(max(ia, 0) + 1, ie + 1)
    dts = t[rows] - t[rows - 1]
    T_w = float(dts.sum())
    inc = dth[rows]
    # each dv resolved in the body frame of the epoch at its interval's middle, with the
    # exact rotations (to first order a 2 s window of a 5 deg/s turn errs by 0.15 deg in roll)
    steps = rotvec_to_dcm(inc)                                           # b_k -> b_(k-1)
    c_k = np.empty_like(steps)                                           # b_k -> b_(first-1)
    c = np.eye(3)
    for j in range(len(inc)):
        c_k[j] = c = c @ steps[j]
    half = rotvec_to_dcm(-0.5 * inc)                                     # mid-interval -> b_k
    dvr = np.einsum("ij,kjl,klm,km->ki", c_k[-1].T, c_k, half, dv[rows])
    f_e = dvr.sum(axis=0) / T_w
    g_mag = float(np.linalg.norm(f_e)) or earth.G0_MPS2
    sig_f = (dvr / dts[:, None]).std(axis=0, ddof=1) / math.sqrt(len(rows))
    if has_fix:
        lat0, alt0 = float(g["lat_rad"][je]), float(g["alt_m"][je])
        kw = np.flatnonzero((g["t_s"] >= t[ia]) & (g["t_s"] <= te))
        v_bar = g["v_n"][kw].mean(axis=0)
        a_n = ((g["v_n"][kw[-1]] - g["v_n"][kw[0]]) / (g["t_s"][kw[-1]] - g["t_s"][kw[0]])
               if len(kw) >= 2 and g["t_s"][kw[-1]] > g["t_s"][kw[0]] else np.zeros(3))
        speed = float(g["speed"][je])
    else:
        lat0, alt0 = float(position[0]), float(position[2])
        v_bar = a_n = np.zeros(3)
        speed = 0.0
    f_n = (a_n + np.cross(2.0 * earth.earth_rate_n(lat0) + earth.transport_rate_n(lat0, alt0, v_bar[0], v_bar[1]),
                          v_bar) - _gravity_n(lat0, alt0, gravity))
    given = np.asarray(GIVEN_SIGMA_RPY_RAD if sigma_given is None else sigma_given, float)
    if q_given is not None:
        q = quat_normalize(np.asarray(q_given, float))
        how = "attitude given (the log's own solution or the user's)"
        s_rpy = given.copy()
    else:
        if heading_given is not None:
            psi, s_yaw, hw = float(heading_given), float(given[2]), "heading given"
        elif speed >= min_speed:
            psi, s_yaw = float(g["track"][je]), IN_MOTION_TRACK_SIGMA_RAD
            hw = f"heading from the GNSS track at {speed:.1f} m/s"
        else:
            raise AlignmentError(f"in-motion alignment: no heading at t = {te:.2f} s (GNSS speed "
                                 f"{speed:.1f} m/s < {min_speed:g} m/s and no heading given: give "
                                 "the initial heading, or use the log's own attitude)")
        r0, p0 = _level(f_e)
        q = _tilt_to(qe(r0, p0, psi), f_e, f_n, psi)
        r, p, _ = euler_from_quat(q)
        s_lvl = _level_sigma(float(r), float(p), sig_f, g_mag)
        s_acc = (math.sqrt(2.0) * float(np.max(vs)) / T_w / g_mag) if has_fix else 0.5 / g_mag
        s_rp = np.sqrt(s_lvl ** 2 + _tilt_prior(prior, g_mag) ** 2 + s_acc ** 2)
        s_rpy = np.array([s_rp[0], s_rp[1], s_yaw])
        how = (f"level from the accelerometers over {T_w:.1f} s before t_s (body frame of t_s, "
               + ("GNSS acceleration and Coriolis removed" if has_fix else "no GNSS: acceleration assumed 0")
               + f"), {hw}")
    w_nb = dth[ie] / (t[ie] - t[ie - 1])
    if has_fix:
        lat, lon, alt, v = _gnss_state(g, je, t[ie], q, w_nb, lever)
        sig_pos = np.array([g["sigma_n_m"][je], g["sigma_e_m"][je], g["sigma_d_m"][je]])
        sig_v = np.asarray(vs, float).copy()
        b_off = _baro_offset(baro, g["t_s"], g["alt_m"], t[ia], te + 1.0)
    else:
        lat, lon, alt, v = float(position[0]), float(position[1]), float(position[2]), np.zeros(3)
        sig_pos, sig_v = np.full(3, 1e4), np.full(3, 100.0)
        b_off = None
        if baro is not None and len(baro):
            hb = baro["baro_alt_m"].to_numpy(float)
            b_off = float(alt - hb[np.argmin(np.abs(baro["t_s"].to_numpy(float) - te))])
    return Alignment(
        t_s=float(t[ie]), row=int(ie), lat_rad=float(lat), lon_rad=float(lon), alt_m=float(alt),
        v_n_mps=np.asarray(v, float), q_nb=np.asarray(q, float), sigma_rpy_rad=s_rpy,
        sigma_v_n_mps=sig_v, sigma_pos_ned_m=sig_pos, mode="in-motion",
        method=f"in-motion at t_s = {t[ie]:.2f} s: {how}; " + ("GNSS position/velocity at t_s" if has_fix else
                                                               "no GNSS: position unknown, velocity 0"),
        level_window_s=(float(t[ia]), float(t[ie])), heading_window_s=(float(t[ie]), float(t[ie])),
        gyro_bias_b_radps=None, baro_offset_m=b_off,
        info={"f_mean_b_mps2": f_e, "mean_accel_n_mps2": a_n, "speed_mps": speed, "gnss": has_fix},
        level_from_accelerometers=q_given is None)
