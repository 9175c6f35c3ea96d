"""``testbed`` command line.  Thin: parse, call the stage, print, map errors to exit codes.

Exit codes: 0 success; 1 a check that failed, or an internal error; 2 bad input or usage
(a malformed mission, an unknown airframe, a mission the aircraft cannot fly, an option out
of range, an output path that cannot be written).

Errors: every foreseeable problem is one message on stderr naming the file, field or option
and what is allowed (``FILE: FIELD: PROBLEM (allowed: ...)``), exit 2.  Anything else is a
bug: one line ``testbed: internal error: TYPE: MESSAGE (details in LOG; --debug shows the
traceback)`` and exit 1, the traceback written to ``LOG`` under :func:`error_log_dir`
(``$TESTBED_CACHE_DIR/errors``, else ``~/.cache/testbed/errors``).  ``--debug`` (before or
after the command) prints the traceback instead.  Ctrl-C: "interrupted", exit 130.

Option ranges (checked at parse time, NaN and inf refused): seeds 0 <= N <= 2^63 - 1 (they
are stored as int64); ``fly``/``closure`` ``--imu-rate`` 50..1000 Hz; ``sense`` and
``stream`` rates 0 < HZ <= 1000; ``--lever-arm`` components within +-50 m; ``--outage``
START >= 0, DURATION > 0 (and checked against the flight where it is known);
``--workers`` 1..256; ``allan --hours`` 0.01..48; ``stream --speed`` 0..1000,
``--duration`` 0 < S <= 86400.  Output paths (``--out``, ``--tlog``, ``--baseline`` with
``--update``) are checked writable before any flight or campaign starts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from testbed.tomlcheck import MAX_SEED

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED = 130
MAX_WORKERS = 256
#: Lever arms: the GNSS spec's bound (an IMU farther than this from the CG is a typo).
MAX_LEVER_ARM_M = 50.0


class _Parser(argparse.ArgumentParser):
    def error(self, message):   # usage errors: exit 2 with the usage line, no traceback
        self.print_usage(sys.stderr)
        if message.endswith("expected one argument"):
            message += " (a value starting with '-' is given as OPTION=VALUE, e.g. --outage=-5:10)"
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


# ---------------------------------------------------------------- option types
def int_arg(lo: int, hi: int, hi_text: str | None = None):
    """An argparse type: an integer lo <= N <= hi (``hi_text`` shows hi in messages)."""
    allowed = f"{lo} <= N <= {hi_text or hi}"

    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed: {allowed})") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is out of range (allowed: {allowed})")
        return v
    parse.__name__ = "integer"
    return parse


#: A seed: numpy's SeedSequence takes any N >= 0; the store and the Parquet metadata keep
#: seeds as int64.
seed_arg = int_arg(0, MAX_SEED, "2^63-1")


def number_arg(key: str = "X", lo=None, hi=None, lo_open=False, unit: str = "", field: str | None = None):
    """An argparse type: a finite float in the range (``key`` names it in the allowed text,
    ``unit`` follows the value, ``field`` prefixes the problem: ``imu_rate_hz: 0 is out of
    range``).  NaN and inf are out of every range."""
    from testbed.tomlcheck import fmt, range_text
    allowed = range_text(key, lo, hi, lo_open) if (lo, hi) != (None, None) else "a finite number"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: {allowed})") from None
        bad = (not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo))
               or (hi is not None and v > hi))
        if bad:
            raise argparse.ArgumentTypeError(f"{field + ': ' if field else ''}{fmt(v)}{unit} is out of "
                                             f"range (allowed: {allowed})")
        return v
    parse.__name__ = "number"
    return parse


workers_arg = int_arg(1, MAX_WORKERS)


# ------------------------------------------------------------- JSON output
from testbed.jsontext import json_text  # noqa: E402  (also cli.json_text, as the tests call it)


# ------------------------------------------------------------- output paths
def out_dir(path, option: str) -> Path:
    """Create directory ``path`` (parents too) and prove it writable, before expensive work;
    InputError naming ``option`` when it is a file, under /proc, read-only, ..."""
    import tempfile

    from testbed.errors import InputError
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option}: {p} exists and is not a directory (allowed: a new or existing directory)")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:
        raise InputError(f"{option}: cannot write to {p}: {e.strerror or e} (allowed: a directory "
                         f"you can create and write)") from None
    return p


def out_file(path, option: str, create_dir: bool = True) -> Path:
    """Check that file ``path`` can be written: InputError naming ``option`` when it is a
    directory, read-only, or its directory cannot be written (or, without ``create_dir``,
    does not exist)."""
    from testbed.errors import InputError
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option}: {p} is a directory (allowed: a file name)")
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(f"{option}: {p} is not writable (allowed: a file you can write)")
    if not create_dir and not p.parent.is_dir():
        raise InputError(f"{option}: {p}: not a file in an existing directory (allowed: a file "
                         f"in an existing directory)")
    out_dir(p.parent, option)
    return p


def _progress_bar(total_s: float | None, enabled: bool, desc: str):
    """(callback(sim_t_s), close()) for progress in simulated seconds on stderr: a tqdm bar
    on a terminal, else a line every few seconds (:mod:`testbed.progress`); no-op when
    disabled."""
    if not enabled:
        return None, (lambda: None)
    from testbed.progress import LineBar
    if not sys.stderr.isatty():
        line = LineBar(round(total_s) if total_s else None, desc, "sim s")

        def cb_line(t_s: float) -> None:
            if line.total is not None and t_s > line.total:
                line.total = round(t_s * 1.1)
            line.update(t_s - line.n)
        return cb_line, line.close
    from tqdm import tqdm
    bar = tqdm(total=round(total_s) if total_s else None, unit="sim s", desc=desc, leave=False, dynamic_ncols=True,
               bar_format="{desc}: {n:.0f}/{total_fmt} sim s [{elapsed}<{remaining}, {rate_fmt}]"
               if total_s else None)

    def cb(t_s: float) -> None:
        if bar.total is not None and t_s > bar.total:    # the estimate was short
            bar.total = round(t_s * 1.1)
        bar.update(t_s - bar.n)
    return cb, bar.close


def _progress(enabled: bool):
    """A progress factory for :mod:`testbed.pipeline` (tqdm bars; None when disabled)."""
    return (lambda desc, total_s: _progress_bar(total_s, True, desc)) if enabled else None


def _load_truth(mission_path: str, aircraft: str | None, imu_rate: float | None, seed: int,
                show_progress: bool, use_cache: bool = True, out: str | None = None):
    """(mission, truth, meta, from_cache, out dir or None): the mission is checked, then
    ``out`` (``--out``) is created and proved writable, then it is flown (or read)."""
    from testbed.flight.missions import load_mission
    from testbed.pipeline import fly_truth
    mission = load_mission(mission_path, aircraft)
    where = out_dir(out, "--out") if out is not None else None
    truth, meta, cached = fly_truth(mission, imu_rate, seed, progress=_progress(show_progress),
                                    use_cache=use_cache)
    return mission, truth, meta, cached, where


def cmd_fly(a) -> int:
    from testbed.flight.summary import flight_summary, format_summary
    from testbed.io.rundir import write_truth
    from testbed.plots import plot_flight

    _, truth, meta, cached, out = _load_truth(a.mission, a.aircraft, a.imu_rate, a.seed,
                                              show_progress=True,
                                              use_cache=not a.no_cache, out=a.out)
    write_truth(out, truth, meta)
    files = [str(out / "truth.parquet"), str(out / "run.json")]
    if not a.no_plot:
        files.append(str(plot_flight(truth, meta, out / f"flight.{a.plot_format}")))
    s = flight_summary(truth, meta)
    s.update(from_cache=cached, out_dir=str(out), files=files)
    if not cached:
        s["wall_s"] = meta.get("wall_s")
    if a.json:
        print(json_text(s, indent=2))
    else:
        how = "from the truth cache" if cached else (
            f"flown in {meta['wall_s']:.1f} s ({s['duration_s'] / meta['wall_s']:.0f}x real time)")
        print(format_summary(s, ["", f"truth {how}; wrote " + ", ".join(files)]))
    return EXIT_OK


def cmd_closure(a) -> int:
    from testbed.closure import closure_summary

    _, truth, meta, _, _ = _load_truth(a.mission, a.aircraft, a.imu_rate, a.seed,
                                       show_progress=True)
    r = closure_summary(truth, meta, gravity=a.gravity)
    if a.json:
        print(json_text(r, indent=2))
    else:
        print(_format_closure(r))
    return EXIT_OK


def _format_closure(r: dict) -> str:
    return (f"closure of {r['mission']} on {r['aircraft']} ({r['duration_s']:.0f} s at "
            f"{r['imu_rate_hz']:.0f} Hz, perfect IMU, {r['gravity']} gravity, vertical channel open):\n"
            f"  max horizontal position error {r['pos_err_h_m']:.3e} m\n"
            f"  max vertical position error   {r['pos_err_v_m']:.3e} m\n"
            f"  max velocity error            {r['vel_err_mps']:.3e} m/s\n"
            f"  max attitude error            {r['att_err_deg']:.3e} deg")


def cmd_export(a) -> int:
    from testbed.io.export import export_run
    from testbed.io.rundir import TRUTH_FILE, read_meta

    if (Path(a.run_dir) / TRUTH_FILE).is_file():
        read_meta(a.run_dir)               # not a run directory: say so before creating --out
        out_dir(a.out, "--out")
    paths = export_run(a.run_dir, a.format, a.out)
    for p in paths:
        print(p)
    return EXIT_OK


def _default_run_dir(mission: str, imu: str, seed: int) -> Path:
    return Path("runs") / f"{Path(mission).stem}-{Path(imu).stem}-s{seed}"


def _outage_args(items) -> tuple:
    """--outage strings -> (start_s, duration_s) pairs; InputError naming a malformed one."""
    from testbed.errors import InputError
    from testbed.sensors.gnss import parse_outages
    for text in items:
        try:
            _, _ = (float(x) for x in text.split(":"))
        except ValueError:
            raise InputError(f"--outage: {text!r} is not START:DURATION (allowed: two numbers "
                             f"in s, e.g. 300:60)") from None
    return parse_outages(list(items), source="--outage")


def _nav_rate_arg(text, mission: str, aircraft, imu: str):
    """--nav-rate HZ|full -> write_run's nav_rate_hz ("default" when not given), a rate checked
    against the run's IMU rate before anything is flown."""
    from testbed.errors import InputError
    from testbed.pipeline import nav_stride
    if text is None or str(text).strip() == "full":
        return "default" if text is None else None
    try:
        rate = float(text)
    except ValueError:
        raise InputError(f"--nav-rate: {text!r} is not a rate (allowed: HZ, the IMU rate divided by a "
                         f"whole number, or full)") from None
    from testbed.flight.missions import load_mission
    from testbed.sensors.grades import load_grade
    imu_rate = load_grade(imu).output_rate_hz or load_mission(mission, aircraft).imu_rate_hz
    nav_stride(imu_rate, rate)
    return rate


