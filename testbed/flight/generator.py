"""Random missions: a seeded grammar of segments inside an airframe's envelope.

:func:`generate_mission` draws a whole mission (start place, heading and altitude, wind,
segments) from a numpy Generator seeded with ``seed``, for one airframe, and returns the
mission file's TOML text; the same seed, airframe and options give the same text, byte for
byte.  The grammar (one step draws one element, weights in :data:`WEIGHTS`):

- ``straight``  20-120 s, or a long one (2-7 min, a quarter of the straights); after a long
  straight the next element is a steep turn, orbit or spiral half of the time (long smooth
  flight then a hard turn is what disturbs a navigator most);
- ``turn``      to a random heading, 15 deg .. max_bank_deg, left / right / shortest;
- ``racetrack`` two 180 deg turns with straights of 30-240 s between (four segments);
- ``orbit``     0.5-2.5 turns;  ``s_turns``  1-4 reversals of 30-90 deg;
- ``spiral``    climbing or descending 100-600 m, the climb rate a share of the airframe's
  banked-turn limit at the spiral's top (:func:`~testbed.flight._segments.climb_bound_mps`);
- ``climb`` / ``descent``  100-600 m at a drawn rate or guidance's default; a climb's rate
  at most :data:`CLIMB_SHARE` of the airframe's climb performance at its top altitude
  (:func:`~testbed.flight.airframes.climb_limit_mps`: it falls with density altitude);
- ``pullup`` / ``pushover``  within a share of the load-factor limits;
- ``roll``      aerobatic airframes only;
- wind: a mean wind in 60 % of the missions, light turbulence in a quarter of those (then
  no pull-ups, push-overs or rolls, climbs with climb power, no climbing spirals:
  :data:`TURBULENT_EXCLUDED`, :meth:`_Builder.spiral`).

Every commanded altitude stays in a band (:func:`altitude_band`) well inside ground ..
ceiling, bank within the airframe's limit, airspeed within 1.3 stall (at the bank's load
factor) .. max; the planned duration (guidance's ``expected_s`` summed, as the mission check
computes it) lands in ``[min_s, max_s]`` and inside the airframe's endurance.

Generated missions have names ``random-<seed>`` (default duration range) or
``random-<seed>-<lo>-<hi>min``; :func:`testbed.flight.missions.load_mission` accepts such a
name in place of a file and generates it (:func:`parse_generated_name`), so a campaign worker
rebuilds a mission from its name alone.
"""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np

from testbed.flight import _segments
from testbed.flight.airframes import Airframe, load_airframe, usable_endurance_s
from testbed.flight.guidance import GuidanceContext, make_guidance

#: Default planned duration range of a generated mission, s (8-30 min).
DEFAULT_MIN_S = 480.0
DEFAULT_MAX_S = 1800.0
GENERATED_PREFIX = "random-"
_NAME_RE = re.compile(r"^random-(\d{1,20})(?:-(\d{1,4})-(\d{1,4})min)?$")

#: Relative weights of the grammar's elements.
WEIGHTS = {"straight": 3.0, "turn": 2.0, "racetrack": 1.0, "orbit": 1.0, "s_turns": 1.0,
           "spiral": 2.0, "climb": 2.0, "pullup": 0.7, "pushover": 0.5,
           "roll": 0.7}
#: Not drawn in turbulence: the maneuver guidance flies them on load factor and pitch with no
#: airspeed protection, and a gust in the recovery can stall a light airframe (a push-over
#: in light turbulence stalled tb-uav in the following orbit; without the push-over, or
#: without the turbulence, the same mission flies).
TURBULENT_EXCLUDED = ("pullup", "pushover", "roll")
#: Highest share of the climb limit (at the segment's top altitude) a commanded climb rate
#: takes in calm air; a spiral's 0.8 of its banked limit (itself cos^2(bank) of it).
CLIMB_SHARE = 0.7
SPIRAL_SHARE = 0.8
#: Longest roll the generator draws, s per m/s of cruise speed: the roll guidance holds a
#: load factor of cos(bank) from a 10 deg nose-up entry at full throttle, so the nose falls
#: by g/2 per second of roll and the speed builds.  Measured on tb-aero (25 m/s cruise) from
#: level flight: rolls of 3.4-4.8 s exit 19-26 deg nose-down at 42-47 m/s, 5.5-6.5 s 33-40
#: deg at 48-50 m/s (2x cruise); random-823810301's two rolls at 105 deg/s (6.9 s), entered
#: from a climbing spiral, overstressed it (load factor 8.25 at 50 m/s).  The time scales
#: with the speed (a vertical-speed budget): 4.8 s at 25 m/s.
ROLL_MAX_S_PER_MPS = 4.8 / 25.0
#: Share of the segments with an airspeed other than cruise.
OFF_CRUISE_SHARE = 0.25
#: Final straight that lets the last maneuver settle, s.
TAIL_S = (30.0, 60.0)


