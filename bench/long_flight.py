"""Memory and time of a long flight, stage by stage (issue 12, point 4; not a test).

    python bench/long_flight.py [--hours H] [--work DIR] [--stages fly,sense,...] [--json]
    python bench/long_flight.py --hours 0.5          # a quick check (~2 min)

Generates a c172x racetrack of ``H`` hours (default 4: 11 laps of two ~10 min legs and two
180-degree turns at 20 degrees of bank, 1500 m, airframe cruise 55 m/s; the c172x model burns
45 lb/h of its 260 lb there, about 5.7 h to dry tanks) into ``WORK/racetrack-<H>h.toml`` and
runs each stage of ``testbed run`` on it in a fresh Python process, each reading its inputs
from the files the stage before left in ``WORK`` (default ``runs/long-flight-<H>h``):

  fly       fly the mission into the bench's own truth cache ``WORK/cache`` (its entry is
            removed first, so it is always flown), as ``testbed run`` does on a cache miss
  sense     read the truth from that cache, sense it (book-mems, single GNSS, seed 1)
  navigate  testbed.nav.navigator.navigate over the streams (every platform + master); also
            lists the arrays the NavRun holds (bytes per IMU sample)
  score     testbed.scoring.score_run of the truth and the NavRun
  write     testbed.pipeline.write_run of the whole RunResult
  run       the whole ``testbed run MISSION --out WORK/run`` (truth from WORK/cache)

Per stage it prints the peak RSS of the stage itself (``/proc/self/status`` VmHWM, reset with
``/proc/self/clear_refs`` once the inputs are loaded), the RSS of its inputs, the process's
peak (getrusage of the child, inputs included), the wall time, and the stage peak per IMU
sample; at the end the size of the run directory ``WORK/run`` per file.  Figures depend on
the machine and on what else runs on it, so no test asserts them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

STAGES = ("fly", "sense", "navigate", "score", "write", "run")
SEED = 1
IMU = "book-mems"
GNSS = "single"
#: c172x racetrack: 20-degree turns at cruise (55 m/s) take ~47 s per 180 degrees
TURN_S = 47.0
LAP_TARGET_S = 1300.0


def racetrack_toml(hours: float) -> str:
    """A c172x racetrack mission of about ``hours`` h (TOML text)."""
    total = hours * 3600.0
    laps = max(1, round(total / LAP_TARGET_S))
    leg = max(30.0, (total / laps - 2 * TURN_S) / 2)
    lines = [f'name = "racetrack-{hours:g}h"',
             f'description = "{hours:g} h c172x racetrack, {laps} laps of two {leg:.0f} s legs, '
             f'180 deg turns at 20 deg of bank (bench/long_flight.py)"',
             'aircraft = "c172x"', "imu_rate_hz = 200", "",
             "[start]", "lat_deg = 47.0", "lon_deg = 8.0", "heading_deg = 0.0",
             "ground_alt_m = 400.0", "alt_m = 1500.0", ""]
    for _ in range(laps):
        for hdg in (180.0, 0.0):
            lines += ["[[segments]]", 'type = "straight"', f"duration_s = {leg:.1f}", "",
                      "[[segments]]", 'type = "turn"', f"to_heading_deg = {hdg:.1f}",
                      "bank_deg = 20.0", 'direction = "right"', ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# measurement inside a stage's process
# ---------------------------------------------------------------------------

def _status_kb(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return -1


def _reset_peak() -> bool:
    """Reset VmHWM to the current RSS (Linux >= 4.0); False where that is not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


class _Stage:
    """Times the block and records the inputs' RSS and the block's peak RSS (bytes)."""

    def __enter__(self):
        self.inputs_b = _status_kb("VmRSS") * 1024
        self.reset = _reset_peak()
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.wall_s = time.perf_counter() - self.t0
        self.peak_b = _status_kb("VmHWM") * 1024
        self.after_b = _status_kb("VmRSS") * 1024
        return False

    def record(self, **extra) -> dict:
        return {"wall_s": self.wall_s, "inputs_rss_b": self.inputs_b, "peak_rss_b": self.peak_b,
                "after_rss_b": self.after_b, "peak_reset": self.reset, **extra}


