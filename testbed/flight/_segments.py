"""Reading and checking the ``[[segments]]`` of a mission (see :mod:`testbed.flight.missions`).

The segment list is checked in order, tracking the commanded altitude
(``SegmentCheckContext.alt_m``) so that a climb must go up, a descent down, and every
commanded altitude stays between ``ground_alt_m + MIN_AGL_M`` and the
airframe's ceiling.  An altitude that cannot be known (a bad value earlier)
switches the relative checks off until the next absolute altitude, so one
mistake is reported once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from testbed.earth import G0_MPS2
from testbed.tomlcheck import Table, fmt, is_finite, show
from testbed.flight.airframes import (Airframe, AirframeError, climb_limit_mps, list_airframes,
                                      load_airframe)

#: Lowest commanded height above ground, m.
MIN_AGL_M = 50.0
#: Waypoints farther than this from the start are taken for typos, m.
MAX_WAYPOINT_RANGE_M = 200e3
MAX_DESCENT_RATE_MPS = 15.0
#: Default spiral descent rate, m/s (as guidance's default descent).
SPIRAL_DESCENT_RATE_MPS = 3.0
#: Share of the banked-turn climb limit a spiral climbs at when rate_mps is not given.
SPIRAL_CLIMB_SHARE = 0.6
R_EARTH_M = 6371e3
#: Bounds on absurd values (typos, 1e12): a mission plans at most MAX_MISSION_S of flight
#: (4 h: ~1 GB of truth at 200 Hz) by :func:`planned_s`'s lower bound; per segment at most
#: MAX_REPEATS orbit turns or rolls, MAX_WAYPOINTS points; at most MAX_SEGMENTS
#: segments.  (Whether the airframe has the endurance is a separate check.)
MAX_MISSION_S = 4 * 3600.0
MAX_REPEATS = 100
MAX_WAYPOINTS = 200
MAX_SEGMENTS = 500

_LR = ("left", "right")


@dataclass
class SegmentCheckContext:
    """What the checks need from the airframe and the start; None where unknown."""
    airframe: Airframe | None
    ground_alt_m: float | None = None
    on_ground: bool | None = None
    alt_m: float | None = None      # commanded altitude, tracked through the segments
    lat_deg: float | None = None
    lon_deg: float | None = None
    types_so_far: list = field(default_factory=list)   # segment types checked so far
    speed_mps: float | None = None  # the airspeed of the segment being checked

    # ------------------------------------------------------- shared field checks
    def altitude(self, t: Table, key: str, *, required=True, value=None) -> float | None:
        """Read (or take ``value``) and check a commanded altitude."""
        v = t.number(key, required=required) if value is None else float(value)
        if v is None or self.ground_alt_m is None:
            return v
        lo = self.ground_alt_m + MIN_AGL_M
        if v < lo:
            t.add(key, f"altitude below ground: {fmt(v)} m is less than {fmt(MIN_AGL_M)} m "
                       f"above ground_alt_m {fmt(self.ground_alt_m)}", f">= {fmt(lo)}")
            return None
        af = self.airframe
        if af is not None and v > af.ceiling_m:
            t.add(key, f"altitude {fmt(v)} m is above the ceiling of {af.name}",
                  f"<= {fmt(af.ceiling_m)}, ceiling_m of {af.name}")
            return None
        return v

    def airspeed(self, t: Table, default_key: str) -> float | None:
        af = self.airframe
        if af is None:
            t.number("airspeed_mps", lo=0.0, lo_open=True)
            return None
        return t.number("airspeed_mps", default=getattr(af, default_key), lo=af.min_airspeed_mps,
                        hi=af.max_mps, why=f"1.3 x stall_mps .. max_mps of {af.name}")

    def bank(self, t: Table) -> float | None:
        af = self.airframe
        if af is None:
            return t.number("bank_deg", required=True, lo=0.0, hi=90.0, lo_open=True, hi_open=True)
        return t.number("bank_deg", required=True, lo=0.0, lo_open=True, hi=af.max_bank_deg,
                        why=f"max_bank_deg of {af.name}")

    def limit(self, attr: str, fallback: float | None = None):
        """(airframe value or fallback, reason text) for a range bound."""
        af = self.airframe
        if af is None:
            return fallback, ""
        return getattr(af, attr), f"{attr} of {af.name}"


# ------------------------------------------------------------ per-type fields
def _duration(t: Table, required=True) -> float | None:
    return t.number("duration_s", required=required, lo=0.0, lo_open=True, hi=MAX_MISSION_S,
                    why="at most 4 h")


def _hold(t: Table, c: SegmentCheckContext) -> dict:
    return dict(duration_s=_duration(t))


def _takeoff(t: Table, c: SegmentCheckContext) -> dict:
    c.alt_m = to = c.altitude(t, "to_alt_m")
    return dict(to_alt_m=to)


def climb_bound_mps(af: Airframe, alt_m: float, bank_deg: float = 0.0) -> float:
    """The highest climb rate a mission may command of ``af`` up to ``alt_m`` at ``bank_deg``,
    m/s: :func:`climb_limit_mps` at that altitude (x cos^2(bank) in a turn,
    :func:`spiral_climb_limit_mps`), rounded down to 0.01 m/s."""
    return math.floor(100.0 * spiral_climb_limit_mps(climb_limit_mps(af, alt_m), bank_deg)) / 100.0


def climb_envelope_text(af: Airframe, alt_m: float) -> str:
    """Why a climb at ``alt_m`` is limited to :func:`climb_limit_mps` (for messages)."""
    return (f"{af.name}'s climb performance at {fmt(round(alt_m))} m: max_climb_rate_mps "
            f"{fmt(af.max_climb_rate_mps)} at {fmt(af.climb_rate_alt_m)} m falling linearly to "
            f"{af.ceiling_climb_rate_mps:.2f} at its {fmt(af.ceiling_m)} m ceiling")


def _climb(t: Table, c: SegmentCheckContext) -> dict:
    to = c.altitude(t, "to_alt_m")
    af = c.airframe
    if af is None or to is None:    # the altitude unknown: the type only
        rate = t.number("rate_mps", lo=0.0, lo_open=True)
    else:   # at the top of the climb, where the engine has the least excess power
        rate = t.number("rate_mps", lo=0.0, lo_open=True, hi=climb_bound_mps(af, to),
                        why=climb_envelope_text(af, to))
    if to is not None and c.alt_m is not None and to <= c.alt_m:
        t.add("to_alt_m", f"{fmt(to)} m is not above the altitude the previous segment ends at "
                          f"({fmt(c.alt_m)} m)", f"> {fmt(c.alt_m)}")
        to = None
    c.alt_m = to
    return dict(to_alt_m=to, rate_mps=rate)


def _descent(t: Table, c: SegmentCheckContext) -> dict:
    rate = t.number("rate_mps", lo=0.0, lo_open=True, hi=MAX_DESCENT_RATE_MPS)
    to = c.altitude(t, "to_alt_m")
    if to is not None and c.alt_m is not None and to >= c.alt_m:
        t.add("to_alt_m", f"{fmt(to)} m is not below the altitude the previous segment ends at "
                          f"({fmt(c.alt_m)} m)", f"< {fmt(c.alt_m)}")
        to = None
    c.alt_m = to
    return dict(to_alt_m=to, rate_mps=rate)


def spiral_climb_limit_mps(max_climb_rate_mps: float, bank_deg: float) -> float:
    """Highest climb rate a spiral may command at ``bank_deg``, m/s, given the wings-level
    climb limit ``max_climb_rate_mps`` at its altitude (:func:`climb_limit_mps`).

    A banked turn at load factor n = 1/cos(bank) costs induced drag ~ n^2, so the excess
    power left for climbing falls fast with bank; cos^2(bank) of the wings-level
    limit is a conservative rule (60 deg: a quarter), checked by flying
    spirals at the limit on c172x and tb-uav (tests/test_flight.py).
    """
    return max_climb_rate_mps * math.cos(math.radians(bank_deg)) ** 2


def density_ratio(alt_m: float) -> float:
    """ISA troposphere air density over sea-level density at ``alt_m`` (m, below 11 km)."""
    return (1.0 - 2.25577e-5 * min(alt_m, 11000.0)) ** 4.2559


def sustained_bank_limit_deg(airframe, tas_mps: float, alt_m: float) -> float:
    """Steepest bank ``airframe`` may hold in a sustained turn at ``tas_mps``, ``alt_m``, deg.

    A level turn at bank b flies at load factor n = 1/cos(b), which raises the stall speed
    by sqrt(n); the bank is limited so the equivalent airspeed keeps the same 1.3 x stall
    margin the airspeed rule asks for (e.g. tb-uav at its 22 m/s cruise and 1500 m: 50.6 deg
    of its 60; at 60 deg it cannot hold altitude, measured), and by ``max_bank_deg``.
    """
    eas = tas_mps * math.sqrt(density_ratio(alt_m))
    n = (eas / (airframe.min_airspeed_mps)) ** 2
    if n <= 1.0:
        return 0.0
    return min(airframe.max_bank_deg, math.degrees(math.acos(1.0 / n)))


def _spiral(t: Table, c: SegmentCheckContext) -> dict:
    entry = c.alt_m
    bank = c.bank(t)
    to = c.altitude(t, "to_alt_m")
    af = c.airframe
    if bank is not None and af is not None and c.speed_mps is not None and to is not None:
        hi = sustained_bank_limit_deg(af, c.speed_mps, max(to, entry or to))
        if bank > hi:
            t.add("bank_deg", f"{fmt(bank)} deg is too steep for a sustained turn of {af.name} "
                              f"at {fmt(c.speed_mps)} m/s and {fmt(round(max(to, entry or to)))} m",
                  f"<= {hi:.1f}: load factor 1/cos(bank) with 1.3 x its raised stall speed; fly "
                  f"faster to bank more")
            bank = None
    if to is not None and c.alt_m is not None and abs(to - c.alt_m) < 1.0:
        t.add("to_alt_m", f"{fmt(to)} m is the altitude the previous segment ends at: a spiral "
                          f"climbs or descends (use an orbit to turn level)",
              f"!= {fmt(c.alt_m)}")
        to = None
    climbing = None if to is None or c.alt_m is None else to > c.alt_m
    if climbing and af is not None and bank is not None:
        hi = climb_bound_mps(af, to, bank)
        rate = t.number("rate_mps", default=SPIRAL_CLIMB_SHARE * hi, lo=0.0, lo_open=True,
                        hi=hi, why=f"cos^2(bank_deg) x {climb_envelope_text(af, to)}: "
                                             f"the climb it has left in a {fmt(bank)} deg turn")
    elif climbing is False:
        rate = t.number("rate_mps", default=SPIRAL_DESCENT_RATE_MPS, lo=0.0, lo_open=True,
                        hi=MAX_DESCENT_RATE_MPS)
    else:     # direction unknown (a bad value before): check the type only
        rate = t.number("rate_mps", default=SPIRAL_DESCENT_RATE_MPS, lo=0.0, lo_open=True)
    c.alt_m = to
    return dict(bank_deg=bank, to_alt_m=to, rate_mps=rate,
                direction=t.string("direction", default="right", choices=_LR))


def _straight(t: Table, c: SegmentCheckContext) -> dict:
    return dict(duration_s=_duration(t))


def _turn(t: Table, c: SegmentCheckContext) -> dict:
    return dict(to_heading_deg=t.number("to_heading_deg", required=True, lo=0.0, hi=360.0),
                bank_deg=c.bank(t),
                direction=t.string("direction", default="shortest", choices=_LR + ("shortest",)))


def _orbit(t: Table, c: SegmentCheckContext) -> dict:
    turns = t.number("turns", lo=0.0, lo_open=True, hi=MAX_REPEATS)
    duration = _duration(t, required=False)
    if t.has("turns") == t.has("duration_s"):
        what = "both given" if t.has("turns") else "neither given"
        t.add("turns/duration_s", f"give exactly one of turns, duration_s ({what})")
    return dict(bank_deg=c.bank(t), turns=turns, duration_s=duration,
                direction=t.string("direction", default="right", choices=_LR))


def _s_turns(t: Table, c: SegmentCheckContext) -> dict:
    return dict(bank_deg=c.bank(t), count=t.integer("count", required=True, lo=1),
                heading_change_deg=t.number("heading_change_deg", default=90.0, lo=10.0, hi=180.0),
                direction=t.string("direction", default="right", choices=_LR))


def _pullup(t: Table, c: SegmentCheckContext) -> dict:
    hi, why = c.limit("max_load_factor")
    return dict(load_factor=t.number("load_factor", required=True, lo=1.0, lo_open=True, hi=hi,
                                     why=why),
                to_pitch_deg=t.number("to_pitch_deg", default=20.0, lo=0.0, lo_open=True, hi=60.0))


def _pushover(t: Table, c: SegmentCheckContext) -> dict:
    lo, why = c.limit("min_load_factor")
    return dict(load_factor=t.number("load_factor", required=True, lo=lo, hi=1.0, hi_open=True,
                                     why=why),
                to_pitch_deg=t.number("to_pitch_deg", default=-10.0, lo=-45.0, hi=0.0,
                                      hi_open=True))


def _roll(t: Table, c: SegmentCheckContext) -> dict:
    hi, why = c.limit("max_roll_rate_dps")
    return dict(rolls=t.number("rolls", default=1.0, lo=0.0, lo_open=True, hi=MAX_REPEATS),
                rate_dps=t.number("rate_dps", required=True, lo=0.0, lo_open=True, hi=hi, why=why),
                direction=t.string("direction", default="right", choices=_LR))


def _waypoints(t: Table, c: SegmentCheckContext) -> dict:
    points = []
    raw = t.raw.get("points")
    t.known.add("points")
    if raw is None:
        t.add("points", "missing required field", "array of [lat_deg, lon_deg, alt_m]")
    elif not isinstance(raw, list) or not raw:
        t.add("points", f"expected a non-empty array of [lat_deg, lon_deg, alt_m], got {show(raw)}")
    elif len(raw) > MAX_WAYPOINTS:
        t.add("points", f"{len(raw)} points are too many", f"1 to {MAX_WAYPOINTS} points")
    else:
        for j, p in enumerate(raw):
            points.append(_point(t, c, f"points[{j}]", p))
        c.alt_m = points[-1][2] if points[-1] is not None else None
    ok = points and all(p is not None for p in points)
    return dict(points=tuple(points) if ok else None, bank_deg=c.bank(t),
                radius_m=t.number("radius_m", default=150.0, lo=0.0, lo_open=True, hi=5000.0))


def _point(t: Table, c: SegmentCheckContext, key: str, p) -> tuple | None:
    if not (isinstance(p, list) and len(p) == 3 and all(is_finite(x) for x in p)):
        t.add(key, f"expected [lat_deg, lon_deg, alt_m] (3 numbers), got {show(p)}")
        return None
    lat = t.check_range(f"{key}.lat_deg", float(p[0]), -89.9, 89.9)
    lon = t.check_range(f"{key}.lon_deg", float(p[1]), -180.0, 180.0)
    alt = c.altitude(t, f"{key}.alt_m", value=p[2])
    if lat is not None and lon is not None and c.lat_deg is not None and c.lon_deg is not None:
        d = _distance_m(c.lat_deg, c.lon_deg, lat, lon)
        if d > MAX_WAYPOINT_RANGE_M:
            t.add(key, f"{fmt(round(d / 1e3))} km from the start (lat/lon swapped?)",
                  f"<= {fmt(MAX_WAYPOINT_RANGE_M / 1e3)} km")
            return None
    return None if None in (lat, lon, alt) else (lat, lon, alt)


def _landing(t: Table, c: SegmentCheckContext) -> dict:
    c.alt_m = c.ground_alt_m
    return dict(glide_deg=t.number("glide_deg", default=3.0, lo=2.0, hi=6.0),
                rollout=t.boolean("rollout", default=True))


_PARSERS = dict(hold=_hold, takeoff=_takeoff, climb=_climb, descent=_descent, straight=_straight, turn=_turn,
                orbit=_orbit, spiral=_spiral, s_turns=_s_turns, pullup=_pullup, pushover=_pushover, roll=_roll,
                waypoints=_waypoints, landing=_landing)
_DEFAULT_SPEED = dict(takeoff="climb_mps", climb="climb_mps", landing="approach_mps")


# --------------------------------------------------------------------- list
def parse(tables: list[Table | None], ctx: SegmentCheckContext, classes: dict, point_class) -> list:
    """Check every segment table; returns the segment objects (complete only if no problems).

    ``classes`` maps type names to segment dataclasses, ``point_class`` builds a waypoint.
    """
    types = list(classes)
    out = []
    for i, t in enumerate(tables):
        if t is None:
            ctx.alt_m = None
            continue
        n0 = len(t.problems)
        typ = t.string("type", required=True, choices=types, noun="segment type")
        if typ is None:  # fields of an unknown type are not worth checking
            ctx.alt_m = None
            continue
        _check_position(t, ctx, typ, i, len(tables))
        entry = ctx.ground_alt_m if typ in ("hold", "takeoff") else ctx.alt_m
        name = t.string("name", default=f"{i}:{typ}")
        speed = ctx.speed_mps = ctx.airspeed(t, _DEFAULT_SPEED.get(typ, "cruise_mps"))
        fields = _PARSERS[typ](t, ctx)
        if typ == "waypoints" and fields["points"] is not None:
            fields["points"] = tuple(point_class(*p) for p in fields["points"])
        t.finish()
        if len(t.problems) == n0 and entry is not None and ctx.alt_m is not None:
            out.append(classes[typ](index=i, name=name, airspeed_mps=speed, entry_alt_m=entry,
                                    exit_alt_m=ctx.alt_m, **fields))
    return out


def _check_position(t: Table, c: SegmentCheckContext, typ: str, i: int, n: int) -> None:
    # On the ground, zero or more holds come first, then the takeoff.
    before = c.types_so_far
    if typ == "hold" and (c.on_ground is False or any(x != "hold" for x in before)):
        t.add("type", "'hold' (at rest on the runway) is only allowed before the takeoff of a "
                      "mission that starts on the ground", "first segments, with start.on_ground = true")
    if typ == "takeoff":
        if any(x != "hold" for x in before):
            t.add("type", "'takeoff' is only allowed as the first segment or after 'hold'",
                  "first segment or after holds, with start.on_ground = true")
        elif c.on_ground is False:
            t.add("type", "'takeoff' needs start.on_ground = true (this mission starts airborne)")
    elif c.on_ground and typ != "hold" and all(x == "hold" for x in before):
        t.add("type", f"with start.on_ground = true the first segments must be 'hold' (optional) and "
                      f"'takeoff', got {typ!r}", ["hold", "takeoff"])
    c.types_so_far.append(typ)
    if typ == "landing" and i != n - 1:
        t.add("type", f"'landing' must be the last segment (the last is segments[{n - 1}])")
    af = c.airframe
    if typ == "roll" and af is not None and not af.aerobatic:
        t.add("type", f"'roll' needs an aerobatic airframe; {af.name} is not "
                      f"(aerobatic: {', '.join(_aerobatic_airframes()) or 'none'})")


def _aerobatic_airframes() -> list[str]:
    names = []
    for name in list_airframes():
        try:
            if load_airframe(name).aerobatic:
                names.append(name)
        except AirframeError:
            pass
    return names


def _distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * R_EARTH_M * math.asin(min(1.0, math.sqrt(a)))


#: The fields that set a segment's planned time (named when a mission plans too long).
PLANNED_BY = {"hold": "duration_s", "straight": "duration_s", "orbit": "turns/duration_s",
              "s_turns": "count", "roll": "rolls", "climb": "rate_mps", "descent": "rate_mps",
              "waypoints": "points"}


def planned_s(seg, airframe: Airframe) -> float:
    """A lower bound of the time a parsed segment commits the flight to, s, from the fields
    that set it (durations, turns at the bank's rate, reversals, rolls, altitude at a given
    rate, waypoint legs at the airspeed); 0 for the rest.  For :data:`MAX_MISSION_S`."""
    typ, tas = seg.type, max(seg.airspeed_mps, 1.0)

    def turn_s(angle_deg: float) -> float:
        rate = G0_MPS2 * math.tan(math.radians(seg.bank_deg)) / tas
        return math.radians(angle_deg) / rate
    if typ in ("hold", "straight"):
        return seg.duration_s
    if typ == "orbit":
        return seg.duration_s if seg.duration_s is not None else turn_s(360.0 * seg.turns)
    if typ == "s_turns":
        return turn_s(min(seg.count, 10**18) * seg.heading_change_deg)
    if typ == "roll":
        return 360.0 * seg.rolls / seg.rate_dps
    if typ in ("climb", "descent") and seg.rate_mps:
        return abs(seg.exit_alt_m - seg.entry_alt_m) / seg.rate_mps
    if typ == "waypoints":
        p = seg.points
        return sum(_distance_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg) for a, b in zip(p, p[1:])) / tas
    return 0.0
