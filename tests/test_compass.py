"""The shared compass (testbed.nav.compass): the in-flight hard-iron fit, the heading it gives a
platform and its sigma, disturbances; and what it gives ``gnss_damped`` and ``scalar`` in flight."""

from __future__ import annotations

import math

import numpy as np

from testbed.nav.compass import Compass
from testbed.nav.platforms.base import Block
from testbed.rotations import dcm_from_quat, quat_from_euler
from testbed.sensors.mag import field_constant_n_uT

B_N = field_constant_n_uT(3.41, 63.11, 48.19)
RATE_HZ = 50


def _soft_iron(rng, diag=0.03, off=0.01):
    e = rng.standard_normal((3, 3))
    E = np.triu(e, 1) * off
    return np.eye(3) + E + E.T + np.diag(np.diag(e)) * diag


def _attitudes(rng, n, roll_deg=40.0, pitch_deg=15.0):
    """n attitudes an aircraft flies: any heading, roll and pitch within the bounds [rad]."""
    return np.column_stack([rng.uniform(-1, 1, n) * math.radians(roll_deg),
                            rng.uniform(-1, 1, n) * math.radians(pitch_deg),
                            rng.uniform(-math.pi, math.pi, n)])


def _block(t0, rpy, h, S, rng, noise=0.3, k=RATE_HZ, extra_b=None):
    """One 1 s block at one attitude: k readings m = S C_bn B + h + n (+ extra_b)."""
    q = quat_from_euler(*rpy)
    Bb = dcm_from_quat(q).T @ B_N
    m = np.full((k + 1, 3), np.nan)
    m[1:] = Bb @ S.T + h + rng.standard_normal((k, 3)) * noise
    if extra_b is not None:
        m[1:] += extra_b
    t = t0 + np.arange(k + 1) / k
    z = np.zeros((k + 1, 3))
    return Block(0, k, t, z, z, np.full(k + 1, np.nan), None, m), np.tile(q, (k + 1, 1))


def _fit(rng, h, S, n_blocks=600, **kw):
    c = Compass(B_N, **kw)
    for i, rpy in enumerate(_attitudes(rng, n_blocks)):
        blk, q = _block(float(i), rpy, h, S, rng)
        c.advance(blk, q[-1])
    return c


def test_sphere_fit_recovers_the_hard_iron_without_soft_iron():
    """No soft iron: the readings lie on a sphere about h, and 600 blocks of an aircraft's
    attitudes recover h within 3 of the fit's sigmas on every axis and within 0.2 uT."""
    rng = np.random.default_rng(5)
    h = np.array([6.0, -4.0, 3.0])
    c = _fit(rng, h, np.eye(3), soft_iron_diag_sigma=0.0, soft_iron_offdiag_sigma=0.0)
    err = c.hard_iron_uT - h
    print(err, c.hard_iron_sigma_uT)
    assert np.all(np.abs(err) < 3.0 * c.hard_iron_sigma_uT)
    assert np.all(np.abs(err) < 0.2)
    assert c.info == {"blocks_used": 600, "blocks_disturbed": 0}


def test_one_attitude_leaves_the_hard_iron_at_its_prior_across_the_field():
    """A straight leg at one attitude gives one equation's worth, 2 m.h + c, which the fit
    cannot split between the hard iron along the field and c: every direction of h keeps
    more than half its prior sigma of 10 uT (measured 6.3, 8.1, 8.1), and the heading sigma
    stays large (over 15 deg)."""
    rng = np.random.default_rng(6)
    c = Compass(B_N)
    rpy = (0.0, 0.05, 0.7)
    for i in range(300):
        blk, q = _block(float(i), rpy, np.array([3.0, 2.0, -1.0]), np.eye(3), rng)
        c.advance(blk, q[-1])
    sig = np.sqrt(np.linalg.eigvalsh(c.P[:3, :3]))
    print(sig)
    assert sig.min() > 5.0
    blk, q = _block(300.0, rpy, np.array([3.0, 2.0, -1.0]), np.eye(3), rng)
    _, s_psi = c.reference(blk, q, 0.001)
    assert math.degrees(s_psi) > 15.0


def test_heading_error_and_its_sigma_with_soft_iron():
    """With the sensor model's default soft iron (3 % diagonal, 1 % off-diagonal) and hard
    iron (5 uT), each draw fitted over an aircraft's attitudes: a platform whose heading is off
    by psi0 reads psi0 back.  The soft iron's error is one draw's, systematic over a flight
    (per draw the RMS error was 0.3-3.1 deg at a sigma of 2 deg), so the sigma is checked over
    20 draws, 150 attitudes each: within 3 sigmas in at least 98 % (measured 99.7 %), and the
    pooled RMS error between 0.5 and 1.5 of the RMS sigma (measured 0.86)."""
    err, sig = [], []
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        h = rng.standard_normal(3) * 5.0
        S = _soft_iron(rng)
        c = _fit(rng, h, S, n_blocks=400)
        for i, rpy in enumerate(_attitudes(rng, 150)):
            psi0 = math.radians(rng.uniform(-20.0, 20.0))
            blk, q = _block(1000.0 + i, rpy, h, S, rng)
            q_wrong = np.tile(quat_from_euler(rpy[0], rpy[1], rpy[2] + psi0), (len(q), 1))
            got = c.reference(blk, q_wrong, 0.001)
            assert got is not None
            err.append(math.remainder(got[0] - psi0, 2 * math.pi))
            sig.append(got[1])
    err, sig = np.degrees(err), np.degrees(sig)
    inside = float(np.mean(np.abs(err) <= 3.0 * sig))
    ratio = float(np.sqrt(np.mean(err ** 2)) / np.sqrt(np.mean(sig ** 2)))
    print(round(inside, 4), round(ratio, 3))
    assert inside >= 0.98
    assert 0.5 <= ratio <= 1.5


