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
and ``gnss_damped``.  Raw class: ``ground`` below ``ground_speed_mps`` (GNSS-aided speed),
else ``maneuver`` if any threshold of :class:`MasterConfig` is exceeded, else ``smooth``.
Hysteresis: a maneuver is entered after ``enter_s``, left after ``exit_s`` of calm.  The
truth labels map onto these classes through :data:`testbed.scoring.MASTER_MODE_MAPPING`.

Combination
-----------
Eligible platforms per (class, GNSS) (:data:`LEVEL_POLICY`, :data:`NAV_POLICY`): the
book's policy (smooth + GNSS: P1/P2 and the filters for level; maneuver + GNSS: P2/EKF;
outage + smooth: P1 level with the Schuler coast for position, i.e. the ``ekf``,
free-inertial since its last fix: P0 started from the best state; outage + maneuver: the
coast), narrowed where the evidence says so (see :data:`LEVEL_POLICY`).
``self_damped`` also waits ``p1_recover_s`` after a maneuver or outage start before it is
used again (its loop re-levels with tau ~ 100 s after the turn it coasted through, and its
level is then still settling), and is dropped when it disagrees with the aided level by more
than ``p1_max_disagree_rad`` (a tilt P1 took from a sustained acceleration its adaptive filter
accepted).  Every platform is also excluded wherever it disagrees with the base by more
than ``gate_sigma`` times their combined predicted sigma (level; heading or velocity for
the navigation weights): the disagreement between platforms is the master's fault detector.  Weights are inverse predicted variances (each platform's ``sigma``) over the
eligible ones.  Attitudes blend as Euler-angle differences from a *base* (the ``ekf``): roll and
pitch with the level weights, heading with the heading weights, so that a platform's level
enters the blend whatever its heading error (Euler angles are singular at +-90 deg pitch,
which no mission here approaches; a vertical-attitude blend would need the tilt of the
body z axis instead); velocity
and NED position blend as differences from the base.  The output is continuous by
construction: the master's attitude is its own propagation with the compensated gyro
increments, pulled toward the blend by at most ``att_step_rad`` per sample
(:func:`testbed.kernels.master.track_attitude`), so consecutive master attitudes differ by
the body's measured motion plus at most that; the velocity and position offsets from the
base are rate-limited per sample (``vel_step_mps``, ``pos_step_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from testbed import earth
from testbed.kernels import master as K
from testbed.nav.strapdown import NavSolution
from testbed.rotations import euler_from_quat, quat_from_euler

CLASSES = ("smooth", "maneuver", "ground")
SMOOTH, MANEUVER, GROUND = 0, 1, 2

#: platforms eligible for the level (roll, pitch) per (class, GNSS available).  The book's
#: policy, narrowed by evidence (tuning seeds 100-102, maneuvering and smooth-cruise):
#: ``gnss_damped`` and ``scalar`` have no heading aid, and a heading error psi turns every
#: horizontal acceleration a into a level error ~ psi a / g (degrees in 45-60 deg banks:
#: P2's turn pitch RMS 2.3 deg against the ekf's 0.7 with book-mems), which their predicted
#: sigmas do not capture well enough for inverse-variance weights; with GNSS in maneuvers
#: the ekf is the level, and in smooth flight the filters and P1 share it.  In an outage the
#: coasting ekf (P0 started from the best state) and P1 share it by their sigmas: P1 wins
#: when the gyro's in-run drift makes the free-inertial tilt grow faster than P1's loop
#: error, the ekf when the gyro is good enough to coast.
LEVEL_POLICY = {
    (SMOOTH, True): ("self_damped", "ekf", "scalar"),
    (MANEUVER, True): ("ekf",),
    (GROUND, True): ("ekf",),
    (SMOOTH, False): ("self_damped", "ekf"),
    (MANEUVER, False): ("ekf",),
    (GROUND, False): ("ekf",),
}
#: platforms eligible for heading, velocity and position per GNSS availability
NAV_POLICY = {True: ("ekf", "scalar"), False: ("ekf",)}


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
    enter_s: float = 0.2
    exit_s: float = 1.0
    gnss_timeout_s: float = 2.5
    p1_recover_s: float = 60.0
    p1_max_disagree_rad: float = math.radians(1.0)
    gate_sigma: float = 3.0
    blend_step_s: float = 0.05
    hat_tau_s: float = 0.0               # > 0: N-cornered-hat level sigmas (hat_level_sigma)
    hat_platforms: tuple = ("ekf", "scalar", "gnss_damped", "self_damped")
    hat_step_s: float = 1.0
    hat_floor_rad: float = math.radians(0.005)
    att_step_rad: float = math.radians(0.03)
    vel_step_mps: float = 0.02
    pos_step_m: float = 0.2


def _moving_mean(x, n):
    """Causal mean over the last n rows (fewer at the start); x (rows, ...) finite."""
    c = np.cumsum(x, axis=0)
    out = c.copy()
    out[n:] = c[n:] - c[:-n]
    cnt = np.minimum(np.arange(1, len(x) + 1), n).reshape((-1,) + (1,) * (x.ndim - 1))
    return out / cnt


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
    q = np.where(np.isfinite(ref.q_nb), ref.q_nb, np.array([1.0, 0.0, 0.0, 0.0]))
    f_n = K.rotate(np.ascontiguousarray(q), np.ascontiguousarray(f_b))
    w_n = K.rotate(np.ascontiguousarray(q), np.ascontiguousarray(w_b))
    m = max(1, int(round(cfg.window_s / float(np.median(dt[r0 + 1:])))))
    f_n_m = _moving_mean(f_n, m)
    fmag = np.linalg.norm(f_b, axis=1)
    fmag_m = _moving_mean(fmag, m)
    f_std = np.sqrt(np.maximum(_moving_mean(fmag ** 2, m) - fmag_m ** 2, 0.0))
    g = float(np.linalg.norm(earth.normal_gravity_n(float(np.nanmean(ref.lat_rad[r0:])),
                                                    float(np.nanmean(ref.alt_m[r0:])))))
    feat = {
        "f_h_mps2": np.hypot(f_n_m[:, 0], f_n_m[:, 1]),
        "yaw_rate_radps": np.abs(_moving_mean(w_n[:, 2], m)),
        "body_rate_radps": np.linalg.norm(_moving_mean(w_b, m), axis=1),
        "load_mps2": np.abs(fmag_m - g),
        "f_std_mps2": f_std,
        "speed_mps": np.hypot(ref.v_n_mps[:, 0], ref.v_n_mps[:, 1]),
    }
    man = ((feat["f_h_mps2"] > cfg.f_h_mps2) | (feat["yaw_rate_radps"] > cfg.yaw_rate_radps)
           | (feat["body_rate_radps"] > cfg.body_rate_radps) | (feat["load_mps2"] > cfg.load_mps2)
           | (feat["f_std_mps2"] > cfg.f_std_mps2))
    raw = np.where(man, MANEUVER, SMOOTH).astype(np.int8)
    raw[feat["speed_mps"] < cfg.ground_speed_mps] = GROUND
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


def run_master(run, cfg: MasterConfig | None = None) -> None:
    """Add ``run.solutions["master"]``, ``run.sigmas["master"]``, ``run.mode`` (str per row,
    "none" before the navigator starts) and ``run.info["master"]``."""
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
    # level disagreement of P1 with the aided level, and its recovery timer
    since_calm_break = _since((code == MANEUVER) | ~gnss_ok, t)
    # the blend (eligibility, gates, weights, offsets) changes slowly: platform sigmas are
    # held per tick and their differences from the base are errors, not motion; it is formed
    # on a 20 Hz grid and interpolated to every row, where the base's own attitude, velocity
    # and position (and the master's gyro propagation) carry the motion
    dt_row = float(np.median(np.diff(t[r0:r0 + 100])))
    dec = max(1, int(round(cfg.blend_step_s / dt_row)))
    rows_d = np.unique(np.r_[np.arange(r0, n, dec), n - 1])
    blend = _blend({p: _rows(sols[p], rows_d) for p in sols if p != "master"},
                   {p: sigs[p][rows_d] for p in sigs if p != "master"}, code[rows_d],
                   gnss_ok[rows_d], since_calm_break[rows_d], t[rows_d], ref_name, cfg)
    xp = rows_d.astype(float)
    tgt = K.interp_rows(n, xp, np.ascontiguousarray(blend["tgt"]))
    sig = K.interp_rows(n, xp, np.ascontiguousarray(blend["var"]))
    lat_ref, lon_ref, h_ref = ref.lat_rad, ref.lon_rad, ref.alt_m
    R_N, R_E = earth.radii(_nz(lat_ref))
    e_base = _euler(ref.q_nb)
    tgt[:r0] = np.nan
    eul = e_base + tgt[:, 0:3]
    q_tgt = quat_from_euler(eul[:, 0], eul[:, 1], eul[:, 2])
    q_tgt[:r0] = np.nan
    # velocity and position are carried as rate-limited offsets from the base; the attitude
    # by the master's own propagation (track_attitude)
    lim = np.array([cfg.vel_step_mps] * 3 + [cfg.pos_step_m] * 3)
    off = K.rate_limited(np.ascontiguousarray(tgt[:, 3:9]), lim, r0)
    q = K.track_attitude(q_tgt, np.ascontiguousarray(_nz(run.dtheta_rad)), r0,
                         cfg.att_step_rad)
    lat = lat_ref + off[:, 3] / (R_N + h_ref)
    lon = lon_ref + off[:, 4] / ((R_E + h_ref) * np.cos(_nz(lat_ref)))
    alt = h_ref - off[:, 5]
    sols["master"] = NavSolution(t, lat, lon, alt, ref.v_n_mps + off[:, 0:3], q)
    sm = np.sqrt(sig)
    sm[:r0] = np.nan
    sigs["master"] = sm
    labels = np.array(CLASSES + ("none",))
    run.mode = labels[np.where(code >= 0, code, len(CLASSES))]
    run.info["master"] = {"reference": ref_name, **blend["weights"],
                          "gnss_ok_share": float(np.mean(gnss_ok[r0:]))}
    run.master_features = feat


def _rows(sol: NavSolution, rows) -> NavSolution:
    return NavSolution(sol.t_s[rows], sol.lat_rad[rows], sol.lon_rad[rows], sol.alt_m[rows],
                       sol.v_n_mps[rows], sol.q_nb[rows])


def _blend(sols, sigs, code, gnss_ok, since_calm_break, t, ref_name, cfg):
    """The blend on the rows given: {"tgt": (m, 9) offsets from the base (Euler roll, pitch,
    yaw [rad], NED velocity [m/s], NED position [m]), "var": (m, 9) their variances,
    "weights": mean weights per quantity and platform}."""
    ref = sols[ref_name]
    lat_ref, lon_ref, h_ref = ref.lat_rad, ref.lon_rad, ref.alt_m
    n = len(t)
    r0 = 0
    R_N, R_E = earth.radii(_nz(lat_ref))
    plats = list(sols)
    rv, dvel, dpos = {}, {}, {}
    base = ref
    e_base = _euler(base.q_nb)
    for p in plats:
        s = sols[p]
        # Euler differences, not rotation vectors: a platform's level must not depend on
        # how far its heading is off (P1's, unaided, can be tens of degrees)
        rv[p] = np.where(np.isfinite(s.q_nb[:, :3]), _wrap(_euler(s.q_nb) - e_base), np.nan)
        dvel[p] = s.v_n_mps - ref.v_n_mps
        dpos[p] = np.stack([(s.lat_rad - lat_ref) * (R_N + h_ref),
                            (s.lon_rad - lon_ref) * (R_E + h_ref) * np.cos(_nz(lat_ref)),
                            -(s.alt_m - h_ref)], axis=1)
    w_level = {p: np.zeros(n) for p in plats}
    w_nav = {p: np.zeros(n) for p in plats}
    w_head, w_vel, w_pos = {}, {}, {}
    for (cls, ok), allowed in LEVEL_POLICY.items():
        rows = (code == cls) & (gnss_ok == ok)
        for p in allowed:
            if p in w_level:
                w_level[p][rows] = 1.0
    for ok, allowed in NAV_POLICY.items():
        rows = (gnss_ok == ok) & (code >= 0)
        for p in allowed:
            if p in w_nav:
                w_nav[p][rows] = 1.0
    if "self_damped" in w_level:
        others = [p for p in ("ekf", "gnss_damped") if p in rv]
        if others:
            aided_level = rv[others[0]][:, :2]
            dis = np.linalg.norm(rv["self_damped"][:, :2] - aided_level, axis=1)
            bad = gnss_ok & (dis > cfg.p1_max_disagree_rad)
            w_level["self_damped"][bad] = 0.0
        # after a maneuver or an outage start, P1 waits unless it is the only level source
        wait = since_calm_break < cfg.p1_recover_s
        w_level["self_damped"][wait & gnss_ok] = 0.0
    # fault exclusion by disagreement: a platform whose level (heading, velocity, position)
    # differs from the base's by more than gate_sigma x their combined predicted sigma is
    # not what its sigma claims, and gets no weight there (the base itself is never gated)
    sb = sigs[ref_name]
    for p in plats:
        if p == ref_name:
            continue
        sg = sigs[p]
        lvl_d = np.linalg.norm(rv[p][:, :2], axis=1)
        lvl_s = np.hypot(np.hypot(sg[:, 0], sg[:, 1]), np.hypot(sb[:, 0], sb[:, 1]))
        w_level[p][~(lvl_d <= cfg.gate_sigma * lvl_s)] = 0.0
        nav_bad = ~(np.abs(rv[p][:, 2]) <= cfg.gate_sigma * np.hypot(sg[:, 2], sb[:, 2]))
        nav_bad |= ~(np.linalg.norm(dvel[p], axis=1)
                     <= cfg.gate_sigma * np.hypot(np.linalg.norm(sg[:, 3:6], axis=1),
                                                  np.linalg.norm(sb[:, 3:6], axis=1)))
        w_nav[p][nav_bad] = 0.0
    hat = hat_level_sigma(rv, [p for p in cfg.hat_platforms if p in rv], t, r0,
                          cfg.hat_tau_s) if cfg.hat_tau_s > 0 else {}
    for p in plats:
        sg = sigs[p]
        lvl = np.hypot(sg[:, 0], sg[:, 1]) / math.sqrt(2.0)
        if p in hat:
            lvl = np.where(np.isfinite(hat[p]), hat[p], lvl)
        w_level[p] = _inv_var(w_level[p], lvl)
        w_head[p] = _inv_var(w_nav[p], sg[:, 2])
        w_vel[p] = _inv_var(w_nav[p], np.linalg.norm(sg[:, 3:6], axis=1))
        w_pos[p] = _inv_var(w_nav[p], np.linalg.norm(sg[:, 6:9], axis=1))
    wl = _normalize(w_level, n)
    wh = _normalize(w_head, n)
    wv = _normalize(w_vel, n)
    wn = _normalize(w_pos, n)
    tgt = np.zeros((n, 9))
    sig = np.zeros((n, 9))
    for p in plats:
        a, h = _nz(wl[p])[:, None], _nz(wh[p])[:, None]
        v, b = _nz(wv[p])[:, None], _nz(wn[p])[:, None]
        tgt[:, 0:2] += a * _nz(rv[p][:, :2])
        tgt[:, 2:3] += h * _nz(rv[p][:, 2:3])
        tgt[:, 3:6] += v * _nz(dvel[p])
        tgt[:, 6:9] += b * _nz(dpos[p])
        sg = _nz(sigs[p])
        sig[:, 0:2] += (a * sg[:, 0:2]) ** 2
        sig[:, 2:3] += (h * sg[:, 2:3]) ** 2
        sig[:, 3:6] += (v * sg[:, 3:6]) ** 2
        sig[:, 6:9] += (b * sg[:, 6:9]) ** 2
    return {"tgt": tgt, "var": sig,
            "weights": {"weights_level": {p: float(np.nanmean(wl[p])) for p in plats},
                        "weights_heading": {p: float(np.nanmean(wh[p])) for p in plats},
                        "weights_velocity": {p: float(np.nanmean(wv[p])) for p in plats},
                        "weights_position": {p: float(np.nanmean(wn[p])) for p in plats}}}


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
    """``np.nan_to_num(x)`` of a float array, compiled (see K.nan_to_num_flat)."""
    a = np.ascontiguousarray(x, dtype=float)
    return K.nan_to_num_flat(a.reshape(-1)).reshape(a.shape)


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _inv_var(mask, sigma):
    s = np.where(np.isfinite(sigma) & (sigma > 0), sigma, np.nan)
    return np.where(mask > 0, 1.0 / s ** 2, 0.0)


def _normalize(w, n):
    tot = np.zeros(n)
    for v in w.values():
        tot += _nz(v)
    return {p: np.where(tot > 0, _nz(v) / np.where(tot > 0, tot, 1.0), np.nan)
            for p, v in w.items()}