def generated_name(seed: int, min_s: float = DEFAULT_MIN_S, max_s: float = DEFAULT_MAX_S) -> str:
    """The mission name of a generated mission (see the module)."""
    if (min_s, max_s) == (DEFAULT_MIN_S, DEFAULT_MAX_S):
        return f"{GENERATED_PREFIX}{int(seed)}"
    return f"{GENERATED_PREFIX}{int(seed)}-{int(round(min_s / 60))}-{int(round(max_s / 60))}min"


def parse_generated_name(name: str) -> tuple[int, float, float] | None:
    """(seed, min_s, max_s) of a generated mission's name, None for any other string."""
    m = _NAME_RE.match(str(name))
    if m is None:
        return None
    if m.group(2) is None:
        return int(m.group(1)), DEFAULT_MIN_S, DEFAULT_MAX_S
    return int(m.group(1)), 60.0 * int(m.group(2)), 60.0 * int(m.group(3))


def altitude_band(af: Airframe, ground_alt_m: float) -> tuple[float, float]:
    """(lowest, highest) altitude a generated mission commands, m: 250 m above ground (room
    for push-overs and descents) to 2500 m or 1000 m below the ceiling, whichever is lower
    (climb performance falls with altitude; the airframes' climb limits are measured at
    1500 m)."""
    return ground_alt_m + 250.0, min(2500.0, af.ceiling_m - 1000.0)


def check_duration_range(min_s: float, max_s: float) -> None:
    """ValueError unless 60 s <= min_s <= max_s <= 6 h."""
    if not (math.isfinite(min_s) and math.isfinite(max_s) and 60.0 <= min_s <= max_s <= 6 * 3600):
        raise ValueError(f"duration range {min_s:g}..{max_s:g} s (allowed: 60 <= min <= max <= 21600)")


