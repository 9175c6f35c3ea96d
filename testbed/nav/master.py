"""The master filter: motion-mode detection from sensor data, and the combination of the
platforms into one continuous solution.

Mode detection (classes :data:`CLASSES`)
-----------------------------------------
Per IMU row, from the compensated increments and the reference platform's attitude
(sensor data and navigation outputs only, never truth), over a causal window
``window_s``: horizontal apparent acceleration |f_h| (g tan(bank) in a coordinated turn),
yaw rate (the body rate resolved in n), body rate norm, | |f| - g | (pull-ups, push-overs)
and the window's standard deviation of |f| (buffeting, rolls); the GNSS availability
(a fix valid within ``gnss_timeout_s``); the level disagreement between ``self_damped``
and ``gnss_damped``.  Raw class: below ``ground_speed_mps`` (GNSS-aided speed) ``ground``,
or for a multirotor (``run.info["vehicle"]``) ``hover`` when the reference's height is more
than ``hover_height_m`` above the lowest it has been so far (in the air at walking speed);
at speed ``maneuver`` if any threshold of :class:`MasterConfig` is exceeded, else ``smooth``.
Hysteresis: a maneuver is entered after ``enter_s``, left after ``exit_s`` of calm.  The
truth labels map onto these classes through :data:`testbed.scoring.MASTER_MODE_MAPPING`.

Combination
-----------
Per component group (level, heading, velocity, position; :data:`GROUPS`), on a 20 Hz grid:
the eligible platforms are those of the policy for the detected class and GNSS state
(:data:`LEVEL_POLICY`, :data:`NAV_POLICY`: the book's, narrowed by evidence), with a finite
predicted sigma, and *healthy*: a platform that reset itself in the last 30 s (its own
monitor's health 2, :attr:`~testbed.nav.platforms.base.Platform.health`) is left out, one
that says it is inconsistent (health 1) has its sigma tripled, and a platform that two
others, agreeing with each other, both disagree with beyond ``consensus_gate`` times the
combined sigma (and a floor per group, :data:`CONSENSUS_FLOOR`) is a failed platform and left
out: the fault detector, which treats the ``ekf`` like every other platform (the shared
GNSS-velocity heading reference is a further witness for the heading).  Sources whose errors
share one cause count as one witness (:data:`WITNESS_GROUPS`), and each accuser must see the
accused off on its own, so one precise source beside vague ones convicts nobody; the
free-inertial heading also witnesses through its change over ``drift_rate_window_s``
(:data:`RATE_WITNESS`).  ``self_damped``
also waits ``p1_recover_s`` after a maneuver or outage start before it is used again, and
is dropped when it disagrees with the aided level by more than ``p1_max_disagree_rad``.
If nobody is left, the healthy platform with the smallest sigma carries on.  Weights are
sigma^-``weight_power`` (the platforms share the bias compensation, so their errors are
correlated and a steeper power than the inverse variance leans on the best-predicted one),
smoothed over ``weight_tau_s`` so the blend glides between sources (an exclusion acts at
once).  Attitudes blend as Euler-angle differences from a fixed reference platform (the
``ekf``): roll and pitch with the level weights, heading with the heading weights, so that a
platform's level enters the blend whatever its heading error (Euler angles are singular at
+-90 deg pitch, which no mission here approaches); velocity and NED position as differences
from the reference.

The output is continuous by construction, whoever is trusted: the master is its own
strapdown, pulled toward the blend.  Its attitude is its own propagation with the
compensated gyro increments, pulled by at most ``att_step_rad`` per sample
(:func:`testbed.kernels.master.track_attitude`); its velocity integrates the compensated
accelerometer increments turned by that attitude, plus gravity, and its position that
velocity, pulled by at most ``vel_step_mps`` / ``pos_step_m`` per sample
(:func:`testbed.kernels.master.track_nav`).  No platform's motion carries it, so a platform
that jumps (a reset, a fault) or a change of the platforms trusted changes where the output
is pulled, never where it is.
"""

from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed import earth
from testbed.kernels import master as K
from testbed.nav.platforms.base import (ATTITUDE, GNSS_TIMEOUT_S, HEADING, LEVEL, N_SIGMA, PD, PE,
                                        PN, POSITION, SIGMA_DTYPE, VELOCITY, VN)
from testbed.nav.strapdown import GRAVITY_MODELS, NavSolution
from testbed.rotations import euler_from_quat, quat_from_euler
from testbed.rotations import wrap_pi as _wrap

CLASSES = ("smooth", "maneuver", "ground", "hover")
SMOOTH, MANEUVER, GROUND, HOVER = 0, 1, 2, 3

#: platforms eligible for the level (roll, pitch) per (class, GNSS available).  The book's
#: policy, narrowed by evidence (tuning seeds 100-102, maneuvering and smooth-cruise):
#: ``gnss_damped`` and ``scalar`` have no heading aid, and a heading error psi turns every
#: horizontal acceleration a into a level error ~ psi a / g (degrees in 45-60 deg banks:
#: P2's turn pitch RMS 2.3 deg against the ekf's 0.7 with book-mems), which their predicted
#: sigmas do not capture well enough for inverse-variance weights; with GNSS in maneuvers
#: the ekf is the level, and in smooth flight the filters and P1 share it.  In an outage the
#: coasting ekf (P0 started from the best state) and P1 share it by their sigmas: P1 wins
#: when the gyro's in-run drift makes the free-inertial tilt grow faster than P1's loop
#: error, the ekf when the gyro is good enough to coast; in a maneuver too (P1's sigma then
#: carries what the acceleration disturbs: a book-mems outage's gentle turn left the coasting
#: ekf 6 deg off in pitch against P1's 1.5 deg).
#: The tightly coupled ``ekf_tc`` (a satellite-level GNSS run only) stands wherever the ``ekf``
#: does: the same filter on the pseudoranges, which it keeps on 1-3 satellites when the
#: receiver has no fix and GNSS reads as lost here (tuning seeds 100-101, smooth-cruise, 2
#: satellites kept for 60 s: its drift 1.2-5.5 m against the ekf's 35-537 m).
LEVEL_POLICY = {
    (SMOOTH, True): ("ekf", "ekf_tc", "scalar"),
    (MANEUVER, True): ("ekf", "ekf_tc"),
    (GROUND, True): ("ekf", "ekf_tc"),
    (SMOOTH, False): ("self_damped", "ekf", "ekf_tc"),
    (MANEUVER, False): ("ekf", "ekf_tc", "self_damped"),
    (GROUND, False): ("ekf", "ekf_tc"),
    # a hover is unaccelerated flight: the filters with GNSS, P1 beside the coasting ekf
    # without (as in smooth flight; no tuning evidence: the airframes here fly at speed)
    (HOVER, True): ("ekf", "ekf_tc"),
    (HOVER, False): ("self_damped", "ekf", "ekf_tc"),
}
#: platforms eligible for heading, velocity and position per GNSS availability; a group
#: may override it in :data:`GROUP_POLICY` (tuning seeds 100-103 on maneuvering,
#: smooth-cruise, full-flight, maneuvering on tb-uav and an unseen racetrack on tb-aero:
#: the ``ekf``'s velocity was the best single one in 145 of 168 mode segments and
#: ``scalar``'s, 1.3-1.9x it in the median, pulled a blend off)
NAV_POLICY = {True: ("ekf", "ekf_tc", "scalar"), False: ("ekf", "ekf_tc")}
#: Heading too: scalar has no heading aid of its own (it sees the heading only through the
#: GNSS velocity in horizontal acceleration) and its heading sigma falls faster than its error
#: after a manoeuvre (0.2 deg claimed, 0.6-0.8 deg off in a climb, tuning seed 100), so with
#: GNSS it pulled the blend off the ekf's (tuning battery, base seed 100, seeds 100-101, 96
#: runs: runs where the master is over 1.2x the ekf in some mode 13 -> 9, heading mode
#: segments over 1.2x the best platform 56 -> 55).
GROUP_POLICY = {"velocity": {True: ("ekf", "ekf_tc"), False: ("ekf", "ekf_tc")},
                "heading": {True: ("ekf", "ekf_tc"), False: ("ekf", "ekf_tc")}}
