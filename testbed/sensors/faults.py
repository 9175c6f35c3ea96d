"""Injected faults: sensor failures the navigator has to notice (issue 13, point 5).

Three kinds, each over a window ``[start_s, start_s + duration_s)`` of the run's time:

``gyro_step``
    a step of ``size`` times the grade's bias instability (default 10) added to one gyro
    axis (``axis`` x, y or z, body FRD).  ``target = "imu"`` (default): in the sensor,
    before saturation and quantization, so every platform sees it (and ``imu_bias.parquet``
    records it); ``target = <platform name>``: in that platform's increments only, after the
    shared compensation (a fault in one calculated platform's channel; the platforms'
    disagreement is then what can find it).
``airspeed_frozen``
    the true-airspeed reading holds the last value before ``start_s``.
``mag_disturbance``
    a field of ``size`` uT (default 20) along body ``axis`` (default y) added to the
    magnetometer: a magnetized payload or a current switched on.

Written as a TOML table (a mission's ``[[faults]]``) or on the command line as
``KIND,key=value,...`` (``testbed run --fault gyro_step,axis=z,start_s=300``), with the same
field names.  A campaign's ``[matrix] faults`` axis takes such strings (``"none"`` for no
fault; several faults in one case joined by ``;``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from testbed.errors import InputError, format_problem

FAULT_KINDS = ("gyro_step", "airspeed_frozen", "mag_disturbance")
AXES = ("x", "y", "z")
#: the default size per kind: gyro_step in multiples of the grade's bias instability,
#: mag_disturbance in uT (airspeed_frozen has none)
DEFAULT_SIZE = {"gyro_step": 10.0, "mag_disturbance": 20.0}
DEFAULT_AXIS = {"gyro_step": "z", "mag_disturbance": "y"}
_FIELDS = ("kind", "start_s", "duration_s", "axis", "size", "target")
#: the longest start or duration [s] a fault may have (a day, as for outages)
MAX_FAULT_S = 86400.0


@dataclass(frozen=True)
class Fault:
    """One injected fault.  start_s, duration_s [s] (inf: to the end of the run); axis: body
    axis; size: see the module (per kind); target: ``imu`` (the sensor) or a platform name
    (``gyro_step`` only)."""
    kind: str
    start_s: float
    duration_s: float = math.inf
    axis: str = ""
    size: float = math.nan
    target: str = "imu"

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    @property
    def axis_index(self) -> int:
        return AXES.index(self.axis)

    def window(self, t_s: np.ndarray) -> np.ndarray:
        """Boolean mask of the times ``t_s`` [s] inside the fault's window."""
        t = np.asarray(t_s, float)
        return (t >= self.start_s) & (t < self.end_s)

    def text(self) -> str:
        """The command-line form, every field spelled out (parses back to this fault)."""
        parts = [self.kind, f"start_s={self.start_s:g}"]
        if math.isfinite(self.duration_s):
            parts.append(f"duration_s={self.duration_s:g}")
        if self.axis:
            parts.append(f"axis={self.axis}")
        if math.isfinite(self.size):
            parts.append(f"size={self.size:g}")
        if self.target != "imu":
            parts.append(f"target={self.target}")
        return ",".join(parts)

    def record(self) -> dict:
        """JSON-ready (strict JSON: an open end is null)."""
        d = asdict(self)
        d["duration_s"] = d["duration_s"] if math.isfinite(d["duration_s"]) else None
        d["size"] = d["size"] if math.isfinite(d["size"]) else None
        return d


def _from_text(text: str) -> dict:
    head, *rest = [s.strip() for s in text.split(",")]
    d = {"kind": head}
    for item in rest:
        if "=" not in item:
            raise ValueError(f"'{item}' is not key=value")
        k, v = item.split("=", 1)
        d[k.strip()] = v.strip()
    return d


