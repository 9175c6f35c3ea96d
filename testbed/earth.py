"""WGS-84 ellipsoid, Earth rate and gravity models (plain numpy, SI units).

Conventions follow :mod:`testbed`: geodetic latitude/longitude in rad, height
above the ellipsoid in m, ECEF ``e`` and local-level NED ``n`` frames.

Two gravity models are provided:

* :func:`gravity_j2_n` -- J2 gravitation plus centrifugal acceleration, the
  model JSBSim's ``FGInertial`` integrates the truth trajectory with.  It is
  the INS default so that the navigator and the truth share one gravity field
  and gravity-model error does not pollute the sensor-error budget.
* :func:`normal_gravity_n` -- Somigliana normal gravity with the WGS-84
  second-order height correction, the textbook alternative.

All functions broadcast over leading array dimensions; vectors live in the
last axis (``(..., 3)``), matrices in the last two (``(..., 3, 3)``).
"""

from __future__ import annotations

import math

import numpy as np

# --- WGS-84 defining and derived constants ---------------------------------
A_M = 6378137.0                      # semi-major axis [m]
F = 1.0 / 298.257223563              # flattening [-]
E2 = F * (2.0 - F)                   # first eccentricity squared [-]
B_M = A_M * (1.0 - F)                # semi-minor axis [m], 6356752.314245...
OMEGA_IE_RADPS = 7.292115e-5         # Earth rotation rate [rad/s]
#: the GNSS interface documents' constants (IS-GPS-200, Galileo ICD): the speed of light
#: [m/s] and the WGS-84 Earth rotation rate to their digits [rad/s] (the satellite orbits and
#: the Sagnac term use these, the navigation frame OMEGA_IE_RADPS)
C_MPS = 299792458.0
OMEGA_E_RADPS = 7.2921151467e-5

# --- Units at the edges: the one definition of each (degrees: testbed.rotations.DEG) -----
#: standard gravity [m/s^2] (exact, CGPM 1901): the "g" of datasheets (mg, g ranges), of load
#: factors and of the ISA atmosphere's geopotential -- not the local gravity, which is
#: gravity_j2_n / normal_gravity_n
G0_MPS2 = 9.80665
FT_M = 0.3048                        # international foot [m] (exact)
KT_MPS = 1852.0 / 3600.0             # knot [m/s] (one international nautical mile per hour)

# --- Gravitation constants: JSBSim FGInertial's, converted at 0.3048 m/ft ---
# FGInertial hard-codes GM = 14.0764417572e15 ft^3/s^2, J2 = 1.08262982e-3,
# a = 20925646.32546 ft, b = 20855486.5951 ft, rotation 7.292115e-5 rad/s.
# Converting rather than typing the WGS-84 numbers keeps our J2 gravitation
# equal to JSBSim's to floating-point rounding.  The conversions land on
#   GM = 3.9860044179985531e14 m^3/s^2  (WGS-84 3.986004418e14; rel. 4e-13)
#   a  = 6378137.0000002 m              (WGS-84 6378137.0; 2e-7 m)
#   b  = 6356752.3142 m (6356752.31418648) -- this does NOT equal WGS-84's
#        derived b = 6356752.314245 m: JSBSim's is 5.9e-5 m short (its
#        implied 1/f is 298.2572227 instead of 298.257223563).  b only
#        enters JSBSim's geodetic<->ECEF conversion, where 0.06 mm at most
#        is far below anything this testbed resolves, so the ellipsoid here
#        stays exact WGS-84; the J2 formula uses JSBSim's converted a.
#        (Checked against JSBSim 1.3.3: its geodetic heights differ from ours
#        by up to 5.7e-5 m near the poles, its gravitation by < 1e-15 rel.)
# J2 = 1.08262982e-3 is WGS-84's ellipsoidal (normal-field) J2,
# 1.082629821313e-3 = -sqrt(5) * C20 with C20 = -0.484166774985e-3, rounded
# (effect 4e-11 m/s^2).  It is not EGM96's actual-Earth 1.0826267e-3, which
# sits 3e-9 lower (~5e-8 m/s^2 of gravity).
GM_M3PS2 = 14.0764417572e15 * FT_M**3
J2 = 1.08262982e-3
JSBSIM_A_M = 20925646.32546 * FT_M
JSBSIM_B_M = 20855486.5951 * FT_M