def _run(mission: str, aircraft, imu: str, gnss: str, outage, seed: int, out, as_json: bool,
         calibration=None, unit_seed=None, nav_rate=None, plot_format: str = "png",
         all_platforms: bool = False, mag: bool = False, air_data: bool = True) -> int:
    from testbed.pipeline import run_mission, write_run
    from testbed.scoring import format_score

    outages = _outage_args(outage or [])
    nav_rate_hz = _nav_rate_arg(nav_rate, mission, aircraft, imu)
    out = Path(out) if out else _default_run_dir(mission, imu, seed)
    r = run_mission(mission, aircraft=aircraft, imu=imu, gnss=gnss, outages=outages, seed=seed,
                    progress=_progress(True),
                    calibration=calibration, unit_seed=unit_seed, mag=mag, air_data=air_data,
                    before_flight=lambda: out_dir(out, "--out"))
    paths = write_run(r, out, nav_rate_hz=nav_rate_hz, plot_format=plot_format, all_platforms=all_platforms)
    if as_json:
        print(json_text(r.score, indent=2))
        return EXIT_OK
    print(format_score(r.score))
    if r.config.calibration is not None:
        c = r.config.calibration
        n = sum(e.estimate is not None for e in c.coefficients.values())
        print(f"IMU part {r.sensor_errors['imu']['unit_seed']} compensated with its {c.procedure} "
              f"calibration ({n} of {len(c.coefficients)} eq. 7.1 coefficients estimated)")
    how = "from the truth cache" if r.from_cache else f"flown in {r.wall_s['fly']:.1f} s"
    print(f"truth {how}; navigated in {r.wall_s['navigate']:.1f} s"
          + (f"; platforms not available: {', '.join(r.skipped_platforms)}" if r.skipped_platforms else ""))
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK


def cmd_run(a) -> int:
    """Fly (cached), sense, navigate, score; print the per-mode table or the JSON."""
    return _run(a.mission, a.aircraft, a.imu, a.gnss, a.outage, a.seed, a.out, a.json,
                a.calibration, a.unit_seed, a.nav_rate, a.plot_format, a.all_platforms,
                mag=getattr(a, "mag", False), air_data=not getattr(a, "no_air_data", False))


def _heading_arg(text: str):
    """--initial-heading: "log" or a number of degrees, -360 <= DEG <= 360 (argparse type)."""
    return "log" if text == "log" else number_arg("DEG", -360, 360, field="--initial-heading")(text)


def _triple_arg(name: str, limits):
    """An argparse type: three comma-separated finite numbers within ``limits`` ((lo, hi) each)."""
    def parse(text: str):
        parts = text.split(",")
        if len(parts) != 3:
            raise argparse.ArgumentTypeError(f"{name}: {text!r} is not three comma-separated numbers "
                                             f"(allowed: e.g. {','.join(str(lo) for lo, _ in limits)})")
        return tuple(number_arg("X", lo, hi, field=name)(x) for x, (lo, hi) in zip(parts, limits))
    parse.__name__ = "numbers"
    return parse