def _mission(work: Path):
    from testbed.flight.missions import load_mission
    return load_mission(next(work.glob("racetrack-*.toml")))


def _truth(work: Path):
    from testbed.pipeline import fly_truth
    truth, meta, cached = fly_truth(_mission(work), None, 0)
    if not cached:
        raise SystemExit("the truth was not in WORK/cache: run the fly stage first")
    return truth, meta


def _sensed(work: Path):
    """(truth, meta, streams, sensor errors) of the run: the truth from the bench's cache,
    sensed as ``testbed run`` senses it (the streams' in-memory layout is the run's)."""
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import SensorSuite, gnss_spec, sense
    truth, meta = _truth(work)
    suite = SensorSuite(imu=load_grade(IMU), gnss=gnss_spec(GNSS), imu_unit_seed=SEED)
    streams, errors = sense(truth, suite, seed=SEED, outages=list(_mission(work).gnss_outages))
    return truth, meta, streams, errors


def _scored(work: Path, truth, meta):
    """The truth as testbed run holds it after navigating: a long flight's scoring columns
    only (testbed.pipeline.run_mission), a shorter one's whole table."""
    from testbed import pipeline
    if not hasattr(pipeline, "_scoring_truth"):
        return truth            # (an older tree holds the whole truth throughout)
    try:
        from testbed.flight.memo import truth_bytes
    except ImportError:         # (a tree with the truth memo in the pipeline)
        truth_bytes = pipeline._truth_bytes
    if truth_bytes(truth) <= pipeline._RELEASE_TRUTH_B:
        return truth
    del truth
    return pipeline._scoring_truth(_mission(work), 0, meta, None)


def _nav_config(work: Path):
    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig
    from testbed.pipeline import available_platforms
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import gnss_spec
    grade = load_grade(IMU)
    names, have_master = available_platforms()
    return NavConfig(prior=ImuPrior.from_grade(grade), grade=grade, calibration=None,
                     gnss_lever_arm_b_m=gnss_spec(GNSS).lever_arm_b_m, platforms=names,
                     master=have_master)


def _holdings(run) -> dict:
    """Bytes the NavRun holds per kind of array (numpy arrays reachable from its fields)."""
    import numpy as np
    seen: set[int] = set()

    def size(x, depth=0) -> int:
        if isinstance(x, np.ndarray):
            base = x if x.base is None else x.base
            if id(base) in seen or not isinstance(base, np.ndarray):
                return 0
            seen.add(id(base))
            return int(base.nbytes)
        if depth > 4:
            return 0
        if isinstance(x, dict):
            return sum(size(v, depth + 1) for v in x.values())
        if isinstance(x, (list, tuple)):
            return sum(size(v, depth + 1) for v in x)
        if hasattr(x, "__dict__"):
            return sum(size(v, depth + 1) for v in vars(x).values())
        return 0

    out = {}
    for name in ("t_s", "dtheta_rad", "dv_mps", "mode"):
        out[name] = size(getattr(run, name, None))
    for p, s in run.solutions.items():
        out[f"solutions.{p}"] = size(s)
    for p, s in (run.sigmas or {}).items():
        out[f"sigmas.{p}"] = size(s)
    out["covariances"] = size(run.covariances)
    for name in ("yaw_ref", "health", "alignment", "compensation", "info"):
        out[name] = size(getattr(run, name, None))
    return out


def _picklable(run):
    """The NavRun without what pickle cannot take (compiled objects), for the next stages."""
    for name in ("yaw_ref", "health"):
        try:
            pickle.dumps(getattr(run, name, None))
        except Exception:
            setattr(run, name, None)
    return run


