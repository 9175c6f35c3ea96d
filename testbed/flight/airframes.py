"""Airframe metadata: ``aircraft/<name>/testbed.toml``.

The metadata says what a mission may ask of an airframe (speeds, limits) and
how to start it (trim).  It is read from the repository's top-level
``aircraft/`` directory, or from ``$TESTBED_AIRCRAFT_DIR`` if set.  Schema
(SI; ``_deg``/``_dps`` values in degrees, degrees/s)::

    [airframe]  name, description, source ("project"|"bundled"), mass_kg,
                wingspan_m, engine ("electric"|"piston")
    [speeds]    stall_mps, rotate_mps, approach_mps, climb_mps, cruise_mps, max_mps
    [limits]    max_bank_deg, max_load_factor, min_load_factor, max_roll_rate_dps,
                max_climb_rate_mps, ceiling_m, aerobatic (bool); optional:
                climb_rate_alt_m (where max_climb_rate_mps holds, default 0: sea level),
                ceiling_climb_rate_mps (best climb rate at ceiling_m, default 0.508 m/s =
                100 ft/min, the definition of a service ceiling): see :func:`climb_limit_mps`
    [trim]      cruise_throttle, gear_agl_m
    [fuel]      fuel_kg (on board at the start), cruise_fuel_flow_kgph (at cruise_mps,
                1500 m, level); optional: without it a mission's duration is not checked

``source = "bundled"`` means the JSBSim model ships with JSBSim (``c172x``);
``"project"`` means ``aircraft/<name>/<name>.xml`` is ours.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from testbed.earth import FT_M
from testbed.errors import InputError
from testbed.tomlcheck import Problems, Table, read_toml

__all__ = ["Airframe", "AirframeError", "UnknownAirframeError", "aircraft_dir", "climb_limit_mps",
           "list_airframes", "load_airframe", "METADATA_FILE", "MIN_AIRSPEED_STALL_RATIO",
           "SERVICE_CEILING_CLIMB_MPS"]

METADATA_FILE = "testbed.toml"
#: Commanded airspeeds must be at least this multiple of the stall speed.
MIN_AIRSPEED_STALL_RATIO = 1.3
#: Best climb rate at a service ceiling, m/s: 100 ft/min, the definition of the service ceiling.
SERVICE_CEILING_CLIMB_MPS = 100 * FT_M / 60.0


class AirframeError(InputError):
    """Unknown airframe or invalid airframe metadata."""


class UnknownAirframeError(AirframeError):
    """No ``aircraft/<name>/testbed.toml`` for the requested name."""


@dataclass(frozen=True)
class Airframe:
    """Validated airframe metadata (the ``testbed.toml`` fields, flattened)."""
    name: str
    description: str
    source: str                 # "project" | "bundled"
    mass_kg: float
    wingspan_m: float
    engine: str                 # "electric" | "piston"
    stall_mps: float
    rotate_mps: float
    approach_mps: float
    climb_mps: float
    cruise_mps: float
    max_mps: float
    max_bank_deg: float
    max_load_factor: float
    min_load_factor: float
    max_roll_rate_dps: float
    max_climb_rate_mps: float
    ceiling_m: float            # highest commanded altitude, m
    aerobatic: bool
    cruise_throttle: float      # normalized 0..1, level flight at cruise_mps
    gear_agl_m: float           # JSBSim reference point above ground when resting on the gear
    dir: Path                   # aircraft/<name>
    #: Directory holding ``<name>/<name>.xml`` (JSBSim's aircraft path, i.e. the
    #: ``aircraft/`` dir) for a project airframe; None for one bundled with JSBSim.
    jsbsim_xml_dir: Path | None
    fuel_kg: float | None = None                # fuel on board at the start, kg
    cruise_fuel_flow_kgph: float | None = None  # fuel flow in level flight at cruise, kg/h
    climb_rate_alt_m: float = 0.0               # altitude max_climb_rate_mps holds at, m
    ceiling_climb_rate_mps: float = SERVICE_CEILING_CLIMB_MPS  # best climb rate at ceiling_m, m/s

    @property
    def endurance_s(self) -> float | None:
        """Time to burn all the fuel at cruise, s (None: no [fuel] figures)."""
        if self.fuel_kg is None or self.cruise_fuel_flow_kgph is None:
            return None
        return 3600.0 * self.fuel_kg / self.cruise_fuel_flow_kgph

    @property
    def min_airspeed_mps(self) -> float:
        """Lowest airspeed a mission may command: 1.3 x stall."""
        return MIN_AIRSPEED_STALL_RATIO * self.stall_mps

    @property
    def max_bank_rad(self) -> float:
        return math.radians(self.max_bank_deg)

    @property
    def max_roll_rate_radps(self) -> float:
        return math.radians(self.max_roll_rate_dps)


def climb_limit_mps(airframe: Airframe, alt_m: float) -> float:
    """The best wings-level climb rate ``airframe`` has at ``alt_m`` (ISA: the density
    altitude), m/s: ``max_climb_rate_mps`` up to ``climb_rate_alt_m``, then falling linearly to
    ``ceiling_climb_rate_mps`` at ``ceiling_m`` (the excess power of a piston engine falls
    about linearly with density altitude; the service ceiling is where 100 ft/min is left).
    Held at the end values outside that range.  Measured on the airframes (full throttle at
    ``climb_mps``, ISA, the autopilot holding the airspeed): the line is within 10 % of
    tb-uav's and tb-aero's climb at 2-6 km and below c172x's (the bundled model out-climbs the
    POH above 2 km: 2.5 m/s at 3.6 km against the line's 1.0)."""
    a = airframe
    h0, h1 = a.climb_rate_alt_m, a.ceiling_m
    x = 0.0 if h1 <= h0 else min(max((float(alt_m) - h0) / (h1 - h0), 0.0), 1.0)
    return a.max_climb_rate_mps + x * (a.ceiling_climb_rate_mps - a.max_climb_rate_mps)


