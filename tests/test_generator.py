"""Spiral segments, the random-mission generator, the endurance check and fuel exhaustion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed.errors import InputError
from testbed.flight import generator as G
from testbed.flight._segments import climb_bound_mps, spiral_climb_limit_mps, sustained_bank_limit_deg
from testbed.flight.airframes import climb_limit_mps, list_airframes, load_airframe
from testbed.flight.guidance import FlightError, planned_duration_s
from testbed.flight.missions import (ENDURANCE_USABLE_SHARE, Spiral, load_mission,
                                     mission_from_text)

AIRFRAMES = ("c172x", "tb-uav", "tb-aero")

HEAD = """name = "{name}"
aircraft = "{ac}"
imu_rate_hz = 50
[start]
lat_deg = 47.0
lon_deg = 8.0
heading_deg = 0.0
ground_alt_m = 400.0
alt_m = 1500.0
"""


def _spiral_text(ac, bank, to_alt, rate=None, direction="left", speed=None, lead_s=10.0):
    extra = (f"rate_mps = {rate}\n" if rate is not None else "") + (
        f"airspeed_mps = {speed}\n" if speed is not None else "")
    return HEAD.format(name="spiral", ac=ac) + f"""
[[segments]]
type = "straight"
duration_s = {lead_s}
[[segments]]
type = "spiral"
name = "sp"
bank_deg = {bank}
to_alt_m = {to_alt}
direction = "{direction}"
{extra}
[[segments]]
type = "straight"
duration_s = 20.0
"""


# ------------------------------------------------------------------ spiral schema
def test_spiral_parses_with_defaults():
    m = mission_from_text(_spiral_text("c172x", 30.0, 1800.0), "sp.toml")
    s = m.segments[1]
    assert isinstance(s, Spiral) and s.type == "spiral"
    assert spiral_climb_limit_mps(4.4, 30.0) == pytest.approx(4.4 * 0.75)
    # the banked limit at the spiral's top: c172x's 4.4 m/s at 1500 m less 3.89 m/s per
    # 2462 m up to its ceiling, x cos^2(30 deg), rounded down to 0.01 m/s
    limit = climb_bound_mps(load_airframe("c172x"), 1800.0, 30.0)
    assert limit == math.floor(100 * 0.75 * (4.4 - (4.4 - 0.508) * 300 / 2462)) / 100 == 2.94
    assert s.rate_mps == pytest.approx(0.6 * limit) and s.direction == "left"
    assert (s.entry_alt_m, s.exit_alt_m) == (1500.0, 1800.0)
    d = mission_from_text(_spiral_text("c172x", 30.0, 1200.0), "sp.toml").segments[1]
    assert d.rate_mps == 3.0 and d.exit_alt_m == 1200.0


@pytest.mark.parametrize("args, field, pattern", [
    (("c172x", 65.0, 1800.0), "bank_deg", r"<= 60.*max_bank_deg of c172x"),
    # 3.93 m/s at 1800 m x cos^2(60)
    (("c172x", 60.0, 1800.0, 1.2), "rate_mps", r"<= 0\.98, cos\^2.*at 1800 m"),
    (("c172x", 30.0, 1200.0, 16.0), "rate_mps", r"<= 15"),
    (("c172x", 30.0, 1500.0), "to_alt_m", r"climbs or descends"),
    (("c172x", 30.0, 420.0), "to_alt_m", r"below ground"),
    (("c172x", 30.0, 5000.0), "to_alt_m", r"above the ceiling"),
    (("tb-uav", 55.0, 1800.0), "bank_deg", r"too steep for a sustained turn of tb-uav at 22 m/s"),
])
def test_spiral_invalid(args, field, pattern):
    with pytest.raises(InputError) as e:
        mission_from_text(_spiral_text(*args), "sp.toml")
    line = next(x for x in str(e.value).splitlines() if f"segments[1].{field}" in x)
    assert line.startswith("sp.toml: segments[1].") and __import__("re").search(pattern, line), line


def test_sustained_bank_limit():
    uav = load_airframe("tb-uav")
    # 22 m/s TAS at 1500 m is 20.4 m/s EAS: n <= (20.4 / 16.25)^2 = 1.58, bank <= 50.8 deg
    assert sustained_bank_limit_deg(uav, 22.0, 1500.0) == pytest.approx(50.8, abs=0.2)
    assert sustained_bank_limit_deg(uav, 35.0, 1500.0) == uav.max_bank_deg
    assert sustained_bank_limit_deg(uav, 15.0, 1500.0) == 0.0


# ------------------------------------------------------------------ spiral flight
def _steady(truth, seg_index, margin_s=15.0):
    seg = truth[truth["segment"] == seg_index]
    t = seg["t_s"].to_numpy()
    return seg, seg[(t > t[0] + margin_s) & (t < t[-1] - margin_s)]


# (airframe, bank deg, altitude change m, rate m/s or None = the climb limit, bank tolerance
#  deg, mode of the steady part).  Tolerances measured: c172x holds the bank within 0.6 deg;
#  tb-uav's roll loop leaves 2-3.5 deg more bank in a climbing turn (its body roll rate in a
#  pitched turn), so its bound is 4 deg.
SPIRALS = [("c172x", 30.0, 200.0, None, 1.0, "turn"),
           ("c172x", 45.0, -300.0, 5.0, 1.0, "maneuver"),
           ("tb-uav", 45.0, 150.0, None, 4.0, "maneuver"),
           ("tb-uav", 30.0, -200.0, 3.0, 4.0, "turn")]


@pytest.mark.parametrize("ac, bank, dh, rate, bank_tol, mode", SPIRALS)
def test_spiral_flies_as_commanded(ac, bank, dh, rate, bank_tol, mode):
    """Bank, turn rate and vertical rate of the steady part against the command, and labels."""
    from testbed.flight.fly import fly
    af = load_airframe(ac)
    if rate is None:
        rate = climb_bound_mps(af, 1500.0 + dh, bank)                          # at the limit
    m = mission_from_text(_spiral_text(ac, bank, 1500.0 + dh, rate), "sp.toml")
    fl = fly(m)
    seg, st = _steady(fl.truth, 1)
    roll = np.degrees(st["roll_rad"].to_numpy())
    assert np.all(roll < 0)                                              # left
    assert abs(abs(roll.mean()) - bank) < bank_tol
    t = st["t_s"].to_numpy()
    turn = np.gradient(np.unwrap(st["yaw_rad"].to_numpy()), t)
    tas = st["tas_mps"].to_numpy()
    coordinated = 9.80665 * np.tan(np.radians(np.abs(roll))) / tas
    assert abs(np.mean(np.abs(turn)) / np.mean(coordinated) - 1.0) < 0.06
    commanded = 9.80665 * math.tan(math.radians(bank)) / af.cruise_mps
    assert abs(np.mean(np.abs(turn)) / commanded - 1.0) < 0.2
    vs = -st["vd_mps"].to_numpy()
    assert abs(vs.mean() - math.copysign(rate, dh)) < 0.05 * rate + 0.05
    assert abs(seg["alt_m"].iloc[-1] - (1500.0 + dh)) < 3.5             # then level at to_alt_m
    labels = st["mode"].astype(str).to_numpy()
    assert np.mean(labels == mode) > 0.95
    # the tracking report covers it: the bank tracked while turning
    rep = next(r for r in fl.meta["tracking"] if r["segment"] == "sp")
    assert rep["type"] == "spiral" and rep["max_bank_err_deg"] < bank_tol + 2.0


# ------------------------------------------------------------------- generator
@pytest.mark.parametrize("ac", AIRFRAMES)
def test_generated_missions_load_inside_the_envelope(ac):
    af = load_airframe(ac)
    types = set()
    for seed in range(40):
        m = load_mission(f"random-{seed}", ac)
        assert m.name == f"random-{seed}" and m.aircraft.name == ac
        d = planned_duration_s(m)
        assert G.DEFAULT_MIN_S <= d <= G.DEFAULT_MAX_S
        lo, hi = G.altitude_band(af, m.start.ground_alt_m)
        top = sustained_bank_limit_deg(af, af.cruise_mps, hi)
        for s in m.segments:
            types.add(s.type)
            assert lo - 1 <= s.exit_alt_m <= hi + 1
            if hasattr(s, "bank_deg"):
                assert 15.0 <= s.bank_deg <= top
                assert s.airspeed_mps >= af.cruise_mps     # banks are drawn for cruise
            if s.type == "pullup":
                assert s.load_factor <= 0.6 * af.max_load_factor
            if s.type == "pushover":
                assert s.load_factor >= min(0.0, af.min_load_factor)
        if m.wind is not None:
            assert math.hypot(m.wind.north_mps, m.wind.east_mps) <= 0.35 * af.cruise_mps
            if m.wind.turbulence != "none":     # no pitch maneuvers, gentle climbs
                assert not {s.type for s in m.segments} & set(G.TURBULENT_EXCLUDED)
                for s in m.segments:
                    if s.type == "climb":       # climb power: the airspeed protected
                        assert s.rate_mps is None
                    if s.type == "spiral":      # descending only
                        assert s.exit_alt_m < s.entry_alt_m
    grammar = {"straight", "turn", "orbit", "s_turns", "spiral", "climb", "descent", "pullup",
               "pushover"} | ({"roll"} if af.aerobatic else set())
    assert types == grammar
    # a long straight (several minutes) occurs
    longs = [s for seed in range(40) for s in load_mission(f"random-{seed}", ac).segments
             if s.type == "straight" and s.duration_s >= 120.0]
    assert longs


def test_generator_is_deterministic_and_names_round_trip(tmp_path):
    a = G.generate_mission(7, "tb-uav")
    assert a == G.generate_mission(7, "tb-uav")
    assert a != G.generate_mission(8, "tb-uav") and a != G.generate_mission(7, "c172x")
    assert G.parse_generated_name("random-7") == (7, G.DEFAULT_MIN_S, G.DEFAULT_MAX_S)
    assert G.parse_generated_name("random-7-3-5min") == (7, 180.0, 300.0)
    assert G.generated_name(7, 180.0, 300.0) == "random-7-3-5min"
    assert G.parse_generated_name("maneuvering") is None
    short = load_mission("random-7-3-5min", "tb-uav")
    assert 180.0 <= planned_duration_s(short) <= 300.0
    # the file the CLI writes is the same mission (same truth cache entry)
    p = tmp_path / "random-7.toml"
    p.write_text(a)
    assert load_mission(p).content_hash() == load_mission("random-7", "tb-uav").content_hash()


def test_generated_mission_needs_an_airframe():
    with pytest.raises(InputError, match=r"random-3: aircraft: a generated mission needs an airframe"):
        load_mission("random-3")
    with pytest.raises(InputError, match=r"random-3: aircraft: unknown aircraft 'nope'"):
        load_mission("random-3", "nope")


def test_generate_cli(tmp_path, capsys):
    from testbed.cli import main
    assert main(["generate", "11", "--aircraft", "tb-aero", "--count", "3", "--minutes", "3-6",
                 "--out", str(tmp_path)]) == 0
    files = sorted(tmp_path.glob("*.toml"))
    assert [f.name for f in files] == [f"random-{k}-3-6min.toml" for k in (11, 12, 13)]
    assert "--minutes 3-6" in files[0].read_text()
    assert load_mission(files[0]).content_hash() == load_mission("random-11-3-6min", "tb-aero").content_hash()
    assert main(["generate", "11", "--minutes", "6-3"]) == 2
    assert "--minutes" in capsys.readouterr().err


@pytest.mark.parametrize("ac", AIRFRAMES)
def test_short_generated_missions_fly(flights, ac):
    """Flown to the end (a FlightError would fail), every segment reached, about as long as
    planned.  The battery slice's first mission (tests/test_battery.py), so its flight is
    shared through the truth cache."""
    from testbed.campaign.spec import mission_seeds
    name = G.generated_name(mission_seeds(2026, 1)[0], 120.0, 240.0)
    m = load_mission(name, ac)
    truth, meta = flights.get(name, ac, path=name)
    assert [s["name"] for s in meta["segments"]] == [s.name for s in m.segments]
    dur = meta["duration_s"]
    assert 0.6 * planned_duration_s(m) < dur < 1.2 * planned_duration_s(m)
    assert truth["alt_m"].min() > m.start.ground_alt_m + 100.0


# ------------------------------------------------------------------- endurance
def test_airframes_have_endurance():
    e = {ac: load_airframe(ac).endurance_s / 3600 for ac in list_airframes()}
    # c172x: 117.9 kg at 20.5 kg/h; tb-uav 0.35 kg at 0.154 kg/h; tb-aero 0.6 kg at 0.304 kg/h
    assert e == pytest.approx({"c172x": 5.74, "tb-uav": 2.27, "tb-aero": 1.97}, abs=0.01)


def test_mission_longer_than_endurance_is_refused(tmp_path):
    p = tmp_path / "long.toml"
    p.write_text(HEAD.format(name="long", ac="tb-aero") + """
