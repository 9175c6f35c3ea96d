"""Three-axis magnetometer: Earth field in NED -> body-frame readings with hard and soft iron.

    m_b = S C_bn B_n + h + n          [uT]

``B_n`` comes from one of two Earth models:

* ``"constant"`` (default): one field vector for the flight area from declination D,
  inclination I and intensity F: ``B_n = F [cos I cos D, cos I sin D, sin I]``.  The
  defaults are the World Magnetic Model WMM2025 (NOAA/BGS) at 47.0 N, 8.0 E, 1.5 km above
  the ellipsoid, epoch 2026.0: D = +3.41 deg (east), I = +63.11 deg (down), F = 48.19 uT
  (N 21.75, E 1.29, D 42.98 uT).  Over a 50 km flight area the real field changes by
  ~0.1 uT and ~0.3 deg, below the sensor errors modelled here.
* ``"dipole"``: the centred tilted dipole of WMM2025's degree-1 coefficients at 2026.0,
  ``B = (a/r)^3 [3 (g . r^) r^ - g]`` with g = (g11, h11, g10) in ECEF and a = 6371.2 km,
  evaluated along the flight.  It is only a dipole: at 47 N 8 E, 1.5 km it gives
  D = -13.4 deg, I = 65.2 deg, F = 48.27 uT (the non-dipole field turns the real declination
  to +3.4 deg), so use it for the variation with position, not for the values.

``h`` (hard iron, N(0, hard_iron_sigma_uT^2) per axis) and ``S = I + E`` (soft iron, E
symmetric with N(0, soft_iron_diag_sigma^2) diagonal and N(0, soft_iron_offdiag_sigma^2)
off-diagonal elements) are drawn once per run; ``n`` is white.  Over all attitudes the
readings lie on the ellipsoid (m - h)^T (S S^T)^-1 (m - h) = |B|^2, centred on h.
Truth is interpolated at the epochs ``t0 + k / rate_hz`` (attitude by nlerp).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from testbed import earth
from testbed.rotations import dcm_from_quat
from testbed.sensors._common import child_rngs, epochs_s, quat_at, truth_columns_at
from testbed.tomlcheck import spec_done, spec_from_table

MAG_COLS = ["t_s", "mx_uT", "my_uT", "mz_uT"]
FIELD_MODELS = ("constant", "dipole")
_STREAMS = ("hard_iron", "soft_iron", "noise")
#: WMM2025 degree-1 Gauss coefficients at 2026.0 (main field + 1 yr secular variation), nT.
WMM2025_G10_NT, WMM2025_G11_NT, WMM2025_H11_NT = -29339.8, -1401.1, 4523.9
WMM_A_M = 6371200.0


#: the World Magnetic Model editions pygeomag carries, by the first year each is valid for
#: (each for five years; the last one's valid span ends at WMM_VALID_UNTIL)
WMM_EDITIONS = ((2010.0, "WMM_2010.COF"), (2015.0, "WMM_2015v2.COF"), (2020.0, "WMM_2020.COF"),
                (2025.0, "WMM_2025.COF"))
WMM_VALID_UNTIL = 2030.0


def world_magnetic_field(lat_deg: float, lon_deg: float, alt_m: float, year: float) -> dict:
    """The main field of the World Magnetic Model (NOAA/BGS, through ``pygeomag``) at a place
    (geodetic latitude, longitude [deg], height above the WGS-84 ellipsoid [m]) and a decimal
    year: {"declination_deg" (east +), "inclination_deg" (down +), "intensity_uT", "model",
    "year"}.  The edition valid for ``year`` is used; outside 2010-2030 the nearest edition
    at its nearest valid year, and ``year`` in the result says which was taken."""
    from pygeomag import GeoMag
    if not all(math.isfinite(v) for v in (lat_deg, lon_deg, alt_m, year)):
        raise ValueError("world_magnetic_field: latitude, longitude, height and year must be finite")
    y = min(max(float(year), WMM_EDITIONS[0][0]), WMM_VALID_UNTIL - 1e-6)
    name = [f for y0, f in WMM_EDITIONS if y >= y0][-1]
    r = GeoMag(coefficients_file=f"wmm/{name}").calculate(glat=float(lat_deg), glon=float(lon_deg),
                                                       alt=float(alt_m) / 1000.0, time=y)
    return {"declination_deg": float(r.d), "inclination_deg": float(r.i),
            "intensity_uT": float(r.f) / 1000.0, "model": name.removesuffix(".COF"), "year": y}


def field_constant_n_uT(declination_deg: float, inclination_deg: float, intensity_uT: float):
    """(3,) NED field [uT] from declination (east +), inclination (down +) [deg], intensity [uT]
    (:func:`testbed.earth.magnetic_field_n_uT`)."""
    return earth.magnetic_field_n_uT(declination_deg, inclination_deg, intensity_uT)


def field_dipole_n_uT(lat_rad, lon_rad, alt_m):
    """(..., 3) NED field [uT] of the WMM2025 (2026.0) centred tilted dipole."""
    r_e = earth.geodetic_to_ecef(lat_rad, lon_rad, alt_m)
    r = np.linalg.norm(r_e, axis=-1, keepdims=True)
    u = r_e / r
    g = np.array([WMM2025_G11_NT, WMM2025_H11_NT, WMM2025_G10_NT]) * 1e-3
    B_e = (WMM_A_M / r) ** 3 * (3.0 * np.sum(u * g, axis=-1, keepdims=True) * u - g)
    return np.einsum("...ij,...j->...i", earth.C_en(lat_rad, lon_rad), B_e)


@dataclass(frozen=True)
class MagSpec:
    """Magnetometer figures: field in uT, angles in deg (as mission files), times in s."""
    rate_hz: float = 50.0
    field_model: str = "constant"
    declination_deg: float = 3.41         # WMM2025, 47 N 8 E, 1.5 km, 2026.0
    inclination_deg: float = 63.11
    intensity_uT: float = 48.19
    # Residual hard iron after a ground calibration, small UAV with motors and ESC wiring.
    hard_iron_sigma_uT: float = 5.0
    # Soft iron: a few % scale (diagonal), ~1 % cross-coupling.
    soft_iron_diag_sigma: float = 0.03
    soft_iron_offdiag_sigma: float = 0.01
    # IST8310 / HMC5883L class noise ~0.2-0.3 uT RMS at tens of Hz (RM3100: ~0.015 uT).
    noise_sigma_uT: float = 0.2

    @classmethod
    def from_dict(cls, d: dict, source: str = "mag") -> "MagSpec":
        """Validated spec from a parsed table; absent keys keep the defaults above.
        Raises InputError, one "SOURCE: FIELD: PROBLEM (allowed: ...)" line per problem."""
        t, base, num = spec_from_table(cls, d, source)
        kw = dict(
            rate_hz=num("rate_hz", lo=1.0, hi=1000.0),
            field_model=t.string("field_model", default=base.field_model, choices=FIELD_MODELS,
                                 noun="field model"),
            declination_deg=num("declination_deg", lo=-180.0, hi=180.0),
            inclination_deg=num("inclination_deg", lo=-90.0, hi=90.0),
            intensity_uT=num("intensity_uT", lo=20.0, hi=70.0, why="the Earth's field"),
            hard_iron_sigma_uT=num("hard_iron_sigma_uT", lo=0.0, hi=500.0),
            soft_iron_diag_sigma=num("soft_iron_diag_sigma", lo=0.0, hi=0.3),
            soft_iron_offdiag_sigma=num("soft_iron_offdiag_sigma", lo=0.0, hi=0.3),
            noise_sigma_uT=num("noise_sigma_uT", lo=0.0, hi=50.0),
        )
        return spec_done(cls, t, kw)


def simulate_mag(truth: pd.DataFrame, spec: MagSpec, rng: np.random.Generator) -> pd.DataFrame:
    """Magnetometer stream (columns :data:`MAG_COLS`): t_s [s], body-axis (FRD) field [uT].

    ``df.attrs`` holds the drawn ``hard_iron_uT`` (3,) and ``soft_iron`` (3x3, symmetric)."""
    s = child_rngs(rng, _STREAMS)
    te = epochs_s(truth, spec.rate_hz)
    n = len(te)
    h = s["hard_iron"].standard_normal(3) * spec.hard_iron_sigma_uT
    e = s["soft_iron"].standard_normal((3, 3))
    E = np.triu(e, 1) * spec.soft_iron_offdiag_sigma
    S = np.eye(3) + E + E.T + np.diag(np.diag(e)) * spec.soft_iron_diag_sigma
    noise = s["noise"].standard_normal((n, 3)) * spec.noise_sigma_uT
    if spec.field_model == "constant":
        B_n = np.broadcast_to(field_constant_n_uT(spec.declination_deg, spec.inclination_deg,
                                                  spec.intensity_uT), (n, 3))
    else:
        B_n = field_dipole_n_uT(*truth_columns_at(truth, te, ["lat_rad", "lon_rad", "alt_m"]).T)
    C_nb = dcm_from_quat(quat_at(truth, te))
    B_b = np.einsum("kji,kj->ki", C_nb, B_n)          # C_bn B_n
    m = B_b @ S.T + h + noise
    df = pd.DataFrame({"t_s": te, "mx_uT": m[:, 0], "my_uT": m[:, 1], "mz_uT": m[:, 2]})
    df.attrs = {"sensor": "mag", "spec": dataclasses.asdict(spec), "hard_iron_uT": h.tolist(),
                "soft_iron": S.tolist()}
    return df
