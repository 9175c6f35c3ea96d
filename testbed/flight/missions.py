"""Mission files: TOML, parsed into frozen dataclasses, fully validated before flying.

A mission names an airframe, a start state, the wind and a list of segments
that guidance flies in order.  :func:`load_mission` checks the whole file
against the airframe's limits (:mod:`testbed.flight.airframes`) and raises one
:class:`MissionError` listing every problem, one per line::

    missions/x.toml: segments[3].bank_deg: 75 is out of range (allowed: 0 < bank_deg <= 60, max_bank_deg of c172x)

Segments are counted from 0 (``segments[0]`` is the first ``[[segments]]``).
Angles are degrees in the file and in these dataclasses (``_deg`` names; the
``_rad`` properties convert); everything else is SI.  Altitudes are heights
above the WGS-84 ellipsoid.  Every default is resolved here (speeds from the
airframe), so consumers never see None except where documented.

Schema: see ``missions/*.toml`` and the segment classes below.  Common segment
fields: ``type``, ``name`` (default ``"<index>:<type>"``), ``airspeed_mps``
(TAS; default the airframe's cruise, climb for takeoff, approach for landing;
allowed 1.3 stall .. max).  Optional ``[[gnss_outages]]`` tables (``start_s`` >= 0,
``duration_s`` > 0, both <= 4 h) schedule GNSS outages for the sensor stage; they do not
change the flown truth (nor its cache key).  Optional ``[[faults]]`` tables inject sensor
faults (:mod:`testbed.sensors.faults`: ``kind``, ``start_s``, ``duration_s``, ``axis``,
``size``, ``target``), for the sensors and the navigator, not the truth, likewise.

Bounds on absurd values (:mod:`testbed.flight._segments`): every number finite; a mission
plans at most ``MAX_MISSION_S`` = 4 h of flight (a lower bound from the segments' own
fields), each ``duration_s`` <= 4 h, orbit ``turns`` and ``rolls`` <= 100, at most 200
waypoints per segment and 500 segments.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import tomllib

from testbed.errors import InputError, format_problem
from testbed.flight import _segments
from testbed.tomlcheck import Problems, Table, fmt, read_top
from testbed.flight import generator
from testbed.flight.airframes import (ENDURANCE_USABLE_SHARE, Airframe, AirframeError, UnknownAirframeError,
                                      list_airframes, load_airframe, usable_endurance_s)

__all__ = [
    "MissionError", "Mission", "Start", "Wind", "Gust", "Segment", "Takeoff", "Climb", "Descent",
    "Straight", "Turn", "Orbit", "Spiral", "STurns", "Pullup", "Pushover", "Roll", "Waypoint", "Waypoints",
    "Landing", "Hold", "load_mission", "mission_from_text", "segment_types", "TURBULENCE_LEVELS",
    "ENDURANCE_USABLE_SHARE", "usable_endurance_s",
]

TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
#: Bump when the meaning of a parsed field changes, to invalidate cached truth.
HASH_VERSION = 1


class MissionError(InputError):
    """A mission file (or the airframe it names) is invalid; one problem per line."""


# ----------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Start:
    lat_deg: float
    lon_deg: float
    heading_deg: float          # true heading, 0..360
    ground_alt_m: float         # terrain height (flat terrain everywhere)
    alt_m: float                # start height; == ground_alt_m when on_ground
    on_ground: bool             # at rest on the runway (first segment is a Takeoff)
    airspeed_mps: float         # start TAS; 0.0 when on_ground
    gps_week: int               # GPS time of t_s = 0, for exports
    gps_sow_s: float

    @property
    def lat_rad(self) -> float:
        return math.radians(self.lat_deg)

    @property
    def lon_rad(self) -> float:
        return math.radians(self.lon_deg)

    @property
    def heading_rad(self) -> float:
        return math.radians(self.heading_deg)


@dataclass(frozen=True)
class Gust:
    """A 1-cosine discrete gust: amplitude (peak) NED components, m/s."""
    start_s: float
    duration_s: float
    north_mps: float = 0.0
    east_mps: float = 0.0
    down_mps: float = 0.0


@dataclass(frozen=True)
class Wind:
    """Mean wind NED (the direction it blows toward), turbulence, gusts."""
    north_mps: float = 0.0
    east_mps: float = 0.0
    down_mps: float = 0.0
    turbulence: str = "none"            # TURBULENCE_LEVELS (JSBSim Milspec/Tustin)
    turbulence_wind_mps: float = 0.0    # wind speed at 6 m AGL driving the turbulence model
    gusts: tuple[Gust, ...] = ()


@dataclass(frozen=True, kw_only=True)
class Segment:
    """Fields common to every segment.

    ``entry_alt_m`` / ``exit_alt_m`` are the commanded altitudes when the
    segment starts / ends (tracked through the list; equal for level segments).
    """
    type: ClassVar[str] = ""
    index: int
    name: str
    airspeed_mps: float
    entry_alt_m: float
    exit_alt_m: float


@dataclass(frozen=True, kw_only=True)
class Hold(Segment):
    """At rest on the runway for duration_s: brakes on, engine idle (static alignment time)."""
    type: ClassVar[str] = "hold"
    duration_s: float


@dataclass(frozen=True, kw_only=True)
class Takeoff(Segment):
    """Ground roll, rotate at rotate_mps, climb on the runway heading to to_alt_m."""
    type: ClassVar[str] = "takeoff"
    to_alt_m: float


@dataclass(frozen=True, kw_only=True)
class Climb(Segment):
    """Climb to to_alt_m at rate_mps, or with climb power if rate_mps is None."""
    type: ClassVar[str] = "climb"
    to_alt_m: float
    rate_mps: float | None


@dataclass(frozen=True, kw_only=True)
class Descent(Segment):
    """Descend to to_alt_m at rate_mps, or guidance's choice (idle-ish) if None."""
    type: ClassVar[str] = "descent"
    to_alt_m: float
    rate_mps: float | None


