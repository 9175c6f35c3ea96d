"""One run of the testbed: fly (cached) -> sense -> navigate -> score.

:func:`run_mission` is ``testbed run`` without the printing: it returns a
:class:`RunResult` holding every stage's output; :func:`write_run` writes its run
directory:

``score.json``
    :func:`testbed.scoring.score_run`'s object (the same as ``testbed run --json``).
``nav.parquet``
    One row per IMU sample: ``t_s`` and, per platform P (``schuler``, ``self_damped``,
    ``gnss_damped``, ``ekf``, ``scalar``, ``master``; those that ran), ``P.lat_rad``,
    ``P.lon_rad``, ``P.alt_m``, ``P.vn_mps``, ``P.ve_mps``, ``P.vd_mps``, ``P.qw`` ..
    ``P.qz``, ``P.roll_rad``, ``P.pitch_rad``, ``P.yaw_rad`` and the predicted 1-sigma
    ``P.sigma_roll_rad`` .. ``P.sigma_d_m`` (:data:`~testbed.nav.platforms.base.SIGMA_COLS`;
    NaN where the platform makes no claim); ``master.mode`` the master's detected class
    (when it ran).  Rows before the navigator's start are NaN ("none").  ``t_s`` and the
    geodetic positions are float64, the rest float32; the schema metadata holds mission,
    aircraft, imu, gnss, seed and ``row0``.
``errors.png``, ``modes.png``
    :func:`testbed.plots.plot_errors`, :func:`testbed.plots.plot_modes`.
``satellites.png`` (satellite-level GNSS)
    :func:`testbed.satellite_plot.plot_satellites`: satellites tracked and HDOP against bank.

Seeds: the run's ``seed`` drives the sensors (:func:`testbed.sensors.sense.sense`).  The
flight takes it too when the mission has turbulence, its only random element; without
turbulence every seed flies the identical truth, so the flight uses seed 0 and one cached
truth serves every sensor seed (``RunResult.flight_seed``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

# the nav.parquet file (schema, rate rule, writer) is io.navfile's; re-exported for the CLI
from testbed.io.navfile import (DEFAULT_NAV_RATE_HZ, NAV_FILE, nav_stride, nav_table,  # noqa: F401
                                write_nav_parquet)

#: progress factory: progress(description, total_sim_s or None) -> (callback(sim_t_s), close())
#: (the CLI passes tqdm bars; None: silent)


def _silent(desc, total_s):
    return None, (lambda: None)


def estimate_duration_s(mission) -> float | None:
    """Rough flight duration [s] of a mission from its segments (for progress bars)."""
    from testbed.flight.guidance import planned_duration_s
    return planned_duration_s(mission)


@contextlib.contextmanager
def _cache_dir(path):
    """Point the truth cache (``$TESTBED_CACHE_DIR``) at ``path`` for the block (None: as is)."""
    if path is None:
        yield
        return
    old = os.environ.get("TESTBED_CACHE_DIR")
    os.environ["TESTBED_CACHE_DIR"] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("TESTBED_CACHE_DIR", None)
        else:
            os.environ["TESTBED_CACHE_DIR"] = old


def mission_flight_seed(mission, flight_seed: int) -> int:
    """The seed a run of ``mission`` flies with: ``flight_seed`` when the mission has
    turbulence (its only random element), else 0, so that one cached truth serves every
    sensor seed (the rule of :func:`run_mission` and of the campaigns' flight grouping)."""
    turbulent = mission.wind is not None and mission.wind.turbulence != "none"
    return int(flight_seed) if turbulent else 0


def fly_truth(mission, imu_rate_hz: float | None = None, seed: int = 0, progress=None,
              use_cache: bool = True, cache_dir=None):
    """(truth, meta, from_cache) of a loaded mission: the truth cache, else a flight.

    ``progress``: a progress factory (see the module) or None; ``cache_dir``: truth cache
    directory (None: ``$TESTBED_CACHE_DIR`` or the default, :func:`testbed.flight.cache.cache_root`).
    """
    from testbed.flight import memo
    from testbed.flight.cache import fly_cached

    with _cache_dir(cache_dir):
        hit = memo.recall(mission, imu_rate_hz, seed) if use_cache else None
        if hit is not None:
            return (*hit, True)
        cb, close = (progress or _silent)(f"flying {mission.name} ({mission.aircraft.name})",
                                          estimate_duration_s(mission) if progress else None)
        try:
            truth, meta, cached = fly_cached(mission, imu_rate_hz, seed, progress=cb, use_cache=use_cache)
        finally:
            close()
        if use_cache and cached:
            memo.remember(mission, imu_rate_hz, seed, truth, meta)
        return truth, meta, cached


#: run_mission does not hold a truth larger than this [bytes] (about an hour at 200 Hz) while
#: the navigator runs (which never sees truth): it reads it again from the cache for scoring
_RELEASE_TRUTH_B = 200e6


def load_truth(mission_path, aircraft: str | None = None, imu_rate_hz: float | None = None,
               seed: int = 0, progress=None, use_cache: bool = True, cache_dir=None):
    """(mission, truth, meta, from_cache) of a mission file (:func:`fly_truth`)."""
    from testbed.flight.missions import load_mission

    mission = load_mission(mission_path, aircraft)
    return (mission, *fly_truth(mission, imu_rate_hz, seed, progress, use_cache, cache_dir))


def available_platforms() -> tuple[tuple[str, ...], bool]:
    """(platforms whose module exists, in PLATFORM_NAMES order; whether the master exists).

    Only a *missing* module is skipped; a module that exists but fails to import raises."""
    from testbed.nav.platforms import PLATFORM_NAMES, platform_class

    names = []
    for p in PLATFORM_NAMES:
        try:
            platform_class(p)
        except ModuleNotFoundError as e:
            if not (e.name or "").startswith("testbed.nav.platforms."):
                raise               # the module exists but imports something missing
            continue
        names.append(p)
    return tuple(names), importlib.util.find_spec("testbed.nav.master") is not None


@dataclass
class RunResult:
    """Everything one run produced."""
    mission_path: str
    mission: object                 # testbed.flight.missions.Mission
    imu: str                        # grade name as given (a name or a .toml path)
    gnss: str
    seed: int
    flight_seed: int
    truth: pd.DataFrame
    meta: dict                      # the truth's run.json
    from_cache: bool
    streams: dict                   # sensed streams (imu, imu_bias, gnss, baro, airspeed)
    sensor_errors: dict             # realized sensor errors (errors.json of testbed sense)
    outages: list                   # GNSS outages applied, [(start_s, duration_s)]
    config: object                  # testbed.nav.navigator.NavConfig
    run: object                     # testbed.nav.navigator.NavRun
    score: dict                     # testbed.scoring.score_run
    wall_s: dict = field(default_factory=dict)   # per stage
    skipped_platforms: tuple = ()
    cache_dir: object = None        # the truth cache directory given to run_mission

    def full_truth(self) -> pd.DataFrame:
        """The whole truth table: ``truth``, or (a long flight's, whose ``truth`` holds the
        scoring columns only, see :func:`run_mission`) read from the truth cache."""
        from testbed.io.schema import TRUTH_COLS
        if list(self.truth.columns) == list(TRUTH_COLS):
            return self.truth
        return fly_truth(self.mission, None, self.flight_seed, cache_dir=self.cache_dir)[0]

    def __repr__(self) -> str:
        """One line (a notebook cell showing the dataclass printed ~86 KB of tables)."""
        return (f"RunResult(mission={self.mission.name!r}, aircraft={self.mission.aircraft.name!r}, "
                f"imu={self.imu!r}, gnss={self.gnss!r}, seed={self.seed}, "
                f"platforms={list(self.score.get('platforms', []))}, {_master_summary(self.score)}"
                f"truth {len(self.truth)} rows{' from the cache' if self.from_cache else ''})")

    def _repr_html_(self) -> str:
        """Jupyter: the per-mode error table of ``testbed run``."""
        import html

        from testbed.scoring import format_score
        return f"<pre>{html.escape(format_score(self.score))}</pre>"


def _scoring_truth(mission, flight_seed: int, meta: dict, cache_dir) -> pd.DataFrame:
    """The truth columns scoring reads (:data:`testbed.scoring.SCORED_TRUTH_COLS`) of a
    flight just flown or read: from its cache entry, else (gone meanwhile) flown again."""
    from testbed.errors import InputError
    from testbed.flight.cache import cache_root
    from testbed.io.rundir import read_truth
    from testbed.scoring import SCORED_TRUTH_COLS
    with _cache_dir(cache_dir):
        try:
            return read_truth(cache_root() / "truth" / meta["cache_key"], columns=SCORED_TRUTH_COLS)[0]
        except (InputError, KeyError):
            return fly_truth(mission, None, flight_seed)[0][list(SCORED_TRUTH_COLS)]


def _master_summary(score: dict) -> str:
    m = (score.get("overall") or {}).get("master") or {}
    if m.get("pos_h_rms_m") is None:
        return ""
    return f"master RMS {m['pos_h_rms_m']:.3g} m horizontal, {m.get('heading_rms_deg', float('nan')):.3g} deg heading, "


def factory_calibration(calibration, grade, seed: int, unit_seed: int | None):
    """(Calibration or None, the IMU part) of a run (see :func:`run_mission`).

    A file must be of the run's grade and, when ``unit_seed`` is given, of that part
    (compensating another part's coefficients is a different experiment: say so)."""
    from testbed.errors import InputError
    if calibration is None or str(calibration) == "none":
        return None, (int(seed) if unit_seed is None else int(unit_seed))
    from testbed.calibration.table import PROCEDURES
    if str(calibration) in PROCEDURES:
        from testbed.calibration.estimate import calibrate
        part = int(seed) if unit_seed is None else int(unit_seed)
        return calibrate(grade, str(calibration), unit_seed=part).calibration(date="simulated"), part
    from testbed.calibration.calfile import load_calibration
    cal = load_calibration(calibration)
    if cal.grade != grade.name:
        raise InputError(f"{calibration}: grade: {cal.grade!r}, but the run's IMU is {grade.name!r} "
                         f"(calibrate that grade: testbed calibrate {grade.name})")
    if cal.unit_seed is None:
        return cal, int(seed) if unit_seed is None else int(unit_seed)
    if unit_seed is not None and int(unit_seed) != int(cal.unit_seed):
        raise InputError(f"{calibration}: unit_seed: {cal.unit_seed}, but the run's IMU part is "
                         f"{unit_seed} (allowed: the file's part, or calibrate part {unit_seed})")
    return cal, int(cal.unit_seed)


def run_mission(mission_path, aircraft: str | None = None, imu: str = "book-mems",
                gnss: str = "single", outages=(), seed: int = 1, cache_dir=None,
                progress=None, flight_seed: int | None = None, calibration=None,
                unit_seed: int | None = None, before_flight=None, mag: bool = False,
                air_data: bool = True, faults=()) -> RunResult:
    """Fly (from the truth cache when there), sense, navigate and score one mission.

    mission_path : mission TOML or a shipped mission's name (``"maneuvering"``); aircraft : airframe override; imu : IMU grade name or
    grade TOML (:func:`testbed.sensors.grades.load_grade`); gnss : receiver spec name or
    TOML (:func:`testbed.sensors.sense.gnss_spec`); outages : extra GNSS outages
    ((start_s, duration_s) pairs or "START:DURATION" strings, added to the mission's
    ``[[gnss_outages]]``); seed : the run's seed (see the module docstring); cache_dir :
    truth cache directory; progress : a progress factory (see the module) or None;
    flight_seed : the wind/turbulence seed (None: ``seed``); either way it is used only by a
    mission with turbulence, any other flies with seed 0.  calibration : None, a calibration
    file (``testbed calibrate --out``) or a procedure name ("six-position", ...: the run's
    part is calibrated with it first); the navigator compensates the raw increments with it
    and takes its residual uncertainties as its IMU prior.  unit_seed : the IMU part (its
    eq. 7.1 coefficients; None: a calibration file's part, else ``seed``).  before_flight : a
    callable run once every input is checked, before the flight (the CLI checks its output
    directory there).  mag : the aircraft carries a magnetometer (the sensor model's default
    :class:`~testbed.sensors.mag.MagSpec`; the ``ekf`` takes heading from it); air_data
    False: the navigator leaves the (still sensed) airspeed stream unused.  faults : injected
    faults (:mod:`testbed.sensors.faults`: tables or ``KIND,key=value,...`` strings, added to
    the mission's ``[[faults]]``).  The outages and faults are checked against the flight
    once it is known (before the sensors): each must start within it, and no outage may
    cover all of it.

    Every platform whose module exists runs, and the master when ``testbed.nav.master``
    exists (:func:`available_platforms`).  Raises :class:`testbed.errors.InputError` on bad
    input (mission, grade, spec, outages) and when the streams cannot be aligned.

    A truth of more than :data:`_RELEASE_TRUTH_B` bytes (about an hour at 200 Hz) is let go
    while the navigator runs, and its scoring columns (:data:`testbed.scoring.SCORED_TRUTH_COLS`)
    are read again from the truth cache after it: ``RunResult.truth`` then holds those
    (``wall_s["fly"]`` includes the read), :meth:`RunResult.full_truth` the whole table; the
    NavRun then keeps no compensated increments, yaw reference or master features (None).
    """
    from testbed.flight.memo import truth_bytes
    from testbed.flight.missions import load_mission
    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig, navigate
    from testbed.nav.platforms import PLATFORM_NAMES
    from testbed.scoring import score_run
    from testbed.sensors.gnss import check_outages, parse_outages
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import SensorSuite, gnss_spec, sense

    from testbed.sensors.faults import check_faults, parse_faults
    wall = {}
    extra = parse_outages(list(outages), source="outages")
    fault_list = parse_faults(list(faults), source="faults")
    grade = load_grade(imu)          # bad input fails before the flight
    spec = gnss_spec(gnss)
    cal, part = factory_calibration(calibration, grade, int(seed), unit_seed)
    from testbed.resources import mission_file
    mission_path = mission_file(mission_path)       # a shipped mission's name: its file, recorded so
    mission = load_mission(mission_path, aircraft)
    flight_seed = mission_flight_seed(mission, int(seed) if flight_seed is None else int(flight_seed))
    if before_flight is not None:
        before_flight()

    t0 = time.perf_counter()
    truth, meta, cached = fly_truth(mission, None, flight_seed, progress=progress, cache_dir=cache_dir)
    wall["fly"] = time.perf_counter() - t0
    span = (float(truth["t_s"].iloc[0]), float(truth["t_s"].iloc[-1]))
    check_outages(extra, *span, source="outages")
    check_outages(mission.gnss_outages, *span, source=f"{mission.path}: gnss_outages")
    fault_list = tuple(mission.faults) + fault_list
    check_faults(fault_list, *span, source="faults")

    t0 = time.perf_counter()
    from testbed.sensors.mag import MagSpec
    suite = SensorSuite(imu=grade, gnss=spec, imu_unit_seed=part, mag=MagSpec() if mag else None,
                        faults=fault_list, **_gnss_context(spec, mission))
    streams, sensor_errors = sense(truth, suite, seed=int(seed),
                                   outages=list(extra) + list(mission.gnss_outages))
    applied = [(float(s), float(d)) for s, d in streams["gnss"].attrs.get("outages", [])]
    wall["sense"] = time.perf_counter() - t0

    names, have_master = available_platforms()
    skipped = tuple(p for p in PLATFORM_NAMES if p not in names)
    prior = ImuPrior.from_grade(grade) if cal is None else ImuPrior(**cal.residual_prior(grade))
    tight = _tight_platform(spec, streams)
    cfg = NavConfig(prior=prior, grade=grade, calibration=cal,
                    gnss_lever_arm_b_m=_gnss_lever_arm(spec, streams["gnss"]),
                    platforms=names + tuple(tight), master=have_master, params=tight,
                    air_data=bool(air_data), faults=fault_list)
    t_end = float(truth["t_s"].iloc[-1])
    release = truth_bytes(truth) > _RELEASE_TRUTH_B
    if release:             # a long flight: its truth is not in memory beside the navigator's
        del truth
    cb, close = (progress or _silent)(f"navigating {mission.name}", t_end)
    t0 = time.perf_counter()
    try:
        run = navigate(streams["imu"], streams["gnss"], streams["baro"], cfg, progress=cb,
                       airspeed=streams.get("airspeed"), mag=streams.get("mag"))
    finally:
        close()
    wall["navigate"] = time.perf_counter() - t0

    if release:             # what scoring reads, from the cache entry
        # and the navigator's working arrays go: the master has used them and no later
        # stage reads them (136 bytes per IMU sample, 0.4 GB of a 4 h flight)
        run.dtheta_rad = run.dv_mps = None
        run.yaw_ref = run.master_features = None
        t0 = time.perf_counter()
        truth = _scoring_truth(mission, flight_seed, meta, cache_dir)
        wall["fly"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    score = score_run(truth, run, applied, mission=mission.name, aircraft=mission.aircraft.name,
                      imu=grade.name, seed=int(seed))
    wall["score"] = time.perf_counter() - t0
    return RunResult(str(mission_path), mission, str(imu), str(gnss), int(seed), flight_seed,
                     truth, meta, cached, streams, sensor_errors, applied, cfg, run, score, wall,
                     skipped, cache_dir)


def _gnss_context(spec, mission) -> dict:
    """SensorSuite fields a satellite-level GNSS spec needs: the airframe's antenna and the
    mission's GPS time (nothing for a PV spec)."""
    if getattr(spec, "kind", None) != "satellites":
        return {}
    from testbed.sensors.gnss_sat.spec import load_antenna
    return {"gnss_antenna": load_antenna(mission.aircraft.name), "gps_week": mission.start.gps_week,
            "gps_sow_s": mission.start.gps_sow_s}


def _tight_platform(spec, streams) -> dict:
    """{"ekf_tc": its parameters} for a satellite-level GNSS run (the tightly coupled filter
    reads the per-satellite observations and the receiver clock's model), else {}."""
    if getattr(spec, "kind", None) != "satellites" or "gnss_obs" not in streams:
        return {}
    return {"ekf_tc": {"obs": streams["gnss_obs"], "latency_s": spec.latency_s,
                       "clock_h0": spec.clock_h0, "clock_h_2": spec.clock_h_2,
                       "elevation_mask_deg": spec.elevation_mask_deg}}


def _gnss_lever_arm(spec, gnss) -> tuple:
    """The antenna lever arm the navigator is told: the spec's, or (satellite-level GNSS) the
    one the sensed stream records (the airframe's antenna unless the spec overrides it)."""
    if getattr(spec, "kind", None) == "satellites":
        return tuple(gnss.attrs["lever_arm_b_m"])
    return spec.lever_arm_b_m


# ---------------------------------------------------------------------------
# the run directory
# ---------------------------------------------------------------------------

SCORE_FILE = "score.json"
ERRORS_PNG = "errors.png"
MODES_PNG = "modes.png"
SUMMARY_PNG = "summary.png"
#: a satellite-level GNSS run's satellites tracked and HDOP against bank angle (issue 15)
SATELLITES_PNG = "satellites.png"


def _figure(name: str, fmt: str) -> str:
    """``errors.png`` as ``errors.<fmt>``."""
    return str(Path(name).with_suffix("." + fmt))


def _write_truth_of(result: RunResult, out: Path) -> list[Path]:
    """truth.parquet and run.json of the run: hard links to the flight's truth cache entry
    when it is there (tens to hundreds of MB, the same bytes: a flight just flown wrote it
    too), else written."""
    from testbed.flight.cache import cache_root
    from testbed.io.rundir import META_FILE, TRUTH_FILE, write_truth

    key = result.meta.get("cache_key")
    with _cache_dir(result.cache_dir):
        entry = cache_root() / "truth" / key if key else None
    if entry is not None and (entry / TRUTH_FILE).is_file() and (entry / META_FILE).is_file():
        paths = []
        for name in (TRUTH_FILE, META_FILE):
            dst = out / name
            tmp = out / f".{name}.link.tmp"
            tmp.unlink(missing_ok=True)
            try:
                os.link(entry / name, tmp)
            except OSError:               # another filesystem: copy
                shutil.copyfile(entry / name, tmp)
            os.replace(tmp, dst)
            paths.append(dst)
        return paths
    return [write_truth(out, result.full_truth(), result.meta), out / META_FILE]


def write_run(result: RunResult, out_dir, nav_rate_hz="default", plot_format: str = "png",
              all_platforms: bool = False) -> list[Path]:
    """Write a run directory (created if needed), each file atomically; returns the paths:
    ``score.json`` (strict JSON: a figure that does not exist is ``null``), ``nav.parquet``,
    ``errors.png`` (the master and the two platforms with the best overall horizontal RMS;
    every platform with ``all_platforms``), ``modes.png``, ``summary.png`` (per-mode RMS bars
    of every platform), with satellite-level GNSS ``satellites.png`` (tracked satellites and
    HDOP against bank angle, :mod:`testbed.satellite_plot`) (``plot_format`` "pdf" or "svg":
    ``errors.pdf``, ... instead), the truth
    (``truth.parquet`` and ``run.json``, as ``testbed fly`` writes them) and the sensed streams
    (``imu.parquet``, ``gnss.parquet``, ``baro.parquet``, ... and ``errors.json``, as
    ``testbed sense`` writes them), so that the directory holds everything the run saw.

    ``nav_rate_hz``: rows of ``nav.parquet`` per second [Hz], the run's IMU rate divided by a
    whole number (``"default"``: :data:`DEFAULT_NAV_RATE_HZ` where it divides the IMU rate,
    see :func:`nav_stride`; None or ``"full"``: every IMU row);
    the schema metadata records it (``nav_rate_hz``, ``nav_stride`` IMU samples per row,
    ``imu_rate_hz``).  :class:`~testbed.errors.InputError` for another rate, before anything
    is written."""
    from testbed.io.rundir import atomic_output, nominal_imu_rate_hz
    from testbed.jsontext import json_text
    from testbed.plots import plot_errors, plot_mode_summary, plot_modes, shown_platforms
    from testbed.scoring import error_magnitudes
    from testbed.sensors.sense import write_streams

    imu_rate = nominal_imu_rate_hz(result.sensor_errors, result.run.t_s)
    stride = nav_stride(imu_rate, nav_rate_hz)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [*_write_truth_of(result, out), *write_streams(out, result.streams, result.sensor_errors)]
    p = out / SCORE_FILE
    with atomic_output(p, "w") as f:
        f.write(json_text(result.score, indent=2) + "\n")
    paths.append(p)

    paths.append(write_nav_parquet(out / NAV_FILE, result.run, {
        "mission": result.mission.name, "aircraft": result.mission.aircraft.name,
        "imu": result.score["imu"], "gnss": result.gnss, "seed": str(result.seed)},
        stride=stride, imu_rate_hz=imu_rate))

    # the plots bin every line to a few thousand points: one platform's errors at a time
    t, labels, errs = error_magnitudes(result.truth, result.run)
    from testbed.scoring import scored_rows
    rows = scored_rows(result.truth, result.run)       # the rows of errs
    sigmas = {k: np.asarray(v)[rows] for k, v in (result.run.sigmas or {}).items()}
    title = (f"{result.mission.name} | {result.mission.aircraft.name} | IMU {result.score['imu']} | "
             f"GNSS {result.gnss} | seed {result.seed}")
    shown = shown_platforms(result.score.get("overall") or {}, errs, all_platforms=all_platforms)
    paths.append(plot_errors(t, {p: errs[p] for p in shown}, sigmas, labels, out / _figure(ERRORS_PNG, plot_format),
                             title=title, outages=result.outages))
    det = None if result.run.mode is None else np.asarray(result.run.mode)[rows]
    paths.append(plot_modes(t, labels, det, out / _figure(MODES_PNG, plot_format),
                            title=title, accuracy=(result.score.get("mode_detection") or {}).get("accuracy")))
    paths.append(plot_mode_summary(result.score, out / _figure(SUMMARY_PNG, plot_format), title=title))
    if "gnss_obs" in result.streams:
        from testbed.satellite_plot import plot_satellites, satellites_by_epoch
        table = satellites_by_epoch(result.truth, result.streams["gnss"], result.streams["gnss_obs"])
        paths.append(plot_satellites(table, out / _figure(SATELLITES_PNG, plot_format), title=title))
    return paths