def stage(name: str, work: Path) -> dict:
    """Run one stage in this process; returns its record."""
    os.environ["TESTBED_CACHE_DIR"] = str(work / "cache")
    if name == "fly":
        from testbed.flight.cache import cache_root, truth_key
        from testbed.pipeline import fly_truth
        m = _mission(work)
        shutil.rmtree(cache_root() / "truth" / truth_key(m, float(m.imu_rate_hz), 0),
                      ignore_errors=True)
        with _Stage() as s:
            truth, meta, _ = fly_truth(m, None, 0)
        return s.record(n_samples=len(truth), duration_s=float(truth["t_s"].iloc[-1]),
                        sim_steps=meta.get("sim_steps"))
    if name == "sense":
        from testbed.sensors.grades import load_grade
        from testbed.sensors.sense import SensorSuite, gnss_spec, sense
        m = _mission(work)
        t0 = time.perf_counter()
        truth, _ = _truth(work)
        read_s = time.perf_counter() - t0
        suite = SensorSuite(imu=load_grade(IMU), gnss=gnss_spec(GNSS), imu_unit_seed=SEED)
        with _Stage() as s:
            sense(truth, suite, seed=SEED, outages=list(m.gnss_outages))
        return s.record(n_samples=len(truth), truth_read_s=read_s)
    if name == "navigate":
        from testbed.nav.navigator import navigate
        truth, _, st, _ = _sensed(work)
        n = len(truth)
        outages = [list(map(float, o)) for o in st["gnss"].attrs.get("outages", [])]
        del truth               # as testbed run does for a long flight
        cfg = _nav_config(work)
        with _Stage() as s:
            run = navigate(st["imu"], st["gnss"], st["baro"], cfg)
        rec = s.record(n_samples=n, holds_b=_holdings(run))
        with open(work / "navrun.pkl", "wb") as f:
            pickle.dump(_picklable(run), f, protocol=5)
        (work / "outages.json").write_text(json.dumps(outages))
        return rec
    if name == "score":
        from testbed.scoring import score_run
        truth = _scored(work, *_truth(work))
        with open(work / "navrun.pkl", "rb") as f:
            run = pickle.load(f)
        outages = [tuple(o) for o in json.loads((work / "outages.json").read_text())]
        with _Stage() as s:
            score = score_run(truth, run, outages, mission=_mission(work).name, aircraft="c172x",
                              imu=IMU, seed=SEED)
        (work / "score.json").write_text(json.dumps(score, indent=1))
        return s.record(n_samples=len(truth))
    if name == "write":
        from testbed.pipeline import RunResult, write_run
        m = _mission(work)
        truth, meta, st, errors = _sensed(work)
        truth = _scored(work, truth, meta)
        with open(work / "navrun.pkl", "rb") as f:
            run = pickle.load(f)
        score = json.loads((work / "score.json").read_text())
        outages = [tuple(o) for o in st["gnss"].attrs["outages"]]
        res = RunResult(str(m.path), m, IMU, GNSS, SEED, 0, truth, meta, True, st, errors,
                        outages, _nav_config(work), run, score)
        out = work / "write"
        shutil.rmtree(out, ignore_errors=True)
        with _Stage() as s:
            write_run(res, out)
        return s.record(n_samples=len(truth))
    raise SystemExit(f"unknown stage {name!r} (allowed: {', '.join(STAGES[:-1])})")


# ---------------------------------------------------------------------------
# the parent
# ---------------------------------------------------------------------------

def _child(argv: list[str], env: dict) -> tuple[int, float, int]:
    """(exit code, wall s, peak RSS bytes from the child's rusage) of a command."""
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, time.perf_counter() - t0, int(ru.ru_maxrss) * 1024


def _dir_sizes(d: Path) -> dict:
    return {p.name: p.stat().st_size for p in sorted(d.iterdir()) if p.is_file()}