@dataclass(frozen=True, kw_only=True)
class Straight(Segment):
    """Hold altitude and heading for duration_s."""
    type: ClassVar[str] = "straight"
    duration_s: float


@dataclass(frozen=True, kw_only=True)
class Turn(Segment):
    type: ClassVar[str] = "turn"
    to_heading_deg: float
    bank_deg: float
    direction: str              # left | right | shortest


@dataclass(frozen=True, kw_only=True)
class Orbit(Segment):
    """Constant-bank circles; exactly one of turns / duration_s is set."""
    type: ClassVar[str] = "orbit"
    bank_deg: float
    turns: float | None
    duration_s: float | None
    direction: str              # left | right


@dataclass(frozen=True, kw_only=True)
class Spiral(Segment):
    """Constant-bank circles while climbing or descending to to_alt_m at rate_mps (m/s,
    positive either way; default: 0.6 x the airframe's climb limit at that bank, or 3 m/s
    down), then wings level on the heading reached.  The climb limit at a bank is
    :func:`testbed.flight._segments.spiral_climb_limit_mps`."""
    type: ClassVar[str] = "spiral"
    bank_deg: float
    to_alt_m: float
    rate_mps: float
    direction: str              # left | right


@dataclass(frozen=True, kw_only=True)
class STurns(Segment):
    """Swing heading_change_deg either side of the entry heading, count reversals,
    then back to the entry heading.  direction: side of the first swing."""
    type: ClassVar[str] = "s_turns"
    bank_deg: float
    count: int
    heading_change_deg: float
    direction: str              # left | right


@dataclass(frozen=True, kw_only=True)
class Pullup(Segment):
    """Pull at load_factor to to_pitch_deg, then back to level flight at entry_alt_m."""
    type: ClassVar[str] = "pullup"
    load_factor: float
    to_pitch_deg: float


@dataclass(frozen=True, kw_only=True)
class Pushover(Segment):
    """Push at load_factor (< 1) to to_pitch_deg (< 0), then recover to entry_alt_m."""
    type: ClassVar[str] = "pushover"
    load_factor: float
    to_pitch_deg: float


@dataclass(frozen=True, kw_only=True)
class Roll(Segment):
    """rolls full aileron rolls at rate_dps (aerobatic airframes only)."""
    type: ClassVar[str] = "roll"
    rolls: float
    rate_dps: float
    direction: str              # left | right