# --- Somigliana normal gravity (WGS-84, NIMA TR8350.2 ch. 4) ----------------
GAMMA_E_MPS2 = 9.7803253359          # normal gravity at the equator [m/s^2]
GAMMA_P_MPS2 = 9.8321849378          # normal gravity at the poles [m/s^2]
# k and m derived from the defining constants rather than typed in, so that
# the pole value is reproduced exactly by the closed form.
_SOMIGLIANA_K = B_M * GAMMA_P_MPS2 / (A_M * GAMMA_E_MPS2) - 1.0
_SOMIGLIANA_M = OMEGA_IE_RADPS**2 * A_M**2 * B_M / 3.986004418e14


def radii(lat_rad):
    """Meridian and prime-vertical radii of curvature.

    Parameters
    ----------
    lat_rad : array_like
        Geodetic latitude [rad].

    Returns
    -------
    (R_N_m, R_E_m) : tuple of ndarray
        Meridian radius R_N and prime-vertical (transverse) radius R_E [m].
    """
    s = np.sin(np.asarray(lat_rad, dtype=float))
    w2 = 1.0 - E2 * s * s
    R_E_m = A_M / np.sqrt(w2)
    R_N_m = R_E_m * (1.0 - E2) / w2
    return R_N_m, R_E_m


def geodetic_to_ecef(lat_rad, lon_rad, alt_m):
    """Geodetic coordinates to an ECEF position.

    Parameters
    ----------
    lat_rad, lon_rad : array_like
        Geodetic latitude and longitude [rad].
    alt_m : array_like
        Height above the WGS-84 ellipsoid [m].

    Returns
    -------
    r_e : ndarray, shape (..., 3)
        ECEF position [m].
    """
    lat, lon, h = np.broadcast_arrays(np.asarray(lat_rad, float),
                                      np.asarray(lon_rad, float),
                                      np.asarray(alt_m, float))
    _, R_E = radii(lat)
    cl = np.cos(lat)
    sl = np.sin(lat)
    x = (R_E + h) * cl * np.cos(lon)
    y = (R_E + h) * cl * np.sin(lon)
    z = (R_E * (1.0 - E2) + h) * sl
    return np.stack((x, y, z), axis=-1)


def ecef_to_geodetic(r_e, n_iter: int = 3):
    """ECEF position to geodetic coordinates (Bowring's iteration).

    Bowring's parametric-latitude update converges cubically; from the
    geometric first guess two passes already reach 1e-15 rad for any point
    within hundreds of km of the surface, and the default three leave margin.
    A fixed count keeps the function branch-free and vectorized.  What is
    left is float64 rounding: ~2 ulp of the inputs (~2e-9 m in height, ~2 ulp
    in latitude).  Valid at the poles (p = 0) and for negative heights;
    undefined only near the Earth's centre.

    Parameters
    ----------
    r_e : array_like, shape (..., 3)
        ECEF position [m].
    n_iter : int
        Number of Bowring iterations.

    Returns
    -------
    (lat_rad, lon_rad, alt_m) : tuple of ndarray
        Geodetic latitude in [-pi/2, pi/2] and longitude in (-pi, pi] [rad],
        height above the ellipsoid [m].
    """
    r_e = np.asarray(r_e, dtype=float)
    x, y, z = r_e[..., 0], r_e[..., 1], r_e[..., 2]
    p = np.hypot(x, y)
    ep2 = E2 / (1.0 - E2)
    beta = np.arctan2(z, (1.0 - F) * p)
    for _ in range(n_iter):
        sb, cb = np.sin(beta), np.cos(beta)
        lat = np.arctan2(z + ep2 * B_M * sb**3, p - E2 * A_M * cb**3)
        beta = np.arctan2((1.0 - F) * np.sin(lat), np.cos(lat))
    sl, cl = np.sin(lat), np.cos(lat)
    # This height form stays well conditioned from equator to pole, unlike
    # p/cos(lat) - N (blows up at the poles) or z/sin(lat) - N(1-e2).
    alt = p * cl + z * sl - A_M * np.sqrt(1.0 - E2 * sl * sl)
    return lat, np.arctan2(y, x), alt