def _threshold_arg(text: str):
    """--align-threshold NAME=VALUE (argparse type): (NAME, value); names and ranges are
    checked by testbed.replay.align_kwargs."""
    name, eq, value = text.partition("=")
    if not eq or not name:
        raise argparse.ArgumentTypeError(f"--align-threshold: {text!r} is not NAME=VALUE (allowed: e.g. "
                                         f"min_static_s=10, static.accel_norm_mps2=0.3)")
    return name.strip(), number_arg("VALUE", field=f"--align-threshold {name.strip()}")(value)


def cmd_replay(a) -> int:
    """Replay a recorded flight log through the navigator; print the table against its reference."""
    from testbed.replay import format_replay, replay_log, write_replay

    out = Path(a.out) if a.out else Path("runs") / f"replay-{Path(a.log).stem}"
    if out.exists() and not out.is_dir():
        from testbed.errors import InputError
        raise InputError(f"--out: {out} exists and is not a directory (allowed: a new or existing directory)")
    out_dir(out.parent, "--out")
    heading = a.initial_heading
    r = replay_log(a.log, fmt=a.format, imu_grade=a.imu_grade, imu_prior=a.imu_prior,
                   imu_instance=a.imu_instance, reference=a.reference, start_s=a.start, end_s=a.end,
                   vehicle=a.vehicle, align=a.align, initial_heading_deg=heading,
                   gnss_latency_s=a.gnss_latency, align_thresholds=dict(a.align_threshold or ()),
                   initial_attitude_deg=a.initial_attitude, initial_position=a.initial_position,
                   progress=_progress_bar(None, True, "replaying")[0])
    paths = write_replay(r, out)
    if a.json:
        print(json_text(r.score, indent=2))
        return EXIT_OK
    print(format_replay(r))
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK


def cmd_demo(a) -> int:
    """``testbed run`` on the demo mission (c172x, book-mems, single GNSS, seed 1)."""
    rc = _run(a.mission, a.aircraft, "book-mems", "single", [], a.seed, a.out, False,
              plot_format=a.plot_format, all_platforms=a.all_platforms)
    print(DEMO_NOTE)
    return rc


#: the demo's last line: why two platforms' errors are kilometres (they are meant to be)
DEMO_NOTE = ("note: schuler (free inertial) and self_damped take no GNSS position, so a MEMS IMU's "
             "biases grow their position errors to kilometres; gnss_damped, ekf, scalar and the "
             "master are the aided ones")


def _vector3(text: str | None, option: str) -> tuple[float, float, float]:
    from testbed.errors import InputError
    if text is None:
        return (0.0, 0.0, 0.0)
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    lim = MAX_LEVER_ARM_M
    if len(v) != 3:
        raise InputError(f"{option}: {text!r} is not a vector (allowed: X,Y,Z in m, body FRD)")
    if not all(math.isfinite(x) and abs(x) <= lim for x in v):
        raise InputError(f"{option}: {text!r} is out of range (allowed: X,Y,Z in m, body FRD, "
                         f"each finite and within +-{lim:g} m)")
    return v


def cmd_sense(a) -> int:
    from testbed.io.rundir import read_truth
    from testbed.sensors.gnss import check_outages
    from testbed.sensors.grades import load_grade
    from testbed.sensors.mag import MagSpec
    from testbed.sensors.sense import SensorSuite, gnss_spec, sense, write_streams

    truth, meta = read_truth(a.run_dir)
    t_span = (float(truth["t_s"].iloc[0]), float(truth["t_s"].iloc[-1]))
    outages = list(check_outages(_outage_args(a.outage or []), *t_span, source="--outage"))
    mission_path = meta.get("mission_path")
    if isinstance(mission_path, str) and mission_path and Path(mission_path).is_file():
        from testbed.flight.missions import load_mission
        m = load_mission(mission_path, meta.get("aircraft") if isinstance(meta.get("aircraft"), str) else None)
        outages += list(check_outages(m.gnss_outages, *t_span, source=f"{mission_path}: gnss_outages"))
    spec = gnss_spec(a.gnss)
    sat_ctx = {}
    if getattr(spec, "kind", None) == "satellites":
        from testbed.sensors.gnss_sat.spec import load_antenna
        ac = meta.get("aircraft") if isinstance(meta.get("aircraft"), str) else None
        sat_ctx = {"gnss_antenna": load_antenna(ac), "gps_week": int(meta.get("gps_week", 2400)),
                   "gps_sow_s": float(meta.get("gps_sow_s", 302400.0))}
    suite = SensorSuite(imu=load_grade(a.imu), gnss=spec,
                        mag=MagSpec() if a.mag else None, imu_output_rate_hz=a.imu_rate,
                        imu_lever_arm_b_m=_vector3(a.lever_arm, "--lever-arm"),
                        imu_disabled=tuple(a.disable or ()), imu_unit_seed=a.unit_seed, **sat_ctx)
    out = out_dir(a.out or a.run_dir, "--out" if a.out else "RUN_DIR")
    streams, errors = sense(truth, suite, seed=a.seed, outages=outages)
    errors["run_dir"] = str(a.run_dir)
    paths = write_streams(out, streams, errors)
    g = streams["gnss"]
    n_fix = int((g["fix_type"] > 0).sum())
    sat = errors["imu"]["saturated_samples"]
    print(f"sensed {meta['mission']} on {meta['aircraft']} ({len(truth)} truth samples) with "
          f"IMU {suite.imu.name} at {errors['imu']['output_rate_hz']:g} Hz, GNSS {a.gnss} at "
          f"{suite.gnss.rate_hz:g} Hz (seed {a.seed})")
    print(f"  GNSS: {n_fix} fixes of {len(g)} epochs; outages "
          + (", ".join(f"{s:g}+{d:g} s" for s, d in g.attrs.get("outages", [])) or "none"))
    print(f"  IMU saturated samples: gyro {sat['gyro']}, accel {sat['accel']}")
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK


def cmd_allan(a) -> int:
    from testbed.io.rundir import atomic_output
    from testbed.sensors.allan import plot_allan
    from testbed.sensors.allan_check import allan_check, format_checks
    from testbed.sensors.grades import load_grade

    grade = load_grade(a.grade)
    out = out_dir(a.out, "--out")
    r = allan_check(grade, hours=a.hours, seed=a.seed)
    with atomic_output(out / "imu.parquet", "wb") as f:
        r["imu"].to_parquet(f, index=False)
    curves = {}
    for sensor in ("gyro", "accel"):
        taus, adev = r["curves"][sensor]
        for k, ax in enumerate("xyz"):
            curves[f"{sensor} {ax}"] = (taus, adev[:, k])
    specs = {s: {"N": getattr(grade, s).random_walk, "B": getattr(grade, s).bias_instability,
                 "K": getattr(grade, s).rate_random_walk} for s in ("gyro", "accel")}
    plot_allan(curves, specs, out / f"allan.{a.plot_format}",
               title=f"Allan deviation, static {grade.name} IMU, {a.hours:g} h (seed {a.seed})")
    if a.json:
        print(json_text({k: r[k] for k in ("grade", "hours", "seed", "rate_hz", "checks")}, indent=2))
    else:
        print(format_checks(r))
        print(f"\nwrote {out / f'allan.{a.plot_format}'}, {out / 'imu.parquet'}")
    return EXIT_OK


