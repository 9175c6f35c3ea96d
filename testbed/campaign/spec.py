"""Campaign files: missions x aircraft x IMU grades x GNSS specs x outage schedules x draws.

A campaign file (TOML, in ``campaigns/``)::

    [campaign]
    name = "example"
    description = "..."
    draws = 12                 # Monte Carlo draws per cell, 1..10000
    base_seed = 1              # every draw's seeds derive from it, 0..2^63-1

    [matrix]
    missions = ["maneuvering", "smooth-cruise"]   # names in missions/, or paths to .toml;
                               # "random:N": N generated missions (testbed.flight.generator,
                               # 8-30 min; "random:N:LO-HI" for LO-HI minutes), seeds from
                               # base_seed, each drawn for every airframe of the aircraft
                               # axis (required then) and named random-<seed>; "random-<seed>"
                               # names one generated mission
    aircraft = ["c172x"]       # optional: each mission's own airframe when absent
    imu = ["book-mems", "industrial-mems"]        # grade names or grade files
    gnss = ["single"]          # receiver names or spec files

    calibration = ["none", "full"]   # optional (default ["none"]): the factory calibration
                               # each draw's IMU part gets before the flight ("none",
                               # "six-position", "twelve-position", "rate-table", "full"), or
                               # a calibration file (testbed calibrate --out): then every draw
                               # flies that file's part (one unit, many power-ons), with the
                               # grade of the file only; the navigator compensates with it
                               # (testbed run --calibration; testbed campaign --calibration
                               # FILE sets this axis to [FILE])

    [[outage_schedules]]       # optional: one schedule "none" (no outage) when absent
    name = "none"
    outages = []
    [[outage_schedules]]
    name = "mid-60"
    outages = ["300:60"]       # START:DURATION [s], as testbed run --outage (START >= 0,
                               # 0 < DURATION, both <= 86400; each run checks them against
                               # its flight)
    [[outage_schedules]]
    name = "gyro-fault"
    outages = []
    faults = ["gyro_step,axis=z,start_s=300"]   # optional: injected faults, as testbed run
                               # --fault (testbed.sensors.faults); the schedule is the fault
                               # axis: one cell per schedule

    [dispersions]
    outage_start_sigma_s = 20.0   # each outage start ~ N(start, sigma) per draw, >= 0
    flight = "per-draw"           # "per-draw": the flight seed is the draw's (wind
                                  # turbulence differs per draw); "fixed": seed 0 for all

Dispersions per draw, and where each comes from: the run-to-run sensor errors of the grade
(turn-on biases, scale factors, noise realizations) and hence the initial alignment errors
are drawn by the sensor seed; the wind/turbulence realization by the flight seed (a mission
without turbulence flies the same truth whatever the seed, so every draw shares one flight);
the outage timing by the jitter above.  Draw d uses the same seeds in every cell (common
random numbers: grades and schedules are compared on the same draws), all derived from
``base_seed`` with numpy's SeedSequence, so a campaign is reproducible on any engine.

Each run's ``run_id`` is a hash of its parameters: stable across re-reads and processes,
the key a resumable store uses.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from testbed.errors import InputError
from testbed.resources import data_root
from testbed.tomlcheck import Problems, Table, read_top, show

#: The data root (``missions/``, ``campaigns/``): the checkout's top level, or the installed
#: package's copy of them (:func:`testbed.resources.data_root`).
REPO = data_root()
FLIGHT_DISPERSIONS = ("per-draw", "fixed")
MAX_DRAWS = 10000


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.  ``outages`` are the jittered (start_s, duration_s) pairs."""
    run_id: str
    index: int
    mission: str            # mission file path
    aircraft: str | None    # None: the mission's own
    imu: str
    gnss: str
    schedule: str           # outage schedule name
    outages: tuple
    draw: int
    seed: int               # sensor seed
    flight_seed: int        # wind/turbulence seed (used by missions with turbulence)
    calibration: str = "none"   # "none" or the factory procedure the draw's part is calibrated with
    faults: tuple = ()          # the schedule's injected faults (testbed.sensors.faults text form)

    def params(self) -> dict:
        """The run's parameters (JSON-ready, ``run_id`` and ``index`` left out; ``faults``
        only when the schedule has any, so runs without keep the ids they always had)."""
        d = asdict(self)
        d.pop("run_id")
        d.pop("index")
        d["outages"] = [list(o) for o in self.outages]
        if self.faults:
            d["faults"] = list(self.faults)
        else:
            d.pop("faults")
        return d


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign file: its settings and the expanded runs (in a fixed order)."""
    path: str
    name: str
    description: str
    draws: int
    base_seed: int
    missions: tuple
    aircraft: tuple
    imu: tuple
    gnss: tuple
    schedules: tuple        # ((name, ((start_s, duration_s), ...)), ...)
    outage_start_sigma_s: float
    flight: str
    runs: tuple
    calibration: tuple = ("none",)
    #: {schedule name: injected faults (text form)} of the schedules that have any
    schedule_faults: dict = field(default_factory=dict)

    def manifest(self) -> dict:
        """JSON-ready description of the campaign (what a store records beside the runs)."""
        return {"name": self.name, "description": self.description, "path": self.path,
                "draws": self.draws, "base_seed": self.base_seed,
                "missions": list(self.missions), "aircraft": list(self.aircraft),
                "imu": list(self.imu), "gnss": list(self.gnss), "calibration": list(self.calibration),
                "outage_schedules": {n: [list(o) for o in s] for n, s in self.schedules},
                "schedule_faults": {n: list(f) for n, f in self.schedule_faults.items()},
                "dispersions": {"outage_start_sigma_s": self.outage_start_sigma_s,
                                "flight": self.flight},
                "n_runs": len(self.runs),
                "run_ids": [r.run_id for r in self.runs]}


def draw_seeds(base_seed: int, draw: int) -> tuple[int, int, np.random.Generator]:
    """(sensor seed, flight seed, generator for the outage jitter) of draw ``draw``."""
    ss = np.random.SeedSequence(int(base_seed), spawn_key=(int(draw),))
    sensor, flight = (int(x) for x in ss.generate_state(2, dtype=np.uint32))
    jitter = np.random.default_rng(np.random.SeedSequence(int(base_seed), spawn_key=(int(draw), 1)))
    return sensor, flight, jitter


def run_id(params: dict) -> str:
    """12 hex digits of the SHA-256 of the canonical JSON of a run's parameters."""
    text = json.dumps(params, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


#: SeedSequence spawn key of the generated missions (draws use (d,) and (d, 1), d < MAX_DRAWS).
MISSION_SPAWN_KEY = 0x6D697373
MAX_RANDOM_MISSIONS = 10000


def mission_seeds(base_seed: int, n: int) -> list[int]:
    """The seeds of the ``n`` generated missions of a campaign with ``base_seed``: a prefix
    of the same sequence whatever ``n`` (random:10's missions are random:20's first ten)."""
    return [int(np.random.SeedSequence(int(base_seed), spawn_key=(MISSION_SPAWN_KEY, k))
                .generate_state(1, dtype=np.uint32)[0]) for k in range(int(n))]


def _random_missions(s: str, base_seed: int, m: Table) -> list[str] | None:
    """The generated mission names of a ``random:N[:LO-HI]`` entry (None: a problem added)."""
    from testbed.flight.generator import check_duration_range, generated_name
    how = "random:N or random:N:LO-HI (N generated missions of LO-HI minutes)"
    parts = s.split(":")
    try:
        n = int(parts[1])
        lo_s, hi_s = ((float(x) * 60.0 for x in parts[2].split("-")) if len(parts) == 3
                      else (None, None))
        if len(parts) > 3:
            raise ValueError
    except (ValueError, IndexError):
        m.add("missions", f"{s!r} is not a random-mission entry", how)
        return None
    if not 1 <= n <= MAX_RANDOM_MISSIONS:
        m.add("missions", f"{s!r}: {n} missions is out of range", f"1 <= N <= {MAX_RANDOM_MISSIONS}")
        return None
    kw = {}
    if lo_s is not None:
        try:
            check_duration_range(lo_s, hi_s)
        except ValueError:
            m.add("missions", f"{s!r}: duration range out of range", "1 <= LO <= HI <= 360 minutes")
            return None
        kw = dict(min_s=lo_s, max_s=hi_s)
    return [generated_name(seed, **kw) for seed in mission_seeds(base_seed, n)]


def _resolve_mission(name: str, base: Path) -> Path | None:
    cands = []
    p = Path(name)
    if p.suffix == ".toml":
        cands += [p] if p.is_absolute() else [base / p, base.parent / p, Path.cwd() / p, REPO / p]
    else:
        cands += [base.parent / "missions" / f"{name}.toml", REPO / "missions" / f"{name}.toml"]
    for c in cands:
        if c.is_file():
            return c.resolve()
    return None


def _string_list(t: Table, key: str, required: bool, problems: Problems) -> list | None:
    v = t.raw.get(key)
    t.known.add(key)
    if v is None:
        if required:
            t.add(key, "missing required field", "a list of strings")
        return None
    if not isinstance(v, list) or not all(isinstance(x, str) and x.strip() for x in v):
        t.add(key, f"expected a list of non-empty strings, got {show(v)}")
        return None
    if required and not v:
        t.add(key, "must not be empty", "a list of strings")
        return None
    if len(set(v)) != len(v):
        t.add(key, f"duplicate entries in {show(v)}")
        return None
    return list(v)


def load_campaign(path, calibration: str | None = None) -> Campaign:
    """Parse and validate a campaign file, expanding it into its runs.

    Raises InputError with one "FILE: FIELD: PROBLEM (allowed: ...)" line per problem:
    unknown keys, bad types and ranges, missions, airframes, grades and GNSS specs that do
    not exist, malformed outages.  ``calibration``: a calibration file that replaces the
    matrix's calibration axis (``testbed campaign --calibration FILE``).
    """
    from testbed.flight.missions import load_mission
    from testbed.sensors.gnss import GNSS_SPECS, parse_outages
    from testbed.sensors.grades import list_grades, load_grade
    from testbed.sensors.sense import gnss_spec

    path = Path(path)
    top = read_top(path)
    problems = top.problems
    c = top.table("campaign", required=True)
    m = top.table("matrix", required=True)
    scheds = top.tables("outage_schedules")
    disp = top.table("dispersions")
    top.finish()
    name = description = None
    draws = base_seed = None
    if c is not None:
        name = c.string("name", required=True)
        description = c.string("description", default="")
        draws = c.integer("draws", required=True, lo=1, hi=MAX_DRAWS)
        base_seed = c.integer("base_seed", default=1, lo=0, hi=2**63 - 1)
        c.finish()
    missions, aircraft, imus, gnsss, cals, cal_files = [], [], [], [], ["none"], {}
    grade_names = {}                  # imu entry -> the grade's name
    if m is not None:
        from testbed.flight.generator import parse_generated_name
        base = path.parent
        aircraft = _string_list(m, "aircraft", False, problems) or []
        for s in _string_list(m, "missions", True, problems) or []:
            if s.startswith("random:") or parse_generated_name(s) is not None:
                if not aircraft:
                    m.add("missions", f"{s!r}: a generated mission is drawn for an airframe: "
                                      f"give the aircraft axis ([matrix] aircraft = [...])")
                    continue
                gen = [s] if not s.startswith("random:") else _random_missions(
                    s, base_seed if base_seed is not None else 1, m)
                missions.extend(x for x in gen or [] if x not in missions)
                continue
            p = _resolve_mission(s, base)
            if p is None:
                m.add("missions", f"mission {s!r} not found (a name in missions/ or a path to a "
                                  f".toml file, or random:N)")
            else:
                missions.append(str(p))
        for s in _string_list(m, "imu", True, problems) or []:
            try:
                grade_names[s] = load_grade(s).name
                imus.append(s)
            except InputError:
                m.add("imu", f"unknown IMU grade {s!r}", ", ".join(list_grades()) + ", or a grade .toml file")
        for s in _string_list(m, "gnss", True, problems) or []:
            try:
                gnss_spec(s)
                gnsss.append(s)
            except InputError:
                from testbed.sensors.gnss_sat.spec import SAT_SPECS
                m.add("gnss", f"unknown GNSS spec {s!r}", ", ".join([*GNSS_SPECS, *SAT_SPECS]) + ", or a spec .toml file")
        cals, cal_files = _calibrations(m, path, calibration, problems)
        m.finish()
        # every (mission, aircraft) pair must load: the airframe exists and may fly the mission
        for mp in missions:
            for ac in aircraft or [None]:
                try:
                    load_mission(mp, ac)
                except InputError as e:
                    lines = e.args[0] if isinstance(e.args[0], list) else [str(e)]
                    for line in lines:
                        m.add("aircraft" if ac else "missions", f"{Path(mp).name}"
                              + (f" on {ac}" if ac else "") + f": {line}")
    from testbed.sensors.faults import parse_faults
    schedules = []
    sched_faults = {}
    if scheds:
        seen = set()
        for st in scheds:
            if st is None:
                continue
            n = st.string("name", required=True)
            raw_out = st.raw.get("outages", [])
            st.known.add("outages")
            try:
                outs = parse_outages(raw_out, source=f"{path}: {st.path}")
            except InputError as e:
                problems.extend(e.args[0] if isinstance(e.args[0], list) else [str(e)])
                outs = None
            st.known.add("faults")
            try:
                fl = parse_faults(st.raw.get("faults", []), source=f"{path}: {st.path}")
                if fl and n is not None:
                    sched_faults[n] = tuple(f.text() for f in fl)
            except InputError as e:
                problems.extend(e.problems)
            st.finish()
            if n is not None and n in seen:
                st.add("name", f"duplicate schedule name {n!r}")
            if n is not None and outs is not None:
                seen.add(n)
                schedules.append((n, tuple((float(a), float(b)) for a, b in outs)))
    else:
        schedules = [("none", ())]
    sigma = flight = None
    if disp is not None:
        sigma = disp.number("outage_start_sigma_s", default=0.0, lo=0.0, hi=3600.0)
        flight = disp.string("flight", default="per-draw", choices=FLIGHT_DISPERSIONS,
                             noun="flight dispersion")
        disp.finish()
    for cal, (grade, _) in cal_files.items():
        if grade not in grade_names.values():
            problems.extend([f"{path}: matrix.calibration: {cal} is of grade {grade!r}, "
                             f"not one of the matrix's imu (allowed: a file of one of "
                             f"{', '.join(imus)})"])
    if len(problems):
        raise InputError(problems.lines)
    runs = []
    for d in range(draws):
        sensor, fseed, jitter = draw_seeds(base_seed, d)
        # one jitter per scheduled outage, drawn in schedule order, the same for every cell
        jit = {n: tuple((max(0.0, s + (float(jitter.normal(0.0, sigma)) if sigma > 0 else 0.0)), du)
                        for s, du in outs) for n, outs in schedules}
        for mp in missions:
            for ac in aircraft or [None]:
                # a calibration file applies to its own grade only; procedures to every grade
                for g, cal in ((g, cal) for g in imus for cal in cals
                               if cal not in cal_files or cal_files[cal][0] == grade_names[g]):
                    for gs in gnsss:
                        for n, _ in schedules:
                            outs = tuple((round(s, 6), du) for s, du in jit[n])
                            p = {"mission": _rel(mp), "aircraft": ac, "imu": g, "gnss": gs,
                                 "schedule": n, "outages": [list(o) for o in outs], "draw": d,
                                 "seed": sensor, "flight_seed": fseed if flight == "per-draw" else 0}
                            if sched_faults.get(n):    # runs without faults keep their ids
                                p["faults"] = list(sched_faults[n])
                            if cal != "none":     # uncalibrated runs keep the ids they always had
                                # a file by its content, so the id follows what compensates
                                p["calibration"] = (f"file:{cal_files[cal][1]}" if cal in cal_files
                                                    else cal)
                            runs.append(RunSpec(run_id(p), len(runs), mp, ac, g, gs, n, outs, d,
                                                sensor, p["flight_seed"], cal,
                                                tuple(sched_faults.get(n, ()))))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):      # identical cells (e.g. duplicate grade files)
        raise InputError(f"{path}: two runs have the same parameters; make the matrix entries distinct")
    return Campaign(str(path), name, description, draws, base_seed, tuple(missions),
                    tuple(aircraft), tuple(imus), tuple(gnsss), tuple(schedules), sigma, flight,
                    tuple(runs), tuple(cals), sched_faults)