#: Share of an airframe's endurance at cruise a mission may plan to fly: the rest is a
#: reserve for what the estimate misses (climbs and maneuvers at full throttle burn more than
#: cruise, captures take longer than planned).
ENDURANCE_USABLE_SHARE = 0.8


def usable_endurance_s(airframe: Airframe) -> float | None:
    """Longest planned duration a mission on ``airframe`` may have, s (None: not checked)."""
    e = airframe.endurance_s
    return None if e is None else ENDURANCE_USABLE_SHARE * e


def aircraft_dir() -> Path:
    """``$TESTBED_AIRCRAFT_DIR`` or the ``aircraft/`` directory of the data root (the
    installed package's copy or the checkout's: :func:`testbed.resources.data_root`)."""
    env = os.environ.get("TESTBED_AIRCRAFT_DIR")
    if env:
        return Path(env)
    from testbed.resources import data_path
    return data_path("aircraft")


def list_airframes() -> list[str]:
    """Names of the airframes with metadata (subdirectories holding a testbed.toml), sorted."""
    root = aircraft_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / METADATA_FILE).is_file())


def load_airframe(name: str) -> Airframe:
    """Load and validate ``aircraft/<name>/testbed.toml``.

    Raises :class:`AirframeError` (an :class:`InputError`) for an unknown name
    or invalid metadata, listing every problem of the file.
    """
    known = list_airframes()
    if name not in known:
        allowed = ", ".join(known) if known else f"none: no */{METADATA_FILE} in {aircraft_dir()}"
        raise UnknownAirframeError(f"unknown aircraft {name!r} (allowed: {allowed})")
    path = aircraft_dir() / name / METADATA_FILE
    problems = Problems(path)
    raw = read_toml(path, problems)
    if raw is None:
        raise AirframeError(problems.lines)
    values = _parse(Table(raw, "", problems), name)
    xml = path.parent / f"{name}.xml"
    if values.get("source") == "project" and not xml.is_file():
        problems.add("airframe.source", f"'project' but the JSBSim model {xml} does not exist",
                     "bundled, for a model that ships with JSBSim")
    if problems:
        raise AirframeError(problems.lines)
    root = path.parent.parent
    return Airframe(**values, dir=path.parent,
                    jsbsim_xml_dir=root if values["source"] == "project" else None)


