"""Tests for testbed.earth: WGS-84 geometry, Earth/transport rates, gravity."""

import numpy as np
import pytest
from numpy.polynomial import legendre

from conftest import import_or_need
from testbed import earth as E

RTOL = 1e-10
DEG = np.pi / 180.0


def _random_geodetic(rng, n, h_lo=-500.0, h_hi=50e3):
    # Uniform on the sphere rather than in latitude, so polar regions are not
    # oversampled but still present.
    lat = np.arcsin(rng.uniform(-1.0, 1.0, n))
    lon = rng.uniform(-np.pi, np.pi, n)
    h = rng.uniform(h_lo, h_hi, n)
    return lat, lon, h


def _grad(f, r, d):
    """Fourth-order central-difference gradient of a scalar field f(r (..., 3))."""
    g = np.empty_like(r)
    for i in range(3):
        e = np.zeros(3)
        e[i] = d
        g[..., i] = (-f(r + 2 * e) + 8 * f(r + e) - 8 * f(r - e) + f(r - 2 * e)) / (12 * d)
    return g


def _zonal_potential(r_e, gm, j_by_degree):
    """GM/r [1 - sum_n J_n (a/r)^n P_n(sin phi_c)], gravitation only."""
    r = np.linalg.norm(r_e, axis=-1)
    s = r_e[..., 2] / r
    acc = np.ones_like(r)
    for n, j in j_by_degree.items():
        coef = np.zeros(n + 1)
        coef[n] = 1.0
        acc -= j * (E.A_M / r) ** n * legendre.legval(s, coef)
    return gm / r * acc


def _to_ned(lat, g_e):
    return np.einsum("...ij,...j->...i", E.C_en(lat, np.zeros_like(lat)), g_e)


# --- constants ---------------------------------------------------------------

def test_constants():
    assert E.E2 == pytest.approx(6.69437999014e-3, rel=1e-11)
    assert E.B_M == pytest.approx(6356752.314245, abs=1e-6)
    # JSBSim's feet values converted: a and GM agree with WGS-84 to rounding,
    # b is 5.87e-5 m short of WGS-84's derived b (documented in earth.py).
    assert E.JSBSIM_A_M == pytest.approx(E.A_M, abs=1e-6)
    assert E.GM_M3PS2 == pytest.approx(3.986004418e14, rel=1e-12)
    assert E.B_M - E.JSBSIM_B_M == pytest.approx(5.87e-5, abs=1e-7)


# --- radii, ECEF <-> geodetic ------------------------------------------------

def test_radii_analytic():
    R_N, R_E = E.radii(np.array([0.0, 90 * DEG, -90 * DEG]))
    np.testing.assert_allclose(R_N[0], E.A_M * (1 - E.E2), rtol=RTOL)
    np.testing.assert_allclose(R_E[0], E.A_M, rtol=RTOL)
    polar = E.A_M / np.sqrt(1 - E.E2)
    np.testing.assert_allclose(R_N[1:], polar, rtol=RTOL)
    np.testing.assert_allclose(R_E[1:], polar, rtol=RTOL)


def test_geodetic_to_ecef_analytic():
    np.testing.assert_allclose(E.geodetic_to_ecef(0.0, 0.0, 0.0), [E.A_M, 0, 0], rtol=RTOL)
    np.testing.assert_allclose(E.geodetic_to_ecef(0.0, 90 * DEG, 100.0),
                               [0, E.A_M + 100, 0], rtol=RTOL, atol=1e-9)
    np.testing.assert_allclose(E.geodetic_to_ecef(90 * DEG, 0.3, 0.0), [0, 0, E.B_M],
                               rtol=RTOL, atol=1e-9)
    np.testing.assert_allclose(E.geodetic_to_ecef(-90 * DEG, 0.0, -200.0),
                               [0, 0, -E.B_M + 200], rtol=RTOL, atol=1e-9)