def C_en(lat_rad, lon_rad):
    """DCM taking ECEF vectors to NED: ``v_n = C_en @ v_e``.

    Parameters
    ----------
    lat_rad, lon_rad : array_like
        Geodetic latitude and longitude [rad].

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rows are the N, E, D unit vectors resolved in ECEF [-].
    """
    lat, lon = np.broadcast_arrays(np.asarray(lat_rad, float),
                                   np.asarray(lon_rad, float))
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(lat)
    rows = (np.stack((-sl * co, -sl * so, cl), axis=-1),
            np.stack((-so, co, zero), axis=-1),
            np.stack((-cl * co, -cl * so, -sl), axis=-1))
    return np.stack(rows, axis=-2)


def C_ne(lat_rad, lon_rad):
    """DCM taking NED vectors to ECEF (transpose of :func:`C_en`), (..., 3, 3)."""
    return np.swapaxes(C_en(lat_rad, lon_rad), -1, -2)


def earth_rate_n(lat_rad):
    """Earth rotation rate omega_ie resolved in NED.

    Parameters
    ----------
    lat_rad : array_like
        Geodetic latitude [rad].

    Returns
    -------
    ndarray, shape (..., 3)
        ``[Omega cos(lat), 0, -Omega sin(lat)]`` [rad/s].
    """
    lat = np.asarray(lat_rad, dtype=float)
    return np.stack((OMEGA_IE_RADPS * np.cos(lat), np.zeros_like(lat),
                     -OMEGA_IE_RADPS * np.sin(lat)), axis=-1)


def transport_rate_n(lat_rad, alt_m, vn_mps, ve_mps):
    """Transport rate omega_en (rotation of NED w.r.t. ECEF) resolved in NED.

    Parameters
    ----------
    lat_rad : array_like
        Geodetic latitude [rad].
    alt_m : array_like
        Height above the ellipsoid [m].
    vn_mps, ve_mps : array_like
        North and east velocity relative to the Earth [m/s].

    Returns
    -------
    ndarray, shape (..., 3)
        ``[ve/(R_E+h), -vn/(R_N+h), -ve tan(lat)/(R_E+h)]`` [rad/s].
    """
    lat, h, vn, ve = np.broadcast_arrays(*(np.asarray(a, float) for a in
                                           (lat_rad, alt_m, vn_mps, ve_mps)))
    R_N, R_E = radii(lat)
    return np.stack((ve / (R_E + h), -vn / (R_N + h),
                     -ve * np.tan(lat) / (R_E + h)), axis=-1)


def gravitation_j2_e(r_e):
    """J2 gravitation (mass attraction only, no centrifugal term).

    Same expression as JSBSim's ``FGInertial::GetGravityJ2``: the latitude
    there is geocentric, so sin(phi_c) = z/r.  The result is in the axes of
    ``r_e``, which may be ECEF or ECI since the field is axially symmetric.

    Parameters
    ----------
    r_e : array_like, shape (..., 3)
        Position from the Earth's centre [m].

    Returns
    -------
    ndarray, shape (..., 3)
        Gravitational acceleration [m/s^2].
    """
    r_e = np.asarray(r_e, dtype=float)
    r = np.linalg.norm(r_e, axis=-1)
    s2 = (r_e[..., 2] / r) ** 2
    pre = 1.5 * J2 * (JSBSIM_A_M / r) ** 2
    g_over_r = GM_M3PS2 / (r * r) / r
    kxy = -g_over_r * (1.0 + pre * (1.0 - 5.0 * s2))
    kz = -g_over_r * (1.0 + pre * (3.0 - 5.0 * s2))
    return np.stack((kxy * r_e[..., 0], kxy * r_e[..., 1], kz * r_e[..., 2]),
                    axis=-1)