#: platforms that keep their own aiding when the receiver's fix is lost, so their sigma may
#: fall in a GNSS outage (:func:`_outage_sigma_hold` leaves them alone)
OWN_AIDING = ("ekf_tc",)
#: (group: (class, GNSS) ...) where the eligible platforms share equally: their predicted
#: sigmas do not rank their errors there (tuning seeds 100-104, maneuvering, level in smooth
#: flight with GNSS: RMS error / RMS sigma 0.80 for the ekf, 0.56 for scalar, the two errors
#: within 10 % of each other), and an equal share of two partly independent errors beats
#: leaning on the one that claims less
EQUAL_WEIGHTS = {"level": ((SMOOTH, True),)}


@dataclass
class MasterConfig:
    """Thresholds [SI] and timing of the master (tuned on seeds 100-199 only)."""
    window_s: float = 1.0
    f_h_mps2: float = 1.2              # ~ g tan(7 deg)
    yaw_rate_radps: float = math.radians(2.5)
    body_rate_radps: float = math.radians(10.0)
    load_mps2: float = 2.0             # | |f| - g |
    f_std_mps2: float = 1.5
    ground_speed_mps: float = 10.0     # below any airframe's flying speed here (tb-uav, tb-aero fly at 20-30 m/s)
    hover_height_m: float = 3.0        # slow and this far above the lowest height so far: hover
    enter_s: float = 0.2
    exit_s: float = 1.0
    gnss_timeout_s: float = GNSS_TIMEOUT_S
    p1_recover_s: float = 60.0
    p1_max_disagree_rad: float = math.radians(1.0)
    blend_step_s: float = 0.05
    hat_tau_s: float = 0.0               # > 0: N-cornered-hat level sigmas (hat_level_sigma)
    hat_platforms: tuple = ("ekf", "scalar", "gnss_damped", "self_damped")
    hat_step_s: float = 1.0
    hat_floor_rad: float = math.radians(0.005)
    att_step_rad: float = math.radians(0.03)
    vel_step_mps: float = 0.02
    pos_step_m: float = 0.2
    consensus_gate: float = 4.0          # sigmas of disagreement that make a platform an outlier
    consensus_precision: float = 2.0     # accusers' combined sigma at most this x the accused's,
    consensus_sure: float = 8.0          # or a disagreement beyond this many combined sigmas
    accuse_gate: float = 2.5             # and two witnesses each this many pair sigmas off
    #: the drift detector (:func:`_drift_exclusion`) per group: a CUSUM of the squared
    #: normalized disagreement above drift_k^2, convicting past drift_h_s [s x sigma^2]
    drift_groups: tuple = ("heading",)
    drift_k: float = 2.5
    drift_h_s: float = 25.0
    drift_accusers: int = 2              # sources that must each have seen the drift (_accusers)
    drift_rate_window_s: float = 60.0    # RATE_WITNESS's window (0: no rate witness)
    equal_share_ratio: float = 2.0       # EQUAL_WEIGHTS share among sigmas within this x the best
    weight_tau_s: float = 2.0            # the weights' smoothing time constant
    weight_power: float = 4.0            # weights ~ sigma^-weight_power (see the module)
    #: per group overrides of weight_power (tuning seeds 100-103: the heading's sigmas rank
    #: the platforms better than the others', a steeper power gained 0.58 -> 0.62 of the
    #: mode segments within 1.2x of the best)
    group_weight_power: dict = dataclasses.field(default_factory=lambda: {"heading": 8.0})


def _moving_mean(x, n):
    """Causal mean over the last n rows (fewer at the start); x (rows, ...) finite."""
    c = np.cumsum(x, axis=0)
    out = np.empty_like(c)
    out[:n] = c[:n]
    np.subtract(c[n:], c[:-n], out=out[n:])
    del c
    out /= np.minimum(np.arange(1.0, len(x) + 1.0), n).reshape((-1,) + (1,) * (x.ndim - 1))
    return out