def test_against_pymap3d():
    pm = import_or_need("pymap3d")          # only this test needs it: the others run without
    rng = np.random.default_rng(20240611)
    lat, lon, h = _random_geodetic(rng, 1000)
    ell = pm.Ellipsoid.from_name("wgs84")
    r_ours = E.geodetic_to_ecef(lat, lon, h)
    r_pm = np.stack(pm.geodetic2ecef(lat, lon, h, ell=ell, deg=False), axis=-1)
    # Measured 2.8e-9 m, i.e. a few ulp of 6.4e6 m.
    assert np.max(np.abs(r_ours - r_pm)) < 1e-8

    lat_o, lon_o, h_o = E.ecef_to_geodetic(r_ours)
    lat_p, lon_p, h_p = pm.ecef2geodetic(*r_ours.T, ell=ell, deg=False)
    assert np.max(np.abs(lat_o - lat_p)) < 1e-12
    assert np.max(np.abs(lon_o - lon_p)) < 1e-12
    assert np.max(np.abs(h_o - h_p)) < 1e-8        # measured 2.3e-9 m
    # and against the generating coordinates
    assert np.max(np.abs(lat_o - lat)) < 1e-14
    assert np.max(np.abs(h_o - h)) < 1e-8


def test_ecef_geodetic_ecef_round_trip():
    rng = np.random.default_rng(7)
    n = 1000
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    # radius band covering -500 m .. 50 km around both axes of the ellipsoid
    r_e = u * rng.uniform(E.B_M - 500.0, E.A_M + 50e3, n)[:, None]
    back = E.geodetic_to_ecef(*E.ecef_to_geodetic(r_e))
    assert np.max(np.linalg.norm(back - r_e, axis=-1)) < 1e-8


def test_ecef_to_geodetic_converged_and_at_rounding_floor():
    rng = np.random.default_rng(8)
    lat, lon, h = _random_geodetic(rng, 2000, -5e3, 1000e3)
    r_e = E.geodetic_to_ecef(lat, lon, h)
    lat3, _, h3 = E.ecef_to_geodetic(r_e)
    lat8, _, h8 = E.ecef_to_geodetic(r_e, n_iter=8)
    # No truncation error left after the default iterations: further passes
    # only flip the last bit of lat, which the height formula turns into one
    # ulp (9.3e-10 m) of its 6.4e6 m terms.
    assert np.max(np.abs(lat3 - lat8)) <= 4.5e-16
    assert np.max(np.abs(h3 - h8)) < 2e-9
    if np.finfo(np.longdouble).eps > 1e-17:
        pytest.skip("long double is no wider than double here")
    # Same algorithm in 64-bit-mantissa long double as the reference: the
    # float64 result is off by ~2 ulp of the 6.4e6 m inputs (ulp 9.3e-10 m),
    # measured 2.1e-9 m in h and 2.1 ulp in lat.
    LD = np.longdouble
    f = LD(1) / LD("298.257223563")
    a, e2 = LD(E.A_M), f * (2 - f)
    b, ep2 = a * (1 - f), e2 / (1 - e2)
    x, y, z = (r_e[:, i].astype(LD) for i in range(3))
    p = np.hypot(x, y)
    beta = np.arctan2(z, (1 - f) * p)
    for _ in range(5):
        lat_ld = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, p - e2 * a * np.cos(beta) ** 3)
        beta = np.arctan2((1 - f) * np.sin(lat_ld), np.cos(lat_ld))
    sl = np.sin(lat_ld)
    h_ld = p * np.cos(lat_ld) + z * sl - a * np.sqrt(1 - e2 * sl * sl)
    assert float(np.max(np.abs(h3 - h_ld))) < 3e-9
    assert float(np.max(np.abs(lat3 - lat_ld))) < 1e-15


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("h", [-500.0, 0.0, 12e3])
def test_ecef_to_geodetic_at_poles(sign, h):
    lat, lon, alt = E.ecef_to_geodetic(np.array([0.0, 0.0, sign * (E.B_M + h)]))
    assert lat == pytest.approx(sign * np.pi / 2, abs=1e-15)
    assert alt == pytest.approx(h, abs=1e-9)
    # a hair off the axis must behave the same
    lat, _, alt = E.ecef_to_geodetic(np.array([1e-3, -1e-3, sign * (E.B_M + h)]))
    assert lat == pytest.approx(sign * np.pi / 2, abs=1e-9)
    assert alt == pytest.approx(h, abs=1e-9)


