"""The random-mission battery: robustness goals of the navigator measured per run.

A battery is many runs (generated missions x airframes x IMU grades x sensor seeds, plus the
committed missions); each run is flown, sensed, navigated and scored as ``testbed run`` does
(:func:`testbed.pipeline.run_mission`), and :func:`run_metrics` measures three goals on it:

(a) **lock-out**: for each aided platform (:data:`AIDED`: every platform that takes GNSS, and
    the master) the longest stretch with horizontal position error > :data:`LOCKOUT_ERR_M`
    while GNSS is available (:func:`gnss_available`: a valid fix within the last few fix
    intervals, and not inside an outage); the run counts as a lock-out when any stretch is
    longer than :data:`LOCKOUT_S`.  A stretch is broken by an outage sample: drift inside an
    outage is not a lock-out, failing to come back within 30 s of its end is.
(b) **EKF consistency**: the EKF's ANEES over the run with the two-sided 95 % chi-square band
    for its number of NEES samples, as :func:`testbed.scoring.score_run` computes them
    (``consistency.nees.ekf``).
(b') **hidden attitude failure**: for each aided platform the longest stretch, GNSS
    available, with its level error (the larger of roll and pitch) above
    :data:`LEVEL_ERR_DEG`, or its heading error above :data:`HEADING_ERR_DEG` *and* above 3
    of its own predicted sigmas (an unobserved heading that says so is not a failure; one
    that claims 3 deg while 24 deg off is); a run counts when a stretch is longer than
    :data:`LOCKOUT_S`.  Position lock-outs miss these: a filter holding a wrong attitude
    in a steady turn (a rotation about the specific force) tracks GNSS to a metre.
(c) **master vs best platform**: per truth mode that lasts at least :data:`RATIO_MIN_MODE_S`,
    master RMS / the smallest RMS of any single platform, for roll, pitch, heading, velocity
    and horizontal position (:data:`RATIO_METRICS`); a ratio above :data:`RATIO_MAX` fails.

:func:`run_group` runs every (grade, seed) of one mission and airframe in one process (the
flight once, then its runs from the truth cache); ``bench/battery.py`` spreads the groups over
a process pool and prints the summary (:func:`summarize`).
"""

from __future__ import annotations

import math
import time
import traceback
import zlib

import numpy as np

from testbed.nav.platforms import base as S

LOCKOUT_ERR_M = 50.0
LOCKOUT_S = 30.0
LEVEL_ERR_DEG = 5.0
HEADING_ERR_DEG = 10.0
RATIO_MIN_MODE_S = 20.0
RATIO_MAX = 1.2
#: Platforms that take GNSS (and the master, which blends them): each must not lock out.
AIDED = ("gnss_damped", "ekf", "scalar", "master")
#: Ratio name -> the score key of its RMS (roll/pitch/heading: RMS of the signed error).
RATIO_METRICS = {"roll": "roll_rms_deg", "pitch": "pitch_rms_deg", "heading": "heading_rms_deg",
                 "vel": "vel_rms_mps", "pos_h": "pos_h_rms_m"}
#: A fix older than this many median fix intervals means GNSS is not available.
FIX_GAP_INTERVALS = 2.5


def gnss_available(t_s, fix_t_s, outages=()) -> np.ndarray:
    """Per sample time ``t_s`` (s): whether GNSS is available - a valid fix at or before it
    no older than :data:`FIX_GAP_INTERVALS` median fix intervals, and not inside an outage
    ((start_s, duration_s) pairs)."""
    t = np.asarray(t_s, dtype=float)
    f = np.sort(np.asarray(fix_t_s, dtype=float))
    f = f[np.isfinite(f)]
    if f.size < 2:
        return np.zeros(t.shape, dtype=bool)
    gap = FIX_GAP_INTERVALS * float(np.median(np.diff(f)))
    k = np.searchsorted(f, t, side="right") - 1
    ok = k >= 0
    ok[ok] = t[ok] - f[k[ok]] <= gap
    for s, d in outages:
        ok &= ~((t >= s) & (t < s + d))
    return ok