@dataclass(frozen=True)
class Waypoint:
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class Waypoints(Segment):
    """Fly to each point in turn (bank up to bank_deg); a point is reached within radius_m."""
    type: ClassVar[str] = "waypoints"
    points: tuple[Waypoint, ...]
    bank_deg: float
    radius_m: float


@dataclass(frozen=True, kw_only=True)
class Landing(Segment):
    """Approach on the current heading on a glide_deg path to the ground, flare,
    touch down, and (rollout) brake to a stop.  exit_alt_m is ground_alt_m."""
    type: ClassVar[str] = "landing"
    glide_deg: float
    rollout: bool


SEGMENT_CLASSES: dict[str, type[Segment]] = {
    c.type: c for c in (Hold, Takeoff, Climb, Descent, Straight, Turn, Orbit, Spiral, STurns, Pullup,
                        Pushover, Roll, Waypoints, Landing)}


def segment_types() -> list[str]:
    """The allowed segment ``type`` names."""
    return list(SEGMENT_CLASSES)


@dataclass(frozen=True)
class Mission:
    name: str
    description: str
    path: Path
    aircraft: Airframe
    imu_rate_hz: int
    start: Start
    wind: Wind
    segments: tuple[Segment, ...]
    #: GNSS outages scheduled by the mission, (start_s, duration_s); sensors, not truth
    gnss_outages: tuple[tuple[float, float], ...] = ()
    #: injected faults (:class:`testbed.sensors.faults.Fault`) of ``[[faults]]``; sensors, not truth
    faults: tuple = ()

    def content_hash(self) -> str:
        """sha256 hex of everything that changes the flown truth (not path/description)."""
        af = {f.name: getattr(self.aircraft, f.name) for f in dataclasses.fields(self.aircraft)
              if f.name not in ("dir", "jsbsim_xml_dir", "description")}
        doc = {
            "hash_version": HASH_VERSION,
            "name": self.name,
            "aircraft": af,
            "imu_rate_hz": self.imu_rate_hz,
            "start": dataclasses.asdict(self.start),
            "wind": dataclasses.asdict(self.wind),
            "segments": [{"type": s.type, **dataclasses.asdict(s)} for s in self.segments],
        }
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()


# ------------------------------------------------------------------- loading
def load_mission(path: str | Path, aircraft: str | None = None) -> Mission:
    """Parse and validate a mission file; ``aircraft`` overrides the file's ``aircraft``.

    ``path`` may also be a shipped mission's name (``maneuvering``: ``missions/maneuvering.toml``
    of :func:`testbed.resources.data_root`) or a generated mission's name (``random-<seed>``, see
    :mod:`testbed.flight.generator`) when no such file exists: the mission is generated for
    ``aircraft`` (required then) and checked like a file.  Raises :class:`MissionError`
    listing every problem found.
    """
    gen = generator.parse_generated_name(str(path)) if not Path(path).exists() else None
    if gen is not None:
        if aircraft is None:
            raise MissionError([format_problem(str(path), "aircraft", "a generated mission "
                                               "needs an airframe (give --aircraft)",
                                               list_airframes())])
        try:
            af = load_airframe(aircraft)
        except AirframeError as e:
            lines = e.args[0] if isinstance(e.args[0], list) else [str(e)]
            raise MissionError([format_problem(str(path), "aircraft", lines[0])]
                               + lines[1:]) from None
        seed, lo, hi = gen
        text = generator.generate_mission(seed, af, min_s=lo, max_s=hi)
        return mission_from_text(text, str(path), aircraft)
    from testbed.resources import mission_file
    path = mission_file(path)
    return _load(read_top(path, MissionError), path, aircraft)


def mission_from_text(text: str, source: str, aircraft: str | None = None) -> Mission:
    """:func:`load_mission` of a mission file's TOML text; ``source`` names it in messages
    and is the mission's ``path``."""
    problems = Problems(source)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise MissionError([format_problem(source, None, f"TOML syntax error: {e}")]) from None
    return _load(Table(raw, "", problems), Path(source), aircraft)