def _cal_names() -> tuple:
    from testbed.calibration.table import PROCEDURES
    return ("none", *PROCEDURES)


_CAL_NAMES = _cal_names()


def _calibrations(m: Table, path: Path, override: str | None, problems: Problems) -> tuple[list, dict]:
    """The calibration axis ("none", procedure names, calibration files resolved) and
    {file: (its grade, content hash)}; each file is loaded here once: a bad file is a
    problem of the campaign."""
    from testbed.calibration.calfile import load_calibration
    raw = [override] if override else (_string_list(m, "calibration", False, problems) or ["none"])
    if override:
        m.known.add("calibration")
    out, files = [], {}
    for s_ in raw:
        if s_ in _CAL_NAMES:
            out.append(s_)
            continue
        cands = [Path(s_)] if Path(s_).is_absolute() else [path.parent / s_, Path.cwd() / s_]
        f = next((c for c in cands if c.is_file()), None)
        if f is None:
            m.add("calibration", f"unknown calibration {s_!r} (no such file)",
                  ", ".join(_CAL_NAMES) + ", or a calibration file")
            continue
        try:
            grade = load_calibration(f).grade
        except InputError as e:
            problems.extend(e.args[0] if isinstance(e.args[0], list) else [str(e)])
            continue
        out.append(str(f.resolve()))
        files[out[-1]] = (grade, hashlib.sha256(f.read_bytes()).hexdigest()[:16])
    return out or ["none"], files


def _rel(p: str) -> str:
    """A mission path as recorded in run ids: relative to the data root when inside it, so
    a campaign has the same ids in every clone and in an installed package."""
    pp = Path(p)
    try:
        return str(pp.relative_to(REPO))
    except ValueError:
        return str(pp)


__all__ = ["Campaign", "RunSpec", "draw_seeds", "load_campaign", "mission_seeds", "run_id"]