[[segments]]
type = "straight"
duration_s = 9000.0
""")
    with pytest.raises(InputError) as e:
        load_mission(p)
    (line,) = str(e.value).splitlines()
    assert line == (f"{p}: segments: planned duration 2.5 h exceeds tb-aero's endurance 2.0 h at "
                    f"cruise (0.6 kg of fuel at 0.304 kg/h) (allowed: <= 1.6 h: the endurance less "
                    f"a 20 % reserve)")
    assert ENDURANCE_USABLE_SHARE == 0.8
    # the same mission fits the Cessna's 5.7 h
    assert planned_duration_s(load_mission(p, "c172x")) == 9000.0


def test_committed_missions_fit_every_airframe():
    from pathlib import Path
    for p in sorted((Path(__file__).resolve().parents[1] / "missions").glob("*.toml")):
        for ac in AIRFRAMES:
            try:
                m = load_mission(p, ac)
            except InputError as e:   # the aerobatic mission refuses the others, never for fuel
                assert p.stem == "aerobatic" and "endurance" not in str(e), e
                continue
            assert planned_duration_s(m) < ENDURANCE_USABLE_SHARE * m.aircraft.endurance_s


def test_fuel_exhaustion_is_named():
    """With 1.5 g of fuel tb-uav's engine (0.154 kg/h at cruise) stops after ~35 s."""
    from testbed.flight.fly import fly
    m = mission_from_text(HEAD.format(name="dry", ac="tb-uav") + """
[[segments]]
type = "straight"
name = "cruise"
duration_s = 120.0
""", "dry.toml")
    with pytest.raises(FlightError) as e:
        fly(m, fuel_kg=0.0015)
    msg = str(e.value)
    assert msg.startswith("dry.toml: fuel exhausted at t = ") and "in segment cruise" in msg
    t = float(msg.split("t = ")[1].split(" s")[0])
    assert 25.0 < t < 45.0
    assert "stall" not in msg


