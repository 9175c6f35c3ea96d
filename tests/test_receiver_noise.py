"""The receiver's velocity noise learned from a filter's innovations
(testbed.nav.receiver_noise): on made-up innovation/residual sequences, and in the ``ekf``
on a flown run, where the stream's own estimate is off by the aircraft's motion."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.nav.receiver_noise import VelocityNoise
from testbed.sensors.gnss import GNSS_SPECS

SIGMA = np.array([0.05, 0.05, 0.08])        # the "single" receiver's velocity noise [m/s]


def _feed(vn, n, sigma, outlier_share=0.0, outlier_mps=1.0, seed=100, dt=1.0):
    """n fixes of white noise ``sigma`` (the residual taken as the fix's own noise, the
    innovation as the next one's): every difference is n_{k+1} - n_k, plus ``outlier_mps``
    on a share of them (a manoeuvre the model did not follow)."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, (n, 3)) * sigma
    hit = rng.random(n) < outlier_share
    for k in range(n):
        nu = noise[k] + (outlier_mps if hit[k] else 0.0)
        vn.prior(k * dt, nu)
        vn.posterior(k * dt, noise[k])


def test_the_noise_is_learned():
    """3000 differences of white noise: the MAD scale is the noise within 6 % (its
    standard error at n = 3000 is ~2 %, a little more for the differences' correlation)."""
    vn = VelocityNoise(sigma0_mps=[0.2, 0.2, 0.3], window=3000)
    _feed(vn, 3001, SIGMA)
    assert vn.count == 3000
    s = vn.sigma_mps()
    print("learned", np.round(s, 4))
    assert np.all(np.abs(s / SIGMA - 1.0) < 0.06), s


def test_outliers_bias_the_estimate_up_a_little_and_no_more():
    """The same with 10 % of the differences 1 m/s off (a manoeuvre the model did not
    follow): the median absolute deviation then reads the 56th percentile of the clean
    deviations instead of the 50th, 1.14x the noise, where their RMS would read 6x: the
    estimate is over the noise (the safe side) by less than 25 %."""
    vn = VelocityNoise(sigma0_mps=[0.2, 0.2, 0.3], window=3000)
    _feed(vn, 3001, SIGMA, outlier_share=0.1)
    s = vn.sigma_mps()
    print("learned", np.round(s / SIGMA, 3), "x the noise")
    assert np.all((s > SIGMA) & (s < 1.25 * SIGMA)), s


def test_the_navigators_figure_holds_until_min_count_and_caps_after():
    """Before ``min_count`` differences the navigator's figure is the answer; after, the
    estimate never exceeds it (noise the stream's own differences do not show is not
    there) and never falls below the floor."""
    vn = VelocityNoise(sigma0_mps=[0.2, 0.03, 0.3], min_count=60, floor_mps=0.06)
    _feed(vn, 60, SIGMA)                      # 59 differences
    assert vn.count == 59
    assert np.array_equal(vn.sigma_mps(), [0.2, 0.03, 0.3])
    _feed(vn, 2, SIGMA, seed=101)             # one more difference at the chain's restart
    s = vn.sigma_mps()
    assert s[1] == 0.03                       # capped at the navigator's 0.03
    assert s[0] == pytest.approx(0.06) and s[2] > 0.06   # the floor; the vertical learned


def test_a_broken_chain_or_a_gap_gives_no_difference():
    """A reset between two fixes (broken()) or an interval beyond ``max_gap_s`` leaves that
    pair out: only differences the filter's model spans count."""
    vn = VelocityNoise(sigma0_mps=SIGMA, max_gap_s=2.5)
    vn.posterior(0.0, np.zeros(3))
    vn.broken()
    vn.prior(1.0, np.ones(3))
    assert vn.count == 0
    vn.posterior(1.0, np.zeros(3))
    vn.prior(4.0, np.ones(3))                 # 3 s later: a gap
    assert vn.count == 0
    vn.posterior(4.0, np.zeros(3))
    vn.prior(5.0, np.full(3, np.nan))         # a fix without velocity
    assert vn.count == 0
    vn.posterior(5.0, np.zeros(3))
    vn.prior(6.0, np.ones(3))
    assert vn.count == 1


def _velocity_consistency(truth, run):
    """RMS error / RMS sigma of the ekf's N, E, D velocity after its first two minutes."""
    from testbed.scoring import nav_errors
    s = run.solutions["ekf"]
    sl = slice(run.row0, None)
    e = nav_errors(truth.iloc[sl], s.lat_rad[sl], s.lon_rad[sl], s.alt_m[sl], s.v_n_mps[sl],
                   s.q_nb[sl])
    t = e.t_s - e.t_s[0]
    sig = run.sigmas["ekf"][sl][:, 3:6]
    ok = (t > 120.0) & np.isfinite(sig).all(axis=1)
    return (np.sqrt(np.mean(e.vel_ned_mps[ok] ** 2, axis=0))
            / np.sqrt(np.mean(sig[ok] ** 2, axis=0)))


@pytest.fixture(scope="module")
def flown(flights):
    """The ekf alone on maneuvering (c172x, 45-60 deg turns, climbs, pull-ups),
    industrial-mems, the 1 Hz "single" receiver, seed 1: (truth, the run learning the noise,
    the run on the navigator's figure given as the receiver's)."""
    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig, navigate
    from testbed.sensors.grades import load_grade
    from testbed.sensors.sense import SensorSuite, sense
    truth, _ = flights.get("maneuvering")
    grade = load_grade("industrial-mems")
    st, _ = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=1)
    cfg = dict(prior=ImuPrior.from_grade(grade), grade=grade, platforms=("ekf",), master=False)
    learned = navigate(st["imu"], st["gnss"], st["baro"], NavConfig(**cfg))
    given = navigate(st["imu"], st["gnss"], st["baro"],
                     NavConfig(**cfg, gnss_vel_sigma_mps=tuple(learned.info["gnss_vel_sigma_mps"])))
    return truth, learned, given