def detect_modes(run, ref: NavSolution, cfg: MasterConfig):
    """(class code per row (int8, -1 before row0), features dict) from sensors and the
    reference platform."""
    t = run.t_s
    r0 = run.row0
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    dth = _nz(run.dtheta_rad)
    dv = _nz(run.dv_mps)
    w_b = dth / dt[:, None]
    f_b = dv / dt[:, None]
    m = max(1, int(round(cfg.window_s / float(np.median(dt[r0 + 1:])))))
    del dt
    # each IMU-rate temporary is freed once its feature is formed (a 4 h flight: 2.9 M rows)
    q = np.where(np.isfinite(ref.q_nb), ref.q_nb, np.array([1.0, 0.0, 0.0, 0.0]))
    feat = {}
    f_n = K.rotate(q, np.ascontiguousarray(f_b))
    f_n_m = _moving_mean(f_n, m)
    del f_n
    feat["f_h_mps2"] = np.hypot(f_n_m[:, 0], f_n_m[:, 1])
    del f_n_m
    w_n = K.rotate(q, np.ascontiguousarray(w_b))
    del q
    feat["yaw_rate_radps"] = np.abs(_moving_mean(w_n[:, 2], m))
    del w_n
    feat["body_rate_radps"] = np.linalg.norm(_moving_mean(w_b, m), axis=1)
    del w_b
    fmag = np.linalg.norm(f_b, axis=1)
    del f_b
    fmag_m = _moving_mean(fmag, m)
    f_std = np.sqrt(np.maximum(_moving_mean(fmag ** 2, m) - fmag_m ** 2, 0.0))
    del fmag
    g = float(np.linalg.norm(earth.normal_gravity_n(float(np.nanmean(ref.lat_rad[r0:])),
                                                    float(np.nanmean(ref.alt_m[r0:])))))
    feat["load_mps2"] = np.abs(fmag_m - g)
    del fmag_m
    feat["f_std_mps2"] = f_std
    feat["speed_mps"] = np.hypot(ref.v_n_mps[:, 0], ref.v_n_mps[:, 1])
    man = ((feat["f_h_mps2"] > cfg.f_h_mps2) | (feat["yaw_rate_radps"] > cfg.yaw_rate_radps)
           | (feat["body_rate_radps"] > cfg.body_rate_radps) | (feat["load_mps2"] > cfg.load_mps2)
           | (feat["f_std_mps2"] > cfg.f_std_mps2))
    raw = np.where(man, MANEUVER, SMOOTH).astype(np.int8)
    # slow: on the ground, or (a multirotor) hovering above it; the lowest height so far
    # stands for the ground (baro/GNSS-aided: its metre-level noise is below hover_height_m;
    # a fixed wing landing on a higher field than it left would read as hovering, so only a
    # multirotor hovers)
    slow = feat["speed_mps"] < cfg.ground_speed_mps
    raw[slow] = GROUND
    if (getattr(run, "info", None) or {}).get("vehicle") == "multirotor":
        h = np.where(np.isfinite(ref.alt_m), ref.alt_m, np.inf)
        h[:r0] = np.inf
        with np.errstate(invalid="ignore"):
            above = h - np.minimum.accumulate(h)
        feat["height_above_lowest_m"] = above
        raw[slow & (above > cfg.hover_height_m)] = HOVER
    code = K.hysteresis(raw, t, cfg.enter_s, cfg.exit_s, r0)
    # GNSS availability: a fix valid within the timeout, known at this row
    ta = np.sort(run.gnss_avail_t_s)
    k = np.searchsorted(ta, t, side="right") - 1
    last = np.where(k >= 0, ta[np.maximum(k, 0)], -np.inf)
    feat["gnss_ok"] = (t - last) <= cfg.gnss_timeout_s
    return code, feat


def _since(flag, t):
    """Time [s] since ``flag`` was last True (inf if never; 0 where True)."""
    idx = np.where(flag, np.arange(len(t)), -1)
    last = np.maximum.accumulate(idx)
    return np.where(last >= 0, t - t[np.maximum(last, 0)], np.inf)


#: rows per chunk where a whole-run expression would hold several IMU-rate temporaries
_CHUNK_ROWS = 1 << 18