def test_broadcast_shapes():
    lat = np.zeros((4, 5))
    assert E.geodetic_to_ecef(lat, 0.0, 0.0).shape == (4, 5, 3)
    assert E.C_en(lat, 0.0).shape == (4, 5, 3, 3)
    assert E.gravity_j2_n(lat, 0.0).shape == (4, 5, 3)
    assert E.normal_gravity_n(0.0, np.zeros(7)).shape == (7, 3)
    assert E.transport_rate_n(lat, 0.0, 1.0, 2.0).shape == (4, 5, 3)
    assert E.ecef_to_geodetic(np.ones((2, 3, 3)) * 7e6)[2].shape == (2, 3)


# --- frames and rates --------------------------------------------------------

def test_C_en():
    np.testing.assert_allclose(E.C_en(0.0, 0.0), [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)
    rng = np.random.default_rng(3)
    lat, lon, h = _random_geodetic(rng, 200)
    C = E.C_en(lat, lon)
    np.testing.assert_allclose(C @ np.swapaxes(C, -1, -2), np.broadcast_to(np.eye(3), C.shape),
                               atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(C), 1.0, atol=1e-14)
    np.testing.assert_array_equal(E.C_ne(lat, lon), np.swapaxes(C, -1, -2))
    # Down is the inward ellipsoid normal: moving along it changes h only.
    r0 = E.geodetic_to_ecef(lat, lon, h)
    r1 = E.geodetic_to_ecef(lat, lon, h - 1.0)
    np.testing.assert_allclose(r1 - r0, C[:, 2, :], atol=1e-8)


def test_earth_rate_n():
    lat = np.linspace(-np.pi / 2, np.pi / 2, 19)
    w = E.earth_rate_n(lat)
    Om = E.OMEGA_IE_RADPS
    np.testing.assert_allclose(w, np.stack([Om * np.cos(lat), 0 * lat, -Om * np.sin(lat)], -1),
                               rtol=RTOL, atol=1e-20)
    # same thing as resolving the ECEF spin axis in NED
    np.testing.assert_allclose(w, E.C_en(lat, 0.3) @ np.array([0, 0, Om]), atol=1e-19)


def test_transport_rate_values():
    R_N0 = E.A_M * (1 - E.E2)
    # Flying north at the equator: the NED frame pitches about -east.
    np.testing.assert_allclose(E.transport_rate_n(0.0, 0.0, 100.0, 0.0),
                               [0.0, -100.0 / R_N0, 0.0], rtol=RTOL, atol=1e-20)
    # Flying east at 45 N, 10 km: rotation about +north and -down (= up).
    lat = 45 * DEG
    _, R_E = E.radii(lat)
    k = 200.0 / (R_E + 10e3)
    np.testing.assert_allclose(E.transport_rate_n(lat, 10e3, 0.0, 200.0),
                               [k, 0.0, -k], rtol=RTOL, atol=1e-20)
    # Flying west in the southern hemisphere flips north and keeps down negative.
    w = E.transport_rate_n(-30 * DEG, 0.0, 0.0, -150.0)
    assert w[0] < 0 and w[1] == 0 and w[2] < 0


def test_transport_rate_matches_frame_kinematics():
    """C_ne' = C_ne skew(omega_en^n), checked by differencing C_ne along a path."""
    rng = np.random.default_rng(11)
    lat, lon, h = _random_geodetic(rng, 50, 0.0, 20e3)
    lat = np.clip(lat, -80 * DEG, 80 * DEG)
    vn, ve = rng.uniform(-300, 300, (2, 50))
    R_N, R_E = E.radii(lat)
    lat_dot = vn / (R_N + h)
    lon_dot = ve / ((R_E + h) * np.cos(lat))
    # 0.1 s: long enough that rounding in C_ne (1e-16) stays ~1e-10 of the
    # rate, short enough that the O(dt^2) truncation does too.
    dt = 0.1
    Cp = E.C_ne(lat + lat_dot * dt, lon + lon_dot * dt)
    Cm = E.C_ne(lat - lat_dot * dt, lon - lon_dot * dt)
    W = np.swapaxes(E.C_ne(lat, lon), -1, -2) @ (Cp - Cm) / (2 * dt)
    w_fd = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1)
    w = E.transport_rate_n(lat, h, vn, ve)
    np.testing.assert_allclose(w_fd, w, rtol=0, atol=1e-9 * np.abs(w).max())


