"""GNSS receiver model: truth -> position/velocity fixes of the antenna, with their own time tags.

Epochs lie on the grid ``t_k = t0 + k / rate_hz`` from the first truth time; truth is
interpolated linearly in time (lat, lon, alt, NED velocity, body rates; attitude by
normalized linear quaternion interpolation).  The fix is of the antenna at
``lever_arm_b_m`` (FRD, from the IMU/CG the truth refers to)::

    r_ant^n = r^n + C_nb l + e_white + e_gm + e_glitch
    v_ant^n = v^n + C_nb (w_nb^b x l) + e_vel,   w_nb^b = w_ib^b - C_bn (w_ie^n + w_en^n)

NED offsets become lat/lon/alt with the radii of curvature at the epoch (first order:
< 2 mm for a 100 m offset).  ``e_white`` is white per axis, ``e_gm`` a first-order
Gauss-Markov process per axis, exactly discretized and started stationary::

    x_0 = s w_0,   x_{k+1} = exp(-dt/tau) x_k + s sqrt(1 - exp(-2 dt/tau)) w_{k+1}

Timing: ``t_s`` is the measurement epoch (the instant the fix is valid for);
``t_avail_s = t_s + latency_s`` is when the receiver delivers it.

No fix (scheduled ``outages`` [start, start + duration) and optional random ones): the
row is present with ``fix_type`` 0, ``num_sats`` 0..3 and NaN position, velocity, DOPs and
sigmas (rows are never dropped, so the stream keeps its fixed rate).  Glitches are
position jumps N(0, glitch_sigma_m^2) per NED axis held for ``glitch_duration_s``
(``glitch`` True); the receiver's reported sigmas do not know about them.

Satellites, DOP and reported sigma: ``num_sats`` = nominal + a Gauss-Markov wander
(rounded, 4..40); ``hdop = hdop_nominal sqrt(num_sats_nominal / num_sats)`` (DOP ~ 1/sqrt N),
likewise vdop; the reported 1-sigma is the model's per-axis sigma
sqrt(white^2 + gm^2) scaled by hdop (N, E) or vdop (D) over its nominal.  The true error
statistics are the spec's, independent of DOP.

Randomness: one child generator per error source, seeded from ``rng`` in a fixed order,
with draw sizes that depend only on the epoch count, so switching one source off
(sigma 0) leaves every other source's realization unchanged.  The helpers
(:func:`epochs_s`, :func:`truth_columns_at`, :func:`quat_at`, :func:`gauss_markov`,
:func:`child_rngs`), shared by the baro, airspeed and magnetometer models, live in
:mod:`testbed.sensors._common` (still importable from here).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed import earth
from testbed.errors import InputError, format_problem
from testbed.io.schema import GNSS_MODEL_COLS as GNSS_COLS  # noqa: F401 (re-exported)
from testbed.io.schema import RATE_COLS
from testbed.rotations import dcm_from_quat
from testbed.sensors._common import child_rngs, epochs_s, gauss_markov, quat_at, truth_columns_at
from testbed.tomlcheck import Problems, Table, is_finite, is_number, show

#: fix_type codes (MAVLink GPS_FIX_TYPE numbering from 2 up; 0 here = no fix of any kind).
FIX_NONE, FIX_2D, FIX_3D, FIX_DGNSS, FIX_RTK_FLOAT, FIX_RTK_FIXED = 0, 2, 3, 4, 5, 6
_STREAMS = ("white", "gm", "vel", "sats", "nofix_sats", "outages", "glitches")
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class GnssSpec:
    """GNSS receiver figures, SI.  Sigmas are 1-sigma per axis (N, E, D); defaults = "sbas"."""
    rate_hz: float = 5.0                              # epoch rate, 1..10 Hz
    pos_white_sigma_m: Vec3 = (1.4, 1.4, 2.5)         # white position error
    pos_gm_sigma_m: Vec3 = (0.5, 0.5, 1.0)            # Gauss-Markov position error, stationary sigma
    pos_gm_tau_s: float = 300.0                       # its correlation time
    vel_sigma_mps: Vec3 = (0.05, 0.05, 0.08)          # white velocity error
    latency_s: float = 0.11                           # t_avail_s - t_s
    lever_arm_b_m: Vec3 = (0.0, 0.0, 0.0)             # antenna from the IMU/CG, body FRD
    fix_type: int = FIX_DGNSS                         # nominal fix type while tracking
    num_sats: int = 14                                # nominal satellites used
    num_sats_sigma: float = 1.5                       # Gauss-Markov wander of num_sats
    num_sats_tau_s: float = 600.0
    hdop: float = 0.9                                 # nominal HDOP at num_sats
    vdop: float = 1.4                                 # nominal VDOP at num_sats
    outage_rate_per_h: float = 0.0                    # random outages (Poisson), per hour
    outage_mean_s: float = 10.0                       # their mean duration (exponential)
    glitch_rate_per_h: float = 0.0                    # position glitches (Poisson), per hour
    glitch_sigma_m: float = 10.0                      # jump, 1-sigma per NED axis
    glitch_duration_s: float = 5.0                    # how long each jump is held

    def __post_init__(self):
        for f in ("pos_white_sigma_m", "pos_gm_sigma_m", "vel_sigma_mps", "lever_arm_b_m"):
            object.__setattr__(self, f, tuple(float(x) for x in getattr(self, f)))

    @classmethod
    def from_dict(cls, d: dict, source: str = "gnss") -> "GnssSpec":
        """Validated spec from a parsed table.  ``preset`` (a :data:`GNSS_SPECS` name, default
        "sbas") gives the values of the keys left out.  Three-axis sigmas take a number (all
        axes), ``[horizontal, vertical]`` or ``[N, E, D]``; ``lever_arm_b_m`` is ``[x, y, z]``.
        Raises InputError, one "SOURCE: FIELD: PROBLEM (allowed: ...)" line per problem."""
        if not isinstance(d, dict):
            raise InputError(format_problem(source, None, f"expected a table, got {show(d)}"))
        problems = Problems(source)
        t = Table(d, "", problems)
        base = GNSS_SPECS.get(t.string("preset", default="sbas", choices=list(GNSS_SPECS),
                                       noun="GNSS preset") or "sbas")
        num = lambda k, **kw: t.number(k, default=getattr(base, k), **kw)  # noqa: E731
        vec = lambda k, **kw: _vec3(t, k, getattr(base, k), **kw)  # noqa: E731
        kw = dict(
            rate_hz=num("rate_hz", lo=1.0, hi=10.0),
            pos_white_sigma_m=vec("pos_white_sigma_m", lo=0.0, hi=100.0),
            pos_gm_sigma_m=vec("pos_gm_sigma_m", lo=0.0, hi=100.0),
            pos_gm_tau_s=num("pos_gm_tau_s", lo=0.0, hi=1e6, lo_open=True),
            vel_sigma_mps=vec("vel_sigma_mps", lo=0.0, hi=10.0),
            latency_s=num("latency_s", lo=0.0, hi=2.0),
            lever_arm_b_m=vec("lever_arm_b_m", lo=-50.0, hi=50.0, hv=False),
            fix_type=t.integer("fix_type", default=base.fix_type, lo=FIX_2D, hi=FIX_RTK_FIXED,
                               why="2 2D, 3 3D, 4 DGNSS/SBAS, 5 RTK float, 6 RTK fixed"),
            num_sats=t.integer("num_sats", default=base.num_sats, lo=4, hi=40),
            num_sats_sigma=num("num_sats_sigma", lo=0.0, hi=10.0),
            num_sats_tau_s=num("num_sats_tau_s", lo=0.0, hi=1e6, lo_open=True),
            hdop=num("hdop", lo=0.3, hi=20.0),
            vdop=num("vdop", lo=0.3, hi=20.0),
            outage_rate_per_h=num("outage_rate_per_h", lo=0.0, hi=3600.0),
            outage_mean_s=num("outage_mean_s", lo=0.0, hi=3600.0, lo_open=True),
            glitch_rate_per_h=num("glitch_rate_per_h", lo=0.0, hi=3600.0),
            glitch_sigma_m=num("glitch_sigma_m", lo=0.0, hi=1e4),
            glitch_duration_s=num("glitch_duration_s", lo=0.0, hi=3600.0, lo_open=True),
        )
        t.finish()
        if len(problems):
            raise InputError(problems.lines)
        return cls(**kw)


# Named receivers.  Datasheet accuracies are CEP (50 % horizontal radius); for a circular
# Gaussian with per-axis sigma s, CEP = 1.1774 s.  Open-sky figures; vertical ~1.6-2x
# horizontal (VDOP/HDOP of a typical sky).  Latency 0.11 s: PX4's EKF2_GPS_DELAY default
# (u-blox receivers deliver a fix ~0.1 s after its epoch; ArduPilot assumes 0.12-0.22 s).
# Velocity 0.05 m/s: u-blox M8 and F9 data sheets, "velocity accuracy 0.05 m/s (50 % @ 30 m/s)".
GNSS_SPECS: dict[str, GnssSpec] = {
    # u-blox NEO-M8 data sheet (UBX-15031086): SBAS 2.0 m CEP; ZED-F9P data sheet
    # (UBX-17051259): SBAS 1.0 m CEP.  Per axis sqrt(1.4^2 + 0.5^2) = 1.49 m -> 1.75 m CEP,
    # between the two; the 0.5 m / 300 s Gauss-Markov part is the slowly varying residual
    # ionosphere/ephemeris error left after SBAS corrections.  5 Hz, 14 satellites.
    "sbas": GnssSpec(),
    # Standalone (no corrections): NEO-M8 "GPS 2.5 m CEP" (24 h static, open sky); in flight
    # standalone errors are larger and strongly correlated: 2.5 m white + 1.5 m / 600 s
    # Gauss-Markov (per axis 2.9 m, 3.4 m CEP, a conservative airborne figure).  1 Hz (the
    # M8 default rate), 3D fix, 10 satellites.
    "single": GnssSpec(rate_hz=1.0, pos_white_sigma_m=(2.5, 2.5, 4.0),
                       pos_gm_sigma_m=(1.5, 1.5, 3.0), pos_gm_tau_s=600.0, fix_type=FIX_3D,
                       num_sats=10, hdop=1.2, vdop=1.8),
    # RTK fixed: ZED-F9P data sheet "RTK 0.01 m + 1 ppm CEP" horizontal, "0.01 m + 1 ppm R50"
    # vertical; with a 10 km baseline 0.02 m CEP -> per axis 0.017 m: 0.01 m white + 0.015 m /
    # 60 s Gauss-Markov (multipath-like) = 0.018 m horizontal, 0.032 m vertical.  5 Hz (the
    # F9P does up to 20 Hz in RTK), RTK fixed, 28 satellites (multi-band, four constellations).
    "rtk": GnssSpec(pos_white_sigma_m=(0.01, 0.01, 0.02), pos_gm_sigma_m=(0.015, 0.015, 0.025),
                    pos_gm_tau_s=60.0, fix_type=FIX_RTK_FIXED, num_sats=28, hdop=0.5, vdop=0.8),
}


def _vec3(t: Table, key: str, default, lo: float, hi: float, hv: bool = True):
    """A 3-vector field: a number (all axes), [h, v] (N = E = h, D = v; if ``hv``) or [x, y, z]."""
    if not t.has(key):
        return tuple(default)
    v = t.raw[key]
    shapes = "a number, [horizontal, vertical] or [N, E, D]" if hv else "[x, y, z]"
    if hv and is_number(v):
        items = [v]
    elif isinstance(v, list) and len(v) in ((2, 3) if hv else (3,)):
        items = v
    else:
        t.add(key, f"expected {shapes}, got {show(v)}")
        return None
    out = []
    for i, x in enumerate(items):
        name = key if not isinstance(v, list) else f"{key}[{i}]"
        if not is_finite(x):
            t.add(name, f"expected a number, got {show(x)}")
            return None
        if t.check_range(name, float(x), lo, hi) is None:
            return None
        out.append(float(x))
    return tuple(out * 3 if len(out) == 1 else [out[0], out[0], out[1]] if len(out) == 2 else out)


#: Longest outage and latest outage start, s: beyond any flight the testbed flies (a
#: mission plans at most testbed.flight._segments.MAX_MISSION_S); catches unit typos.
MAX_OUTAGE_S = 86400.0


def parse_outages(items, source: str = "outages") -> tuple[tuple[float, float], ...]:
    """Scheduled outages from a mission or the CLI: ``[[start_s, duration_s], ...]`` or
    ``["START:DURATION", ...]`` strings, s: finite, 0 <= start_s <= MAX_OUTAGE_S,
    0 < duration_s <= MAX_OUTAGE_S.  Raises InputError naming the bad entry.  Against a
    flight: :func:`check_outages`."""
    problems = Problems(source)
    out = []
    if not isinstance(items, (list, tuple)):
        raise InputError(format_problem(source, None, f"expected a list of [start_s, duration_s], "
                                        f"got {show(items)}"))
    for i, it in enumerate(items):
        field = f"outages[{i}]"
        if isinstance(it, np.ndarray):
            it = it.tolist()
        given = it
        if isinstance(it, str):
            try:
                it = [float(x) for x in it.split(":")]
            except ValueError:
                it = None
        if not isinstance(it, (list, tuple)) or len(it) != 2 or not all(is_finite(x) for x in it):
            problems.add(field, f"expected [start_s, duration_s] or 'START:DURATION', got {show(given)}")
        elif not 0 <= it[0] <= MAX_OUTAGE_S:
            problems.add(field, f"start {it[0]:g} s is out of range", f"0 <= start_s <= {MAX_OUTAGE_S:g}")
        elif not 0 < it[1] <= MAX_OUTAGE_S:
            problems.add(field, f"duration {it[1]:g} s is out of range", f"0 < duration_s <= {MAX_OUTAGE_S:g}")
        else:
            out.append((float(it[0]), float(it[1])))
    if len(problems):
        raise InputError(problems.lines)
    return tuple(out)


def check_outages(outages, t0_s: float, t_end_s: float, source: str = "outages") -> tuple:
    """``outages`` ((start_s, duration_s) pairs, s) checked against a flight from ``t0_s`` to
    ``t_end_s``: each must start before the flight ends, and together they must leave some of
    it with fixes (an outage over the whole flight leaves the navigator nothing to align on).
    Returns them as a tuple; raises InputError naming the outage (``SOURCE: outages[i]``)."""
    problems = Problems(source)
    outs = [(float(a), float(d)) for a, d in outages]
    for i, (a, d) in enumerate(outs):
        if a >= t_end_s:
            problems.add(f"outages[{i}]", f"{a:g}:{d:g} starts after the flight ends at {t_end_s:g} s",
                         f"start_s < {t_end_s:g}")
    # the union of the outages: does it cover [t0_s, t_end_s]?
    reach, covering = t0_s, []
    for i, (a, d) in sorted(enumerate(outs), key=lambda x: x[1][0]):
        if a > reach:
            break
        if a + d > reach:
            reach = a + d
            covering.append(i)
        if reach >= t_end_s:
            names = ", ".join(f"outages[{j}] {outs[j][0]:g}:{outs[j][1]:g}" for j in sorted(covering))
            problems.add(None, f"{names} cover{'s' if len(covering) == 1 else ''} the whole flight "
                               f"({t0_s:g} to {t_end_s:g} s): no GNSS fix at all",
                         "outages that leave part of the flight with fixes")
            break
    if len(problems):
        raise InputError(problems.lines)
    return tuple(outs)


def simulate_gnss(truth: pd.DataFrame, spec: GnssSpec, rng: np.random.Generator,
                  outages=()) -> pd.DataFrame:
    """GNSS fixes (columns :data:`GNSS_COLS`) of the antenna, one row per epoch.

    ``outages``: scheduled (start_s, duration_s) no-fix intervals [start, start + duration),
    see :func:`parse_outages`.  ``df.attrs`` holds what was drawn: ``outages`` (all applied,
    sorted [start_s, duration_s]), ``glitches`` ([start_s, duration_s, dn_m, de_m, dd_m]).
    """
    outages = parse_outages(list(outages))
    s = child_rngs(rng, _STREAMS)
    te = epochs_s(truth, spec.rate_hz)
    n, dt = len(te), 1.0 / spec.rate_hz
    t0, span = te[0], float(truth["t_s"].iloc[-1] - truth["t_s"].iloc[0])
    lat, alt, vn, ve, vd = truth_columns_at(truth, te, ["lat_rad", "alt_m", "vn_mps", "ve_mps", "vd_mps"]).T
    lon = np.interp(te, truth["t_s"].to_numpy(float), np.unwrap(truth["lon_rad"].to_numpy(float)))
    v_n = np.stack([vn, ve, vd], axis=1)
    lever = np.asarray(spec.lever_arm_b_m)
    dr_n, dv_n = np.zeros((n, 3)), np.zeros((n, 3))
    if np.any(lever != 0.0):
        C_nb = dcm_from_quat(quat_at(truth, te))
        w_in_n = earth.earth_rate_n(lat) + earth.transport_rate_n(lat, alt, vn, ve)
        w_nb_b = truth_columns_at(truth, te, RATE_COLS) - np.einsum("kji,kj->ki", C_nb, w_in_n)
        dr_n = C_nb @ lever
        dv_n = np.einsum("kij,kj->ki", C_nb, np.cross(w_nb_b, lever))

    white = s["white"].standard_normal((n, 3)) * np.asarray(spec.pos_white_sigma_m)
    gm = gauss_markov(s["gm"], n, dt, spec.pos_gm_sigma_m, spec.pos_gm_tau_s)
    e_vel = s["vel"].standard_normal((n, 3)) * np.asarray(spec.vel_sigma_mps)

    rg = s["glitches"]
    k = rg.poisson(spec.glitch_rate_per_h / 3600.0 * span)
    g_start = np.sort(t0 + rg.uniform(0.0, span, k))
    g_off = rg.standard_normal((k, 3)) * spec.glitch_sigma_m
    jump, glitch = np.zeros((n, 3)), np.zeros(n, bool)
    for ts, off in zip(g_start, g_off):
        m = (te >= ts) & (te < ts + spec.glitch_duration_s)
        jump[m] += off
        glitch |= m

    ro = s["outages"]
    k = ro.poisson(spec.outage_rate_per_h / 3600.0 * span)
    o_start = t0 + ro.uniform(0.0, span, k)
    o_dur = ro.exponential(spec.outage_mean_s, k)
    all_out = sorted(list(outages) + list(zip(o_start.tolist(), o_dur.tolist())))
    nofix = np.zeros(n, bool)
    for ts, d in all_out:
        nofix |= (te >= ts) & (te < ts + d)

    err = dr_n + white + gm + jump
    R_N, R_E = earth.radii(lat)
    lat_m = lat + err[:, 0] / (R_N + alt)
    lon_m = lon + err[:, 1] / ((R_E + alt) * np.cos(lat))
    lon_m = (lon_m + np.pi) % (2.0 * np.pi) - np.pi
    alt_m = alt - err[:, 2]
    vel = v_n + dv_n + e_vel

    wander = gauss_markov(s["sats"], n, dt, spec.num_sats_sigma, spec.num_sats_tau_s)[:, 0]
    sats = np.clip(np.rint(spec.num_sats + wander), 4, 40)
    ratio = np.sqrt(spec.num_sats / sats)
    hdop, vdop = np.round(spec.hdop * ratio, 2), np.round(spec.vdop * ratio, 2)
    model = np.hypot(np.asarray(spec.pos_white_sigma_m), np.asarray(spec.pos_gm_sigma_m))
    sig = model * np.stack([hdop / spec.hdop, hdop / spec.hdop, vdop / spec.vdop], axis=1)
    nofix_sats = s["nofix_sats"].integers(0, 4, n)

    nan = np.where(nofix, np.nan, 1.0)
    df = pd.DataFrame({
        "t_s": te, "t_avail_s": te + spec.latency_s,
        "lat_rad": lat_m * nan, "lon_rad": lon_m * nan, "alt_m": alt_m * nan,
        "vn_mps": vel[:, 0] * nan, "ve_mps": vel[:, 1] * nan, "vd_mps": vel[:, 2] * nan,
        "fix_type": np.where(nofix, FIX_NONE, spec.fix_type).astype(np.uint8),
        "num_sats": np.where(nofix, nofix_sats, sats).astype(np.uint8),
        "hdop": hdop * nan, "vdop": vdop * nan,
        "sigma_n_m": sig[:, 0] * nan, "sigma_e_m": sig[:, 1] * nan, "sigma_d_m": sig[:, 2] * nan,
        "glitch": glitch & ~nofix,
    })
    df.attrs = {"sensor": "gnss", "spec": dataclasses.asdict(spec),
                "outages": [[float(a), float(b)] for a, b in all_out],
                "glitches": [[float(a), spec.glitch_duration_s, *map(float, o)]
                             for a, o in zip(g_start, g_off)]}
    return df