def _climb_rate_bounds(m):
    """[(segment, commanded climb rate, highest allowed)] of m's climbing climbs and spirals
    with a rate: CLIMB_SHARE / SPIRAL_SHARE of the airframe's climb performance at the
    segment's top altitude (x cos^2(bank) in a spiral)."""
    af = m.aircraft
    out = []
    for s in m.segments:
        if s.type == "climb" and s.rate_mps is not None:
            lim = G.CLIMB_SHARE * climb_limit_mps(af, s.exit_alt_m)
        elif s.type == "spiral" and s.exit_alt_m > s.entry_alt_m:
            lim = G.SPIRAL_SHARE * spiral_climb_limit_mps(climb_limit_mps(af, s.exit_alt_m), s.bank_deg)
        else:
            continue
        out.append((s, s.rate_mps, lim))
    return out


@pytest.mark.parametrize("ac", AIRFRAMES)
def test_generated_climbs_are_inside_the_climb_performance_at_their_altitude(ac):
    """200 generated missions per airframe: every commanded climb rate is at most 70 % (a
    spiral's 80 % of its banked limit) of what the airframe can climb at the segment's top
    altitude, which falls linearly from max_climb_rate_mps at climb_rate_alt_m to
    ceiling_climb_rate_mps at the ceiling (the generator used to draw up to 0.7 x the
    1500 m figure at any altitude: c172x at 2275 m was drawn 1.58 m/s in turbulence and
    stalled)."""
    af = load_airframe(ac)
    n_climbs, worst = 0, 0.0
    for seed in range(200):
        m = load_mission(f"random-{seed}", ac)
        for s, rate, lim in _climb_rate_bounds(m):
            n_climbs += 1
            assert rate <= lim + 0.005, (seed, s.name, rate, lim)
            worst = max(worst, rate / lim)
    assert n_climbs > 100 and worst > 0.9        # the draws reach toward the bound
    # the bound itself falls with altitude: at the ceiling only the 100 ft/min of a service
    # ceiling (c172x) or the measured figure is left
    assert climb_limit_mps(af, af.climb_rate_alt_m) == af.max_climb_rate_mps
    assert climb_limit_mps(af, af.ceiling_m) == af.ceiling_climb_rate_mps < af.max_climb_rate_mps
    assert climb_limit_mps(af, 0.5 * (af.climb_rate_alt_m + af.ceiling_m)) == pytest.approx(
        0.5 * (af.max_climb_rate_mps + af.ceiling_climb_rate_mps))


