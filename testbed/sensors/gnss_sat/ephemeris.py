"""Broadcast ephemerides: RINEX 3 navigation files and the interface-control orbit equations.

Satellite position, velocity and clock of GPS (IS-GPS-200, section 20.3.3.4.3, Table 20-IV:
Kepler orbit with the six harmonic corrections, the secular node and inclination rates;
20.3.3.3.3.1: the clock polynomial, the relativistic term ``F e sqrt(A) sin E`` and the L1
group delay ``T_GD``) and Galileo (OS SIS ICD, section 5.1.1: the same orbit model with its
own GM; 5.1.4-5.1.5: clock, relativistic term, ``BGD(E1,E5b)`` for an E1 single-frequency
user).  Velocities and clock drifts are the analytic time derivatives of the same formulas.

Time: every time here is GPS time in seconds since the start of a *reference week*
``ref_week`` of the :class:`NavData` (``t = (week - ref_week) * 604800 + sow``), so values stay
below ~1e6 s and keep 1e-10 s resolution (GPS seconds since 1980 in float64 would round to
2.4e-7 s: 71 m of range).  Galileo System Time is taken equal to GPS time (the GGTO, a few
ns, is not modelled).

Positions are ECEF (WGS-84 / GTRF, not distinguished) at the instant asked for; the Earth's
rotation during the signal's flight is applied by :func:`rotate_earth` (see
:mod:`testbed.sensors.gnss_sat.signals`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# the speed of light (IS-GPS-200 and Galileo ICD) and the WGS-84 Earth rotation rate
# (IS-GPS-200 20.3.3.4.3) live in earth, where the kernels take them too
from testbed.earth import C_MPS, OMEGA_E_RADPS
from testbed.errors import InputError, format_problem

WEEK_S = 604800.0
HALF_WEEK_S = 302400.0

#: per system: GM [m^3/s^2], relativistic constant F [s/m^0.5], carrier frequency [Hz]
SYSTEMS = {
    "G": {"name": "GPS", "mu": 3.986005e14, "F": -4.442807633e-10, "freq_hz": 1575.42e6},
    "E": {"name": "Galileo", "mu": 3.986004418e14, "F": -4.442807309e-10, "freq_hz": 1575.42e6},
}

#: the fields of one ephemeris record, in RINEX 3 order (the 29 numbers after the epoch)
FIELDS = ("af0", "af1", "af2",
          "iode", "crs", "delta_n", "m0",
          "cuc", "e", "cus", "sqrt_a",
          "toe", "cic", "omega0", "cis",
          "i0", "crc", "omega", "omega_dot",
          "idot", "codes", "week", "l2p",
          "accuracy", "health", "tgd", "iodc",
          "tx_time", "fit_h")
#: Galileo names for the same slots (RINEX 3.04 table A8): data sources, SISA, BGDs
GAL_ALIAS = {"codes": "data_sources", "l2p": "spare", "accuracy": "sisa", "tgd": "bgd_e5a",
             "iodc": "bgd_e5b"}


@dataclass
class NavData:
    """Broadcast ephemerides of a navigation file, one array entry per record.

    ``sat`` ("G01", "E11", ...); ``toc`` [s] (clock reference, from the record's epoch) and
    the :data:`FIELDS` as float arrays; ``t_toe`` [s] is ``toe`` on the reference-week time
    axis.  ``ion_alpha`` / ``ion_beta``: Klobuchar coefficients (GPSA, GPSB; s, s/sc, ...).
    ``source``: the file read."""
    ref_week: int
    sat: np.ndarray
    toc: np.ndarray
    values: dict
    ion_alpha: tuple = (0.0, 0.0, 0.0, 0.0)
    ion_beta: tuple = (0.0, 0.0, 0.0, 0.0)
    source: str = ""
    header_lines: list = field(default_factory=list)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.values[key]

    @property
    def t_toe(self) -> np.ndarray:
        return (self.values["week"] - self.ref_week) * WEEK_S + self.values["toe"]

    @property
    def satellites(self) -> list[str]:
        """Distinct satellites, sorted (GPS first, then Galileo, by number)."""
        return sorted(set(self.sat.tolist()), key=lambda s: ("GE".index(s[0]), int(s[1:])))

    def subset(self, mask) -> "NavData":
        m = np.asarray(mask, bool)
        return NavData(self.ref_week, self.sat[m], self.toc[m], {k: v[m] for k, v in self.values.items()},
                       self.ion_alpha, self.ion_beta, self.source, self.header_lines)

    def span_s(self) -> tuple[float, float]:
        """(earliest, latest) time [s, reference-week axis] some record is valid for: every
        toe +- half its fit interval (4 h when the file says 0)."""
        half = 0.5 * 3600.0 * np.where(self.values["fit_h"] > 0, self.values["fit_h"], 4.0)
        return float(np.min(self.t_toe - half)), float(np.max(self.t_toe + half))


# ---------------------------------------------------------------------------- RINEX 3 reading
def _num(text: str) -> float:
    text = text.strip().replace("D", "E").replace("d", "e")
    return float(text) if text else 0.0


def _gps_seconds(y, mo, d, h, mi, s) -> tuple[int, float]:
    """(GPS week, seconds of week) of a calendar epoch in GPS time."""
    import datetime as _dt
    days = (_dt.date(y, mo, d) - _dt.date(1980, 1, 6)).days
    return days // 7, (days % 7) * 86400.0 + h * 3600.0 + mi * 60.0 + s


def gps_calendar(week: int, sow_s: float) -> tuple[int, int, int, int, int, float]:
    """(year, month, day, hour, minute, second) of a GPS (week, seconds of week) in GPS time."""
    import datetime as _dt
    day, rest = divmod(float(sow_s), 86400.0)
    date = _dt.date(1980, 1, 6) + _dt.timedelta(days=int(week) * 7 + int(day))
    h, rest = divmod(rest, 3600.0)
    mi, s = divmod(rest, 60.0)
    return date.year, date.month, date.day, int(h), int(mi), s


def read_rinex_nav(path: str | os.PathLike, systems: str = "GE") -> NavData:
    """GPS and Galileo records (of ``systems``) of a RINEX 3 navigation file.

    Records of other systems are skipped; Galileo keeps only I/NAV records (data sources bit 0)
    whose clock is for E1/E5b, the pair an E1 user needs.  Raises InputError naming the file
    and line for a file that is not RINEX 3 navigation data or a record that does not parse."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(format_problem(path, None, f"cannot read a RINEX navigation file: {e}")) from None
    if not lines or not lines[0][:9].strip().startswith("3") or "N" not in lines[0][20:21]:
        raise InputError(format_problem(path, "line 1", "not a RINEX 3 navigation file "
                                        "(allowed: 'RINEX VERSION / TYPE' 3.xx, type N)"))
    alpha, beta, header, i = (0.0,) * 4, (0.0,) * 4, [], 0
    for i, ln in enumerate(lines):
        header.append(ln)
        label = ln[60:].strip()
        if label == "IONOSPHERIC CORR" and ln[:4] in ("GPSA", "GPSB"):
            vals = tuple(_num(ln[5 + 12 * k:17 + 12 * k]) for k in range(4))
            alpha, beta = (vals, beta) if ln[:4] == "GPSA" else (alpha, vals)
        if label == "END OF HEADER":
            break
    else:
        raise InputError(format_problem(path, None, "no END OF HEADER line"))
    sats, tocs, rows, weeks = [], [], [], []
    nlines = {"G": 7, "E": 7, "R": 3, "S": 3, "C": 7, "J": 7, "I": 7}
    k = i + 1
    while k < len(lines):
        ln = lines[k]
        if not ln.strip():
            k += 1
            continue
        sysid = ln[0]
        extra = nlines.get(sysid)
        if extra is None:
            raise InputError(format_problem(path, f"line {k + 1}", f"unknown satellite system {sysid!r}",
                                            "G, R, E, C, J, I, S records"))
        block = lines[k:k + 1 + extra]
        k += 1 + extra
        if sysid not in systems:
            continue
        try:
            y, mo, d, h, mi, s = (int(ln[4:8]), int(ln[9:11]), int(ln[12:14]), int(ln[15:17]),
                                  int(ln[18:20]), int(ln[21:23]))
            vals = [_num(ln[23 + 19 * j:42 + 19 * j]) for j in range(3)]
            for b in block[1:]:
                b = b.ljust(80)
                vals += [_num(b[4 + 19 * j:23 + 19 * j]) for j in range(4)]
        except (ValueError, IndexError):
            raise InputError(format_problem(path, f"line {k - extra}", "an ephemeris record that does "
                                            "not parse as RINEX 3 (A1,I2,1X,I4,5(1X,I2),3D19.12 "
                                            "then 4X,4D19.12 lines)")) from None
        vals = (vals + [0.0] * len(FIELDS))[:len(FIELDS)]
        if sysid == "E" and not int(vals[FIELDS.index("codes")]) & 1:
            continue                                      # F/NAV: clock for E1/E5a
        week, sow = _gps_seconds(y, mo, d, h, mi, s)
        sats.append(f"{sysid}{int(ln[1:3]):02d}")
        tocs.append((week, sow))
        rows.append(vals)
        weeks.append(vals[FIELDS.index("week")])
    if not rows:
        raise InputError(format_problem(path, None, f"no {'/'.join(SYSTEMS[s]['name'] for s in systems)} "
                                        "ephemeris records"))
    arr = np.asarray(rows, float)
    ref_week = int(min(w for w, _ in tocs))
    toc = np.array([(w - ref_week) * WEEK_S + s for w, s in tocs])
    values = {f: arr[:, j] for j, f in enumerate(FIELDS)}
    return NavData(ref_week, np.array(sats), toc, values, alpha, beta, str(path), header)


# ---------------------------------------------------------------------------- RINEX 3 writing
def _d19(x: float) -> str:
    s = f"{float(x):19.12E}"
    return s if len(s) == 19 else f"{float(x):18.11E}".rjust(19)


def format_nav_record(sat: str, toc_week: int, toc_sow: float, vals) -> list[str]:
    """The 8 lines of one GPS/Galileo ephemeris record (``vals`` in :data:`FIELDS` order)."""
    y, mo, d, h, mi, s = gps_calendar(toc_week, toc_sow)
    out = [f"{sat} {y:4d} {mo:02d} {d:02d} {h:02d} {mi:02d} {int(round(s)):02d}"
           + "".join(_d19(v) for v in vals[:3])]
    rest = list(vals[3:])
    for j in range(0, len(rest), 4):
        out.append("    " + "".join(_d19(v) for v in rest[j:j + 4]))
    return out


def nav_header(alpha, beta, comment: list[str] = (), leap_s: int = 18) -> list[str]:
    """Header lines of a mixed (GPS + Galileo) RINEX 3.04 navigation file."""
    def lab(text, label):
        return f"{text:<60}{label}"
    lines = [lab(f"{'3.04':>9}{'':11}{'N: GNSS NAV DATA':<20}{'M: MIXED':<20}", "RINEX VERSION / TYPE"),
             lab(f"{'testbed':<20}{'testbed':<20}{'':20}", "PGM / RUN BY / DATE")]
    lines += [lab(c[:60], "COMMENT") for c in comment]
    lines.append(lab("GPSA " + "".join(f"{v:12.4E}" for v in alpha), "IONOSPHERIC CORR"))
    lines.append(lab("GPSB " + "".join(f"{v:12.4E}" for v in beta), "IONOSPHERIC CORR"))
    lines.append(lab(f"{leap_s:6d}", "LEAP SECONDS"))
    lines.append(lab("", "END OF HEADER"))
    return lines


def write_rinex_nav(path: str | os.PathLike, nav: NavData, mask=None, comment: list[str] = ()) -> Path:
    """Write the records of ``nav`` (those of ``mask``) as a RINEX 3.04 navigation file."""
    from testbed.io.rundir import atomic_output
    m = np.ones(len(nav.sat), bool) if mask is None else np.asarray(mask, bool)
    lines = nav_header(nav.ion_alpha, nav.ion_beta, list(comment))
    order = sorted(np.flatnonzero(m), key=lambda j: (nav.toc[j], "GE".index(nav.sat[j][0]), nav.sat[j]))
    for j in order:
        week, sow = divmod(float(nav.toc[j]), WEEK_S)
        lines += format_nav_record(str(nav.sat[j]), nav.ref_week + int(week), sow,
                                   [nav.values[f][j] for f in FIELDS])
    path = Path(path)
    with atomic_output(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------- orbit and clock
def select(nav: NavData, sats, t_s) -> np.ndarray:
    """Index of the record to use for each (satellite, time): the record of that satellite
    with the nearest toe (-1: the satellite has no record).  ``sats`` (m,), ``t_s`` (...): the
    result has shape t_s.shape + (m,)."""
    t = np.asarray(t_s, float)
    out = np.full(t.shape + (len(sats),), -1, dtype=np.int64)
    toe = nav.t_toe
    for j, s in enumerate(sats):
        idx = np.flatnonzero(nav.sat == s)
        if idx.size == 0:
            continue
        idx = idx[np.argsort(toe[idx])]
        te = toe[idx]
        mid = 0.5 * (te[1:] + te[:-1])
        out[..., j] = idx[np.searchsorted(mid, t)]
    return out


def _kepler(M, e, n_iter: int = 8):
    """Eccentric anomaly from the mean anomaly (Newton, from E = M; e < 0.03 needs 3-4)."""
    E = M.copy()
    for _ in range(n_iter):
        E = E - (E - e * np.sin(E) - M) / (1.0 - e * np.cos(E))
    return E


@dataclass
class SatState:
    """Satellite states at the asked instants (arrays of the query's shape): ECEF position
    ``pos_m`` (..., 3) and velocity ``vel_mps`` (..., 3); clock offset ``clock_s`` (the
    broadcast satellite clock correction dt_sv, relativistic term and group delay included:
    GPS time = SV time - dt_sv) and drift ``clock_drift_sps`` [s/s]; ``rel_s`` the relativistic
    term alone; ``valid`` (a record exists and is within its fit interval, healthy)."""
    pos_m: np.ndarray
    vel_mps: np.ndarray
    clock_s: np.ndarray
    clock_drift_sps: np.ndarray
    rel_s: np.ndarray
    valid: np.ndarray


def sat_state(nav: NavData, rec, t_s) -> SatState:
    """Position, velocity and clock of the satellites of records ``rec`` (indices from
    :func:`select`, any shape; -1 gives NaN) at GPS times ``t_s`` [s, reference-week axis;
    broadcast against ``rec``] -- the time of *transmission* for ranging."""
    rec, t = np.broadcast_arrays(np.asarray(rec), np.asarray(t_s, float))
    ok = rec >= 0
    r = np.where(ok, rec, 0)
    v = {k: a[r] for k, a in nav.values.items()}
    is_gal = np.char.startswith(nav.sat[r].astype(str), "E")
    mu = np.where(is_gal, SYSTEMS["E"]["mu"], SYSTEMS["G"]["mu"])
    F = np.where(is_gal, SYSTEMS["E"]["F"], SYSTEMS["G"]["F"])

    A = v["sqrt_a"] ** 2
    n = np.sqrt(mu / A**3) + v["delta_n"]
    tk = t - nav.t_toe[r]
    M = v["m0"] + n * tk
    e = v["e"]
    E = _kepler(M, e)
    sE, cE = np.sin(E), np.cos(E)
    den = 1.0 - e * cE
    nu = np.arctan2(np.sqrt(1.0 - e * e) * sE, cE - e)
    phi = nu + v["omega"]
    s2, c2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    u = phi + v["cus"] * s2 + v["cuc"] * c2
    rad = A * den + v["crs"] * s2 + v["crc"] * c2
    inc = v["i0"] + v["cis"] * s2 + v["cic"] * c2 + v["idot"] * tk
    omg_dot = v["omega_dot"] - OMEGA_E_RADPS
    Om = v["omega0"] + omg_dot * tk - OMEGA_E_RADPS * v["toe"]
    xp, yp = rad * np.cos(u), rad * np.sin(u)
    sO, cO, si, ci = np.sin(Om), np.cos(Om), np.sin(inc), np.cos(inc)
    pos = np.stack([xp * cO - yp * ci * sO, xp * sO + yp * ci * cO, yp * si], axis=-1)

    # time derivatives of the same formulas (IS-GPS-200 Table 20-IV, velocity part)
    Ed = n / den
    nud = Ed * np.sqrt(1.0 - e * e) / den
    ud = nud * (1.0 + 2.0 * (v["cus"] * c2 - v["cuc"] * s2))
    rd = A * e * sE * Ed + 2.0 * nud * (v["crs"] * c2 - v["crc"] * s2)
    incd = v["idot"] + 2.0 * nud * (v["cis"] * c2 - v["cic"] * s2)
    xpd = rd * np.cos(u) - rad * ud * np.sin(u)
    ypd = rd * np.sin(u) + rad * ud * np.cos(u)
    vel = np.stack([
        -xp * omg_dot * sO + xpd * cO - ypd * sO * ci - yp * (omg_dot * cO * ci - incd * sO * si),
        xp * omg_dot * cO + xpd * sO + ypd * cO * ci - yp * (omg_dot * sO * ci + incd * cO * si),
        ypd * si + yp * incd * ci], axis=-1)

    dt = t - nav.toc[r]
    rel = F * e * v["sqrt_a"] * sE
    group = np.where(is_gal, v["iodc"], v["tgd"])     # Galileo: BGD(E1,E5b) sits in the IODC slot
    clock = v["af0"] + v["af1"] * dt + v["af2"] * dt * dt + rel - group
    drift = v["af1"] + 2.0 * v["af2"] * dt + F * e * v["sqrt_a"] * cE * Ed
    half = 0.5 * 3600.0 * np.where(v["fit_h"] > 0, v["fit_h"], 4.0)
    valid = ok & (np.abs(tk) <= half) & (v["health"] == 0)
    nanm = np.where(ok, 1.0, np.nan)
    return SatState(pos * nanm[..., None], vel * nanm[..., None], clock * nanm, drift * nanm,
                    rel * nanm, valid)


def rotate_earth(pos_m, vel_mps, tau_s):
    """ECEF position/velocity of the transmit instant expressed in the ECEF frame of the
    reception instant ``tau_s`` later (the Earth turned by omega_e tau during the flight:
    the Sagnac correction)."""
    a = OMEGA_E_RADPS * np.asarray(tau_s, float)
    ca, sa = np.cos(a), np.sin(a)
    def rot(x):
        return np.stack([ca * x[..., 0] + sa * x[..., 1], -sa * x[..., 0] + ca * x[..., 1], x[..., 2]], axis=-1)
    return rot(np.asarray(pos_m, float)), rot(np.asarray(vel_mps, float))


def klobuchar_s(alpha, beta, lat_rad, lon_rad, az_rad, el_rad, t_gps_s):
    """L1 ionospheric delay [s] of the broadcast model (IS-GPS-200 20.3.3.5.2.5), for a
    receiver at geodetic lat/lon [rad], a satellite at azimuth/elevation [rad], GPS time
    ``t_gps_s`` (only its time of day matters).  Arrays broadcast."""
    E = np.asarray(el_rad, float) / math.pi               # semicircles
    psi = 0.0137 / (E + 0.11) - 0.022
    phi_i = np.clip(np.asarray(lat_rad) / math.pi + psi * np.cos(az_rad), -0.416, 0.416)
    lam_i = np.asarray(lon_rad) / math.pi + psi * np.sin(az_rad) / np.cos(phi_i * math.pi)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * math.pi)
    t = np.mod(4.32e4 * lam_i + np.asarray(t_gps_s, float), 86400.0)
    amp = np.maximum(sum(a * phi_m**k for k, a in enumerate(alpha)), 0.0)
    per = np.maximum(sum(b * phi_m**k for k, b in enumerate(beta)), 72000.0)
    x = 2.0 * math.pi * (t - 50400.0) / per
    f = 1.0 + 16.0 * (0.53 - E) ** 3
    return np.where(np.abs(x) < 1.57, f * (5e-9 + amp * (1.0 - x * x / 2.0 + x**4 / 24.0)), f * 5e-9)
