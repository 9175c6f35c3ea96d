"""Guidance: mission segments -> autopilot setpoints, phase by phase.

Each segment type is one class with ``start(s, ctx)`` and ``update(s, ctx)``;
``update`` returns the :class:`~testbed.flight.autopilot.Setpoint`, the
quantities being tracked this tick (for the per-segment tracking report) and
whether the segment is done.  ``ctx`` carries what one segment hands the next:
the commanded altitude, heading and airspeed.

``s`` is the autopilot state dict of :mod:`testbed.flight.jsbsim_fdm` (SI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from testbed.earth import G0_MPS2
from testbed.flight.autopilot import Setpoint, heading_gain
from testbed.rotations import wrap_pi_floor

SETTLE_S = 8.0      # tracking starts this long after a new hold phase (transient excluded)
TAS_CAPTURE_MPS = 1.0   # airspeed is tracked once it first comes this close to the command
CAPTURE_DEG = 1.0


class FlightError(RuntimeError):
    """The aircraft could not fly what the mission commands (stall, crash, unreachable)."""


@dataclass
class GuidanceContext:
    alt_m: float
    heading_rad: float
    tas_mps: float
    airframe: object
    ground_alt_m: float
    gains: object = None      # the autopilot's Gains (guidance anticipates its heading loop)
    lat_rad: float | None = None    # where the segment starts, when known (duration estimates)
    lon_rad: float | None = None


@dataclass
class Tracked:
    """Commanded values being tracked this tick (None: not tracked now)."""
    alt_m: float | None = None
    heading_rad: float | None = None
    bank_rad: float | None = None
    tas_mps: float | None = None
    load_factor: float | None = None


def _speed(seg, ctx: GuidanceContext) -> float:
    v = getattr(seg, "airspeed_mps", None)
    return float(v) if v is not None else ctx.airframe.cruise_mps


def _dir_sign(direction: str, delta_rad: float) -> float:
    if direction == "left":
        return -1.0
    if direction == "right":
        return 1.0
    return 1.0 if wrap_pi_floor(delta_rad) >= 0.0 else -1.0


def turn_rate_radps(bank_rad: float, tas_mps: float) -> float:
    """Coordinated level-turn rate, rad/s."""
    return G0_MPS2 * math.tan(abs(bank_rad)) / max(tas_mps, 1.0)


class SegmentGuidance:
    """Base: phase bookkeeping, time limit."""
    kind = "segment"
    holds_altitude = False      # level segments: losing the commanded altitude is a failure

    def __init__(self, seg, name: str):
        self.seg = seg
        self.name = name
        self.t0 = 0.0
        self.phase = ""
        self.phase_t0 = 0.0

    def expected_s(self, ctx: GuidanceContext) -> float:
        return 120.0

    def time_limit_s(self, ctx: GuidanceContext) -> float:
        return 2.0 * self.expected_s(ctx) + 90.0

    def advance(self, ctx: GuidanceContext) -> None:
        """Move ``ctx`` to where the segment plans to leave it (altitude; heading and place
        in the subclasses), without flying: for duration estimates."""
        to = getattr(self.seg, "to_alt_m", None)
        if to is not None:
            ctx.alt_m = to

    def set_phase(self, phase: str, s: dict) -> None:
        self.phase = phase
        self.phase_t0 = s["t_s"]

    def in_phase_s(self, s: dict) -> float:
        return s["t_s"] - self.phase_t0

    def start(self, s: dict, ctx: GuidanceContext) -> None:
        self.t0 = s["t_s"]
        self.set_phase("hold", s)

    def unreached(self, s: dict, ctx: GuidanceContext) -> str:
        return f"phase '{self.phase}' not completed"

    def update(self, s: dict, ctx: GuidanceContext) -> tuple[Setpoint, Tracked, bool]:
        raise NotImplementedError

    # Shared setpoint for "hold what the context says".
    def hold(self, ctx: GuidanceContext, tas: float, bank_limit_rad: float = math.radians(25)) -> Setpoint:
        return Setpoint(lateral="heading", heading_rad=ctx.heading_rad, bank_rad=bank_limit_rad,
                        longitudinal="altitude", alt_m=ctx.alt_m, vs_mps=3.0,
                        speed="airspeed", tas_mps=tas)

    def hold_tracked(self, s: dict, ctx: GuidanceContext, tas: float) -> Tracked:
        if self.in_phase_s(s) < SETTLE_S:
            return Tracked(tas_mps=tas)
        return Tracked(alt_m=ctx.alt_m, heading_rad=ctx.heading_rad, bank_rad=None, tas_mps=tas)


class StraightGuidance(SegmentGuidance):
    kind = "straight"
    holds_altitude = True

    def expected_s(self, ctx):
        return self.seg.duration_s

    def time_limit_s(self, ctx):
        return self.seg.duration_s + 1.0

    def update(self, s, ctx):
        tas = _speed(self.seg, ctx)
        ctx.tas_mps = tas
        done = s["t_s"] - self.t0 >= self.seg.duration_s
        return self.hold(ctx, tas), self.hold_tracked(s, ctx, tas), done


class HeadingChange(SegmentGuidance):
    """A turn through a known total angle at a bank, then heading capture (turn, orbit, s-turns)."""
    kind = "turn"
    holds_altitude = True

    def __init__(self, seg, name):
        super().__init__(seg, name)
        self.legs: list[tuple[float, float]] = []   # (signed total angle rad, bank rad)
        self.leg = 0
        self.turned = 0.0
        self.prev_yaw = 0.0
        self.target = 0.0

    def plan(self, s, ctx) -> list[tuple[float, float]]:
        seg = self.seg
        bank = math.radians(seg.bank_deg)
        target = math.radians(seg.to_heading_deg)
        delta = wrap_pi_floor(target - ctx.heading_rad)
        sign = _dir_sign(getattr(seg, "direction", "shortest"), delta)
        total = delta % (2 * math.pi) if sign > 0 else -((-delta) % (2 * math.pi))
        return [(total, bank)]

    def expected_s(self, ctx):
        tas = _speed(self.seg, ctx)
        legs = self.legs or self.plan(None, ctx)
        return sum(abs(a) / turn_rate_radps(b, tas) for a, b in legs) + 30.0

    def advance(self, ctx):
        total = sum(a for a, _ in self.plan(None, ctx))
        super().advance(ctx)
        ctx.heading_rad = wrap_pi_floor(ctx.heading_rad + total)

    def vertical(self, ctx) -> tuple[float, float]:
        """(commanded altitude m, climb-rate limit m/s) while turning: level by default."""
        return ctx.alt_m, 3.0

    def start(self, s, ctx):
        super().start(s, ctx)
        self.legs = self.plan(s, ctx)
        self.leg = 0
        self._start_leg(s, ctx)

    def _start_leg(self, s, ctx):
        total, _ = self.legs[self.leg]
        self.turned = 0.0
        self.prev_yaw = s["yaw_rad"]
        self.target = wrap_pi_floor(ctx.heading_rad + total)
        self.set_phase("turn" if abs(total) > 1e-6 else "capture", s)

    def update(self, s, ctx):
        tas = _speed(self.seg, ctx)
        ctx.tas_mps = tas
        total, bank = self.legs[self.leg]
        self.turned += wrap_pi_floor(s["yaw_rad"] - self.prev_yaw)
        self.prev_yaw = s["yaw_rad"]
        sign = 1.0 if total >= 0 else -1.0
        remaining = sign * (total - self.turned)
        k_psi = heading_gain(ctx.gains, s["tas_mps"])
        tr = Tracked(tas_mps=tas, alt_m=ctx.alt_m if self.holds_altitude else None)
        if self.phase == "turn":
            # Roll out where the heading-capture law asks for less than the full bank;
            # between S-turn legs, reverse straight into the next leg instead.
            if remaining * k_psi < bank and self.leg + 1 < len(self.legs):
                ctx.heading_rad = self.target
                self.leg += 1
                self._start_leg(s, ctx)
                return self.update(s, ctx)
            if remaining * k_psi < bank:
                self.set_phase("capture", s)
            else:
                alt, vs = self.vertical(ctx)
                sp = Setpoint(lateral="bank", bank_rad=sign * bank, longitudinal="altitude",
                              alt_m=alt, vs_mps=vs, speed="airspeed", tas_mps=tas)
                if self.in_phase_s(s) > abs(bank) / math.radians(15) + 2.0:
                    tr.bank_rad = sign * bank
                return sp, tr, False
        alt, vs = self.vertical(ctx)
        sp = Setpoint(lateral="heading", heading_rad=self.target, bank_rad=bank,
                      longitudinal="altitude", alt_m=alt, vs_mps=vs,
                      speed="airspeed", tas_mps=tas)
        err = wrap_pi_floor(self.target - s["yaw_rad"])
        captured = abs(err) < math.radians(CAPTURE_DEG) and abs(s["roll_rad"]) < math.radians(5)
        if captured or self.in_phase_s(s) > 30.0:
            ctx.heading_rad = self.target
            self.leg += 1
            if self.leg >= len(self.legs):
                return sp, tr, True
            self._start_leg(s, ctx)
        return sp, tr, False

    def unreached(self, s, ctx):
        return (f"heading {math.degrees(self.target) % 360:.0f} deg not captured "
                f"(heading {math.degrees(s['yaw_rad']) % 360:.0f} deg)")


class TurnGuidance(HeadingChange):
    kind = "turn"


class OrbitGuidance(HeadingChange):
    kind = "orbit"

    def plan(self, s, ctx):
        seg = self.seg
        bank = math.radians(seg.bank_deg)
        sign = -1.0 if getattr(seg, "direction", "right") == "left" else 1.0
        turns = getattr(seg, "turns", None)
        if turns is None:
            turns = seg.duration_s * turn_rate_radps(bank, _speed(seg, ctx)) / (2 * math.pi)
        return [(sign * 2 * math.pi * turns, bank)]


class SpiralGuidance(HeadingChange):
    """An orbit flown while climbing/descending at rate_mps: the turn lasts the planned time
    of the altitude change, then wings level on the heading reached, holding the climb
    until to_alt_m if the turn ended first."""
    kind = "spiral"
    holds_altitude = False

    def change_s(self, ctx) -> float:
        return abs(self.seg.to_alt_m - ctx.alt_m) / self.seg.rate_mps

    def plan(self, s, ctx):
        seg = self.seg
        bank = math.radians(seg.bank_deg)
        sign = -1.0 if getattr(seg, "direction", "right") == "left" else 1.0
        return [(sign * self.change_s(ctx) * turn_rate_radps(bank, _speed(seg, ctx)), bank)]

    def expected_s(self, ctx):
        return self.change_s(ctx) + 30.0

    def start(self, s, ctx):
        super().start(s, ctx)
        self.turn_done = False

    def vertical(self, ctx):
        return self.seg.to_alt_m, self.seg.rate_mps

    def update(self, s, ctx):
        if not self.turn_done:
            sp, tr, self.turn_done = super().update(s, ctx)
        else:
            tas = _speed(self.seg, ctx)
            sp = Setpoint(lateral="heading", heading_rad=ctx.heading_rad,
                          bank_rad=math.radians(self.seg.bank_deg), longitudinal="altitude",
                          alt_m=self.seg.to_alt_m, vs_mps=self.seg.rate_mps, speed="airspeed",
                          tas_mps=tas)
            tr = Tracked(tas_mps=tas, heading_rad=ctx.heading_rad)
        reached = abs(s["alt_m"] - self.seg.to_alt_m) < 3.0
        if self.turn_done and reached:
            ctx.alt_m = self.seg.to_alt_m
            return sp, tr, True
        return sp, tr, False

    def unreached(self, s, ctx):
        if self.turn_done:
            return (f"altitude {self.seg.to_alt_m:.0f} m not reached "
                    f"(altitude {s['alt_m']:.0f} m)")
        return super().unreached(s, ctx)


class STurnsGuidance(HeadingChange):
    kind = "s_turns"

    def plan(self, s, ctx):
        seg = self.seg
        bank = math.radians(seg.bank_deg)
        half = math.radians(getattr(seg, "heading_change_deg", 90.0))
        first = -1.0 if getattr(seg, "direction", "right") == "left" else 1.0
        legs = [(first * half, bank)]
        sign = -first
        for _ in range(int(seg.count)):
            legs.append((sign * 2 * half, bank))
            sign = -sign
        legs.append((sign * half, bank))   # back to the base heading
        return legs


#: the lowest climb rate a climb at climb power commands, m/s: below zero, so an airspeed
#: that keeps falling is bought back with height.  At +0.5 the altitude loop held a climb on
#: the back of the power curve: tb-uav in light turbulence at 2380 m (random-2167540585) had
#: 22.3 m/s commanded, 16.6 m/s flown, and pitched up from 22 to 31 deg while the airspeed
#: fell to 12.4 m/s, a stall at 20 deg angle of attack.  The rate is through the air (the
#: FDM's total vertical wind taken off): held over the ground, a 3 m/s downdraft is a 3 m/s
#: climb through the air, and the same climb still slowed to 13.0 m/s (1.04x stall); through
#: the air its slowest is 17.1 m/s.
CLIMB_POWER_MIN_RATE_MPS = -1.0


class AltitudeChange(SegmentGuidance):
    """climb / descent to an altitude, at a rate or at an airspeed with climb power."""
    kind = "climb"

    def expected_s(self, ctx):
        rate = getattr(self.seg, "rate_mps", None) or self.default_rate(ctx)
        return abs(self.seg.to_alt_m - ctx.alt_m) / rate + 30.0

    def default_rate(self, ctx):
        af = ctx.airframe
        return 0.7 * af.max_climb_rate_mps if self.seg.to_alt_m > ctx.alt_m else 3.0

    def start(self, s, ctx):
        super().start(s, ctx)
        self.from_alt = s["alt_m"]
        self.set_phase("change", s)

    def update(self, s, ctx):
        seg = self.seg
        tas = _speed(seg, ctx)
        ctx.tas_mps = tas
        rate = getattr(seg, "rate_mps", None) or self.default_rate(ctx)
        climbing = seg.to_alt_m > self.from_alt
        long = "altitude"
        if climbing and getattr(seg, "rate_mps", None) is None:
            # Climb power: trade climb rate for airspeed when the engine cannot give both, the
            # rate through the air (a downdraft is not climbed out of at the airspeed's cost)
            rate = max(CLIMB_POWER_MIN_RATE_MPS, rate - 0.6 * max(0.0, tas - s["tas_mps"]))
            rate -= s.get("wind_d_mps", 0.0)
            if rate <= 0.5:
                long = "vspeed"
        sp = Setpoint(lateral="heading", heading_rad=ctx.heading_rad, bank_rad=math.radians(25),
                      longitudinal=long, alt_m=seg.to_alt_m, vs_mps=rate,
                      speed="airspeed", tas_mps=tas)
        tr = Tracked(heading_rad=ctx.heading_rad if self.in_phase_s(s) > SETTLE_S else None,
                     tas_mps=tas if not climbing or getattr(seg, "rate_mps", None) else None)
        done = abs(s["alt_m"] - seg.to_alt_m) < 3.0
        if done:
            ctx.alt_m = seg.to_alt_m
        return sp, tr, done

    def unreached(self, s, ctx):
        return f"altitude {self.seg.to_alt_m:.0f} m not reached (altitude {s['alt_m']:.0f} m)"


class ClimbGuidance(AltitudeChange):
    kind = "climb"


class DescentGuidance(AltitudeChange):
    kind = "descent"


class PitchManeuver(SegmentGuidance):
    """pull-up (n > 1 to a nose-up pitch) or push-over (n < 1 to a nose-down pitch), then recover
    to the entry altitude."""
    kind = "pullup"

    def expected_s(self, ctx):
        return 60.0

    def start(self, s, ctx):
        super().start(s, ctx)
        self.set_phase("pitch", s)

    def update(self, s, ctx):
        seg = self.seg
        tas = _speed(seg, ctx)
        up = seg.load_factor > 1.0
        target = math.radians(seg.to_pitch_deg)
        tr = Tracked(heading_rad=ctx.heading_rad)
        if self.phase == "pitch":
            reached = s["pitch_rad"] >= target if up else s["pitch_rad"] <= target
            if reached:
                self.set_phase("level", s)
            else:
                sp = Setpoint(lateral="heading", heading_rad=ctx.heading_rad, bank_rad=math.radians(10),
                              longitudinal="load_factor", load_factor=seg.load_factor,
                              speed="throttle", throttle=1.0 if up else 0.3)
                if self.in_phase_s(s) > 1.0:
                    tr.load_factor = seg.load_factor
                return sp, tr, False
        if self.phase == "level":
            sp = Setpoint(lateral="heading", heading_rad=ctx.heading_rad, bank_rad=math.radians(10),
                          longitudinal="pitch", pitch_rad=0.0, speed="throttle",
                          throttle=1.0 if up else 0.5)
            if abs(s["pitch_rad"]) < math.radians(3) or self.in_phase_s(s) > 15.0:
                self.set_phase("recover", s)
            return sp, tr, False
        sp = self.hold(ctx, tas)
        sp.vs_mps = 5.0
        done = abs(s["alt_m"] - ctx.alt_m) < 5.0 and self.in_phase_s(s) > 3.0
        return sp, tr, done

    def unreached(self, s, ctx):
        return (f"pitch {self.seg.to_pitch_deg:.0f} deg / recovery not completed "
                f"(phase {self.phase}, pitch {math.degrees(s['pitch_rad']):.1f} deg)")


class PullupGuidance(PitchManeuver):
    kind = "pullup"


class PushoverGuidance(PitchManeuver):
    kind = "pushover"


class RollGuidance(SegmentGuidance):
    """Axial roll(s) at a roll rate (aerobatic airframes), then wings level at the entry altitude."""
    kind = "roll"

    def expected_s(self, ctx):
        seg = self.seg
        return 360.0 * seg.rolls / seg.rate_dps + 40.0

    def start(self, s, ctx):
        super().start(s, ctx)
        self.rolled = 0.0
        self.prev_roll = s["roll_rad"]
        self.set_phase("entry", s)

    def update(self, s, ctx):
        seg = self.seg
        tas = _speed(seg, ctx)
        sign = -1.0 if getattr(seg, "direction", "right") == "left" else 1.0
        total = 2 * math.pi * seg.rolls
        if self.phase == "entry":
            sp = Setpoint(lateral="bank", bank_rad=0.0, longitudinal="pitch",
                          pitch_rad=math.radians(10), speed="throttle", throttle=1.0)
            if s["pitch_rad"] > math.radians(8) or self.in_phase_s(s) > 6.0:
                self.set_phase("roll", s)
                self.prev_roll = s["roll_rad"]
            return sp, Tracked(), False
        if self.phase == "roll":
            self.rolled += wrap_pi_floor(s["roll_rad"] - self.prev_roll)
            self.prev_roll = s["roll_rad"]
            if sign * self.rolled >= total - math.radians(20):
                self.set_phase("level", s)
            else:
                sp = Setpoint(lateral="roll_rate", roll_rate_radps=sign * math.radians(seg.rate_dps),
                              longitudinal="load_factor", load_factor=math.cos(s["roll_rad"]),
                              speed="throttle", throttle=1.0)
                return sp, Tracked(), False
        sp = self.hold(ctx, tas)
        sp.lateral = "bank"
        sp.bank_rad = 0.0
        sp.vs_mps = 5.0
        done = (abs(s["alt_m"] - ctx.alt_m) < 5.0 and abs(s["roll_rad"]) < math.radians(3)
                and self.in_phase_s(s) > 3.0)
        return sp, Tracked(heading_rad=None), done


def _bearing_distance(lat1, lon1, lat2, lon2):
    """Initial great-circle bearing (rad) and distance (m, spherical) from 1 to 2."""
    dlon = lon2 - lon1
    y = math.sin(dlon) * math.cos(lat2)
    x = math.cos(lat1) * math.sin(lat2) - math.sin(lat1) * math.cos(lat2) * math.cos(dlon)
    a = math.sin((lat2 - lat1) / 2) ** 2 + math.cos(lat1) * math.cos(lat2) * math.sin(dlon / 2) ** 2
    return math.atan2(y, x), 2 * 6371008.8 * math.asin(min(1.0, math.sqrt(a)))


class WaypointsGuidance(SegmentGuidance):
    kind = "waypoints"

    def path_m(self, lat_rad: float | None, lon_rad: float | None) -> float:
        """Great-circle length of the legs from (lat, lon) (None: the first point) on, m."""
        pts = [(math.radians(p.lat_deg), math.radians(p.lon_deg)) for p in self.seg.points]
        if lat_rad is not None and lon_rad is not None:
            pts.insert(0, (lat_rad, lon_rad))
        return sum(_bearing_distance(*a, *b)[1] for a, b in zip(pts, pts[1:]))

    def expected_s(self, ctx):
        # each point costs about a turn toward it (60 s) on top of the legs
        return (self.path_m(ctx.lat_rad, ctx.lon_rad) / _speed(self.seg, ctx)
                + 60.0 * len(self.seg.points))

    def time_limit_s(self, ctx):
        return self._limit

    def advance(self, ctx):
        p = self.seg.points[-1]
        ctx.alt_m = p.alt_m
        ctx.lat_rad, ctx.lon_rad = math.radians(p.lat_deg), math.radians(p.lon_deg)

    def start(self, s, ctx):
        super().start(s, ctx)
        self.idx = 0
        dist = self.path_m(s["lat_rad"], s["lon_rad"])
        self._limit = 2.0 * dist / max(_speed(self.seg, ctx) - 15.0, 5.0) + 120.0
        self.set_phase("leg0", s)

    def update(self, s, ctx):
        seg = self.seg
        tas = _speed(seg, ctx)
        ctx.tas_mps = tas
        p = seg.points[self.idx]
        lat, lon, alt = p.lat_deg, p.lon_deg, p.alt_m
        brg, dist = _bearing_distance(s["lat_rad"], s["lon_rad"], math.radians(lat), math.radians(lon))
        ctx.alt_m = float(alt)
        radius = getattr(seg, "radius_m", 150.0)
        done = False
        if dist < radius:
            self.idx += 1
            self.set_phase(f"leg{self.idx}", s)
            if self.idx >= len(seg.points):
                ctx.heading_rad = s["yaw_rad"]
                done = True
                self.idx -= 1
        sp = Setpoint(lateral="heading", heading_rad=brg, bank_rad=math.radians(seg.bank_deg),
                      longitudinal="altitude", alt_m=ctx.alt_m, vs_mps=3.0, speed="airspeed", tas_mps=tas)
        tr = Tracked(tas_mps=tas, alt_m=ctx.alt_m if self.in_phase_s(s) > 30.0 else None)
        return sp, tr, done

    def unreached(self, s, ctx):
        return f"waypoint {self.idx + 1} of {len(self.seg.points)} not reached"


class HoldGuidance(SegmentGuidance):
    """At rest on the runway: brakes set, engine idle, for duration_s."""
    kind = "hold"

    def expected_s(self, ctx):
        return self.seg.duration_s

    def time_limit_s(self, ctx):
        return self.seg.duration_s + 1.0

    def update(self, s, ctx):
        sp = Setpoint(lateral="runway", heading_rad=ctx.heading_rad, longitudinal="ground",
                      speed="throttle", throttle=0.0, brake=1.0)
        return sp, Tracked(heading_rad=ctx.heading_rad), s["t_s"] - self.t0 >= self.seg.duration_s


class TakeoffGuidance(SegmentGuidance):
    kind = "takeoff"

    def expected_s(self, ctx):
        return (self.seg.to_alt_m - ctx.ground_alt_m) / (0.6 * ctx.airframe.max_climb_rate_mps) + 90.0

    def start(self, s, ctx):
        super().start(s, ctx)
        self.runway_heading = ctx.heading_rad
        self.set_phase("roll", s)

    def update(self, s, ctx):
        af = ctx.airframe
        tas_climb = af.climb_mps
        if self.phase == "roll":
            sp = Setpoint(lateral="runway", heading_rad=self.runway_heading, longitudinal="ground",
                          speed="throttle", throttle=1.0)
            if s["tas_mps"] >= af.rotate_mps:
                self.set_phase("rotate", s)
            return sp, Tracked(heading_rad=self.runway_heading), False
        if self.phase == "rotate":
            sp = Setpoint(lateral="runway" if s["wow"] > 0.5 else "heading",
                          heading_rad=self.runway_heading, bank_rad=math.radians(5),
                          longitudinal="pitch", pitch_rad=math.radians(8), speed="throttle", throttle=1.0)
            if s["agl_m"] > 15.0:
                self.set_phase("climbout", s)
            return sp, Tracked(), False
        rate = max(0.5, 0.7 * af.max_climb_rate_mps - 0.6 * max(0.0, tas_climb - s["tas_mps"]))
        sp = Setpoint(lateral="heading", heading_rad=self.runway_heading, bank_rad=math.radians(15),
                      longitudinal="altitude", alt_m=self.seg.to_alt_m, vs_mps=rate,
                      speed="airspeed", tas_mps=tas_climb)
        done = abs(s["alt_m"] - self.seg.to_alt_m) < 3.0
        if done:
            ctx.alt_m = self.seg.to_alt_m
            ctx.heading_rad = self.runway_heading
            ctx.tas_mps = tas_climb
        tr = Tracked(heading_rad=self.runway_heading if self.in_phase_s(s) > SETTLE_S else None)
        return sp, tr, done


class LandingGuidance(SegmentGuidance):
    kind = "landing"

    def expected_s(self, ctx):
        af = ctx.airframe
        sink = af.approach_mps * math.tan(math.radians(getattr(self.seg, "glide_deg", 3.0)))
        return (ctx.alt_m - ctx.ground_alt_m) / sink + 120.0

    def advance(self, ctx):
        ctx.alt_m = ctx.ground_alt_m

    def start(self, s, ctx):
        super().start(s, ctx)
        self.set_phase("approach", s)

    def update(self, s, ctx):
        af = ctx.airframe
        seg = self.seg
        v_app = af.approach_mps
        sink = v_app * math.tan(math.radians(getattr(seg, "glide_deg", 3.0)))
        flare_agl = max(1.0, 3.0 * sink)
        if self.phase == "approach":
            sp = Setpoint(lateral="heading", heading_rad=ctx.heading_rad, bank_rad=math.radians(15),
                          longitudinal="vspeed", vs_mps=-sink, speed="airspeed", tas_mps=v_app)
            if s["agl_m"] < flare_agl:
                self.set_phase("flare", s)
            tr = Tracked(heading_rad=ctx.heading_rad if self.in_phase_s(s) > SETTLE_S else None,
                         tas_mps=v_app)
            return sp, tr, False
        if self.phase == "flare":
            # Exponential flare: the sink rate falls with height, touchdown at ~0.3 m/s.
            vs = -(s["agl_m"] / 3.0 + 0.3)
            sp = Setpoint(lateral="heading", heading_rad=ctx.heading_rad, bank_rad=math.radians(5),
                          longitudinal="vspeed", vs_mps=vs, speed="throttle", throttle=0.0)
            if s["wow"] > 0.5:
                self.set_phase("rollout", s)
            return sp, Tracked(), False
        sp = Setpoint(lateral="runway", heading_rad=ctx.heading_rad, longitudinal="ground",
                      speed="throttle", throttle=0.0, brake=0.6 if self.in_phase_s(s) > 2.0 else 0.0)
        done = (not getattr(seg, "rollout", True)) or s["gs_mps"] < 1.0
        return sp, Tracked(), done

    def unreached(self, s, ctx):
        return f"landing phase '{self.phase}' not completed (AGL {s['agl_m']:.1f} m)"


SEGMENT_GUIDANCE = {cls.kind: cls for cls in (
    HoldGuidance, StraightGuidance, TurnGuidance, OrbitGuidance, SpiralGuidance, STurnsGuidance,
    ClimbGuidance, DescentGuidance, PullupGuidance, PushoverGuidance, RollGuidance, WaypointsGuidance,
    TakeoffGuidance, LandingGuidance)}


def planned_duration_s(mission) -> float:
    """Planned flight time of a mission, s: the sum of each segment's ``expected_s`` (its
    nominal time plus the capture allowance guidance plans with), walking the commanded
    altitude and heading through the list.  An estimate for checks and progress bars."""
    af, st = mission.aircraft, mission.start
    ctx = GuidanceContext(alt_m=st.alt_m, heading_rad=st.heading_rad, tas_mps=af.cruise_mps,
                  airframe=af, ground_alt_m=st.ground_alt_m, lat_rad=st.lat_rad,
                  lon_rad=st.lon_rad)
    total = 0.0
    for i, seg in enumerate(mission.segments):
        g = make_guidance(seg, i)
        total += g.expected_s(ctx)
        g.advance(ctx)
    return total


def make_guidance(seg, index: int) -> SegmentGuidance:
    """The guidance object for mission segment ``seg`` (index for naming)."""
    name = getattr(seg, "name", None) or f"{index}:{seg.type}"
    return SEGMENT_GUIDANCE[seg.type](seg, name)


@dataclass
class TrackingStats:
    """Per-segment maximum tracking errors (SI); None where the quantity was not commanded."""
    name: str
    type: str
    t_start_s: float = 0.0
    t_end_s: float = 0.0
    max_alt_err_m: float | None = None
    max_heading_err_rad: float | None = None
    max_bank_err_rad: float | None = None
    max_airspeed_err_mps: float | None = None
    max_load_factor_err: float | None = None
    _tas_captured: bool = False

    @staticmethod
    def _max(cur: float | None, new: float) -> float:
        return new if cur is None or new > cur else cur

    def add(self, s: dict, tr: Tracked, nz: float) -> None:
        if tr.alt_m is not None:
            self.max_alt_err_m = self._max(self.max_alt_err_m, abs(s["alt_m"] - tr.alt_m))
        if tr.heading_rad is not None:
            self.max_heading_err_rad = self._max(self.max_heading_err_rad,
                                                 abs(wrap_pi_floor(s["yaw_rad"] - tr.heading_rad)))
        if tr.bank_rad is not None:
            self.max_bank_err_rad = self._max(self.max_bank_err_rad, abs(s["roll_rad"] - tr.bank_rad))
        if tr.tas_mps is not None:
            # A new speed command is reached by accelerating: track from its first capture.
            err = abs(s["tas_mps"] - tr.tas_mps)
            self._tas_captured = self._tas_captured or err < TAS_CAPTURE_MPS
            if self._tas_captured:
                self.max_airspeed_err_mps = self._max(self.max_airspeed_err_mps, err)
        if tr.load_factor is not None:
            self.max_load_factor_err = self._max(self.max_load_factor_err, abs(nz - tr.load_factor))

    def report(self) -> dict:
        """JSON-ready row: errors in m, deg, m/s, g (None: not commanded in this segment)."""
        deg = (lambda x: None if x is None else math.degrees(x))
        return {"segment": self.name, "type": self.type,
                "max_alt_err_m": self.max_alt_err_m,
                "max_heading_err_deg": deg(self.max_heading_err_rad),
                "max_bank_err_deg": deg(self.max_bank_err_rad),
                "max_airspeed_err_mps": self.max_airspeed_err_mps,
                "max_load_factor_err": self.max_load_factor_err}