def test_c172x_ceiling_is_a_service_ceiling():
    af = load_airframe("c172x")
    assert af.ceiling_climb_rate_mps == pytest.approx(0.508, abs=1e-3)     # 100 ft/min
    assert climb_limit_mps(af, 2275.0) == pytest.approx(4.4 - 3.892 * 775 / 2462, abs=1e-3)


def test_hand_written_climb_beyond_the_envelope_at_its_altitude_is_refused():
    """A climb the airframe cannot make at its altitude is refused, naming the file, the
    segment's field and what is allowed there; the same rate lower down passes."""
    text = HEAD.format(name="high", ac="c172x") + """
[[segments]]
type = "climb"
to_alt_m = 3600.0
rate_mps = 2.0
"""
    with pytest.raises(InputError) as e:
        mission_from_text(text, "high.toml")
    line = str(e.value).splitlines()[0]
    assert line.startswith("high.toml: segments[0].rate_mps: 2 is out of range (allowed: "
                           "0 < rate_mps <= 1.08, c172x's climb performance at 3600 m"), line
    assert "4.4 at 1500 m falling linearly to 0.51 at its 3962 m ceiling" in line
    ok = mission_from_text(text.replace("3600.0", "1800.0"), "low.toml")
    assert ok.segments[0].rate_mps == 2.0