def longest_excursion_s(t_s, err, available, threshold: float = LOCKOUT_ERR_M) -> float:
    """Longest run of consecutive samples with ``err > threshold`` and ``available``, s (the
    samples' intervals summed, :func:`testbed.scoring.sample_intervals`); NaN errors count as
    excursions (a lost solution is no better than a wrong one)."""
    from testbed.scoring import sample_intervals
    t = np.asarray(t_s, dtype=float)
    if t.size == 0:
        return 0.0
    e = np.asarray(err, dtype=float)
    bad = (~(e <= threshold)) & np.asarray(available, dtype=bool)
    dt = sample_intervals(t)
    # the summed intervals of each run of bad samples: cumulative sums at the run edges
    edges = np.diff(np.concatenate(([0], bad.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if starts.size == 0:
        return 0.0
    c = np.concatenate(([0.0], np.cumsum(dt)))
    return float(np.max(c[ends] - c[starts]))


def master_ratios(score: dict, min_mode_s: float = RATIO_MIN_MODE_S) -> list[dict]:
    """Per truth mode of ``score`` (a :func:`~testbed.scoring.score_run` object) lasting at
    least ``min_mode_s`` and per :data:`RATIO_METRICS`: {"mode", "metric", "master", "best",
    "best_platform", "ratio", "ok", "ekf_ratio"} with ratio = master RMS / the smallest
    single-platform RMS (inf when that is 0 and the master's is not; NaN when the master has
    none) and ekf_ratio = master RMS / the ``ekf``'s (NaN without an ``ekf``): above 1 the
    blend lost to its own reference, which no choice of sources excuses."""
    out = []
    for mode, per in (score.get("modes") or {}).items():
        if "master" not in per or per["master"].get("duration_s", 0.0) < min_mode_s:
            continue
        for name, key in RATIO_METRICS.items():
            m = per["master"].get(key)
            singles = {p: abs(v[key]) for p, v in per.items()
                       if p != "master" and v.get(key) is not None and math.isfinite(v[key])}
            if m is None or not math.isfinite(m) or not singles:
                ratio, best_p, best = math.nan, None, None
            else:
                best_p = min(singles, key=singles.get)
                best = singles[best_p]
                ratio = abs(m) / best if best > 0 else (1.0 if m == 0 else math.inf)
            e = singles.get("ekf")
            ekf_ratio = (abs(m) / e if e else math.nan) if m is not None and e is not None \
                and math.isfinite(m) else math.nan
            out.append({"mode": mode, "metric": name, "master": m, "best": best,
                        "best_platform": best_p, "ratio": ratio,
                        "ok": bool(ratio <= RATIO_MAX) if math.isfinite(ratio) else False,
                        "ekf_ratio": ekf_ratio})
    return out


def _rows(sig, rows: slice):
    return None if sig is None else np.asarray(sig)[rows]


def attitude_badness(rpy_err_rad, sigma_rows=None) -> np.ndarray:
    """Per sample: > 1 where the attitude counts as failed (b' of the module): the larger
    of |roll|, |pitch| error over :data:`LEVEL_ERR_DEG`, and |heading error| over the larger
    of :data:`HEADING_ERR_DEG` and 3 predicted sigmas (``sigma_rows`` (n, >=3) [rad] of
    :data:`testbed.nav.platforms.base.SIGMA_COLS`; None: the fixed threshold alone)."""
    e = np.degrees(np.abs(np.asarray(rpy_err_rad, dtype=float)))
    level = np.maximum(e[:, 0], e[:, 1]) / LEVEL_ERR_DEG
    lim = np.full(len(e), HEADING_ERR_DEG)
    if sigma_rows is not None:
        s3 = 3.0 * np.degrees(np.asarray(sigma_rows[:, S.YAW], dtype=float))
        lim = np.maximum(lim, np.where(np.isfinite(s3), s3, np.inf))
    # NaN errors count (a lost solution is no better than a wrong one), as in the lock-out
    return np.fmax(np.where(np.isnan(level), np.inf, level), e[:, 2] / lim)


def ekf_anees(score: dict) -> dict | None:
    """{"anees", "lo", "hi", "inside", "n", "n_eff", "n_eff_source"} of the EKF in ``score``
    (None: no covariance); the band is for the effective number of independent epochs
    ("model": the filter's own model of their correlation; "sample": the run's)."""
    r = ((score.get("consistency") or {}).get("nees") or {}).get("ekf")
    if not r:
        return None
    return {k: r.get(k) for k in ("anees", "lo", "hi", "inside", "n", "n_eff", "n_eff_source")}


#: the components whose predicted sigma :func:`sigma_honesty` checks: (name, error getter,
#: sigma column of :data:`testbed.nav.platforms.base.SIGMA_COLS`)
HONESTY_COMPONENTS = (("roll", lambda e: e.rpy_rad[:, 0], S.ROLL), ("pitch", lambda e: e.rpy_rad[:, 1], S.PITCH),
                      ("heading", lambda e: e.rpy_rad[:, 2], S.YAW),
                      ("vel_n", lambda e: e.vel_ned_mps[:, 0], S.VN), ("vel_e", lambda e: e.vel_ned_mps[:, 1], S.VE),
                      ("pos_n", lambda e: e.pos_ned_m[:, 0], S.PN), ("pos_e", lambda e: e.pos_ned_m[:, 1], S.PE))
#: rows per honesty sample (200 Hz IMU rows: 10 Hz)
HONESTY_STEP = 20


def sigma_honesty(run, errs, avail, scored: slice | None = None) -> dict:
    """Whether each platform's predicted sigma is honest, per component and the master's
    detected class and GNSS state: {platform: {"<class>/<gnss|nognss>": {component:
    [samples, sum of (error / sigma)^2, samples within 3 sigma]}}}.  Sums, so runs pool by
    adding; an honest sigma has mean z^2 near 1 and ~99.7 % within 3 sigma (Gaussian).
    ``scored``: the run's rows ``errs`` are on (:func:`testbed.scoring.scored_rows`; None:
    from ``run.row0`` on)."""
    from testbed.nav.master import CLASSES
    scored = slice(int(run.row0), None) if scored is None else scored
    mode = getattr(run, "mode", None)
    if mode is None:
        return {}
    codes = np.asarray(mode.codes)[scored][::HONESTY_STEP]
    gok = np.asarray(avail, bool)[::HONESTY_STEP]
    out = {}
    for p, e in errs.items():
        sg = run.sigmas.get(p)
        if sg is None:
            continue
        S = np.asarray(sg, float)[scored][::HONESTY_STEP]
        comps = [(name, np.asarray(get(e), float)[::HONESTY_STEP], col)
                 for name, get, col in HONESTY_COMPONENTS]
        per = {}
        for ci, cname in enumerate(CLASSES):
            for ok in (True, False):
                rows = (codes == ci) & (gok == ok)
                if not rows.any():
                    continue
                cell = {}
                for name, xs, col in comps:
                    x = xs[rows]
                    sv = S[rows, col]
                    good = np.isfinite(x) & np.isfinite(sv) & (sv > 0)
                    if good.any():
                        z = x[good] / sv[good]
                        cell[name] = [int(good.sum()), float(np.sum(z * z)),
                                      int(np.sum(np.abs(z) <= 3.0))]
                per[f"{cname}/{'gnss' if ok else 'nognss'}"] = cell
        out[p] = per
    return out


def run_metrics(truth, run, score: dict, outages=()) -> dict:
    """The battery's figures of one navigated run (see the module): ``lockout_s`` {platform:
    longest excursion s}, ``lockout`` (bool), ``anees`` (:func:`ekf_anees`), ``ratios``
    (:func:`master_ratios`), ``ratio_failures`` (those not ok), ``max_ratio``."""
    from testbed.scoring import run_errors, scored_rows
    T, errs = run_errors(truth, run)
    rows = scored_rows(truth, run)
    t = T["t_s"].to_numpy(float)
    avail = gnss_available(t, run.gnss_valid_t_s, outages)
    lock = {p: longest_excursion_s(t, errs[p].pos_h_m, avail) for p in AIDED if p in errs}
    att = {p: longest_excursion_s(t, attitude_badness(errs[p].rpy_rad, _rows(run.sigmas.get(p), rows)),
                                  avail, threshold=1.0)
           for p in AIDED if p in errs}
    ratios = master_ratios(score)
    finite = [r["ratio"] for r in ratios if not math.isnan(r["ratio"])]
    return {"lockout_s": lock, "lockout": any(v > LOCKOUT_S for v in lock.values()),
            "attitude_s": att, "attitude_failure": any(v > LOCKOUT_S for v in att.values()),
            "gnss_available_share": float(avail.mean()) if avail.size else 0.0,
            "anees": ekf_anees(score), "ratios": ratios,
            "sigma_honesty": sigma_honesty(run, errs, avail, rows),
            "ratio_failures": [r for r in ratios if not r["ok"]],
            "max_ratio": max(finite) if finite else None}


def run_group(mission: str, aircraft: str, cells, gnss: str = "single", mag: bool = False) -> list[dict]:
    """Run ``cells`` [(imu grade, sensor seed), ...] of one mission on one airframe (the
    flight once, shared through the truth cache); one row per cell: the parameters, status
    ("ok" or "failed" with ``error``), :func:`run_metrics` and ``wall_s``.  Never raises for a
    run's failure: it is the row.  ``mag``: the aircraft carries a magnetometer
    (:func:`testbed.pipeline.run_mission`'s ``mag``)."""
    from testbed.pipeline import run_mission
    rows = []
    for imu, seed in cells:
        t0 = time.perf_counter()
        row = {"mission": str(mission), "aircraft": aircraft, "imu": imu, "seed": int(seed),
               "gnss": gnss, **({"mag": True} if mag else {})}
        try:
            # flight_seed 0: the battery's dispersion is the mission itself, so a turbulent
            # mission's sensor seeds share one flight
            r = run_mission(mission, aircraft=aircraft, imu=imu, gnss=gnss, seed=int(seed),
                            flight_seed=0, mag=mag)
            row.update(status="ok", mission_name=r.mission.name,
                       duration_s=float(r.truth["t_s"].iloc[-1]),
                       **run_metrics(r.truth, r.run, r.score, r.outages))
        except Exception as e:    # recorded: a battery goes on past a failed run
            row.update(status="failed", error=f"{type(e).__name__}: {e}",
                       traceback=traceback.format_exc(limit=4))
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def run_seed(seed: int, mission: str, aircraft: str) -> int:
    """The sensor seed of a battery run with independent draws: one per (``seed``, mission,
    airframe), from numpy's SeedSequence keyed by the mission's and airframe's names (CRC-32),
    so every run draws its own IMU unit and receiver-error path, the same on any machine."""
    key = (zlib.crc32(str(mission).encode()), zlib.crc32(str(aircraft).encode()))
    return int(np.random.SeedSequence(int(seed), spawn_key=key).generate_state(1, dtype=np.uint32)[0])


def battery_groups(n_missions: int, minutes: tuple[float, float], aircraft: list[str],
                   imus: list[str], seeds: list[int], committed: bool, base_seed: int,
                   independent: bool = False) -> list:
    """The groups of a battery, [(mission, aircraft, [(imu, seed), ...]), ...], one per
    flight: ``n_missions`` generated missions of ``minutes`` (lo, hi) on each airframe
    (seeds from ``base_seed`` as a campaign's ``random:N`` draws them), then, with
    ``committed``, every ``missions/*.toml`` on each airframe that can fly it.

    The sensor seeds: ``seeds`` as given, so every mission of a seed shares its IMU unit and
    receiver-error path (a battery of 60 runs at two seeds holds two sensor draws); with
    ``independent``, each run's own (:func:`run_seed` of the seed, mission and airframe)."""
    from testbed.campaign.spec import REPO, mission_seeds
    from testbed.errors import InputError
    from testbed.flight.generator import generated_name
    from testbed.flight.missions import load_mission

    def cells(mission, ac):
        return [(g, run_seed(s, mission, ac) if independent else s) for g in imus for s in seeds]
    names = [generated_name(s, 60.0 * minutes[0], 60.0 * minutes[1])
             for s in mission_seeds(base_seed, n_missions)]
    groups = [(n, ac, cells(n, ac)) for ac in aircraft for n in names]
    if committed:
        for p in sorted((REPO / "missions").glob("*.toml")):
            for ac in aircraft:
                try:
                    load_mission(p, ac)        # the airframes that can fly it (aerobatic: tb-aero)
                except InputError:
                    continue
                groups.append((str(p), ac, cells(p.stem, ac)))
    return groups


def summarize(rows: list[dict]) -> dict:
    """The battery's counts: runs, ok, failed; lock-out runs (and per platform); ANEES inside
    the band (share of ok runs with an EKF figure; the runs above it, overconfident, and
    below it, cautious); runs with a master ratio failure, and the failures per (mode,
    metric)."""
    ok = [r for r in rows if r["status"] == "ok"]
    with_anees = [r for r in ok if r.get("anees") and r["anees"].get("anees") is not None]
    per_platform = {p: sum(1 for r in ok if r["lockout_s"].get(p, 0.0) > LOCKOUT_S) for p in AIDED}
    cells: dict = {}
    for r in ok:
        for f in r["ratio_failures"]:
            k = f"{f['mode']}/{f['metric']}"
            cells[k] = cells.get(k, 0) + 1
    att_platform = {p: sum(1 for r in ok if r.get("attitude_s", {}).get(p, 0.0) > LOCKOUT_S) for p in AIDED}
    inside = sum(1 for r in with_anees if r["anees"]["inside"])
    above = sum(1 for r in with_anees if not r["anees"]["inside"]
                and r["anees"]["anees"] > (r["anees"].get("hi") or math.inf))
    honesty: dict = {}
    for r in ok:
        for p, per in (r.get("sigma_honesty") or {}).items():
            for cell, comps in per.items():
                for c, (n, z2, n3) in comps.items():
                    acc = honesty.setdefault(p, {}).setdefault(cell, {}).setdefault(c, [0, 0.0, 0])
                    acc[0] += n
                    acc[1] += z2
                    acc[2] += n3
    pooled = {p: {cell: {c: {"samples": n, "rms_z": math.sqrt(z2 / n), "inside_3sigma": n3 / n}
                         for c, (n, z2, n3) in comps.items() if n}
                  for cell, comps in per.items()} for p, per in honesty.items()}
    return {"runs": len(rows), "ok": len(ok), "failed": len(rows) - len(ok),
            "lockout_runs": sum(1 for r in ok if r["lockout"]),
            "lockout_runs_per_platform": per_platform,
            "attitude_failure_runs": sum(1 for r in ok if r.get("attitude_failure")),
            "attitude_failure_runs_per_platform": att_platform,
            "anees_runs": len(with_anees),
            "anees_in_band_share": inside / len(with_anees) if with_anees else None,
            "anees_above_band_runs": above,
            "anees_below_band_runs": len(with_anees) - inside - above,
            "ratio_failure_runs": sum(1 for r in ok if r["ratio_failures"]),
            "ratio_failures_by_mode_metric": dict(sorted(cells.items())),
            # the blend's own losses: a (mode, metric) where the master is over RATIO_MAX x
            # the ekf it is referenced to
            "ekf_ratio_failure_runs": sum(1 for r in ok if any(
                x.get("ekf_ratio", math.nan) > RATIO_MAX for x in r.get("ratios", ()))),
            "median_max_ratio": (float(np.median([r["max_ratio"] for r in ok
                                                  if r.get("max_ratio") is not None]))
                                 if any(r.get("max_ratio") is not None for r in ok) else None),
            "sigma_honesty": pooled,
            "failed_runs": [{k: r[k] for k in ("mission", "aircraft", "imu", "seed", "error")}
                            for r in rows if r["status"] != "ok"]}


__all__ = ["AIDED", "attitude_badness", "battery_groups", "HEADING_ERR_DEG", "LEVEL_ERR_DEG", "LOCKOUT_ERR_M", "LOCKOUT_S", "RATIO_MAX", "RATIO_METRICS", "RATIO_MIN_MODE_S",
           "ekf_anees", "gnss_available", "HONESTY_COMPONENTS", "sigma_honesty", "longest_excursion_s", "master_ratios", "run_group",
           "run_metrics", "summarize"]