def gravity_j2_n(lat_rad, alt_m):
    """J2 gravity (gravitation plus centrifugal) resolved in geodetic NED.

    This is the INS default (JSBSim's truth model).  It lacks the J4 and
    higher zonal terms of the WGS-84 normal field, so on the ellipsoid it is
    not exactly along the geodetic down axis: the missing J4 term's horizontal
    gradient leaves a north component of up to 6.2e-5 m/s^2 (near +/-66 deg),
    and the magnitude falls short of Somigliana's by 4.4e-5 (equator) to
    1.2e-4 m/s^2 (poles).  Above the ellipsoid the north component also grows
    by ~8e-6 m/s^2 per km * sin(2 lat), the physical curvature of the plumb
    line that the Somigliana height series leaves out.

    Parameters
    ----------
    lat_rad : array_like
        Geodetic latitude [rad].
    alt_m : array_like
        Height above the ellipsoid [m].

    Returns
    -------
    ndarray, shape (..., 3)
        Gravity [m/s^2] (north, east = 0, down).
    """
    lat, h = np.broadcast_arrays(np.asarray(lat_rad, float),
                                 np.asarray(alt_m, float))
    # The field is axially symmetric, so longitude 0 loses nothing.
    lon = np.zeros_like(lat)
    r_e = geodetic_to_ecef(lat, lon, h)
    g_e = gravitation_j2_e(r_e)
    # -omega x (omega x r) with omega along +z is omega^2 * (x, y, 0).
    w2 = OMEGA_IE_RADPS**2
    g_e = g_e + np.stack((w2 * r_e[..., 0], w2 * r_e[..., 1], np.zeros_like(lat)),
                         axis=-1)
    return np.einsum("...ij,...j->...i", C_en(lat, lon), g_e)


def normal_gravity_n(lat_rad, alt_m):
    """Somigliana normal gravity with the WGS-84 height correction, in NED.

    ``g_h = g_0 [1 - 2/a (1 + f + m - 2 f sin^2 lat) h + 3 h^2/a^2]``, with
    ``g_0`` Somigliana's closed form on the ellipsoid.  Normal gravity is
    normal to the ellipsoid by construction, so the north component is zero
    (the height series ignores the small deflection of the plumb line off the
    ellipsoid).

    Parameters
    ----------
    lat_rad : array_like
        Geodetic latitude [rad].
    alt_m : array_like
        Height above the ellipsoid [m].

    Returns
    -------
    ndarray, shape (..., 3)
        Gravity [m/s^2] (0, 0, down).
    """
    lat, h = np.broadcast_arrays(np.asarray(lat_rad, float),
                                 np.asarray(alt_m, float))
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E_MPS2 * (1.0 + _SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2 * s2)
    gh = g0 * (1.0 - 2.0 / A_M * (1.0 + F + _SOMIGLIANA_M - 2.0 * F * s2) * h
               + 3.0 * h * h / A_M**2)
    zero = np.zeros_like(lat)
    return np.stack((zero, zero, gh), axis=-1)


def magnetic_field_n_uT(declination_deg: float, inclination_deg: float, intensity_uT: float) -> np.ndarray:
    """The Earth's magnetic field in NED [uT], (3,), from declination (east +), inclination
    (down +) [deg] and intensity [uT]: F [cos I cos D, cos I sin D, sin I].  The one home of
    the formula: the sensor model's constant field (:func:`testbed.sensors.mag.field_constant_n_uT`)
    and the field the navigator assumes (``NavConfig.mag_*``) both use it."""
    D, I = math.radians(declination_deg), math.radians(inclination_deg)
    return intensity_uT * np.array([math.cos(I) * math.cos(D), math.cos(I) * math.sin(D), math.sin(I)])