def run_master(run, cfg: MasterConfig | None = None) -> None:
    """Add ``run.solutions["master"]``, ``run.sigmas["master"]``, ``run.mode`` (a
    pandas Categorical of the class names per row, "none" before the navigator starts) and ``run.info["master"]``."""
    cfg = cfg or MasterConfig()
    sols, sigs = run.solutions, run.sigmas
    names = [p for p in ("ekf", "scalar", "gnss_damped", "schuler", "self_damped") if p in sols]
    ref_name = names[0]
    ref = sols[ref_name]
    t, r0, n = run.t_s, run.row0, len(run.t_s)
    # the features need only the level (|f_h| and the vertical rate do not depend on the
    # heading): take it from the best-levelled platform available
    code, feat = detect_modes(run, ref, cfg)
    gnss_ok = feat["gnss_ok"]
    since_calm_break = _since((code == MANEUVER) | ~gnss_ok, t)
    # the blend (eligibility, health, consensus, weights) changes slowly: it is formed on a
    # 20 Hz grid as offsets from a fixed reference platform and interpolated to every row
    dt_row = float(np.median(np.diff(t[r0:r0 + 100])))
    dec = max(1, int(round(cfg.blend_step_s / dt_row)))
    rows_d = np.unique(np.r_[np.arange(r0, n, dec), n - 1])
    health = getattr(run, "health", None) or {}
    yaw_ref = getattr(run, "yaw_ref", None)
    witness = None
    if yaw_ref is not None:
        witness = (np.asarray(yaw_ref.yaw)[rows_d], np.asarray(yaw_ref.sigma)[rows_d])
    plats = [p for p in sols if p != "master"]
    blend = _blend({p: _rows(sols[p], rows_d) for p in plats},
                   {p: sigs[p][rows_d] for p in plats},
                   {p: (np.asarray(health[p])[rows_d] if p in health else np.zeros(len(rows_d), np.int8))
                    for p in plats},
                   code[rows_d], gnss_ok[rows_d], since_calm_break[rows_d], t[rows_d], ref_name,
                   cfg, witness)
    xp = rows_d.astype(float)
    # from here every (n, c) array is one IMU-rate column block: a 4 h flight has 2.9 M rows,
    # so temporaries are freed as soon as they are used (the run's peak memory is here)
    tgt = K.interp_rows(n, xp, np.ascontiguousarray(blend["tgt"]))
    tgt[:r0] = np.nan
    lat_ref, lon_ref, h_ref = ref.lat_rad, ref.lon_rad, ref.alt_m
    eul = _euler(ref.q_nb)
    eul += tgt[:, ATTITUDE]
    q_tgt = np.empty((n, 4))
    for k in range(0, n, _CHUNK_ROWS):          # its sin/cos temporaries a chunk at a time
        e = eul[k:k + _CHUNK_ROWS]
        q_tgt[k:k + _CHUNK_ROWS] = quat_from_euler(e[:, 0], e[:, 1], e[:, 2])
        del e
    del eul
    q_tgt[:r0] = np.nan
    q = K.track_attitude(q_tgt, np.ascontiguousarray(_nz(run.dtheta_rad)), r0,
                         cfg.att_step_rad)
    del q_tgt
    # velocity and position: the master's own integration of the accelerometer increments
    # with its own attitude, pulled toward the blend (kernels.master.track_nav)
    R_N, R_E = earth.radii(_nz(lat_ref))
    R_N += h_ref                                    # radii at the reference's height
    R_E += h_ref
    R_E *= np.cos(_nz(lat_ref))                     # east metres per radian of longitude
    v_t = ref.v_n_mps + tgt[:, VELOCITY]
    lat_t = lat_ref + tgt[:, PN] / R_N
    lon_t = lon_ref + tgt[:, PE] / R_E
    alt_t = h_ref - tgt[:, PD]
    del tgt
    lat, lon, alt = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    vel = np.full((n, 3), np.nan)
    K.track_nav(np.ascontiguousarray(_nz(q)), np.ascontiguousarray(_nz(run.dv_mps)), t,
                np.ascontiguousarray(lat_t), np.ascontiguousarray(lon_t), np.ascontiguousarray(alt_t),
                np.ascontiguousarray(v_t), GRAVITY_MODELS[getattr(run, "gravity", "j2")],
                cfg.vel_step_mps, cfg.pos_step_m, r0, lat, lon, alt, vel)
    sols["master"] = NavSolution(t, lat, lon, alt, vel, q)
    # the master's sigma: the blend's, plus what the rate limits still owe the target
    # (formed a chunk of rows at a time: np.interp is interp_rows' value, bit for bit)
    sm = np.empty((n, N_SIGMA), SIGMA_DTYPE)
    fp = blend["var"]
    for k in range(0, n, _CHUNK_ROWS):
        sl = slice(k, min(k + _CHUNK_ROWS, n))
        rows = np.arange(sl.start, sl.stop, dtype=float)
        var = np.stack([np.interp(rows, xp, fp[:, j]) for j in range(N_SIGMA)], axis=1)
        var[:, VELOCITY] += _nz(v_t[sl] - vel[sl]) ** 2
        var[:, PN] += _nz((lat_t[sl] - lat[sl]) * R_N[sl]) ** 2
        var[:, PE] += _nz((lon_t[sl] - lon[sl]) * R_E[sl]) ** 2
        var[:, PD] += _nz(alt_t[sl] - alt[sl]) ** 2
        sm[sl] = np.sqrt(var, out=var)
    del v_t, lat_t, lon_t, alt_t, R_N, R_E
    sm[:r0] = np.nan
    sigs["master"] = sm
    # one byte per row (a 4 h flight: 2.9 MB, not 93 MB of strings)
    run.mode = pd.Categorical.from_codes(np.where(code >= 0, code, len(CLASSES)).astype(np.int8),
                                         categories=list(CLASSES) + ["none"])
    run.info["master"] = {"reference": ref_name, **blend["weights"],
                          "excluded_share": blend["excluded_share"],
                          "gnss_ok_share": float(np.mean(gnss_ok[r0:]))}
    run.master_features = feat
    #: the blend on its own grid, for the fault scores (testbed.scoring.faults): per group
    #: (GROUPS) the (platforms, rows) weights and the consensus convictions
    run.master_blend = {"rows": rows_d, "t_s": t[rows_d], **blend["rows"]}


def _offsets(sol: NavSolution, ref: NavSolution, R_N, R_E) -> np.ndarray:
    """(n, 6) velocity [m/s] and NED position [m] of ``sol`` less the reference's."""
    lat_ref = _nz(ref.lat_rad)
    return np.hstack([_nz(sol.v_n_mps - ref.v_n_mps),
                      np.stack([(sol.lat_rad - ref.lat_rad) * (R_N + ref.alt_m),
                                (sol.lon_rad - ref.lon_rad) * (R_E + ref.alt_m) * np.cos(lat_ref),
                                -(sol.alt_m - ref.alt_m)], axis=1)])


def _rows(sol: NavSolution, rows) -> NavSolution:
    return NavSolution(sol.t_s[rows], sol.lat_rad[rows], sol.lon_rad[rows], sol.alt_m[rows],
                       sol.v_n_mps[rows], sol.q_nb[rows])


#: the component groups of the blend: columns of the (m, 9) offsets and sigmas
#: (:data:`~testbed.nav.platforms.base.SIGMA_COLS`)
GROUPS = {"level": LEVEL, "heading": HEADING, "velocity": VELOCITY, "position": POSITION}


#: the smallest disagreement that makes a platform an outlier, per group (rad, rad, m/s, m):
#: far above what any two healthy platforms here differ by, far below a failure
CONSENSUS_FLOOR = {"level": math.radians(1.0), "heading": math.radians(5.0), "velocity": 1.0,
                   "position": 20.0}

#: per group, the sources whose errors share one cause and so count as one witness in the
#: fault detectors ("gnss_velocity_heading" is the shared GNSS-velocity heading reference,
#: :mod:`testbed.nav.yaw_gsf`).  Heading: ``schuler``, ``self_damped`` and ``gnss_damped``
#: integrate the same compensated z gyro from the same alignment (gnss_damped nudged toward
#: the reference after turns), and ``scalar`` sees the heading only through the GNSS velocity
#: in horizontal acceleration, as the reference does, and resets onto it.  Counted apart they
#: outvote a platform that knows better: in a wobbly book-mems cruise (+-3 deg of roll) scalar
#: and the reference were 90-110 deg off together at sigmas of 6-15 deg, the free-inertial
#: three 30-48 deg off together, and they convicted an ekf 5 deg off at a sigma of 2.4 deg
#: for 4 % of the run (tuning seed 100, c172x, random-2049873757).
WITNESS_GROUPS = {"heading": (("schuler", "self_damped", "gnss_damped"),
                              ("scalar", "gnss_velocity_heading"))}
HEADING_REFERENCE = "gnss_velocity_heading"
#: the free-inertial platform whose heading no law corrects: its heading error is vague, its
#: change over a minute precise, so it witnesses a platform that turns away from the gyro
#: (:func:`_accusers`; the window, ``drift_rate_window_s``, from the tuning seeds 100-102 of
#: a 0.3 deg/s z gyro step in the ekf, maneuvering, book-mems: 30 s let the convicted ekf back
#: in once its own sigma grew, 90 s convicted it late; 60 s convicted it as soon as a single
#: accuser had, within 0.6 s, on two seeds of three, 5.6 s later on the third)
RATE_WITNESS = "schuler"