def _load(top: Table, path: Path, aircraft: str | None) -> Mission:
    problems = top.problems

    name = top.string("name", required=True)
    description = top.string("description", default="")
    airframe = _airframe(top, aircraft)
    imu_rate_hz = top.integer("imu_rate_hz", default=200, lo=50, hi=1000)
    start_t = top.table("start", required=True)
    ctx = _segments.SegmentCheckContext(airframe)
    start = _start(start_t, ctx) if start_t is not None else None
    wind_t = top.table("wind")
    wind = _wind(wind_t, airframe) if wind_t is not None else None
    outages = []
    for t in top.tables("gnss_outages") or []:
        if t is None:
            continue
        a = t.number("start_s", required=True, lo=0.0, hi=_segments.MAX_MISSION_S)
        d = t.number("duration_s", required=True, lo=0.0, lo_open=True, hi=_segments.MAX_MISSION_S)
        t.finish()
        if a is not None and d is not None:
            outages.append((a, d))
    faults = []
    for i, t in enumerate(top.tables("faults") or []):
        if t is None:
            continue
        from testbed.sensors.faults import parse_fault
        t.known.update(t.raw)           # parse_fault checks the keys itself
        try:
            faults.append(parse_fault(t.raw, source=str(path), field=f"faults[{i}]"))
        except InputError as e:
            problems.extend(e.problems)
    seg_tables = top.tables("segments", required=True)
    segments = None
    if seg_tables is not None:
        if not seg_tables:
            problems.add("segments", "at least one [[segments]] table is required", segment_types())
        if len(seg_tables) > _segments.MAX_SEGMENTS:
            problems.add("segments", f"{len(seg_tables)} segments are too many",
                         f"1 to {_segments.MAX_SEGMENTS} [[segments]] tables")
            seg_tables = []
        segments = _segments.parse(seg_tables, ctx, SEGMENT_CLASSES, Waypoint)
    top.finish()
    if not problems and airframe is not None:
        _check_planned(segments, airframe, problems)

    if problems:
        raise MissionError(problems.lines)
    if len(segments) != len(seg_tables):
        raise RuntimeError(f"internal: {path}: a segment was dropped without a problem")
    mission = Mission(name=name, description=description, path=path, aircraft=airframe,
                      imu_rate_hz=imu_rate_hz, start=start, wind=wind, segments=tuple(segments),
                      gnss_outages=tuple(outages), faults=tuple(faults))
    _check_endurance(mission, problems)
    if problems:
        raise MissionError(problems.lines)
    return mission


def _check_endurance(mission: Mission, problems: Problems) -> None:
    """A mission must not plan to fly longer than the airframe's fuel lasts (with reserve)."""
    from testbed.flight.guidance import planned_duration_s
    af = mission.aircraft
    usable = usable_endurance_s(af)
    if usable is None:
        return
    planned = planned_duration_s(mission)
    if planned > usable:
        h = (lambda x: f"{x / 3600:.1f} h" if x >= 3600 else f"{x / 60:.0f} min")
        problems.add("segments", f"planned duration {h(planned)} exceeds {af.name}'s endurance "
                     f"{h(af.endurance_s)} at cruise ({fmt(af.fuel_kg)} kg of fuel at "
                     f"{fmt(af.cruise_fuel_flow_kgph)} kg/h)",
                     f"<= {h(usable)}: the endurance less a "
                     f"{round(100 * (1 - ENDURANCE_USABLE_SHARE))} % reserve")


def _check_planned(segments, airframe: Airframe, problems) -> None:
    """At most MAX_MISSION_S of planned flight (a lower bound, :func:`_segments.planned_s`)."""
    times = [_segments.planned_s(s, airframe) for s in segments]
    total, hi = sum(times), _segments.MAX_MISSION_S
    if total > hi:
        k = max(range(len(times)), key=times.__getitem__)
        problems.add(f"segments[{k}].{_segments.PLANNED_BY.get(segments[k].type, 'type')}",
                     f"the segments plan at least {fmt(total)} s of flight, this one "
                     f"({segments[k].name!r}) {fmt(times[k])} s",
                     f"a mission of at most {fmt(hi)} s ({fmt(hi / 3600)} h)")


