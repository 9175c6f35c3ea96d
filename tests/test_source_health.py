"""The aiding-source monitor (testbed.nav.source_health): when a source is refused and taken
back, on made-up innovations, and in the ekf on a flown run with a magnetometer disturbance
and a frozen airspeed."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.nav.source_health import InnovationMonitor, frozen


def _feed(mon, nus, hph=0.0, t0=0.0, dt=1.0):
    """admit() over innovation vectors nus, one tick each: the list of verdicts."""
    return [mon.admit(t0 + i * dt, np.asarray(nu, float), np.full(len(nu), hph / len(nu)))
            for i, nu in enumerate(nus)]


def test_noise_at_the_baseline_is_never_refused():
    """Gaussian innovations of the floor's power: g = chi2(3)/3 has P(g > k = 4) = 7e-5 a
    tick and the CUSUM needs its excesses to sum past h = 20: 10 000 ticks, no refusal."""
    rng = np.random.default_rng(100)
    mon = InnovationMonitor(floor=4.0)
    assert all(_feed(mon, rng.normal(0.0, 2.0, (10_000, 3))))
    assert mon.cusum < mon.h


def test_a_step_is_refused_in_the_tick_its_excess_passes_h():
    """After quiet ticks at the floor, a step of power ratio g: refused at the first tick
    where the summed excess sum(g - k) exceeds h, i.e. after ceil(h / (g - k)) ticks."""
    for g, ticks in ((30.0, 1), (9.0, 5), (6.0, 11)):
        mon = InnovationMonitor(floor=1.0)
        _feed(mon, np.zeros((20, 3)))
        step = np.full(3, np.sqrt(g))               # power per row g over the floor 1
        got = _feed(mon, [step] * 15, t0=20.0)
        assert got.index(False) + 1 == ticks, g
        assert mon.refused_since == 20.0 + ticks - 1


def test_the_predicted_share_counts_as_expected_power():
    """The same innovation with the filter's H P H^T beside the baseline is not a fault:
    a source whose own error states have just been reset may show large innovations."""
    mon = InnovationMonitor(floor=1.0)
    nu = np.full(3, 20.0)
    assert all(_feed(mon, [nu] * 30, hph=3 * 400.0))


def test_readmission_after_a_passing_fault_and_relearning_after_a_lasting_one():
    mon = InnovationMonitor(floor=1.0, clear_ticks=3, relearn_s=20.0)
    big, small = np.full(3, 10.0), np.zeros(3)
    got = _feed(mon, [big] * 5 + [small] * 5)
    # refused at tick 0 (g = 100), three clear ticks (5, 6, 7) needed: admitted again at 7
    assert got == [False] * 7 + [True] * 3
    assert mon.refused_since is None and mon.cusum == 0.0
    # a lasting fault: refused at 10, the relearning due 20 s later, not before
    _feed(mon, [big], t0=10.0)
    assert not mon.relearn_due(29.9) and mon.relearn_due(30.0)
    mon.readmit()
    assert mon.refused_since is None


def test_a_fault_does_not_teach_the_baseline():
    """The baseline learns only from ticks below k: a fault's build-up leaves it alone."""
    mon = InnovationMonitor(floor=1.0, h=1e9, cap=2e9)
    _feed(mon, [np.full(3, 3.0)] * 100)             # g = 9 > k: never learned
    assert mon.power == 1.0
    _feed(mon, [np.full(3, 1.5)] * 600, t0=100.0)   # g = 2.25 < k: learned, tau 60 s
    assert mon.power == pytest.approx(2.25, rel=1e-3)


def test_frozen_readings():
    rng = np.random.default_rng(101)
    moving = 25.0 + rng.normal(0.0, 0.3, 20)
    assert not frozen(moving)
    assert frozen(np.full(20, 24.37))
    assert not frozen(np.full(4, 24.37))            # too few samples to tell
    assert not frozen(np.zeros(20))                 # below the sensor's range: 0, not frozen
    held = np.r_[np.full(10, 24.37), np.nan, np.full(9, 24.37)]
    assert frozen(held)


def test_the_ekf_refuses_a_frozen_airspeed_and_a_disturbed_magnetometer(flights):
    """maneuvering, book-mems, seed 1, magnetometer: the airspeed frozen 300-360 s, then a
    20 uT disturbance on body y from 420 s to the end.  The ekf refuses the airspeed at the
    first tick whose block is all frozen and takes it back when it moves again; it refuses
    the magnetometer at the first tick after the onset (innovation power 32x its baseline)
    and re-learns the hard iron 20 s later.  Its heading RMS from 460 s on: measured 0.32 deg
    (0.19 without the faults), bound 0.5; on the same streams without the monitors the
    disturbance is pulled into the heading: 13.4 deg, bound >= 3."""
    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig, navigate
    from testbed.rotations import euler_from_quat, wrap_pi
    from testbed.sensors.faults import parse_faults
    from testbed.sensors.gnss import GNSS_SPECS
    from testbed.sensors.grades import load_grade
    from testbed.sensors.mag import MagSpec
    from testbed.sensors.sense import SensorSuite, sense

    truth, _ = flights.get("maneuvering")
    grade = load_grade("book-mems")
    suite = SensorSuite(imu=grade, gnss=GNSS_SPECS["single"], mag=MagSpec(),
                        faults=parse_faults(["airspeed_frozen,start_s=300,duration_s=60",
                                             "mag_disturbance,start_s=420"]))
    streams, _ = sense(truth, suite, seed=1)

    def nav(params):
        return navigate(streams["imu"], streams["gnss"], streams["baro"],
                        NavConfig(prior=ImuPrior.from_grade(grade), grade=grade, master=False,
                                  params=params),
                        airspeed=streams["airspeed"], mag=streams["mag"])

    def heading_rms_deg(run, t0):
        t = run.t_s[run.row0:]
        psi = np.asarray(euler_from_quat(run.solutions["ekf"].q_nb[run.row0:]))[2]
        psi_t = np.interp(t, truth["t_s"], np.unwrap(truth["yaw_rad"]))
        late = t >= t0
        return float(np.degrees(np.sqrt(np.mean(wrap_pi(psi[late] - psi_t[late]) ** 2))))

    run = nav({})
    rej = run.rejections["ekf"]
    tas, mag = rej["airspeed"], rej["mag"]
    assert 300.0 < tas[0] <= 302.0 and 358.0 <= tas[-1] < 360.0     # the blocks frozen whole
    assert len(tas) == 59
    assert 420.0 < mag[0] <= 422.0
    events = dict((m, t) for t, m in run.info["events"]["ekf"])
    assert events["magnetometer's hard iron re-learned"] == pytest.approx(mag[0] + 20.0)
    assert heading_rms_deg(run, 460.0) <= 0.5
    off = nav({"ekf": {"mag_monitor": False, "airspeed_stale_s": 0.0}})
    assert "mag" not in off.rejections.get("ekf", {})
    assert heading_rms_deg(off, 460.0) >= 3.0