def _witnesses(names, groups):
    """Index lists into ``names``, one per witness: each group's members present, then every
    other source alone."""
    idx = {p: i for i, p in enumerate(names)}
    out, seen = [], set()
    for grp in groups:
        members = [idx[p] for p in grp if p in idx]
        if members:
            out.append(members)
            seen.update(members)
    return out + [[i] for i in range(len(names)) if i not in seen]


def _collapse(x, s, valid, witnesses):
    """(W, m, c) values, (W, m) sigmas and validity of the witnesses: per row, the valid
    member with the smallest sigma speaks for its group (their errors are one error: an
    average would claim a precision none of them has)."""
    W, m = len(witnesses), x.shape[1]
    xw = np.full((W, m, x.shape[2]), np.nan)
    sw = np.full((W, m), np.nan)
    cols = np.arange(m)
    for k, members in enumerate(witnesses):
        sm = np.where(valid[members], s[members], np.inf)
        j = np.asarray(members)[np.argmin(sm, axis=0)]
        xw[k], sw[k] = x[j, cols], s[j, cols]
    vw = np.stack([valid[members].any(axis=0) for members in witnesses])
    return xw, sw, vw


def _expand(out_w, witnesses, valid):
    """(P, m) convictions of the sources from their witnesses' (a convicted group convicts
    each valid member)."""
    out = np.zeros(valid.shape, dtype=bool)
    for k, members in enumerate(witnesses):
        out[members] = out_w[k][None] & valid[members]
    return out


def _fault_exclusion(x, s, valid, gate, floor, precision_ratio=math.inf, sure_gate=math.inf,
                     accuse_gate=None):
    """The one platform whose removal makes the rest consistent, where they are not:
    receiver-autonomous integrity monitoring's fault detection and exclusion, on platforms.

    x (P, m, c) values, s (P, m) their 1-sigma (per component), valid (P, m) bool.  Per
    row: with the inverse-variance mean of the valid platforms, the test statistic
    T = sum_p |x_p - mean|^2 / s_p^2 against the chi-square threshold (dof (n - 1) c) of a
    ``gate``-sigma false-alarm rate; if it fails, the platform p whose leave-one-out T_-p is
    smallest is the fault, excluded when the rest then pass and it lies more than ``floor``
    from their mean (a fault detector for gross errors: the platforms share the bias
    compensation, so fine accuracy is the sigmas' business, not this test's).  Two precise
    platforms that disagree are told apart by the others, however imprecise: removing the
    wrong one leaves the third disagreeing with the survivor.  A platform is convicted only
    by accusers that know better: the rest's combined sigma (inverse-variance) at most
    ``precision_ratio`` times its own, or a disagreement beyond ``sure_gate`` combined sigmas,
    which no honest pair of sigmas explains.  A precise platform against a cloud of vague
    ones is otherwise the vague ones' word against its own, and vague sources that lie share
    a cause more often than not (``scalar`` resets its heading onto the GNSS-velocity
    reference, so the two were 80 and 100 deg off together with sigmas of 18-27 deg, and
    convicted an ``ekf`` 3 deg off with a sigma of 3.6 deg: tuning seed 100, tb-aero).
    Returns (P, m) bool."""
    from scipy.stats import chi2, norm
    P, m, c = x.shape
    out = np.zeros((P, m), dtype=bool)
    if P < 3:
        return out
    p_fa = 2.0 * norm.sf(gate)
    w = np.where(valid, 1.0 / np.where(s > 0, s, np.inf) ** 2, 0.0)        # (P, m)
    xz = np.where(valid[..., None], x, 0.0)

    def stat(wk):
        tot = wk.sum(axis=0)
        mean = np.einsum("pm,pmc->mc", wk, xz) / np.where(tot > 0, tot, 1.0)[:, None]
        r2 = np.sum((xz - mean[None]) ** 2, axis=2)                          # (P, m)
        return np.sum(wk * r2, axis=0), mean, (wk > 0).sum(axis=0)

    T, _, nv = stat(w)
    # the thresholds by dof, one isf call per platform count (per row it was a tenth of the
    # master's time): k platforms give dof (k - 1) c, fewer than 2 no test
    table = np.full(P + 1, np.inf)
    table[2:] = chi2.isf(p_fa, np.arange(1, P) * c)
    thr = lambda k: table[np.clip(k, 0, P)]  # noqa: E731
    bad = (nv >= 3) & (T > thr(nv))
    if not bad.any():
        return out
    Tl = np.full((P, m), np.inf)
    means = np.zeros((P, m, c))
    for p in range(P):
        wk = w.copy()
        wk[p] = 0.0
        Tp, mp, _ = stat(wk)
        Tl[p] = np.where(valid[p], Tp, np.inf)
        means[p] = mp
    pick = np.argmin(Tl, axis=0)
    cols = np.arange(m)
    rest_ok = Tl[pick, cols] <= thr(nv - 1)
    dist = np.linalg.norm(x[pick, cols] - means[pick, cols], axis=1)
    far = dist > floor
    w_rest = w.sum(axis=0) - w[pick, cols]
    s_rest = 1.0 / np.sqrt(np.where(w_rest > 0, w_rest, np.nan))
    s_p = s[pick, cols]
    known = ~(s_rest > precision_ratio * s_p) \
        | (dist > sure_gate * np.sqrt(c) * np.hypot(s_p, s_rest))   # NaN sigma: no claim to test
    hit = bad & rest_ok & far & known
    if accuse_gate is not None:
        # and two witnesses that each, on its own, disagree with it beyond accuse_gate
        # sigmas of the pair: a vague one agrees with anything, so one precise accuser
        # beside vague ones is one word against another, not a consensus
        d_q = np.linalg.norm(x - x[pick, cols][None], axis=2)                # (P, m)
        with np.errstate(invalid="ignore"):
            accuse = valid & (d_q > np.maximum(accuse_gate * math.sqrt(c)
                                               * np.hypot(s_p[None], s), floor))
        accuse[pick, cols] = False
        hit &= accuse.sum(axis=0) >= 2
    out[pick[hit], cols[hit]] = True
    return out