# --- gravity -----------------------------------------------------------------

def test_gravitation_j2_matches_potential_gradient():
    rng = np.random.default_rng(5)
    lat, lon, h = _random_geodetic(rng, 300, -500.0, 400e3)
    r_e = E.geodetic_to_ecef(lat, lon, h)
    g_fd = _grad(lambda r: _zonal_potential(r, E.GM_M3PS2, {2: E.J2}), r_e, d=50.0)
    g = E.gravitation_j2_e(r_e)
    rel = np.linalg.norm(g - g_fd, axis=-1) / np.linalg.norm(g, axis=-1)
    assert rel.max() < 1e-9      # measured 4.9e-11 (difference rounding)


def test_gravitation_j2_matches_jsbsim(tmp_path, monkeypatch):
    jsbsim = pytest.importorskip("jsbsim")
    monkeypatch.chdir(tmp_path)
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.load_model("ball")
    for lat_deg, h_m in [(0.0, 1000.0), (37.6, 5000.0), (60.0, 12000.0), (-80.0, 30.0)]:
        fdm["ic/lat-geod-deg"] = lat_deg
        fdm["ic/long-gc-deg"] = 10.0
        fdm["ic/h-sl-ft"] = h_m / E.FT_M
        fdm.run_ic()
        r = fdm["position/radius-to-vehicle-ft"] * E.FT_M
        phi_c = fdm["position/lat-gc-rad"]
        r_e = r * np.array([np.cos(phi_c), 0.0, np.sin(phi_c)])
        g_ours = np.linalg.norm(E.gravitation_j2_e(r_e))
        g_jsb = fdm["accelerations/gravity-ft_sec2"] * E.FT_M
        assert g_ours == pytest.approx(g_jsb, rel=1e-14)


def test_somigliana_analytic():
    g = E.normal_gravity_n(np.array([0.0, 90 * DEG, -90 * DEG]), 0.0)
    np.testing.assert_allclose(g[:, 2], [9.7803253359, 9.8321849378, 9.8321849378], rtol=RTOL)
    np.testing.assert_array_equal(g[:, :2], 0.0)
    # TR8350.2 height gradient at the equator, -2 g_e/a (1 + f + m) ~ -3.0877e-6 s^-2
    dg = (E.normal_gravity_n(0.0, 1.0) - E.normal_gravity_n(0.0, 0.0))[2]
    assert dg == pytest.approx(-3.0877e-6, rel=1e-4)


def _normal_field_n(lat, h):
    """Exact WGS-84 normal gravity in NED: gradient of the normal potential.

    Zonal coefficients J_2n of the level ellipsoid from e^2 and J2
    (Heiskanen & Moritz eq. 2-92), plus the centrifugal potential.
    """
    j2 = 1.082629821313e-3            # WGS-84 ellipsoidal J2 (C20 = -0.484166774985e-3)
    js = {2: j2}
    for k in range(2, 6):
        js[2 * k] = ((-1) ** (k + 1) * 3 * E.E2**k * (1 - k + 5 * k * j2 / E.E2)
                     / ((2 * k + 1) * (2 * k + 3)))
    w2 = E.OMEGA_IE_RADPS**2

    def U(r):
        return _zonal_potential(r, 3.986004418e14, js) + 0.5 * w2 * (r[..., 0]**2 + r[..., 1]**2)

    r_e = E.geodetic_to_ecef(lat, np.zeros_like(lat), h)
    return _to_ned(lat, _grad(U, r_e, d=50.0)), js