def parse_fault(item, source: str = "faults", field: str = "faults[0]",
                platforms: tuple = ()) -> Fault:
    """One fault from a TOML table (dict) or a ``KIND,key=value,...`` string.  ``platforms``:
    the platform names a ``target`` may name besides ``imu`` (empty: any name).  Raises
    InputError naming ``source: field`` and what is allowed."""
    def bad(problem, allowed=None):
        return InputError(format_problem(source, field, problem, allowed))

    if isinstance(item, str):
        try:
            d = _from_text(item)
        except ValueError as e:
            raise bad(f"{e} in '{item}'", "KIND,key=value,... e.g. gyro_step,axis=z,start_s=300")
    elif isinstance(item, dict):
        d = dict(item)
    else:
        raise bad(f"expected a table or a 'KIND,key=value,...' string, got {type(item).__name__}")
    unknown = sorted(set(d) - set(_FIELDS))
    if unknown:
        raise bad(f"unknown key {', '.join(unknown)}", ", ".join(_FIELDS))
    kind = d.get("kind")
    if kind not in FAULT_KINDS:
        raise bad(f"kind {kind!r} is not a fault kind", ", ".join(FAULT_KINDS))

    def number(key, default, lo, hi, lo_open=False):
        v = d.get(key, default)
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise bad(f"{key} {v!r} is not a number")
        if math.isnan(x) or x < lo or x > hi or (lo_open and x == lo):
            rel = "<" if lo_open else "<="
            raise bad(f"{key} {x:g} is out of range", f"{lo:g} {rel} {key} <= {hi:g}")
        return x

    if "start_s" not in d:
        raise bad("start_s is missing (the fault's onset, s)")
    start = number("start_s", 0.0, 0.0, MAX_FAULT_S)
    dur = number("duration_s", math.inf, 0.0, math.inf, lo_open=True)
    axis = str(d.get("axis", DEFAULT_AXIS.get(kind, "")))
    if kind == "airspeed_frozen":
        if "axis" in d or "size" in d:
            raise bad("airspeed_frozen takes no axis or size (the reading holds its last value)")
        size = math.nan
    else:
        if axis not in AXES:
            raise bad(f"axis {axis!r} is not a body axis", ", ".join(AXES))
        size = number("size", DEFAULT_SIZE[kind], -1e6, 1e6)
    target = str(d.get("target", "imu"))
    if target != "imu":
        if kind != "gyro_step":
            raise bad(f"target {target!r}: only a gyro_step can be put into one platform",
                      "imu")
        if platforms and target not in platforms:
            raise bad(f"target {target!r} is not a platform of this run",
                      ", ".join(("imu",) + tuple(platforms)))
    return Fault(kind, start, dur, axis, size, target)


def parse_faults(items, source: str = "faults", platforms: tuple = ()) -> tuple[Fault, ...]:
    """A list of faults (tables or strings; ``"none"`` and empty strings are no fault)."""
    if isinstance(items, (str, dict)):
        items = [items]
    if not isinstance(items, (list, tuple)):
        raise InputError(format_problem(source, None, "expected a list of faults",
                                        "tables or 'KIND,key=value,...' strings"))
    out = []
    for i, it in enumerate(items):
        if isinstance(it, Fault):
            out.append(it)
        elif not (isinstance(it, str) and it.strip() in ("", "none")):
            out.append(parse_fault(it, source, f"faults[{i}]", platforms))
    return tuple(out)


def parse_fault_case(text: str, source: str = "faults", platforms: tuple = ()) -> tuple[Fault, ...]:
    """A campaign axis value: ``"none"`` or faults joined by ``;``."""
    return parse_faults([s for s in str(text).split(";")], source, platforms)


def check_faults(faults, t0_s: float, t_end_s: float, source: str = "faults") -> None:
    """Each fault must start inside the flight [t0_s, t_end_s)."""
    for i, f in enumerate(faults):
        if not t0_s <= f.start_s < t_end_s:
            raise InputError(format_problem(source, f"faults[{i}]",
                                            f"start_s {f.start_s:g} is outside the flight",
                                            f"{t0_s:g} <= start_s < {t_end_s:g}"))


def gyro_steps(faults, gyro_bias_instability_radps: float, target: str = "imu") -> list:
    """[(axis index, rate [rad/s], start_s, end_s)] of the ``gyro_step`` faults on ``target``."""
    return [(f.axis_index, f.size * gyro_bias_instability_radps, f.start_s, f.end_s)
            for f in faults if f.kind == "gyro_step" and f.target == target]


def add_gyro_steps(t_s: np.ndarray, rate_b_radps: np.ndarray, steps) -> None:
    """Add ``steps`` (:func:`gyro_steps`) in place to ``rate_b_radps`` (n, 3) at times ``t_s``."""
    for ax, rate, t0, t1 in steps:
        rate_b_radps[(t_s >= t0) & (t_s < t1), ax] += rate


def apply_stream_faults(streams: dict, faults) -> list[dict]:
    """The airspeed and magnetometer faults, in place on ``streams`` (DataFrames
    ``airspeed``: tas_mps, ``mag``: mx/my/mz_uT).  Returns one record per fault applied, with
    the samples it touched.  A stream the run does not have is an error naming the fault."""
    recs = []
    for i, f in enumerate(faults):
        if f.kind == "airspeed_frozen":
            df = streams.get("airspeed")
            if df is None:
                raise InputError(format_problem("faults", f"faults[{i}]",
                                                "airspeed_frozen: the run has no airspeed stream"))
            t = df["t_s"].to_numpy()
            w = f.window(t)
            tas = df["tas_mps"].to_numpy().copy()
            if w.any():
                # the last reading before the onset (none: the window's first)
                held = t < f.start_s
                tas[w] = tas[np.flatnonzero(held)[-1]] if held.any() else tas[np.argmax(w)]
            df["tas_mps"] = tas
        elif f.kind == "mag_disturbance":
            df = streams.get("mag")
            if df is None:
                raise InputError(format_problem("faults", f"faults[{i}]",
                                                "mag_disturbance: the run has no magnetometer "
                                                "(testbed run --mag)"))
            w = f.window(df["t_s"].to_numpy())
            col = f"m{f.axis}_uT"
            m = df[col].to_numpy().copy()
            m[w] += f.size
            df[col] = m
        else:
            continue
        recs.append({**f.record(), "samples": int(w.sum())})
    return recs