def _drift_exclusion(x, s, valid, t, k, h, floor, precision_ratio=math.inf, accusers=1,
                     rate=None):
    """The platforms whose disagreement with the rest has *persisted*: a fault that grows (a
    gyro step in one platform turns its heading at a constant rate) is outvoted by the
    instantaneous test (:func:`_fault_exclusion`) only once it is gross, while its own sigma
    grows along and the others' stays; this one sums the evidence.

    x (P, m, c), s (P, m), valid (P, m), t (m,) [s].  Per platform and row: the rest's
    inverse-variance mean and combined sigma s_r, z = |x_p - mean| / (sqrt(c) hypot(s_p, s_r)),
    and the CUSUM S = max(0, S + (z^2 - k^2) dt), capped at 2 h (so a platform that agrees
    again within k sigma is readmitted within h / k^2 s or so).  Convicted while S > h, it
    lies more than ``floor`` from the rest (back within it: readmitted at once) and the rest
    know better (s_r at most ``precision_ratio`` x s_p, as :func:`_fault_exclusion`'s
    accusers), and at least ``accusers`` sources have each seen it off on their own
    (:func:`_accusers`, ``rate`` its rate witness).  Returns (P, m) bool."""
    P, m, c = x.shape
    out = np.zeros((P, m), dtype=bool)
    if P < 3 or m < 2:
        return out
    w = np.where(valid, 1.0 / np.where(s > 0, s, np.inf) ** 2, 0.0)
    xz = np.where(valid[..., None], x, 0.0)
    tot = w.sum(axis=0)
    wx = np.einsum("pm,pmc->mc", w, xz)
    dt = np.diff(t, prepend=t[0])
    enough = valid.sum(axis=0) >= 3                 # the accused and at least two accusers
    for p in range(P):
        w_r = tot - w[p]
        ok = valid[p] & (w_r > 0) & enough
        if not ok.any():
            continue
        mean = (wx - w[p][:, None] * xz[p]) / np.where(w_r > 0, w_r, 1.0)[:, None]
        s_r = 1.0 / np.sqrt(np.where(w_r > 0, w_r, np.nan))
        dist = np.linalg.norm(x[p] - mean, axis=1)
        Sv = _cusum(dist ** 2 / (c * (s[p] ** 2 + s_r ** 2)), ok, dt, k, h)
        conv = ok & (Sv > h) & (dist > floor) & ~(s_r > precision_ratio * s[p])
        if accusers > 1 and conv.any():
            conv &= _accusers(x, s, valid, p, dt, k, h, floor, rate) >= accusers
        out[p] = conv
    return out


def _cusum(z2, ok, dt, k, h):
    """(m,) the drift detectors' CUSUM of a squared normalized disagreement z2 (m,): S =
    max(0, S + (min(z2, 100) - k^2) dt) where ``ok`` and z2 is finite, falling by k^2 dt
    elsewhere, capped at 2 h."""
    inc = np.where(ok & np.isfinite(z2), (np.minimum(z2, 100.0) - k * k) * dt, -k * k * dt)
    return K.capped_cusum(np.ascontiguousarray(inc, dtype=np.float64), 2.0 * h)


def _accusers(x, s, valid, p, dt, k, h, floor, rate=None):
    """(m,) how many other sources each, on its own, have seen source p beyond k sigma
    lately: their pairwise CUSUM (as :func:`_drift_exclusion`'s, the pair's combined sigma)
    above 0, and more than ``floor`` apart.  A vague source never accuses, so one precise
    source beside vague ones cannot convict (an ekf 2-3 deg off at a 0.8 deg sigma, convicted
    on the word of scalar alone, 13 deg off at 1.1 deg, beside free-inertial platforms at
    60 deg: tuning seed 100, c172x, book-mems).

    ``rate`` = (q, x_r (m, c), s_r (m,), valid_r (m,), lag (m,) row index a window earlier,
    -1 where none; heading only: the change is wrapped to +-pi): source q also accuses
    through a free-inertial solution r, vague in value but precise in change: over the window, the
    change of r - p has the 1-sigma
    sqrt(s_p(t)^2 + s_p(t - W)^2 + (s_r(t) - s_r(t - W))^2), p's error at both ends and what
    r's grew by (its sigma is a sum of sigma_g dt), so a platform that turns away from the gyro
    it integrates (a gyro step of its own) is seen within the window, whatever r's error."""
    P, m, c = x.shape
    n = np.zeros(m, dtype=np.int64)

    def seen(d, var, ok):
        with np.errstate(invalid="ignore", divide="ignore"):
            z2 = d ** 2 / (c * var)
        return ok & (_cusum(z2, ok, dt, k, h) > 0) & (d > floor)

    for q in range(P):
        if q == p:
            continue
        both = valid[p] & valid[q]
        if not both.any():
            continue
        acc = seen(np.linalg.norm(x[p] - x[q], axis=1), s[p] ** 2 + s[q] ** 2, both)
        if rate is not None and rate[0] == q:
            _, x_r, s_r, v_r, lag = rate
            j = np.maximum(lag, 0)
            dr = x_r - x[p]
            ok = (lag >= 0) & v_r & v_r[j] & valid[p] & valid[p][j]
            acc |= seen(np.linalg.norm(_wrap(dr - dr[j]), axis=1),
                        s[p] ** 2 + s[p][j] ** 2 + (s_r - s_r[j]) ** 2, ok)
        n += acc
    return n


def _outage_sigma_hold(S, gnss_ok):
    """(P, m, 9) sigmas that only grow through each GNSS outage: a running maximum from the
    outage's first row.  A coasting platform gets no new fix, so a sigma that falls there
    is a model's claim the master cannot check (the ekf's level sigma fell from 5.7 to 2.7
    deg in a turn of a book-mems outage, its error staying at 5.8 deg)."""
    out = S.copy()
    lost = ~np.asarray(gnss_ok, bool)
    if not lost.any():
        return out
    edges = np.diff(np.r_[0, lost.astype(np.int8), 0])
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        seg = np.where(np.isfinite(out[:, a:b]), out[:, a:b], -np.inf)
        out[:, a:b] = np.where(np.isfinite(out[:, a:b]), np.maximum.accumulate(seg, axis=1), np.nan)
    return out