def test_the_climb_that_stalled_flies_now():
    """random-2899202685 on c172x (battery base seed 31) stalled in its first climb: 1.58 m/s
    held over the ground from 2042 m in light turbulence (a 1.7 m/s downdraft 36 s long). The
    generator now gives that climb climb power in turbulence; flown alone (the mission's
    start, wind and turbulence, seed 0, its first two segments) it keeps its airspeed."""
    from testbed.flight.fly import fly
    full = load_mission("random-2899202685", "c172x")
    assert full.wind.turbulence == "light"
    climb = full.segments[1]
    assert climb.type == "climb" and climb.rate_mps is None and climb.exit_alt_m == 2275.0
    text = G.generate_mission(2899202685, "c172x")
    head, rest = text.split("[[segments]]", 1)
    two = "[[segments]]".join([head] + rest.split("[[segments]]")[:2])
    m = mission_from_text(two, "random-2899202685-climb.toml")
    assert [s.type for s in m.segments] == ["straight", "climb"]
    fl = fly(m, seed=0)
    seg = fl.truth[fl.truth["segment"] == 1]
    assert seg["alt_m"].iloc[-1] == pytest.approx(2275.0, abs=3.5)
    assert seg["tas_mps"].min() > 1.2 * m.aircraft.stall_mps        # measured 33.8 m/s = 1.29 stall


