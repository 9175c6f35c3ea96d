"""Mission files and airframe metadata: parsing, defaults, and every validation error.

Most tests run against fake airframe metadata in a tmp dir (TESTBED_AIRCRAFT_DIR)
so their limits are known; one test checks the real aircraft/ metadata when present.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

import testbed
from testbed.errors import InputError
from testbed.flight.airframes import AirframeError, aircraft_dir, list_airframes, load_airframe
from testbed.flight.missions import (Climb, Landing, Mission, MissionError, Orbit, STurns,
                                     Straight, Takeoff, Turn, Waypoints, load_mission,
                                     segment_types)

REPO = Path(testbed.__file__).resolve().parents[1]
MISSIONS = sorted((REPO / "missions").glob("*.toml"))
SHIPPED = ("smooth-cruise", "maneuvering", "full-flight")

FAKE_AIRFRAMES = {
    # name: (source, aerobatic, stall, cruise, max, max_bank, max_n, min_n, roll_dps, climb, ceiling)
    "c172x": ("bundled", False, 24.0, 55.0, 80.0, 60.0, 3.8, -1.5, 60.0, 4.0, 4000.0),
    "tb-uav": ("project", False, 11.0, 20.0, 32.0, 60.0, 3.0, -1.0, 90.0, 4.0, 3000.0),
    "tb-aero": ("project", True, 15.0, 30.0, 60.0, 85.0, 6.0, -3.0, 240.0, 8.0, 3000.0),
}


def airframe_toml(name, source, aerobatic, stall, cruise, vmax, bank, nmax, nmin, roll, climb, ceiling):
    return textwrap.dedent(f"""\
        [airframe]
        name = "{name}"
        description = "fake {name} for tests"
        source = "{source}"
        mass_kg = 10.0
        wingspan_m = 2.0
        engine = "electric"
        [speeds]
        stall_mps = {stall}
        rotate_mps = {stall * 1.1}
        approach_mps = {stall * 1.3}
        climb_mps = {stall * 1.5}
        cruise_mps = {cruise}
        max_mps = {vmax}
        [limits]
        max_bank_deg = {bank}
        max_load_factor = {nmax}
        min_load_factor = {nmin}
        max_roll_rate_dps = {roll}
        max_climb_rate_mps = {climb}
        climb_rate_alt_m = 1500.0
        ceiling_m = {ceiling}
        aerobatic = {str(aerobatic).lower()}
        [trim]
        cruise_throttle = 0.6
        gear_agl_m = 0.5
        """)


@pytest.fixture
def fake_aircraft(tmp_path, monkeypatch):
    root = tmp_path / "aircraft"
    for name, spec in FAKE_AIRFRAMES.items():
        (root / name).mkdir(parents=True)
        (root / name / "testbed.toml").write_text(airframe_toml(name, *spec))
        if spec[0] == "project":
            (root / name / f"{name}.xml").write_text("<fdm_config/>\n")
    (root / "no-metadata").mkdir()                 # ignored: no testbed.toml
    monkeypatch.setenv("TESTBED_AIRCRAFT_DIR", str(root))
    return root


HEADER = 'name = "t"\naircraft = "c172x"\n'
AIRBORNE = """
[start]
lat_deg = 47.0
lon_deg = 8.0
heading_deg = 0.0
ground_alt_m = 400.0
alt_m = 1500.0
"""
ON_GROUND = """
[start]
lat_deg = 47.0
lon_deg = 8.0
heading_deg = 90.0
ground_alt_m = 400.0
on_ground = true
"""
STRAIGHT = '\n[[segments]]\ntype = "straight"\nduration_s = 10.0\n'


def seg(type_, **fields) -> str:
    body = "".join(f"{k} = {_toml(v)}\n" for k, v in fields.items())
    return f'\n[[segments]]\ntype = "{type_}"\n{body}'


def _toml(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def write(tmp_path, text: str, name="m.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------ shipped missions
def test_three_missions_are_shipped():
    assert {p.stem for p in MISSIONS} >= set(SHIPPED)
    for p in MISSIONS:
        assert p.read_text().startswith("#"), f"{p.name} needs a header comment"


@pytest.mark.parametrize("aircraft", ["c172x", "tb-uav"])
@pytest.mark.parametrize("stem", SHIPPED)
def test_shipped_missions_load(fake_aircraft, stem, aircraft):
    m = load_mission(REPO / "missions" / f"{stem}.toml", aircraft=aircraft)
    assert m.name == stem and m.aircraft.name == aircraft
    assert m.segments and all(s.airspeed_mps > 0 for s in m.segments)


def test_shipped_missions_shape(fake_aircraft):
    cruise = load_mission(REPO / "missions" / "smooth-cruise.toml")
    straight_s = sum(s.duration_s for s in cruise.segments if isinstance(s, Straight))
    assert straight_s >= 25 * 60
    assert all(s.bank_deg <= 20 for s in cruise.segments if isinstance(s, Turn))
    full = load_mission(REPO / "missions" / "full-flight.toml")
    assert full.start.on_ground and isinstance(full.segments[1], Takeoff)
    assert full.segments[0].type == "hold" and full.segments[0].duration_s == 60.0
    assert isinstance(full.segments[-1], Landing) and full.segments[-1].exit_alt_m == 400.0
    assert any(isinstance(s, Waypoints) for s in full.segments)


def test_real_metadata():
    af = load_airframe("c172x")
    assert af.source == "bundled" and af.jsbsim_xml_dir is None
    assert 0 < af.stall_mps < af.cruise_mps <= af.max_mps
    for p in MISSIONS:
        for name in list_airframes():
            # the aerobatic mission is for aerobatic airframes only (refusal tested elsewhere)
            if p.stem == "aerobatic" and not load_airframe(name).aerobatic:
                continue
            load_mission(p, aircraft=name)


# ---------------------------------------------------------- parse and defaults
def test_defaults_and_tracking(fake_aircraft, tmp_path):
    text = (HEADER + ON_GROUND + seg("takeoff", to_alt_m=700.0) + seg("climb", to_alt_m=1500.0)
            + seg("turn", to_heading_deg=270.0, bank_deg=30.0)
            + seg("orbit", bank_deg=30.0, turns=1.5)
            + seg("s_turns", bank_deg=45.0, count=3, airspeed_mps=60.0)
            + seg("waypoints", points=[[47.01, 8.0, 1200.0]], bank_deg=30.0)
            + seg("landing"))
    m = load_mission(write(tmp_path, text))
    af = m.aircraft
    assert isinstance(m, Mission) and m.imu_rate_hz == 200 and m.description == ""
    assert m.start.alt_m == 400.0 and m.start.airspeed_mps == 0.0
    assert (m.start.gps_week, m.start.gps_sow_s) == (2400, 302400.0)
    assert m.wind.turbulence == "none" and m.wind.gusts == ()
    to, climb, turn, orbit, st, wp, land = m.segments
    assert to.name == "0:takeoff" and to.airspeed_mps == af.climb_mps
    assert (to.entry_alt_m, to.exit_alt_m) == (400.0, 700.0)
    assert isinstance(climb, Climb) and climb.rate_mps is None and climb.airspeed_mps == af.climb_mps
    assert (climb.entry_alt_m, climb.exit_alt_m) == (700.0, 1500.0)
    assert turn.direction == "shortest" and turn.exit_alt_m == 1500.0
    assert isinstance(orbit, Orbit) and orbit.turns == 1.5 and orbit.duration_s is None
    assert orbit.direction == "right"
    assert isinstance(st, STurns) and st.heading_change_deg == 90.0 and st.airspeed_mps == 60.0
    assert wp.points[0].alt_m == 1200.0 and wp.radius_m == 150.0 and wp.exit_alt_m == 1200.0
    assert land.glide_deg == 3.0 and land.rollout and land.airspeed_mps == af.approach_mps
    assert land.exit_alt_m == 400.0
    assert segment_types() == ["hold", "takeoff", "climb", "descent", "straight", "turn", "orbit",
                               "spiral", "s_turns", "pullup", "pushover", "roll", "waypoints", "landing"]


def test_wind_and_gusts(fake_aircraft, tmp_path):
    text = HEADER + AIRBORNE + STRAIGHT + textwrap.dedent("""
        [wind]
        north_mps = 3.0
        east_mps = -4.0
        turbulence = "moderate"
        turbulence_wind_mps = 8.0
        [[wind.gusts]]
        start_s = 5.0
        duration_s = 2.0
        down_mps = -3.0
        """)
    w = load_mission(write(tmp_path, text)).wind
    assert (w.north_mps, w.east_mps, w.down_mps, w.turbulence) == (3.0, -4.0, 0.0, "moderate")
    assert len(w.gusts) == 1 and w.gusts[0].down_mps == -3.0 and w.gusts[0].north_mps == 0.0


def test_aircraft_override_and_hash(fake_aircraft, tmp_path):
    path = write(tmp_path, HEADER + AIRBORNE + STRAIGHT)
    a, b = load_mission(path), load_mission(path)
    uav = load_mission(path, aircraft="tb-uav")
    assert uav.aircraft.name == "tb-uav" and uav.start.airspeed_mps == 20.0
    assert uav.aircraft.jsbsim_xml_dir == fake_aircraft
    assert a.content_hash() == b.content_hash() != uav.content_hash()
    assert re.fullmatch(r"[0-9a-f]{64}", a.content_hash())
    moved = write(tmp_path, HEADER + 'description = "other words"\n' + AIRBORNE + STRAIGHT, "n.toml")
    assert load_mission(moved).content_hash() == a.content_hash()   # path/description don't count
    longer = write(tmp_path, HEADER + AIRBORNE + STRAIGHT.replace("10.0", "11.0"), "o.toml")
    assert load_mission(longer).content_hash() != a.content_hash()


# ------------------------------------------------------------- invalid inputs
BAD = [
    ("unknown segment type", HEADER + AIRBORNE + seg("trun", bank_deg=30.0),
     r"m\.toml: segments\[0\]\.type: unknown segment type 'trun' \(did you mean 'turn'\?\) "
     r"\(allowed: hold, takeoff, climb, descent, straight, turn, .*landing\)"),
    ("missing required field", HEADER + AIRBORNE + seg("straight"),
     r"m\.toml: segments\[0\]\.duration_s: missing required field"),
    ("string for a number", HEADER + AIRBORNE + seg("turn", to_heading_deg=90.0, bank_deg="45"),
     r"m\.toml: segments\[0\]\.bank_deg: expected a number, got string '45' "
     r"\(allowed: 0 < bank_deg <= 60, max_bank_deg of c172x\)"),
    ("float for an int count", HEADER + AIRBORNE + seg("s_turns", bank_deg=30.0, count=2.5),
     r"m\.toml: segments\[0\]\.count: expected an integer, got float 2\.5 \(allowed: 1 <= count\)"),
    ("unknown key with suggestion", HEADER + AIRBORNE + seg("orbit", bank_dg=30.0, turns=1.0),
     r"m\.toml: segments\[0\]\.bank_dg: unknown key \(did you mean 'bank_deg'\?\) "
     r"\(allowed: airspeed_mps, bank_deg, direction, duration_s, name, turns, type\)"),
    ("unknown top-level key", HEADER + "imu_rate = 100\n" + AIRBORNE + STRAIGHT,
     r"m\.toml: imu_rate: unknown key \(did you mean 'imu_rate_hz'\?\)"),
    ("bank beyond the airframe limit", HEADER + AIRBORNE + seg("turn", to_heading_deg=90.0, bank_deg=75.0),
     r"m\.toml: segments\[0\]\.bank_deg: 75 is out of range "
     r"\(allowed: 0 < bank_deg <= 60, max_bank_deg of c172x\)"),
    ("altitude below ground", HEADER + AIRBORNE + seg("descent", to_alt_m=420.0),
     r"m\.toml: segments\[0\]\.to_alt_m: altitude below ground: 420 m is less than 50 m above "
     r"ground_alt_m 400 \(allowed: >= 450\)"),
    ("airborne start below ground", HEADER + AIRBORNE.replace("1500.0", "430.0") + STRAIGHT,
     r"m\.toml: start\.alt_m: altitude below ground: 430 m .*\(allowed: >= 450\)"),
    ("above the ceiling", HEADER + AIRBORNE + seg("climb", to_alt_m=5000.0),
     r"m\.toml: segments\[0\]\.to_alt_m: altitude 5000 m is above the ceiling of c172x "
     r"\(allowed: <= 4000, ceiling_m of c172x\)"),
    ("climb not upwards", HEADER + AIRBORNE + seg("climb", to_alt_m=1200.0),
     r"m\.toml: segments\[0\]\.to_alt_m: 1200 m is not above the altitude the previous segment "
     r"ends at \(1500 m\) \(allowed: > 1500\)"),
    ("unknown aircraft", HEADER.replace("c172x", "c17") + AIRBORNE + STRAIGHT,
     r"m\.toml: aircraft: unknown aircraft 'c17' \(allowed: c172x, tb-aero, tb-uav\)"),
    ("roll on a non-aerobatic airframe", HEADER + AIRBORNE + seg("roll", rate_dps=40.0),
     r"m\.toml: segments\[0\]\.type: 'roll' needs an aerobatic airframe; c172x is not "
     r"\(aerobatic: tb-aero\)"),
    ("takeoff not first", HEADER + ON_GROUND + seg("takeoff", to_alt_m=700.0)
     + seg("takeoff", to_alt_m=800.0),
     r"m\.toml: segments\[1\]\.type: 'takeoff' is only allowed as the first segment or after 'hold' "
     r"\(allowed: first segment or after holds, with start\.on_ground = true\)"),
    ("takeoff from the air", HEADER + AIRBORNE + seg("takeoff", to_alt_m=1700.0),
     r"m\.toml: segments\[0\]\.type: 'takeoff' needs start\.on_ground = true"),
    ("on the ground without takeoff", HEADER + ON_GROUND + STRAIGHT,
     r"m\.toml: segments\[0\]\.type: with start\.on_ground = true the first segments must be "
     r"'hold' \(optional\) and 'takeoff', got 'straight' \(allowed: hold, takeoff\)"),
    ("hold in the air", HEADER + AIRBORNE + seg("hold", duration_s=10.0),
     r"m\.toml: segments\[0\]\.type: 'hold' \(at rest on the runway\) is only allowed before the takeoff"),
    ("landing not last", HEADER + AIRBORNE + seg("landing") + STRAIGHT,
     r"m\.toml: segments\[0\]\.type: 'landing' must be the last segment \(the last is segments\[1\]\)"),
    ("imu_rate_hz out of range", HEADER + "imu_rate_hz = 20\n" + AIRBORNE + STRAIGHT,
     r"m\.toml: imu_rate_hz: 20 is out of range \(allowed: 50 <= imu_rate_hz <= 1000\)"),
    ("TOML syntax error", 'name = "t"\naircraft = "c172x"\nimu_rate_hz = = 3\n',
     r"m\.toml: line 3, column \d+: TOML syntax error: "),
    ("bad choice", HEADER + AIRBORNE + seg("turn", to_heading_deg=90.0, bank_deg=30.0, direction="lft"),
     r"segments\[0\]\.direction: 'lft' is not allowed \(did you mean 'left'\?\) "
     r"\(allowed: left, right, shortest\)"),
    ("orbit needs turns or duration", HEADER + AIRBORNE + seg("orbit", bank_deg=30.0),
     r"segments\[0\]\.turns/duration_s: give exactly one of turns, duration_s \(neither given\)"),
    ("airspeed below 1.3 stall", HEADER + AIRBORNE + seg("straight", duration_s=5.0, airspeed_mps=25.0),
     r"segments\[0\]\.airspeed_mps: 25 is out of range \(allowed: 31\.2 <= airspeed_mps <= 80, "
     r"1\.3 x stall_mps \.\. max_mps of c172x\)"),
    ("pull-up beyond the load limit", HEADER + AIRBORNE + seg("pullup", load_factor=4.5),
     r"segments\[0\]\.load_factor: 4\.5 is out of range \(allowed: 1 < load_factor <= 3\.8, "
     r"max_load_factor of c172x\)"),
    ("push-over limits", HEADER + AIRBORNE + seg("pushover", load_factor=1.2, to_pitch_deg=5.0),
     r"segments\[0\]\.load_factor: 1\.2 is out of range \(allowed: -1\.5 <= load_factor < 1"),
    ("on-ground start with alt_m", HEADER + ON_GROUND + "alt_m = 500.0\n" + seg("takeoff", to_alt_m=700.0),
     r"start\.alt_m: not allowed with on_ground = true"),
    ("waypoint out of range", HEADER + AIRBORNE
     + seg("waypoints", points=[[47.0, 8.0, 1500.0], [8.0, 47.0, 1500.0]], bank_deg=30.0),
     r"segments\[0\]\.points\[1\]: \d+ km from the start \(lat/lon swapped\?\) \(allowed: <= 200 km\)"),
    ("waypoint malformed", HEADER + AIRBORNE + seg("waypoints", points=[[47.0, 8.0]], bank_deg=30.0),
     r"segments\[0\]\.points\[0\]: expected \[lat_deg, lon_deg, alt_m\] \(3 numbers\), "
     r"got array \[47\.0, 8\.0\]"),
    ("no segments", HEADER + AIRBORNE,
     r"m\.toml: segments: missing required field"),
    ("strong wind", HEADER + AIRBORNE + STRAIGHT + "[wind]\nnorth_mps = 40.0\n",
     r"wind\.north_mps/east_mps: mean horizontal wind 40 m/s is too strong for c172x "
     r"\(allowed: <= 27\.5 m/s, half its cruise_mps\)"),
    ("bad turbulence", HEADER + AIRBORNE + STRAIGHT + '[wind]\nturbulence = "strong"\n',
     r"wind\.turbulence: 'strong' is not allowed .*\(allowed: none, light, moderate, severe\)"),
]


@pytest.mark.parametrize("text, pattern", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_invalid(fake_aircraft, tmp_path, text, pattern):
    path = write(tmp_path, text)
    with pytest.raises(MissionError, match=pattern) as err:
        load_mission(path)
    assert isinstance(err.value, InputError) and isinstance(err.value, ValueError)
    for line in err.value.problems:
        assert line.startswith(str(path)), line


def test_all_errors_collected(fake_aircraft, tmp_path):
    text = (HEADER + "imu_rate_hz = 5000\n" + AIRBORNE
            + seg("turn", to_heading_deg=400.0, bank_deg=70.0)
            + seg("straight", duration_s=-1.0, colour="red")
            + seg("landing") + STRAIGHT)
    with pytest.raises(MissionError) as err:
        load_mission(write(tmp_path, text))
    lines = str(err.value).splitlines()
    assert lines == list(err.value.problems)
    fields = [re.match(r".*?m\.toml: (\S+):", ln).group(1) for ln in lines]
    assert fields == ["imu_rate_hz", "segments[0].to_heading_deg", "segments[0].bank_deg",
                      "segments[1].duration_s", "segments[1].colour", "segments[2].type"]


def test_override_aircraft_limits(fake_aircraft, tmp_path):
    path = write(tmp_path, HEADER + AIRBORNE + seg("roll", rate_dps=200.0))
    assert load_mission(path, aircraft="tb-aero").segments[0].rate_dps == 200.0
    with pytest.raises(MissionError, match=r"aircraft: unknown aircraft 'nope' \(from --aircraft\)"):
        load_mission(path, aircraft="nope")


def test_missing_file(fake_aircraft, tmp_path):
    with pytest.raises(MissionError, match=r"absent\.toml: cannot read file"):
        load_mission(tmp_path / "absent.toml")


# ------------------------------------------------------------------ airframes
def test_airframes(fake_aircraft):
    assert aircraft_dir() == fake_aircraft
    assert list_airframes() == ["c172x", "tb-aero", "tb-uav"]
    af = load_airframe("tb-aero")
    assert af.aerobatic and af.dir == fake_aircraft / "tb-aero"
    assert af.jsbsim_xml_dir == fake_aircraft and af.min_airspeed_mps == pytest.approx(19.5)
    assert load_airframe("c172x").jsbsim_xml_dir is None
    with pytest.raises(AirframeError, match=r"^unknown aircraft 'x' \(allowed: c172x, tb-aero, tb-uav\)$"):
        load_airframe("x")


def test_default_aircraft_dir(monkeypatch):
    monkeypatch.delenv("TESTBED_AIRCRAFT_DIR", raising=False)
    assert aircraft_dir() == REPO / "aircraft"


def test_bad_airframe_metadata(fake_aircraft, tmp_path):
    f = fake_aircraft / "tb-uav" / "testbed.toml"
    text = f.read_text().replace("stall_mps = 11.0", 'stall_mps = "slow"')
    text = text.replace('engine = "electric"', 'engine = "jet"\nmass = 3')
    f.write_text(text)
    (fake_aircraft / "tb-uav" / "tb-uav.xml").unlink()
    with pytest.raises(AirframeError) as err:
        load_airframe("tb-uav")
    msg = str(err.value)
    assert all(ln.startswith(str(f)) for ln in err.value.problems)
    assert "airframe.engine: 'jet' is not allowed (allowed: electric, piston)" in msg
    assert "airframe.mass: unknown key (did you mean 'mass_kg'?)" in msg
    assert "speeds.stall_mps: expected a number, got string 'slow'" in msg
    assert "airframe.source: 'project' but the JSBSim model" in msg
    # a mission naming it reports the metadata problems under 'aircraft'
    path = write(tmp_path, HEADER.replace("c172x", "tb-uav") + AIRBORNE + STRAIGHT)
    with pytest.raises(MissionError, match=r"m\.toml: aircraft: airframe 'tb-uav' has invalid metadata"):
        load_mission(path)