def _blend(sols, sigs, health, code, gnss_ok, since_calm_break, t, ref_name, cfg, witness=None):
    """The blend on the rows given: {"tgt": (m, 9) offsets from the reference (Euler roll,
    pitch, yaw [rad], NED velocity [m/s], NED position [m]), "var": (m, 9) their variances,
    "weights": mean weights per
    quantity and platform, "excluded_share": share of rows each platform was excluded,
    "rows": {"platforms", "weights": {group: (P, m)}, "convicted": {group: (P, m) bool}}:
    per row, each platform's weight and whether the fault detector convicted it}.

    Per component group (:data:`GROUPS`): eligible = the policy's platforms for the class
    and GNSS state, with a finite sigma, not reset in the last 30 s (health 2; an
    inconsistent one, health 1, has its sigma tripled), not a consensus outlier; weights =
    inverse predicted variance, smoothed over ``weight_tau_s`` (an exclusion acts at once)."""
    ref = sols[ref_name]
    lat_ref = ref.lat_rad
    plats = list(sols)
    P = len(plats)
    n = len(t)
    R_N, R_E = earth.radii(_nz(lat_ref))
    e_ref = _euler(ref.q_nb)
    X = np.full((P, n, N_SIGMA), np.nan)
    S = np.full((P, n, N_SIGMA), np.nan)
    for i, p in enumerate(plats):
        s = sols[p]
        X[i, :, ATTITUDE] = np.where(np.isfinite(s.q_nb[:, :3]), _wrap(_euler(s.q_nb) - e_ref), np.nan)
        X[i, :, VN:PD + 1] = _offsets(s, ref, R_N, R_E)          # VELOCITY, POSITION
        sg = np.where(np.asarray(sigs[p]) > 0, sigs[p], np.nan)
        h = np.asarray(health[p])
        S[i] = np.where((h == 1)[:, None], 3.0 * sg, sg)
    own = np.isin(plats, OWN_AIDING)
    S = np.where(own[:, None, None], S, _outage_sigma_hold(S, gnss_ok))
    healthy = np.stack([np.asarray(health[p]) < 2 for p in plats])
    # eligibility by the policy
    elig = {g: np.zeros((P, n), bool) for g in GROUPS}
    idx = {p: i for i, p in enumerate(plats)}
    for (cls, ok), allowed in LEVEL_POLICY.items():
        rows = (code == cls) & (gnss_ok == ok)
        for p in allowed:
            if p in idx:
                elig["level"][idx[p], rows] = True
    for g in ("heading", "velocity", "position"):
        for ok, allowed in GROUP_POLICY.get(g, NAV_POLICY).items():
            rows = (gnss_ok == ok) & (code >= 0)
            for p in allowed:
                if p in idx:
                    elig[g][idx[p], rows] = True
    if "self_damped" in idx:
        i = idx["self_damped"]
        others = [p for p in ("ekf", "gnss_damped") if p in idx]
        if others:
            dis = np.linalg.norm(X[i, :, LEVEL] - X[idx[others[0]], :, LEVEL], axis=1)
            elig["level"][i, gnss_ok & (dis > cfg.p1_max_disagree_rad)] = False
        # after a maneuver or an outage start, P1 waits (its loop is still settling)
        elig["level"][i, (since_calm_break < cfg.p1_recover_s) & gnss_ok] = False
    weights, tgt, var, excluded = ({}, np.zeros((n, N_SIGMA)), np.zeros((n, N_SIGMA)),
                                   np.zeros((P, n), bool))
    convicted = {}
    a = min(1.0, float(np.median(np.diff(t))) / cfg.weight_tau_s) if n > 1 else 1.0
    from scipy.signal import lfilter
    hat = {}
    if cfg.hat_tau_s > 0:
        rv = {p: X[i, :, ATTITUDE] for i, p in enumerate(plats)}
        hat = hat_level_sigma(rv, [p for p in cfg.hat_platforms if p in rv], t, 0, cfg.hat_tau_s,
                              cfg.hat_step_s, cfg.hat_floor_rad)
    for g, sl in GROUPS.items():
        x = X[:, :, sl]
        sg = np.sqrt(np.nansum(S[:, :, sl] ** 2, axis=2) / x.shape[2])     # per component
        if g == "level":
            # the level's sigmas from the platforms' disagreements (N-cornered hat) where
            # they exist: what each platform's level error actually is, not what it claims
            for p, hs in hat.items():
                i = idx[p]
                sg[i] = np.where(np.isfinite(hs) & np.isfinite(sg[i]), hs, sg[i])
        valid = healthy & np.isfinite(sg) & np.isfinite(x).all(axis=2)
        srcs, xs, ss, vs = plats, x, sg, valid
        if g == "heading" and witness is not None:
            yw = np.where(np.isfinite(witness[0]), _wrap(witness[0] - e_ref[:, 2]), np.nan)
            srcs = plats + [HEADING_REFERENCE]
            xs = np.concatenate([x, yw[None, :, None]], axis=0)
            ss = np.concatenate([sg, witness[1][None]], axis=0)
            vs = np.concatenate([valid, (np.isfinite(yw) & np.isfinite(witness[1]))[None]], axis=0)
        wit = _witnesses(srcs, WITNESS_GROUPS.get(g, ()))
        out = _expand(_fault_exclusion(*_collapse(xs, ss, vs, wit), cfg.consensus_gate,
                                       CONSENSUS_FLOOR[g], cfg.consensus_precision,
                                       cfg.consensus_sure, cfg.accuse_gate), wit, vs)[:P]
        if g in cfg.drift_groups:
            # the platforms only: the GNSS-velocity heading witness can sit 100-145 deg off
            # at a 12 deg sigma for minutes (a generated mission's book-mems cruise, tuning
            # seed 101), and a sum of evidence would convict whoever disagrees with it; nor
            # those the instantaneous test convicted (an ekf 30 deg off at a fine sigma made
            # scalar, carrying the heading without it, the odd one out)
            wit = _witnesses(plats, WITNESS_GROUPS.get(g, ()))
            v_d = valid & ~out
            rate = None
            if g == "heading" and RATE_WITNESS in idx and cfg.drift_rate_window_s > 0:
                # the free-inertial heading, through its change over the window
                r = idx[RATE_WITNESS]
                q = next(k for k, members in enumerate(wit) if r in members)
                j = np.searchsorted(t, t - cfg.drift_rate_window_s, side="right") - 1
                rate = (q, x[r], sg[r], valid[r], j)
            out |= _expand(_drift_exclusion(*_collapse(x, sg, v_d, wit), t, cfg.drift_k,
                                            cfg.drift_h_s, CONSENSUS_FLOOR[g],
                                            cfg.consensus_precision, cfg.drift_accusers, rate),
                              wit, v_d)
        # in an outage the coasting platforms share the IMU's drift and agree with each
        # other: no witnesses against one that still has its own aiding (the coasting ekf,
        # scalar and schuler, 10-24 m/s off together, outvoted ekf_tc at 0.2 m/s on 2
        # satellites: tuning seed 101, book-mems, smooth-cruise)
        out &= ~(own[:, None] & ~np.asarray(gnss_ok, bool)[None, :])
        convicted[g] = out & valid
        ok = elig[g] & valid & ~out
        # nobody left: the platform with the smallest sigma carries on, first among those the
        # fault detector did not exclude (the policy's all failed: the best of the rest),
        # then among the eligible, then any healthy one
        none = ~ok.any(axis=0)
        if none.any():
            cand = valid & ~out
            cand = np.where(cand.any(axis=0), cand, elig[g] & valid)
            cand = np.where(cand.any(axis=0), cand, valid)
            s_c = np.where(cand, sg, np.inf)
            best = np.argmin(s_c, axis=0)
            pick = none & np.isfinite(s_c.min(axis=0))
            ok[best[pick], np.flatnonzero(pick)] = True
        excluded |= (elig[g] & ~ok)
        # weights ~ sigma^-weight_power: 2 is the inverse-variance blend of independent
        # errors; the platforms share the bias compensation, so their errors are correlated
        # and averaging gains little, while a worse platform's error beyond its sigma costs
        # in full: a steeper power leans on the best-predicted source
        pw = cfg.group_weight_power.get(g, cfg.weight_power)
        w = np.where(ok, 1.0 / np.where(np.isfinite(sg) & (sg > 0), sg, np.inf) ** pw, 0.0)
        for (cls, gok) in EQUAL_WEIGHTS.get(g, ()):
            # an equal share among the platforms whose sigmas are alike; one that claims
            # far more than the best is not an equal (scalar 20 deg off in pitch with a
            # 20 deg sigma took half the level from an ekf at 0.5 deg: tuning seed 100)
            rows = (code == cls) & (gnss_ok == gok)
            s_ok = np.where(ok[:, rows], sg[:, rows], np.inf)
            alike = s_ok <= cfg.equal_share_ratio * s_ok.min(axis=0)[None]
            w[:, rows] = np.where(ok[:, rows] & alike, 1.0, 0.0)
        # smooth the (normalized) weights so the blend glides between sources; an exclusion
        # acts at once
        tw = w.sum(axis=0)
        w = np.where(tw > 0, w / np.where(tw > 0, tw, 1.0), 0.0)
        ws = lfilter([a], [1.0, a - 1.0], w, axis=1, zi=(1 - a) * w[:, :1])[0] if n > 1 else w
        ws = np.where(ok, ws, 0.0)
        tot = ws.sum(axis=0)
        ws = np.where(tot > 0, ws / np.where(tot > 0, tot, 1.0), 0.0)
        weights[g] = ws
        tgt[:, sl] = np.einsum("pm,pmc->mc", ws, _nz(x))
        var[:, sl] = np.einsum("pm,pmc->mc", ws ** 2, _nz(S[:, :, sl]) ** 2)
    names = {"level": "weights_level", "heading": "weights_heading", "velocity": "weights_velocity",
             "position": "weights_position"}
    return {"tgt": tgt, "var": var,
            "rows": {"platforms": plats,
                     "weights": {g: w.astype(np.float32) for g, w in weights.items()},
                     "convicted": convicted},
            "weights": {names[g]: {p: float(np.mean(weights[g][i])) for i, p in enumerate(plats)}
                        for g in GROUPS},
            "excluded_share": {p: float(np.mean(excluded[i])) for i, p in enumerate(plats)}}