def cmd_generate(a) -> int:
    from testbed.errors import InputError
    from testbed.flight.airframes import load_airframe
    from testbed.flight.generator import check_duration_range, generate_mission, generated_name
    from testbed.flight.missions import mission_from_text

    if not 1 <= a.count <= 10000:
        raise InputError(f"--count: {a.count} is out of range (allowed: 1 <= N <= 10000)")
    if a.seed < 0:
        raise InputError(f"SEED: {a.seed} is out of range (allowed: SEED >= 0)")
    try:
        lo, hi = (float(x) * 60.0 for x in a.minutes.split("-"))
        check_duration_range(lo, hi)
    except ValueError:
        raise InputError(f"--minutes: {a.minutes!r} is not a range (allowed: LO-HI minutes, "
                         f"1 <= LO <= HI <= 360)") from None
    af = load_airframe(a.aircraft)
    out = Path(a.out) if a.out else None
    for seed in range(a.seed, a.seed + a.count):
        name = generated_name(seed, lo, hi)
        text = generate_mission(seed, af, min_s=lo, max_s=hi)
        mission_from_text(text, name)          # the check every generated mission passes
        if out is None:
            print(text, end="\n" if a.count > 1 else "")
            continue
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{name}.toml"
        path.write_text(text)
        print(path)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from testbed import __version__
    from testbed.plots import FIGURE_FORMATS
    p = _Parser(prog="testbed", description="Flight-dynamics-coupled INS testbed.")
    p.add_argument("--version", action="version", version=f"testbed {__version__}",
                   help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def mission_args(sp, rate=True):
        sp.add_argument("mission", metavar="MISSION", help="mission file (TOML) or the name of a shipped mission, e.g. maneuvering")
        sp.add_argument("--aircraft", metavar="A", help="airframe (overrides the mission's): c172x, tb-uav, tb-aero")
        if rate:
            sp.add_argument("--imu-rate", metavar="HZ", help="truth/IMU rate, 50..1000 Hz",
                            type=number_arg("imu_rate_hz", 50, 1000, field="imu_rate_hz"))
        sp.add_argument("--seed", metavar="N", type=seed_arg, default=0,
                        help="turbulence seed, 0 <= N <= 2^63-1 (default 0)")

    sp = sub.add_parser("fly", help="fly a mission (or reuse the truth cache), write truth.parquet and flight.png")
    mission_args(sp)
    sp.add_argument("--out", metavar="DIR", default="runs/latest", help="run directory (default runs/latest)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.add_argument("--no-plots", "--no-plot", dest="no_plot", action="store_true",
                    help="skip flight.png (--no-plot: the older spelling)")
    sp.add_argument("--no-cache", action="store_true", help="fly even if the truth is cached")
    sp.add_argument("--plot-format", choices=FIGURE_FORMATS, default="png",
                    help="figure files: png (default), or pdf / svg (vector, for a paper)")
    sp.set_defaults(func=cmd_fly)

    sp = sub.add_parser("closure", help="integrate the perfect IMU with the strapdown and print the truth-closure errors")
    mission_args(sp)
    sp.add_argument("--gravity", choices=("j2", "normal"), default="j2",
                    help="INS gravity model: j2 (JSBSim's, default) or normal (Somigliana: shows the mismatch)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.set_defaults(func=cmd_closure)

    sp = sub.add_parser("export", help="export a run directory for external navigators (KF-GINS text, CSV, "
                                       "RINEX 3) or as a flight log (ArduPilot .bin, PX4 .ulg)")
    sp.add_argument("run_dir", metavar="RUN_DIR", help="run directory (testbed run --out DIR, or testbed sense)")
    sp.add_argument("--format", required=True, choices=("kfgins", "csv", "rinex", "ardupilot-bin", "ulog"),
                    help="kfgins (text: truth and sensed streams), csv, rinex (RINEX 3.04 obs + nav of a "
                         "--gnss satellites run), ardupilot-bin (run.bin) or ulog (run.ulg): the sensed run "
                         "as a flight log for testbed replay")
    sp.add_argument("--out", metavar="DIR", required=True, help="output directory (created)")
    sp.set_defaults(func=cmd_export)

    sp = sub.add_parser("sense", help="corrupt a run's truth into IMU, GNSS, baro and airspeed streams")
    sp.add_argument("run_dir", metavar="RUN_DIR", help="run directory with truth.parquet (from testbed fly)")
    sp.add_argument("--imu", metavar="GRADE", required=True,
                    help="IMU grade: book-mems, consumer-mems, industrial-mems, tactical, perfect, or a .toml")
    sp.add_argument("--gnss", metavar="SPEC", default="single",
                    help="GNSS receiver: single (default, as testbed run), sbas, rtk, satellites, satellites-gps "
                         "(satellite level: pseudoranges, masking, the receiver's own fix), or a .toml")
    sp.add_argument("--seed", metavar="N", type=seed_arg, default=1, help="sensor seed (default 1, as testbed run)")
    sp.add_argument("--outage", metavar="START:DURATION", action="append",
                    help="GNSS outage, s (repeatable; added to the mission's [[gnss_outages]])")
    sp.add_argument("--imu-rate", metavar="HZ", type=number_arg("HZ", 0, 1000, lo_open=True, unit=" Hz"),
                    help="IMU output rate, 0 < HZ <= 1000 (divides the truth rate)")
    sp.add_argument("--mag", action="store_true", help="also simulate a magnetometer (mag.parquet)")
    sp.add_argument("--lever-arm", metavar="X,Y,Z", help="IMU position from the CG, body FRD, m")
    sp.add_argument("--disable", metavar="TERM", action="append",
                    help="switch one IMU error term off (repeatable): bias_fixed, scale_factor, "
                         "misalignment, g_misalignment, bias_rtr, bias_instability, random_walk, "
                         "rate_random_walk, quantization, saturation, lever_arm, jitter; "
                         "prefix gyro. or accel. for one sensor")
    sp.add_argument("--unit-seed", metavar="N", type=seed_arg,
                    help="seed of the part's eq. 7.1 coefficients (default: --seed)")
    sp.add_argument("--out", metavar="DIR", help="output directory (default: RUN_DIR)")
    sp.set_defaults(func=cmd_sense)

    sp = sub.add_parser("allan", help="Allan deviation of a static IMU of a grade, measured against its spec")
    sp.add_argument("grade", metavar="GRADE", help="IMU grade (book-mems, consumer-mems, industrial-mems, "
                    "tactical, perfect) or a grade .toml file")
    sp.add_argument("--hours", type=number_arg("hours", 0.01, 48), default=2.0,
                    help="static record length, 0.01..48 h (default 2)")
    sp.add_argument("--seed", metavar="N", type=seed_arg, default=1,
                    help="sensor seed (default 1, as testbed run and sense)")
    sp.add_argument("--out", metavar="DIR", default="runs/allan", help="output directory (default runs/allan)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.add_argument("--plot-format", choices=FIGURE_FORMATS, default="png",
                    help="figure files: png (default), or pdf / svg (vector, for a paper)")
    sp.set_defaults(func=cmd_allan)

    sp = sub.add_parser("run", help="fly (cached), sense, navigate with every platform and the master, "
                                    "score; print the per-mode error table")
    sp.add_argument("mission", metavar="MISSION", help="mission file (TOML) or the name of a shipped mission, e.g. maneuvering")
    sp.add_argument("--aircraft", metavar="A", help="airframe (overrides the mission's): c172x, tb-uav, tb-aero")
    sp.add_argument("--imu", metavar="GRADE", default="book-mems",
                    help="IMU grade: book-mems (default), consumer-mems, industrial-mems, tactical, perfect, "
                         "or a .toml")
    sp.add_argument("--gnss", metavar="SPEC", default="single",
                    help="GNSS receiver: single (default), sbas, rtk, satellites, satellites-gps "
                         "(satellite level: pseudoranges, airframe masking, the receiver's own fix), or a .toml")
    sp.add_argument("--outage", metavar="START:DURATION", action="append",
                    help="GNSS outage, s (repeatable; added to the mission's [[gnss_outages]])")
    sp.add_argument("--seed", metavar="N", type=seed_arg, default=1,
                    help="run seed: sensors, and turbulence if the mission has any (default 1)")
    sp.add_argument("--out", metavar="DIR",
                    help="run directory (default runs/<mission>-<imu>-s<seed>)")
    sp.add_argument("--json", action="store_true", help="print score.json's object")
    sp.add_argument("--calibration", metavar="FILE",
                    help="factory calibration (testbed calibrate --out FILE, or a procedure name: "
                         "six-position, twelve-position, rate-table, full): the navigator "
                         "compensates the raw increments with it")
    sp.add_argument("--unit-seed", metavar="N", type=seed_arg,
                    help="the IMU part (its eq. 7.1 coefficients; default: the calibration's "
                         "part, else --seed)")
    sp.add_argument("--nav-rate", metavar="HZ",
                    help="rows per second of nav.parquet: the IMU rate divided by a whole number, or "
                         "full (every IMU row) (default 10, or the highest rate below it that divides "
                         "the IMU rate; the scores use the full-rate solution)")
    sp.add_argument("--plot-format", choices=FIGURE_FORMATS, default="png",
                    help="figure files: png (default), or pdf / svg (vector, for a paper)")
    sp.add_argument("--all-platforms", action="store_true",
                    help="errors figure: every platform (default: the master and the two platforms "
                         "with the smallest overall horizontal RMS)")
    sp.add_argument("--mag", action="store_true",
                    help="the aircraft carries a magnetometer (mag.parquet): the ekf takes heading "
                         "from it, with its hard iron as states")
    sp.add_argument("--no-air-data", action="store_true",
                    help="the navigator leaves the airspeed stream unused (default: the ekf's "
                         "true-airspeed updates, once the wind is known)")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("replay", help="run the multiplatform INS on a recorded flight log (ArduPilot .bin, "
                                       "PX4 .ulg, KF-GINS, CSV/Parquet) and score it against the autopilot's "
                                       "own solution or a truth file")
    sp.add_argument("log", metavar="LOG", help="flight log: an ArduPilot .bin, a PX4 .ulg, a KF-GINS data set "
                                               "(directory or its IMU file), a directory of CSV/Parquet streams")
    sp.add_argument("--format", choices=("auto", "ardupilot", "ulog", "kfgins", "csv", "parquet"), default="auto",
                    help="log format (default auto: from the content)")
    grp = sp.add_mutually_exclusive_group()
    grp.add_argument("--imu-grade", metavar="GRADE",
                     help="the IMU's grade for the filters' noise and initial uncertainty (default consumer-mems)")
    grp.add_argument("--imu-prior", metavar="FILE", help="JSON/TOML file of ImuPrior fields (SI) instead of a grade")
    sp.add_argument("--imu-instance", metavar="N", type=int_arg(0, 15),
                    help="IMU instance (ArduPilot IMU I, PX4 vehicle_imu multi id; default the first healthy)")
    sp.add_argument("--reference", metavar="FILE",
                    help="truth table to score against (Parquet, CSV, KF-GINS .nav, run directory): takes "
                         "precedence over the log's own solution")
    sp.add_argument("--start", metavar="S", type=number_arg("S", 0, 1e7, unit=" s"),
                    help="use the log from S seconds after its first IMU sample")
    sp.add_argument("--end", metavar="S", type=number_arg("S", 0, 1e7, unit=" s"), help="... up to S seconds")
    sp.add_argument("--vehicle", choices=("fixed-wing", "multirotor"),
                    help="vehicle class (default: from the log; multirotor drops the zero-sideslip constraint)")
    sp.add_argument("--align", choices=("auto", "ground", "air", "in-motion"), default="auto",
                    help="alignment: auto (the navigator's ground or air alignment, else in-motion with the "
                         "log's own attitude), ground, air, in-motion")
    sp.add_argument("--initial-heading", metavar="DEG|log", type=_heading_arg,
                    help="in-motion alignment with this initial heading (deg from north; log: the autopilot's), "
                         "level from the accelerometers")
    sp.add_argument("--initial-attitude", metavar="R,P,Y", dest="initial_attitude",
                    type=_triple_arg("--initial-attitude", ((-180, 180), (-90, 90), (-360, 360))),
                    help="in-motion alignment from this attitude (roll, pitch, yaw in deg; replaces the log's "
                         "own and --initial-heading)")
    sp.add_argument("--initial-position", metavar="LAT,LON,ALT", dest="initial_position",
                    type=_triple_arg("--initial-position", ((-90, 90), (-180, 180), (-1000, 1e5))),
                    help="initial position (deg, deg, m ellipsoidal) for the in-motion alignment, e.g. of a "
                         "log without GNSS")
    sp.add_argument("--align-threshold", metavar="NAME=VALUE", action="append", type=_threshold_arg,
                    help="change an alignment limit (repeatable; SI units as named): min_static_s, "
                         "max_static_s, min_speed_mps, level_window_s, max_track_change_rad, heading_window_s, "
                         "min_heading_s, max_rate_radps, window_s, and the quiet-window tests "
                         "static.NAME / steady.NAME with NAME gyro_norm_radps, accel_norm_mps2 (the |f| - g "
                         "test), gyro_std_radps, accel_std_mps2, gyro_step_radps, accel_step_mps2")
    sp.add_argument("--gnss-latency-s", "--gnss-latency", metavar="S", dest="gnss_latency",
                    type=number_arg("S", 0, 2, unit=" s"),
                    help="the fixes are valid S seconds before they are logged (default: the log's, e.g. "
                         "EKF2_GPS_DELAY, GPA.lag; else 0)")
    sp.add_argument("--out", metavar="DIR", help="run directory (default runs/replay-<log name>)")
    sp.add_argument("--json", action="store_true", help="print score.json's object")
    sp.set_defaults(func=cmd_replay)

    sp = sub.add_parser("campaign", help="run a Monte Carlo campaign file into a resumable Parquet store")
    sp.add_argument("file", metavar="FILE", help="campaign file (TOML), e.g. campaigns/example.toml")
    sp.add_argument("--out", metavar="DIR", required=True,
                    help="campaign directory (created; rerunning the command resumes it)")
    sp.add_argument("--engine", choices=["local", "dask"], default="local",
                    help="local: a process pool on this machine (default); dask: dask.distributed, "
                         "a LocalCluster or the cluster of --scheduler")
    sp.add_argument("--workers", metavar="N", type=workers_arg,
                    help="worker processes (default: all cores; with --scheduler: the cluster's)")
    sp.add_argument("--scheduler", metavar="ADDRESS",
                    help="an existing dask scheduler, e.g. tcp://host:8786 (with --engine dask)")
    sp.add_argument("--calibration", metavar="FILE",
                    help="a calibration file (testbed calibrate --out): every run flies its part, "
                         "compensated with it (replaces the file's [matrix] calibration axis)")
    sp.add_argument("--grace", metavar="S", type=number_arg("S", 0, 3600, unit=" s"), default=5.0,
                    help="seconds Ctrl-C lets the runs in flight finish before dropping them (default 5)")
    sp.add_argument("--json", action="store_true", help="print the summary as JSON")
    sp.set_defaults(func=cmd_campaign)

    sp = sub.add_parser("summarize", help="statistics of a campaign directory: summary.json, summary.md, "
                                          "plots/ and a self-contained report.html")
    sp.add_argument("dir", metavar="DIR", help="campaign directory (testbed campaign --out DIR)")
    sp.add_argument("--json", action="store_true", help="print summary.json instead of the tables")
    sp.add_argument("--no-plots", action="store_true", help="tables only (faster)")
    sp.set_defaults(func=cmd_summarize)

    sp = sub.add_parser("regress", help="run the regression campaign fresh and compare its accuracy "
                                        "with the committed baseline (exit 1 when worse)")
    sp.add_argument("--baseline", metavar="FILE", default=str(_repo_file("campaigns/regression-baseline.json")),
                    help="baseline figures (default campaigns/regression-baseline.json)")
    sp.add_argument("--update", action="store_true",
                    help="write the baseline from this run instead of comparing (after an intended change)")
    sp.add_argument("--campaign", metavar="FILE", default=str(_repo_file("campaigns/regression.toml")),
                    help="regression campaign (default campaigns/regression.toml)")
    sp.add_argument("--out", metavar="DIR",
                    help="keep the campaign's results here (a new or empty directory; default: a "
                         "temporary one, removed)")
    sp.add_argument("--engine", choices=["local", "dask"], default="local", help="as testbed campaign")
    sp.add_argument("--workers", metavar="N", type=workers_arg, help="worker processes (default: all cores)")
    sp.add_argument("--json", action="store_true", help="print the comparison as JSON")
    sp.set_defaults(func=cmd_regress)

    sp = sub.add_parser("stream", help="stream a run to ground stations as MAVLink 2 (master solution, truth, "
                                       "sensors; paced in real time) and/or write a .tlog")
    sp.add_argument("source", metavar="SOURCE",
                    help="run directory (from testbed run --out DIR; streamed as it is), replay directory "
                         "(from testbed replay LOG --out DIR: the log's reference as vehicle 2) or a mission "
                         "file or shipped mission's name (run first, into runs/<mission>-book-mems-s1)")
    sp.add_argument("--to", metavar="ADDRESS",
                    help="udpout:HOST:PORT (default udpout:127.0.0.1:14550, where QGroundControl and "
                         "Mission Planner listen), udpin:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT "
                         "(PX4 SITL connects to tcpin:127.0.0.1:4560); udpin/tcpin listen on HOST only "
                         "(127.0.0.1: this machine; 0.0.0.0: every interface, when you mean it) and "
                         "stream to the first ground station that comes")
    sp.add_argument("--bind", metavar="HOST[:PORT]",
                    help="local address of a udpout: (or tcp:) link, where the replies arrive (default: "
                         "127.0.0.1 for a loopback target, else the one address the route to the target "
                         "leaves from; never every interface unless you give 0.0.0.0)")
    sp.add_argument("--allow", metavar="HOST[:PORT]", action="append",
                    help="also hear (and answer) requests from this sender, any port without :PORT "
                         "(repeatable); by default only the peer is heard: udpout's target, the first "
                         "udpin sender or tcpin client; on udpin/tcpin only an allowed one can become the "
                         "peer. Packets from anyone else are dropped and counted (inbound_ignored)")
    sp.add_argument("--read-only", action="store_true",
                    help="answer nothing inbound: stream only (no parameters, mission list or command "
                         "answers, no message interval changes; a ground station's requests time out)")
    sp.add_argument("--speed", metavar="X", type=number_arg("X", 0, 1000), default=1.0,
                    help="x real time (default 1); 0 writes the --tlog as fast as possible, no network")
    sp.add_argument("--duration", metavar="S", type=number_arg("S", 0, 86400, lo_open=True, unit=" s"),
                    help="stream only the first S simulated seconds (default: the whole run)")
    sp.add_argument("--tlog", metavar="FILE", help="also write every packet to this .tlog (simulated time)")
    sp.add_argument("--imu-rate", metavar="HZ", type=number_arg("HZ", 0, 1000, lo_open=True, unit=" Hz"),
                    help="HIGHRES_IMU / HIL_SENSOR rate: the run's IMU rate divided by a whole number "
                         "(default: the run's IMU rate)")
    sp.add_argument("--nav-rate", metavar="HZ", type=number_arg("HZ", 0, 1000, lo_open=True, unit=" Hz"),
                    default=10.0,
                    help="rate of the navigation messages (attitude, position, HUD, estimator, errors), "
                         "the run's IMU rate divided by a whole number (default 10)")
    sp.add_argument("--hil", action="store_true",
                    help="also send HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION (PX4 / ArduPilot input)")
    sp.add_argument("--hil-eph", choices=("dop", "cm"), default="dop",
                    help="HIL_GPS eph/epv: dop = HDOP/VDOP x 100 as the common set defines them "
                         "(ArduPilot, default); cm = 1-sigma accuracy in cm, as PX4 reads them")
    sp.add_argument("--platform", metavar="NAME", action="append",
                    help="add a single platform's solution as a further vehicle (repeatable; all for every "
                         "one): schuler (system 11), self_damped (12), gnss_damped (13), ekf (14), scalar (15)")
    sp.add_argument("--json", action="store_true", help="print the stream's report as JSON")
    sp.set_defaults(func=cmd_stream)

    sp = sub.add_parser("demo", help="testbed run missions/maneuvering.toml (c172x, book-mems, single "
                                     "GNSS, seed 1) and print the per-mode error table")
    sp.add_argument("--mission", default=str(_repo_file("missions/maneuvering.toml")), help=argparse.SUPPRESS)
    sp.add_argument("--aircraft", metavar="A", help="airframe (default: the mission's)")
    sp.add_argument("--seed", type=seed_arg, default=1, help="run seed (default 1)")
    sp.add_argument("--out", metavar="DIR", default="runs/demo", help="run directory (default runs/demo)")
    sp.add_argument("--plot-format", choices=FIGURE_FORMATS, default="png",
                    help="figure files: png (default), or pdf / svg (vector, for a paper)")
    sp.add_argument("--all-platforms", action="store_true",
                    help="errors figure: every platform (default: the master and the two platforms "
                         "with the smallest overall horizontal RMS)")
    sp.set_defaults(func=cmd_demo)

    sp = sub.add_parser("generate", help="write random missions (testbed.flight.generator): "
                                         "seeded, inside an airframe's envelope")
    sp.add_argument("seed", metavar="SEED", type=int, help="first mission seed")
    sp.add_argument("--aircraft", metavar="A", default="c172x", help="airframe (default c172x)")
    sp.add_argument("--count", metavar="N", type=int, default=1, help="missions SEED .. SEED+N-1 (default 1)")
    sp.add_argument("--minutes", metavar="LO-HI", default="8-30",
                    help="planned duration range, minutes (default 8-30)")
    sp.add_argument("--out", metavar="DIR", help="write DIR/random-<seed>.toml (default: print the TOML)")
    sp.set_defaults(func=cmd_generate)

    from testbed.calibration.cli import add_parser as add_calibrate_parser
    add_calibrate_parser(sub)
    debug = dict(action="store_true", help="on an internal error, print the traceback (instead of "
                                           "one line and a log file)")
    p.add_argument("--debug", **debug)
    for sp in sub.choices.values():       # also after the command: testbed run M --debug
        sp.add_argument("--debug", default=argparse.SUPPRESS, **debug)
    return p


def cmd_campaign(a) -> int:
    from testbed.campaign.engines import run_campaign
    from testbed.campaign.spec import load_campaign

    c = load_campaign(a.file, calibration=a.calibration)
    out_dir(a.out, "--out")
    r = run_campaign(c, a.out, engine=a.engine, workers=a.workers, scheduler=a.scheduler,
                     progress=True, grace_s=a.grace)
    if a.json:
        print(json_text(r))
    elif r["interrupted"]:
        print(f"interrupted: {r['ok'] + r['failed']} stored, {r['dropped']} dropped, resume with the same "
              f"command ({r['not_started']} not started; "
              f"{r['skipped'] + r['ok'] + r['failed']} of {r['n_runs']} runs in {a.out}/results)")
    else:
        print(f"campaign {c.name}: {r['n_runs']} runs, {r['skipped']} already stored, "
              f"{r['ok']} ok, {r['failed']} failed (recorded with their error), "
              + (f"{r['lost']} lost to a dead worker (rerun to redo them), " if r.get("lost") else "")
              + f"{r['flights']} flights, {r['wall_s']:.1f} s -> {a.out}/results")
    return 130 if r["interrupted"] else 0


def cmd_summarize(a) -> int:
    from testbed.campaign.summary import format_summary, load, write_summary

    load(a.dir)                       # no campaign there: say so before checking it is writable
    out_dir(a.dir, "DIR")
    paths = write_summary(a.dir, plots=not a.no_plots)
    text = paths["summary.json"].read_text()
    if a.json:
        print(text, end="" if text.endswith("\n") else "\n")
    else:
        print(format_summary(json.loads(text)))
        print(f"\nwrote {', '.join(sorted(k for k in paths if '/' not in k))} and "
              f"{sum('/' in k for k in paths)} plots in {a.dir}")
    return 0


def cmd_regress(a) -> int:
    import tempfile

    from testbed.campaign import regress, store
    from testbed.campaign.engines import run_campaign
    from testbed.campaign.spec import load_campaign
    from testbed.errors import InputError
    from testbed.io.rundir import atomic_output

    c = load_campaign(a.campaign)
    base = None
    if not a.update:
        base = regress.load_baseline(a.baseline)
        if base.get("run_ids") != [r.run_id for r in c.runs]:
            raise InputError(f"{a.baseline}: taken from another campaign than {a.campaign} "
                             f"(its run ids differ); compare with its own campaign or --update")
    if a.out and store.finished_ids(out_dir(a.out, "--out")):
        raise InputError(f"--out: {a.out} already holds results; regress runs fresh "
                         f"(use a new directory)")
    if a.update:
        out_file(a.baseline, "--baseline")
    with tempfile.TemporaryDirectory(prefix="testbed-regress-") as tmp:
        out = a.out or tmp
        r = run_campaign(c, out, engine=a.engine, workers=a.workers,
                         progress=True)
        if r["interrupted"]:              # Ctrl-C: a part of the campaign compares to nothing
            print(f"interrupted: {r['ok'] + r['failed']} runs stored, {r['dropped']} dropped; nothing compared",
                  file=sys.stderr)
            return 130
        df = store.read_results(out)
    failed = df[df["status"] != "ok"]
    if a.update:
        doc = regress.baseline_from(df, c.manifest())
        with atomic_output(Path(a.baseline), "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        print(f"baseline {a.baseline}: {len(doc['figures'])} figures from {r['n_runs']} runs "
              f"({r['wall_s']:.0f} s)")
        return 0
    cmp = regress.compare(df, base)
    if a.json:
        print(json_text({**regress.comparison_json(cmp), "campaign": r}))
    else:
        print(f"regression campaign {c.name}: {r['n_runs']} runs ({r['ok']} ok, {r['failed']} failed) "
              f"in {r['wall_s']:.0f} s, against {a.baseline}")
        for _, row in failed.iterrows():
            print(f"  failed run {row['run_id']}: {str(row['error']).splitlines()[0]}")
        print(regress.format_comparison(cmp))
        print("PASS" if cmp.passed else "FAIL: accuracy regressed (see WORSE above)")
    return 0 if cmp.passed else EXIT_CHECK_FAILED


def cmd_stream(a) -> int:
    """Stream a run directory (or a mission file, run first) as MAVLink 2; print the report."""
    from testbed.errors import InputError
    from testbed.stream.link import DEFAULT_TARGET, check_link_options, parse_endpoint, parse_target
    from testbed.stream.run import check_speed, stream_run
    from testbed.stream.schedule import StreamConfig

    speed = check_speed(a.speed)
    for opt, given in (("--to", a.to is not None), ("--bind", a.bind is not None), ("--allow", bool(a.allow))):
        if speed == 0 and given:
            raise InputError(f"{opt}: --speed 0 writes only the .tlog (no network); drop {opt} or give a speed > 0")
    to = None if speed == 0 else (a.to or DEFAULT_TARGET)
    allow = list(a.allow or ())
    if to is not None:                   # a bad address fails before a mission is run
        check_link_options(parse_target(to), parse_endpoint(a.bind, "--bind") if a.bind is not None else None,
                           [parse_endpoint(x, "--allow") for x in allow])
    if a.tlog is not None:
        out_file(a.tlog, "--tlog", create_dir=False)
    cfg = StreamConfig(imu_rate_hz=a.imu_rate, nav_rate_hz=a.nav_rate, duration_s=a.duration, hil=a.hil,
                       hil_eph=a.hil_eph, platforms=tuple(a.platform or ()))
    from testbed.resources import mission_file, mission_names
    src = mission_file(a.source)
    if src.is_dir():
        run_dir = src
    elif src.is_file() and src.suffix == ".toml":
        from testbed.pipeline import run_mission, write_run
        run_dir = _default_run_dir(str(src), "book-mems", 1)       # run_mission's defaults
        r = run_mission(src, progress=_progress(True),
                        before_flight=lambda: out_dir(run_dir, "SOURCE's run directory"))
        write_run(r, run_dir, nav_rate_hz=a.nav_rate)      # nav.parquet at the stream's nav rate
        print(f"ran {src} into {run_dir}", file=sys.stderr)
    else:
        raise InputError(f"{a.source}: not a run directory or a mission .toml file (allowed: a directory "
                         f"from testbed run --out DIR, a mission file such as missions/maneuvering.toml, or "
                         f"a shipped mission's name: {', '.join(mission_names())})")

    def ready(plan, link):
        names = ", ".join(f"{v.name} (system {v.sysid})" for v in plan.vehicles)
        where = f"to {link.target}" if link is not None else "into the .tlog only"
        heard = ""
        if link is not None:
            where += f" {'listening on' if link.target.kind.endswith('in') else 'from'} {link.local_address}"
            heard = (" (answering nothing: --read-only)" if a.read_only else
                     " (hearing only the peer" + (", " + ", ".join(allow) if allow else "") + ")")
        print(f"streaming {plan.info.get('mission', '')} {plan.t_end_s - plan.t_start_s:.1f} s, {len(plan)} packets "
              f"{where} at {speed:g}x{heard}: {names}", file=sys.stderr)

    def waiting(link):
        print(f"waiting for a peer on {link.target} (Ctrl-C to stop)", file=sys.stderr)

    _, rep = stream_run(run_dir, cfg, to=to, speed=speed, tlog=a.tlog, on_ready=ready, on_wait=waiting,
                        bind=a.bind, allow=allow, read_only=a.read_only)
    d = rep.as_dict()
    if a.json:
        print(json_text(d, default=str))
    else:
        late = (f"; lateness p50 {rep.late_p50_ms:.3f} ms, p99 {rep.late_p99_ms:.3f} ms, max {rep.late_max_ms:.2f} ms"
                if rep.late_p99_ms == rep.late_p99_ms else "")
        print(f"sent {rep.sent} of {rep.planned} packets ({rep.skipped} held back by a message interval) over "
              f"{rep.sim_s:.1f} simulated s in {rep.wall_s:.1f} s{late}")
        ignored = "".join(f", {k} x{v}" for k, v in sorted(rep.ignored_from.items()))
        print(f"inbound: {rep.inbound_packets} packets, {rep.inbound_bad} malformed, {rep.inbound_ignored} ignored "
              f"from others{ignored}; "
              + ("answered nothing (--read-only)" if rep.read_only else
                 "answered " + (", ".join(f"{k} x{v}" for k, v in sorted(rep.handled.items())) or "nothing")
                 + f" with {rep.replies} packets"))
        if a.tlog:
            print(f"wrote {a.tlog} ({rep.tlog_packets} packets)")
        if rep.closed:
            print(f"link closed: {rep.closed}", file=sys.stderr)
        if rep.interrupted:
            print(f"interrupted after {rep.sim_s:.1f} simulated s", file=sys.stderr)
    if rep.interrupted:
        return 130
    return EXIT_CHECK_FAILED if rep.closed else EXIT_OK


def _repo_file(rel: str) -> Path:
    from testbed.resources import data_path
    return data_path(rel)


def error_log_dir() -> Path:
    """Where internal errors leave their traceback: ``errors/`` in the testbed's cache
    directory (``$TESTBED_CACHE_DIR``, else ``$XDG_CACHE_HOME/testbed``, else
    ``~/.cache/testbed``), as :func:`testbed.flight.cache.cache_root` finds it."""
    from testbed.flight.cache import cache_root
    return cache_root() / "errors"


#: How many error logs are kept (the oldest are removed beyond it).
MAX_ERROR_LOGS = 50


def _write_error_log(argv, exc: BaseException) -> str:
    """Write the traceback of ``exc`` (and the command line) to a new log file; its path, or
    why it could not be written."""
    import tempfile
    import time
    import traceback

    from testbed import __version__
    text = (f"testbed {__version__}, python {sys.version.split()[0]}, pid {os.getpid()}\n"
            f"cwd: {os.getcwd()}\nargv: {json.dumps(list(sys.argv[1:] if argv is None else argv))}\n\n"
            + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    now = time.time_ns()                 # the names sort in time order (pruning keeps the newest)
    prefix = f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime(now // 10**9))}.{now % 10**9:09d}-{os.getpid()}-"
    try:
        d = error_log_dir()
    except Exception:                   # the cache module itself is what broke
        d = Path(tempfile.gettempdir()) / "testbed-errors"
    for where in (d, Path(tempfile.gettempdir()) / "testbed-errors"):
        try:
            where.mkdir(parents=True, exist_ok=True)
            fd, path = tempfile.mkstemp(prefix=prefix, suffix=".log", dir=where)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            for old in sorted(where.glob("*.log"))[:-MAX_ERROR_LOGS]:     # oldest first
                old.unlink(missing_ok=True)
            return path
        except OSError:
            continue
    return "nowhere: the log could not be written"


def main(argv: list[str] | None = None) -> int:
    """``testbed ARGV``: the exit code (see the module for the error handling)."""
    from testbed.errors import InputError
    from testbed.flight.guidance import FlightError

    parser = build_parser()
    a = parser.parse_args(argv)
    debug = bool(getattr(a, "debug", False))
    if not getattr(a, "func", None):
        parser.print_help(sys.stderr)
        print(f"{parser.prog}: error: give a command", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return a.func(a)
    except (InputError, FlightError) as e:
        if debug:
            import traceback
            traceback.print_exc()
        print(f"{'flight failed' if isinstance(e, FlightError) else 'error'}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:
        if debug:
            raise
        if isinstance(e, OSError) and e.filename is not None:
            # a file the command reads or writes, not a bug (a full disk, a read-only place, a
            # directory where a file belongs): output paths are checked up front, this is the net
            where = e.filename if e.filename2 is None else f"{e.filename} -> {e.filename2}"
            print(f"error: {where}: {e.strerror or e}", file=sys.stderr)
            return EXIT_BAD_INPUT
        where = _write_error_log(argv, e)
        first = (str(e).strip().splitlines() or [""])[0]
        first = first if len(first) <= 300 else first[:297] + "..."
        print(f"testbed: internal error: {type(e).__name__}: {first} (details in {where}; "
              f"--debug shows the traceback)", file=sys.stderr)
        return EXIT_CHECK_FAILED


if __name__ == "__main__":
    raise SystemExit(main())