class _Builder:
    """The grammar's state: the segments so far and what guidance will command next."""

    def __init__(self, rng: np.random.Generator, af: Airframe, ground_alt_m: float,
                 alt_m: float, heading_deg: float):
        self.rng, self.af = rng, af
        self.lo_m, self.hi_m = altitude_band(af, ground_alt_m)
        self.alt_m = alt_m
        self.heading_deg = heading_deg
        self.turbulent = False
        self.segments: list[dict] = []
        self.undo: list[tuple] = []      # per segment: (expected_s, ctx alt, heading before)
        self.total_s = 0.0
        self.ctx = GuidanceContext(alt_m=alt_m, heading_rad=math.radians(heading_deg),
                           tas_mps=af.cruise_mps, airframe=af, ground_alt_m=ground_alt_m)

    # ------------------------------------------------------------ primitives
    def u(self, a: float, b: float, nd: int = 1) -> float:
        return round(float(self.rng.uniform(a, b)), nd)

    def side(self) -> str:
        return "left" if self.rng.random() < 0.5 else "right"

    def bank(self, steep: bool = False) -> float:
        """A bank angle, deg: up to what the airframe sustains at cruise at the top of the
        altitude band (turns at other speeds are flown faster, never slower)."""
        hi = math.floor(_segments.sustained_bank_limit_deg(self.af, self.af.cruise_mps, self.hi_m))
        return self.u(0.8 * hi if steep else 15.0, hi, 0)

    def speed(self, bank_deg: float = 0.0) -> float | None:
        """An airspeed other than cruise now and then (None: the segment's default), high
        enough for the bank's load factor."""
        if self.rng.random() >= OFF_CRUISE_SHARE:
            return None
        af = self.af
        if bank_deg > 0.0:      # banks are drawn for cruise: turn at it or a little faster
            lo, hi = af.cruise_mps, min(0.85 * af.max_mps, 1.15 * af.cruise_mps)
        else:
            lo = max(0.85 * af.cruise_mps, 1.15 * af.min_airspeed_mps)
            hi = min(0.85 * af.max_mps, 1.3 * af.cruise_mps)
        return self.u(lo, hi) if hi > lo else None

    def add(self, seg: dict) -> None:
        """Append a segment, advancing the commanded altitude and heading as guidance does."""
        seg = {k: v for k, v in seg.items() if v is not None}
        g = make_guidance(SimpleNamespace(**seg), len(self.segments))
        dur = g.expected_s(self.ctx)
        self.total_s += dur
        self.undo.append((dur, self.ctx.alt_m, self.ctx.heading_rad))
        self.segments.append(seg)
        g.advance(self.ctx)         # as the mission check's planned_duration_s walks it
        self.alt_m = self.ctx.alt_m
        self.heading_deg = math.degrees(self.ctx.heading_rad) % 360.0

    def truncate(self, n: int) -> None:
        """Drop the segments after the first ``n``, back to the state they started from."""
        while len(self.segments) > n:
            self.segments.pop()
            dur, self.ctx.alt_m, self.ctx.heading_rad = self.undo.pop()
            self.total_s -= dur
        self.alt_m = self.ctx.alt_m
        self.heading_deg = math.degrees(self.ctx.heading_rad) % 360.0

    # -------------------------------------------------------------- elements
    def straight(self, long: bool = False) -> None:
        self.add(dict(type="straight", duration_s=self.u(120.0, 420.0, 0) if long
                      else self.u(20.0, 120.0, 0), airspeed_mps=self.speed()))

    def turn(self, steep: bool = False) -> None:
        b = self.bank(steep)
        self.add(dict(type="turn", to_heading_deg=self.u(0.0, 359.9), bank_deg=b,
                      direction=str(self.rng.choice(["left", "right", "shortest"])),
                      airspeed_mps=self.speed(b)))

    def racetrack(self) -> None:
        b, d, leg = self.bank(), self.side(), self.u(30.0, 240.0, 0)
        for _ in range(2):
            self.add(dict(type="turn", to_heading_deg=round((self.heading_deg + 180.0) % 360.0, 3),
                          bank_deg=b, direction=d))
            self.add(dict(type="straight", duration_s=leg))

    def orbit(self, steep: bool = False) -> None:
        b = self.bank(steep)
        self.add(dict(type="orbit", bank_deg=b, turns=self.u(0.5, 2.5, 2), direction=self.side(),
                      airspeed_mps=self.speed(b)))

    def s_turns(self) -> None:
        b = self.bank()
        self.add(dict(type="s_turns", bank_deg=b, count=int(self.rng.integers(1, 5)),
                      heading_change_deg=self.u(30.0, 90.0, 0), direction=self.side()))

    def _alt_change(self, up: bool) -> float | None:
        dh = self.u(100.0, 600.0, 0)
        if up:
            to = min(self.alt_m + dh, self.hi_m)
            return round(to) if to - self.alt_m >= 50.0 else None
        to = max(self.alt_m - dh, self.lo_m)
        return round(to) if self.alt_m - to >= 50.0 else None

    def _up(self) -> bool:
        """Climb or descend: toward the middle of the band, at random in the middle half."""
        x = (self.alt_m - self.lo_m) / max(self.hi_m - self.lo_m, 1.0)
        return bool(self.rng.random() < (0.85 if x < 0.25 else 0.15 if x > 0.75 else 0.5))

    def spiral(self, steep: bool = False) -> None:
        """A spiral climbing or descending toward the middle of the band.

        No climbing spiral in turbulence (an orbit is drawn instead): the autopilot
        holds the climb rate over the ground, so a downdraft of the turbulence (sigma ~2
        m/s at 2 km, 2.5 m/s for 30 s in 15 min of c172x's light turbulence) adds to the
        climb through the air, and the bank has already taken the stall margin's share
        (a 3 m/s spiral at 0.7 of tb-uav's limit stalled in one; at 0.4 of it, 0.66 m/s
        at 43 deg stalled random-3399186159 of battery base seed 100, and with the banks
        kept 2 m/s of airspeed off their limit instead, 0.76 m/s at 25 deg stalled
        random-2167540585).  Wings-level climbs in turbulence take climb power instead
        (no rate: guidance gives up climb rate for airspeed): c172x climbing at a held
        1.58 m/s from 2042 m (random-2899202685 before the altitude bound) stalled in a
        1.7 m/s downdraft 36 s long, and at 1.18 m/s fell to 27.8 m/s (1.06 stall); with
        climb power it kept 33.8 m/s.  Descending spirals stay."""
        up = self._up()
        if up and self.turbulent:
            return self.orbit(steep)
        to = self._alt_change(up)
        if to is None:
            return self.orbit(steep)
        b = self.bank(steep)
        if up:
            rate = self.u(0.3, SPIRAL_SHARE, 2) * _segments.climb_bound_mps(self.af, to, b)
        else:
            rate = self.u(1.5, 6.0, 1)
        self.add(dict(type="spiral", bank_deg=b, to_alt_m=to, rate_mps=round(max(rate, 0.2), 2),
                      direction=self.side()))

    def climb(self, up: bool | None = None) -> None:
        """A climb or (up False) a descent; None: toward the middle of the band."""
        up = self._up() if up is None else up
        to = self._alt_change(up)
        if to is None:
            return self.straight()
        if up:
            # the draw is made in turbulence too (the same stream of draws), its rate dropped
            rate = (None if self.rng.random() < 0.3 else round(
                self.u(0.3, CLIMB_SHARE, 2) * _segments.climb_bound_mps(self.af, to), 2))
            self.add(dict(type="climb", to_alt_m=to, rate_mps=None if self.turbulent else rate))
        else:
            rate = None if self.rng.random() < 0.3 else self.u(1.5, 8.0)
            self.add(dict(type="descent", to_alt_m=to, rate_mps=rate))

    def descent(self) -> None:
        self.climb(False)

    def pullup(self) -> None:
        af = self.af
        if self.alt_m > self.hi_m - 150.0:    # the pull gains height before recovering
            return self.climb(False)
        hi_n = min(3.5 if af.aerobatic else 2.5, 0.6 * af.max_load_factor)
        self.add(dict(type="pullup", load_factor=self.u(1.4, hi_n, 2),
                      to_pitch_deg=self.u(10.0, 30.0 if af.aerobatic else 20.0, 0)))

    def pushover(self) -> None:
        if self.alt_m < self.lo_m + 150.0:
            return self.climb(True)
        lo_n = 0.0 if self.af.aerobatic else 0.3
        self.add(dict(type="pushover", load_factor=self.u(lo_n, 0.6, 2),
                      to_pitch_deg=self.u(-15.0, -5.0, 0)))

    def roll(self) -> None:
        af = self.af
        rolls = float(self.rng.choice([1.0, 2.0]))
        rate = self.u(0.4 * af.max_roll_rate_dps, 0.9 * af.max_roll_rate_dps, 0)
        # no longer than the roll guidance flies: one roll first, then a faster rate (the
        # draws stay as they were, so every other mission's text is unchanged)
        t_max = ROLL_MAX_S_PER_MPS * af.cruise_mps
        if 360.0 * rolls / rate > t_max and rolls > 1.0:
            rolls = 1.0
        if 360.0 * rolls / rate > t_max:
            rate = float(min(math.ceil(360.0 * rolls / t_max), 0.9 * af.max_roll_rate_dps))
        self.add(dict(type="roll", rolls=rolls, rate_dps=rate, direction=self.side()))