def hat_level_sigma(rv, names, t, r0, tau_s, step_s=1.0, floor_rad=math.radians(0.005)):
    """Each platform's level-error 1-sigma [rad] from the platforms' disagreements alone:
    the N-cornered hat.

    For independent errors Var(e_i - e_j) = s_i^2 + s_j^2; with N >= 3 platforms the N(N-1)/2
    pair variances (causal exponential averages over ``tau_s`` of the squared level
    differences, roll and pitch pooled, sampled every ``step_s``) give every s_i^2 by least
    squares.  Errors the platforms share (the common bias compensation) cancel in every
    difference and are not seen; they do not change which platform is better.  Returns
    {name: (n,) sigma, NaN before the averages exist}; {} with fewer than 3 platforms."""
    from itertools import combinations

    from scipy.signal import lfilter

    n = len(t)
    if len(names) < 3:
        return {}
    step = max(1, int(round(step_s / float(np.median(np.diff(t[r0:r0 + 100]))))))
    rows = np.arange(r0, n, step)
    pairs = list(combinations(range(len(names)), 2))
    A = np.zeros((len(pairs), len(names)))
    D = np.empty((len(rows), len(pairs)))
    for k, (i, j) in enumerate(pairs):
        A[k, i] = A[k, j] = 1.0
        d = rv[names[i]][rows, :2] - rv[names[j]][rows, :2]
        D[:, k] = 0.5 * np.nansum(d * d, axis=1)
    a = min(step_s / tau_s, 1.0)
    V = lfilter([a], [1.0, a - 1.0], D, axis=0)
    V /= (1.0 - (1.0 - a) ** np.arange(1, len(rows) + 1))[:, None]   # unbiased start
    S2 = V @ np.linalg.pinv(A).T
    S = np.sqrt(np.maximum(S2, floor_rad ** 2))
    idx = np.clip(np.searchsorted(rows, np.arange(n), side="right") - 1, 0, len(rows) - 1)
    out = {}
    for i, p in enumerate(names):
        s = S[idx, i]
        s[:r0] = np.nan
        out[p] = s
    return out


def _euler(q):
    """(n, 3) roll, pitch, yaw [rad]; unset rows (NaN) read as level north."""
    q = np.where(np.isfinite(q), q, [1.0, 0.0, 0.0, 0.0])
    return np.stack(euler_from_quat(q), axis=-1)


def _nz(x):
    """``np.nan_to_num(x)`` of a float array, compiled (see K.nan_to_num_flat); ``x`` itself
    (no copy) when it is a contiguous float array without a NaN or inf."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous \
            and np.isfinite(x).all():
        return x
    a = np.ascontiguousarray(x, dtype=float)
    return K.nan_to_num_flat(a.reshape(-1)).reshape(a.shape)