def test_somigliana_matches_normal_potential():
    lat = np.linspace(-90, 90, 181) * DEG
    g_exact, js = _normal_field_n(lat, np.zeros_like(lat))
    assert js[4] == pytest.approx(-2.37091e-6, rel=1e-5)
    g = E.normal_gravity_n(lat, 0.0)
    # On the ellipsoid (an equipotential) the closed form is exact: the
    # residual is the finite difference's rounding (~5e-10 m/s^2).
    assert np.max(np.abs(np.linalg.norm(g_exact, axis=-1) - g[:, 2])) < 3e-9
    assert np.max(np.abs(g_exact[:, 0])) < 3e-9
    # The second-order height series: measured 1.0e-7 at 1 km, 1.4e-6 at 20 km.
    for h, bound in [(1e3, 2e-7), (20e3, 2e-6)]:
        g_exact, _ = _normal_field_n(lat, np.full_like(lat, h))
        err = np.abs(np.linalg.norm(g_exact, axis=-1) - E.normal_gravity_n(lat, h)[:, 2])
        assert err.max() < bound


def test_gravity_j2_vs_normal_gravity():
    lat = np.linspace(-90, 90, 3601) * DEG
    gj = E.gravity_j2_n(lat, 0.0)
    gs = E.normal_gravity_n(lat, 0.0)
    assert np.all(gj[:, 1] == 0.0)
    d_mag = np.linalg.norm(gj, axis=-1) - gs[:, 2]
    # J2-only lacks the normal field's J4 term: 5 g J4 P4(sin lat) to first
    # order, -4.37e-5 at the equator (P4 = 3/8) and -1.181e-4 at the poles.
    assert np.max(np.abs(d_mag)) < 1.2e-4
    assert d_mag[1800] == pytest.approx(-4.37e-5, abs=1e-6)
    assert d_mag[0] == pytest.approx(-1.181e-4, abs=1e-6)
    # Its horizontal gradient g J4 cos(lat) P4'(sin lat) is the north
    # component: max 6.23e-5 m/s^2 near +/-66 deg.
    north = np.abs(gj[:, 0])
    assert north.max() < 6.5e-5
    assert abs(np.degrees(lat[np.argmax(north)])) == pytest.approx(66.3, abs=0.5)
    # ...and that is all of it: adding back the missing J4..J10 terms leaves
    # only the J2/GM rounding (< 1e-10 m/s^2) and finite-difference noise.
    g_exact, js = _normal_field_n(lat[::20], np.zeros(181))
    js_high = {n: j for n, j in js.items() if n > 2}

    def U_high(r):
        return _zonal_potential(r, E.GM_M3PS2, js_high) - _zonal_potential(r, E.GM_M3PS2, {})

    dJ = _grad(U_high, E.geodetic_to_ecef(lat[::20], 0.0, 0.0), d=50.0)
    resid = gj[::20] + _to_ned(lat[::20], dJ) - g_exact
    assert np.max(np.abs(resid)) < 3e-9         # measured 6.5e-10


def test_gravity_j2_down_dominates_and_is_jsbsim_gravitation_plus_centrifugal():
    rng = np.random.default_rng(9)
    lat, lon, h = _random_geodetic(rng, 100, -500.0, 20e3)
    g_n = E.gravity_j2_n(lat, h)
    r_e = E.geodetic_to_ecef(lat, lon, h)
    w = np.array([0.0, 0.0, E.OMEGA_IE_RADPS])
    g_e = E.gravitation_j2_e(r_e) - np.cross(w, np.cross(w, r_e))
    # longitude-independent: resolve at the true longitude and compare
    np.testing.assert_allclose(np.einsum("nij,nj->ni", E.C_en(lat, lon), g_e), g_n,
                               rtol=0, atol=1e-13)
    assert np.all((g_n[:, 2] > 9.7) & (g_n[:, 2] < 9.84))