def _airframe(top: Table, override: str | None) -> Airframe | None:
    in_file = top.string("aircraft")
    name = override if override is not None else in_file
    if name is None:
        if "aircraft" not in top.raw:
            top.add("aircraft", "missing required field (or give --aircraft)", list_airframes())
        return None
    try:
        return load_airframe(name)
    except UnknownAirframeError as e:
        how = " (from --aircraft)" if override is not None else ""
        top.add("aircraft", str(e).replace(" (allowed:", f"{how} (allowed:", 1))
    except AirframeError as e:  # the metadata file itself is bad: its lines name that file
        top.add("aircraft", f"airframe {name!r} has invalid metadata:")
        top.problems.extend("  " + line for line in e.problems)
    return None


def _start(t: Table, ctx: _segments.SegmentCheckContext) -> Start | None:
    """Read [start]; also fills ``ctx`` (ground, start altitude) for the segment checks."""
    n0, af = len(t.problems), ctx.airframe
    lat = t.number("lat_deg", required=True, lo=-89.9, hi=89.9)
    lon = t.number("lon_deg", required=True, lo=-180.0, hi=180.0)
    heading = t.number("heading_deg", required=True, lo=0.0, hi=360.0)
    ground = t.number("ground_alt_m", default=0.0, lo=-500.0, hi=9000.0)
    on_ground = t.boolean("on_ground", default=False)
    ctx.ground_alt_m, ctx.on_ground = ground, on_ground
    if on_ground:
        for key in ("alt_m", "airspeed_mps"):
            if t.has(key):
                t.add(key, "not allowed with on_ground = true (the aircraft starts at rest on the ground)")
        alt, tas = ground, 0.0
    else:
        alt = ctx.altitude(t, "alt_m", required=on_ground is not None)  # None: bad on_ground
        tas = ctx.airspeed(t, "cruise_mps")
    ctx.alt_m, ctx.lat_deg, ctx.lon_deg = alt, lat, lon
    gps_week = t.integer("gps_week", default=2400, lo=0, hi=9999)
    gps_sow = t.number("gps_sow_s", default=302400.0, lo=0.0, hi=604800.0, hi_open=True)
    t.finish()
    if len(t.problems) > n0 or af is None:
        return None
    return Start(lat_deg=lat, lon_deg=lon, heading_deg=heading, ground_alt_m=ground, alt_m=alt,
                 on_ground=bool(on_ground), airspeed_mps=tas, gps_week=gps_week, gps_sow_s=gps_sow)


def _wind(t: Table, af: Airframe | None) -> Wind | None:
    n0 = len(t.problems)
    north = t.number("north_mps", default=0.0)
    east = t.number("east_mps", default=0.0)
    down = t.number("down_mps", default=0.0, lo=-5.0, hi=5.0)
    if north is not None and east is not None and af is not None:
        speed, hi = math.hypot(north, east), 0.5 * af.cruise_mps
        if speed > hi:
            t.add("north_mps/east_mps", f"mean horizontal wind {fmt(speed)} m/s is too strong for "
                  f"{af.name}", f"<= {fmt(hi)} m/s, half its cruise_mps")
    turbulence = t.string("turbulence", default="none", choices=TURBULENCE_LEVELS)
    turb_wind = t.number("turbulence_wind_mps", default=0.0, lo=0.0, hi=30.0)
    gusts = []
    for g in t.tables("gusts") or []:
        if g is None:
            continue
        comp = dict(lo=-25.0, hi=25.0)
        gusts.append(Gust(start_s=g.number("start_s", required=True, lo=0.0, hi=_segments.MAX_MISSION_S),
                          duration_s=g.number("duration_s", required=True, lo=0.0, lo_open=True,
                                              hi=600.0),
                          north_mps=g.number("north_mps", default=0.0, **comp),
                          east_mps=g.number("east_mps", default=0.0, **comp),
                          down_mps=g.number("down_mps", default=0.0, **comp)))
        g.finish()
    t.finish()
    if len(t.problems) > n0:
        return None
    return Wind(north_mps=north, east_mps=east, down_mps=down, turbulence=turbulence,
                turbulence_wind_mps=turb_wind, gusts=tuple(gusts))