def test_the_ekf_learns_the_receivers_velocity_noise(flown):
    """At 1 Hz the stream's second differences carry the aircraft's motion: the navigator's
    figure is over 1.3x the noise on some axis (measured 0.080, 0.077, 0.141 m/s against
    0.05, 0.05, 0.08).  The ekf's estimate from its innovations lies within -10 % .. +25 %
    of the noise on every axis (measured 0.056, 0.051, 0.079), and its velocity sigma is
    more honest for it: RMS error / RMS sigma after the first two minutes up by at least
    0.1 on every axis against the same filter given the navigator's figure (measured
    0.66, 0.69, 0.51 -> 0.86, 0.82, 0.64), and not above 1 (optimistic)."""
    truth, learned, given = flown
    assert GNSS_SPECS["single"].vel_sigma_mps == tuple(SIGMA)
    nav = np.asarray(learned.info["gnss_vel_sigma_mps"])
    sv = np.asarray(learned.info["filters"]["ekf"]["gnss_vel_sigma_mps"])
    assert "gnss_vel_sigma_mps" not in given.info["filters"]["ekf"]     # a figure given stays
    r_l, r_g = _velocity_consistency(truth, learned), _velocity_consistency(truth, given)
    print("navigator's figure", np.round(nav, 3), "ekf's", np.round(sv, 3),
          "velocity RMS error / RMS sigma", np.round(r_g, 2), "->", np.round(r_l, 2))
    assert np.max(nav / SIGMA) > 1.3, nav
    assert np.all(sv > 0.9 * SIGMA) and np.all(sv < 1.25 * SIGMA), sv
    assert np.all(r_l > r_g + 0.1), (r_g, r_l)
    assert np.all(r_l < 1.0), r_l