def test_the_spiral_that_stalled_flies_now():
    """random-3399186159 on tb-uav (battery base seed 100) stalled in its second spiral: 43
    deg of bank climbing 0.66 m/s over the ground in light turbulence (7 m/s), 0.4 of its
    climb limit, as the generator then allowed.  It draws no climbing spiral in turbulence
    now (an orbit instead), and the whole mission flies (seed 0) with its slowest airspeed
    above 1.1 stall (measured 15.8 m/s = 1.26 stall, flown to 1254 s)."""
    from testbed.flight.fly import fly
    m = load_mission("random-3399186159", "tb-uav")
    assert m.wind.turbulence == "light"
    assert not [s for s in m.segments if s.type == "spiral" and s.exit_alt_m > s.entry_alt_m]
    fl = fly(m, seed=0)
    assert fl.truth["tas_mps"].min() > 1.1 * m.aircraft.stall_mps


def test_generated_rolls_are_no_longer_than_the_roll_guidance_flies():
    """random-823810301 on tb-aero (battery base seed 61) drew two rolls at 105 deg/s
    (6.9 s): from a climbing spiral at full throttle the nose fell to 36 deg down, the speed
    doubled to 50 m/s and the load-factor loop overstressed it (8.25 g).  The generator now
    caps a roll at ROLL_MAX_S_PER_MPS x cruise (4.8 s on tb-aero: one roll first, then a
    faster rate) with the same draws, so that mission has one roll at 105 deg/s, and over 60
    seeds no roll is longer.  Flown to the end of the turn after the roll (seed 0), the roll
    keeps within the airframe's load factor and under 1.8x cruise (measured 41.5 m/s,
    19 deg nose-down)."""
    from testbed.flight.fly import fly
    af = load_airframe("tb-aero")
    t_max = G.ROLL_MAX_S_PER_MPS * af.cruise_mps
    rolls = [s for seed in range(60) for s in load_mission(f"random-{seed}", "tb-aero").segments
             if s.type == "roll"]
    assert rolls and max(360.0 * s.rolls / s.rate_dps for s in rolls) <= t_max
    full = load_mission("random-823810301", "tb-aero")
    roll = full.segments[2]
    assert roll.type == "roll" and roll.rolls == 1.0 and roll.rate_dps == 105.0
    text = G.generate_mission(823810301, "tb-aero")
    head, rest = text.split("[[segments]]", 1)
    m = mission_from_text("[[segments]]".join([head] + rest.split("[[segments]]")[:4]),
                          "random-823810301-roll.toml")
    assert [s.type for s in m.segments] == ["straight", "spiral", "roll", "turn"]
    fl = fly(m, seed=0)
    seg = fl.truth[fl.truth["segment"].isin([2, 3])]
    nz = -seg["fz_mps2"] / 9.80665
    assert nz.max() <= af.max_load_factor
    assert seg["tas_mps"].max() < 1.8 * af.cruise_mps


def test_a_climb_at_climb_power_buys_airspeed_back_with_height():
    """random-2167540585 on tb-uav (battery base seed 71) stalled in its second climb (to
    2500 m in light turbulence, 22.3 m/s commanded): climb power held at least +0.5 m/s, so on
    the back of the power curve the altitude loop pitched up from 22 to 31 deg while the
    airspeed fell from 16.6 to 12.4 m/s in a downdraft, and the wing stalled at 20 deg angle
    of attack at 636.8 s.  With the commanded rate free to fall to CLIMB_POWER_MIN_RATE_MPS
    (below zero) the mission flew, but slowed to 13.0 m/s (1.04x stall): the rate was held
    over the ground, and a 3 m/s downdraft is a 3 m/s climb through the air.  Held through
    the air, the whole mission flies (seed 0), the climb reaches its altitude and never slows
    to 1.15x stall (measured 17.1 m/s, 1.37x)."""
    from testbed.flight.fly import fly
    from testbed.flight.guidance import CLIMB_POWER_MIN_RATE_MPS
    assert CLIMB_POWER_MIN_RATE_MPS < 0.0
    m = load_mission("random-2167540585", "tb-uav")
    assert m.wind.turbulence == "light"
    climb = m.segments[4]
    assert climb.type == "climb" and climb.rate_mps is None and climb.exit_alt_m == 2500.0
    fl = fly(m, seed=0)
    seg = fl.truth[fl.truth["segment"] == 4]
    assert seg["alt_m"].iloc[-1] == pytest.approx(2500.0, abs=3.5)
    assert seg["tas_mps"].min() > 1.15 * m.aircraft.stall_mps