def _parse(top: Table, dirname: str) -> dict:
    v: dict = {}
    sec = {s: top.table(s, required=True) for s in ("airframe", "speeds", "limits", "trim")}
    fuel = top.table("fuel") if "fuel" in top.raw else None
    top.finish()
    pos = dict(lo=0.0, lo_open=True)
    if (t := sec["airframe"]) is not None:
        v["name"] = t.string("name", required=True)
        if v["name"] is not None and v["name"] != dirname:
            t.add("name", f"{v['name']!r} differs from the directory name", [dirname])
        v["description"] = t.string("description", default="")
        v["source"] = t.string("source", required=True, choices=("project", "bundled"))
        v["mass_kg"] = t.number("mass_kg", required=True, **pos)
        v["wingspan_m"] = t.number("wingspan_m", required=True, **pos)
        v["engine"] = t.string("engine", required=True, choices=("electric", "piston"))
        t.finish()
    if (t := sec["speeds"]) is not None:
        for key in ("stall_mps", "rotate_mps", "approach_mps", "climb_mps", "cruise_mps", "max_mps"):
            v[key] = t.number(key, required=True, **pos)
        t.finish()
        _check_speeds(t, v)
    if (t := sec["limits"]) is not None:
        v["max_bank_deg"] = t.number("max_bank_deg", required=True, lo=0.0, hi=90.0, lo_open=True,
                                     hi_open=True)
        v["max_load_factor"] = t.number("max_load_factor", required=True, lo=1.0, lo_open=True)
        v["min_load_factor"] = t.number("min_load_factor", required=True, hi=1.0, hi_open=True)
        v["max_roll_rate_dps"] = t.number("max_roll_rate_dps", required=True, **pos)
        v["max_climb_rate_mps"] = t.number("max_climb_rate_mps", required=True, **pos)
        v["ceiling_m"] = t.number("ceiling_m", required=True, **pos)
        v["aerobatic"] = t.boolean("aerobatic", required=True)
        v["climb_rate_alt_m"] = t.number("climb_rate_alt_m", default=0.0, lo=-500.0,
                                         hi=v["ceiling_m"], hi_open=True, why="below ceiling_m")
        v["ceiling_climb_rate_mps"] = t.number(
            "ceiling_climb_rate_mps", default=SERVICE_CEILING_CLIMB_MPS, lo=0.0, lo_open=True,
            hi=v["max_climb_rate_mps"], why="up to max_climb_rate_mps")
        t.finish()
    if (t := sec["trim"]) is not None:
        v["cruise_throttle"] = t.number("cruise_throttle", required=True, lo=0.0, hi=1.0, lo_open=True)
        v["gear_agl_m"] = t.number("gear_agl_m", required=True, lo=0.0)
        t.finish()
    if fuel is not None:
        v["fuel_kg"] = fuel.number("fuel_kg", required=True, **pos)
        v["cruise_fuel_flow_kgph"] = fuel.number("cruise_fuel_flow_kgph", required=True, **pos)
        fuel.finish()
    return v


def _check_speeds(t: Table, v: dict) -> None:
    """stall < rotate, approach, climb;  1.3 stall <= cruise <= max;  climb <= max."""
    stall, vmax = v.get("stall_mps"), v.get("max_mps")
    if stall is not None:
        for key in ("rotate_mps", "approach_mps", "climb_mps"):
            if v.get(key) is not None:
                t.check_range(key, v[key], lo=stall, lo_open=True, hi=vmax, why="above stall_mps")
        if v.get("cruise_mps") is not None:
            t.check_range("cruise_mps", v["cruise_mps"], lo=MIN_AIRSPEED_STALL_RATIO * stall,
                          hi=vmax, why="1.3 x stall_mps .. max_mps")