def generate_mission(seed: int, airframe: str | Airframe, *, min_s: float = DEFAULT_MIN_S,
                     max_s: float = DEFAULT_MAX_S, name: str | None = None) -> str:
    """The TOML text of random mission ``seed`` for ``airframe`` (a name or an Airframe).

    min_s, max_s : range of the planned duration, s (the mission check's estimate; the flown
    time differs by the captures); the draw is uniform in the range, capped by the airframe's
    usable endurance.  name : the mission's name (default :func:`generated_name`).
    Deterministic: the same arguments give the same text.
    """
    check_duration_range(min_s, max_s)
    af = load_airframe(airframe) if isinstance(airframe, str) else airframe
    rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
    name = name or generated_name(seed, min_s, max_s)
    cap = usable_endurance_s(af)
    if cap is not None:
        max_s = min(max_s, cap)
        min_s = min(min_s, max_s)
    target = float(rng.uniform(min_s, max_s))

    ground = round(float(rng.uniform(0.0, 600.0)))
    lo, hi = altitude_band(af, ground)
    start = dict(lat_deg=round(float(rng.uniform(-60.0, 60.0)), 5),
                 lon_deg=round(float(rng.uniform(-180.0, 180.0)), 5),
                 heading_deg=round(float(rng.uniform(0.0, 360.0)), 1) % 360.0,
                 ground_alt_m=float(ground),
                 alt_m=float(round(rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo)))))
    wind = None
    if rng.random() < 0.6:
        speed, to = float(rng.uniform(0.0, 0.35 * af.cruise_mps)), float(rng.uniform(0, 2 * math.pi))
        wind = dict(north_mps=round(speed * math.cos(to), 2), east_mps=round(speed * math.sin(to), 2))
        if rng.random() < 0.25:
            wind.update(turbulence="light", turbulence_wind_mps=round(float(rng.uniform(2.0, 8.0)), 1))

    b = _Builder(rng, af, ground, start["alt_m"], start["heading_deg"])
    b.turbulent = bool(wind and "turbulence" in wind)
    kinds = [k for k in WEIGHTS if (k != "roll" or af.aerobatic)
             and not (wind and "turbulence" in wind and k in TURBULENT_EXCLUDED)]
    p = np.array([WEIGHTS[k] for k in kinds])
    p /= p.sum()
    b.straight()
    tail = float(round(rng.uniform(*TAIL_S)))
    after_long, misses = False, 0
    # Elements are drawn until the planned time reaches the target; one that would pass
    # max_s is taken back and another drawn (a few times, then the mission ends short).
    while b.total_s + tail < target and misses < 20:
        n0 = len(b.segments)
        if after_long and rng.random() < 0.5:
            getattr(b, str(rng.choice(["turn", "orbit", "spiral"])))(steep=True)
            after_long = False
        else:
            kind = str(rng.choice(kinds, p=p))
            if kind == "straight":
                after_long = bool(rng.random() < 0.25)
                b.straight(long=after_long)
            else:
                getattr(b, kind)()
                after_long = False
        if b.total_s + tail > max_s:
            b.truncate(n0)
            misses += 1
    b.add(dict(type="straight", duration_s=tail))
    return _toml_text(name, seed, af, start, wind, b.segments, b.total_s)