def test_a_disturbance_is_left_out_and_holds_the_compass():
    """A 20 uT field on the body y axis (the sensor model's mag_disturbance) for 30 s: every
    disturbed block is left out of the fit, the compass gives no heading during it and for
    hold_s (10 s) after, and then it does again, with the hard iron as before the
    disturbance (within 0.1 uT)."""
    rng = np.random.default_rng(7)
    h = np.array([4.0, -2.0, 1.0])
    c = _fit(rng, h, np.eye(3), n_blocks=300, soft_iron_diag_sigma=0.0, soft_iron_offdiag_sigma=0.0)
    h_before = c.hard_iron_uT
    got = []
    for i, rpy in enumerate(_attitudes(rng, 60)):
        t0 = 300.0 + i
        extra = np.array([0.0, 20.0, 0.0]) if i < 30 else None
        blk, q = _block(t0, rpy, h, np.eye(3), rng, extra_b=extra)
        c.advance(blk, q[-1])
        got.append(c.reference(blk, q, 0.001))
    assert c.info["blocks_disturbed"] == 30
    print([i for i, g in enumerate(got) if g is None])
    assert all(g is None for g in got[:39])
    assert all(g is not None for g in got[39:])
    assert np.all(np.abs(c.hard_iron_uT - h_before) < 0.1)


def test_in_flight_the_compass_holds_gnss_damped_heading_and_leaves_the_ekf_alone():
    """maneuvering, c172x, industrial-mems, seed 1, with a magnetometer (the sensor model's
    defaults: hard iron 5 uT, soft iron 3 %): ``gnss_damped``'s heading RMS over the run falls
    to below 0.75 of its figure without the compass (measured 1.48 -> 0.92 deg), its level
    RMS does not rise (measured 0.366 -> 0.283 deg), and in every truth mode its heading RMS
    is at most 1.05x the one without.  The compass's hard-iron estimate is within 3 of its
    sigmas (the soft iron's pull on the fit's centre included) of the drawn one on every axis
    (measured -0.45, +0.38, -0.99 uT at 0.92, 0.92, 2.62).  The ``ekf``, which fuses the
    magnetometer itself, is bit-identical with and without the compass."""
    import dataclasses

    from testbed.nav.navigator import navigate
    from testbed.pipeline import run_mission
    from testbed.scoring import nav_errors, truth_at
    r = run_mission("maneuvering", imu="industrial-mems", seed=1, mag=True)
    st = r.streams
    out = {}
    for on in (True, False):
        run = r.run if on else navigate(st["imu"], st["gnss"], st["baro"],
                                        dataclasses.replace(r.config, compass=False),
                                        airspeed=st.get("airspeed"), mag=st.get("mag"))
        k0 = run.row0
        tr = truth_at(r.truth, run.t_s[k0:])
        sol = run.solutions["gnss_damped"]
        e = nav_errors(tr, sol.lat_rad[k0:], sol.lon_rad[k0:], sol.alt_m[k0:], sol.v_n_mps[k0:],
                       sol.q_nb[k0:]).rpy_rad
        mode = tr["mode"].astype(str).to_numpy()
        out[on] = (math.degrees(math.sqrt(np.mean(e[:, 2] ** 2))),
                   math.degrees(math.sqrt(np.mean(e[:, :2] ** 2))),
                   {m: math.degrees(math.sqrt(np.mean(e[mode == m, 2] ** 2))) for m in set(mode)},
                   run)
    print({k: (round(v[0], 3), round(v[1], 3), {m: round(x, 2) for m, x in v[2].items()})
           for k, v in out.items()})
    assert r.run.compass is not None and out[False][3].compass is None
    c = r.run.compass
    d = c.hard_iron_uT - np.asarray(st["mag"].attrs["hard_iron_uT"])
    print(d, c.hard_iron_sigma_uT)
    assert np.all(np.abs(d) < 3.0 * c.hard_iron_sigma_uT)
    assert out[True][0] < 0.75 * out[False][0]
    assert out[True][1] <= out[False][1]
    for m, x in out[True][2].items():
        assert x <= 1.05 * out[False][2][m], m
    a, b = out[True][3].solutions["ekf"], out[False][3].solutions["ekf"]
    assert np.array_equal(a.q_nb, b.q_nb, equal_nan=True)
    assert np.array_equal(a.lat_rad, b.lat_rad, equal_nan=True)