def _mb(b) -> str:
    return f"{b / 1e6:9.1f}" if b is not None and b >= 0 else f"{'-':>9}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=4.0, help="mission length, h (default 4)")
    ap.add_argument("--work", type=Path, help="work directory (default runs/long-flight-<H>h)")
    ap.add_argument("--stages", default=",".join(STAGES),
                    help=f"comma-separated stages, in order (default: {','.join(STAGES)})")
    ap.add_argument("--json", action="store_true", help="print the records as JSON")
    ap.add_argument("--stage", help=argparse.SUPPRESS)       # internal: run one stage here
    a = ap.parse_args(argv)
    work = (a.work or REPO / "runs" / f"long-flight-{a.hours:g}h").resolve()
    if a.stage:
        rec = stage(a.stage, work)
        (work / f"stage-{a.stage}.json").write_text(json.dumps(rec, indent=1))
        return 0
    if not (math.isfinite(a.hours) and 0 < a.hours <= 6):
        ap.error(f"--hours: {a.hours:g} is out of range (allowed: 0 < H <= 6, the c172x's fuel)")
    stages = [s for s in a.stages.split(",") if s]
    bad = [s for s in stages if s not in STAGES]
    if bad:
        ap.error(f"--stages: unknown {', '.join(bad)} (allowed: {', '.join(STAGES)})")
    work.mkdir(parents=True, exist_ok=True)
    for old in work.glob("racetrack-*.toml"):
        old.unlink()
    mission = work / f"racetrack-{a.hours:g}h.toml"
    mission.write_text(racetrack_toml(a.hours))
    env = dict(os.environ, TESTBED_CACHE_DIR=str(work / "cache"), PYTHONPATH=str(REPO))
    records = {}
    for s in stages:
        if s == "run":
            out = work / "run"
            shutil.rmtree(out, ignore_errors=True)
            testbed = Path(sys.executable).with_name("testbed")
            cmd = [str(testbed)] if testbed.exists() else [sys.executable, "-m", "testbed.cli"]
            rc, wall, peak = _child(cmd + ["run", str(mission), "--imu", IMU, "--gnss", GNSS,
                                           "--seed", str(SEED), "--out", str(out)], env)
            rec = {"wall_s": wall, "process_peak_rss_b": peak, "peak_rss_b": peak}
            if rc == 0:
                rec["run_dir_b"] = _dir_sizes(out)
        else:
            (work / f"stage-{s}.json").unlink(missing_ok=True)
            rc, wall, peak = _child([sys.executable, __file__, "--hours", f"{a.hours:g}",
                                     "--work", str(work), "--stage", s], env)
            rec = (json.loads((work / f"stage-{s}.json").read_text()) if rc == 0 else {})
            rec.update(process_peak_rss_b=peak, process_wall_s=wall)
        rec["exit"] = rc
        records[s] = rec
        if rc != 0:
            print(f"stage {s} failed (exit {rc})", file=sys.stderr)
            break
    n = next((r["n_samples"] for r in records.values() if "n_samples" in r), None)
    if a.json:
        print(json.dumps({"hours": a.hours, "n_samples": n, "stages": records}, indent=1))
        return 0 if all(r["exit"] == 0 for r in records.values()) else 1
    print(f"racetrack {a.hours:g} h, c172x, 200 Hz: {n} IMU samples; {IMU}, {GNSS}, seed {SEED}")
    print(f"{'stage':<9} {'wall s':>8} {'inputs MB':>9} {'peak MB':>9} {'process MB':>10} "
          f"{'B/sample':>9}")
    for s, r in records.items():
        per = (r["peak_rss_b"] / n) if n and "peak_rss_b" in r else None
        print(f"{s:<9} {r.get('wall_s', float('nan')):8.1f} {_mb(r.get('inputs_rss_b'))} "
              f"{_mb(r.get('peak_rss_b'))} {_mb(r.get('process_peak_rss_b')):>10} "
              f"{per if per is not None else float('nan'):9.0f}")
    nav = records.get("navigate", {}).get("holds_b")
    if nav and n:
        print("navigate: arrays the NavRun holds [MB, B/sample]:")
        for k, v in sorted(nav.items(), key=lambda kv: -kv[1]):
            if v:
                print(f"  {k:<24} {_mb(v)} {v / n:9.1f}")
        print(f"  {'total':<24} {_mb(sum(nav.values()))} {sum(nav.values()) / n:9.1f}")
    sizes = records.get("run", {}).get("run_dir_b")
    if sizes:
        print(f"run directory {work / 'run'}: {sum(sizes.values()) / 1e6:.1f} MB")
        for k, v in sizes.items():
            print(f"  {k:<20} {_mb(v)} MB")
    return 0 if all(r["exit"] == 0 for r in records.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