def _toml_text(name: str, seed: int, af: Airframe, start: dict, wind: dict | None,
               segments: list[dict], target_s: float) -> str:
    lines = [f"# Generated by testbed.flight.generator (seed {int(seed)}, airframe {af.name}, "
             f"planned ~{target_s / 60:.0f} min): regenerate with",
             f"# testbed generate {int(seed)} --aircraft {af.name}{_minutes_opt(name)}",
             f'name = "{name}"',
             f'description = "random mission {int(seed)} for {af.name}"',
             f'aircraft = "{af.name}"', "", "[start]"]
    lines += [f"{k} = {_val(v)}" for k, v in start.items()]
    if wind:
        lines += ["", "[wind]"] + [f"{k} = {_val(v)}" for k, v in wind.items()]
    for seg in segments:
        lines += ["", "[[segments]]"] + [f"{k} = {_val(v)}" for k, v in seg.items()]
    return "\n".join(lines) + "\n"


def _val(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


__all__ = ["DEFAULT_MAX_S", "DEFAULT_MIN_S", "altitude_band", "generate_mission",
           "generated_name", "parse_generated_name"]


def _minutes_opt(name: str) -> str:
    p = parse_generated_name(name)
    if p is None or (p[1], p[2]) == (DEFAULT_MIN_S, DEFAULT_MAX_S):
        return ""
    return f" --minutes {p[1] / 60:.0f}-{p[2] / 60:.0f}"
