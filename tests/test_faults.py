"""Injected faults (testbed.sensors.faults): parsing, what each does to the streams (exactly,
and nothing else), a platform's gyro step in the navigator (against the Schuler platform's
analytic heading drift), the fault scores, and the campaign's fault schedules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import MANEUVERING_RUN
from testbed.errors import InputError
from testbed.sensors.faults import Fault, parse_fault, parse_faults
from testbed.sensors.grades import load_grade
from testbed.sensors.mag import MagSpec
from testbed.sensors.sense import SensorSuite, sense


def test_text_form_parses_back_and_defaults():
    f = parse_fault("gyro_step,axis=x,start_s=120.5,duration_s=30,target=scalar")
    assert f == Fault("gyro_step", 120.5, 30.0, "x", 10.0, "scalar")
    assert parse_fault(f.text()) == f
    m = parse_fault({"kind": "mag_disturbance", "start_s": 5})
    assert (m.axis, m.size, m.duration_s, m.target) == ("y", 20.0, math.inf, "imu")
    a = parse_fault("airspeed_frozen,start_s=60")
    assert a.axis == "" and math.isnan(a.size) and parse_fault(a.text()) == a
    assert parse_faults(["none", "", a]) == (a,)


@pytest.mark.parametrize("text, words", [
    ("gyro_jump,start_s=1", "kind 'gyro_jump' is not a fault kind (allowed: gyro_step"),
    ("gyro_step,axis=w,start_s=1", "axis 'w' is not a body axis (allowed: x, y, z)"),
    ("gyro_step,axis=z", "start_s is missing"),
    ("gyro_step,start_s=-1", "start_s -1 is out of range"),
    ("gyro_step,start_s=1,duration_s=0", "duration_s 0 is out of range"),
    ("gyro_step,start_s=1,colour=red", "unknown key colour"),
    ("gyro_step,start_s=x", "start_s 'x' is not a number"),
    ("mag_disturbance,start_s=1,target=ekf", "only a gyro_step can be put into one platform"),
    ("airspeed_frozen,start_s=1,size=3", "takes no axis or size"),
    ("gyro_step,start_s", "'start_s' is not key=value"),
])
def test_bad_faults_name_the_field_and_what_is_allowed(text, words):
    with pytest.raises(InputError) as e:
        parse_faults([text], source="--fault")
    assert str(e.value).startswith("--fault: faults[0]: ") and words in str(e.value)


def test_a_target_must_be_a_platform_of_the_run():
    with pytest.raises(InputError, match=r"target 'ekff' is not a platform of this run \(allowed: imu, ekf"):
        parse_fault("gyro_step,start_s=1,target=ekff", platforms=("ekf", "scalar"))


def _short(truth, t_end_s=120.0):
    return truth[truth["t_s"] <= t_end_s].reset_index(drop=True)


def test_sensor_faults_change_exactly_their_window(flights):
    truth = _short(flights.get("maneuvering")[0])
    grade = load_grade("industrial-mems")
    suite = SensorSuite(imu=grade, mag=MagSpec())
    base, _ = sense(truth, suite, seed=7)
    faults = parse_faults(["gyro_step,axis=y,start_s=40,duration_s=30,size=10",
                           "airspeed_frozen,start_s=50,duration_s=20",
                           "mag_disturbance,axis=z,start_s=60,size=25"])
    suite.faults = faults
    got, errors = sense(truth, suite, seed=7)
    rate = 10.0 * grade.gyro.bias_instability
    # the gyro step is part of the recorded bias: exactly the step inside, nothing outside
    tb = base["imu_bias"]["t_s"].to_numpy()
    dby = got["imu_bias"]["gyro_bias_y_radps"].to_numpy() - base["imu_bias"]["gyro_bias_y_radps"].to_numpy()
    inside = (tb >= 40.0) & (tb < 70.0)
    np.testing.assert_allclose(dby[inside], rate, rtol=1e-12)
    assert np.all(dby[~inside & np.isfinite(dby)] == 0.0)
    for c in ("gyro_bias_x_radps", "gyro_bias_z_radps"):
        assert np.array_equal(got["imu_bias"][c].to_numpy(), base["imu_bias"][c].to_numpy(), equal_nan=True)
    # and in the increments: the quantizer carries its residual, so the summed angle is the
    # step's to within a quantum at every sample (and nothing before the onset)
    dth = got["imu"]["dthy_rad"].to_numpy() - base["imu"]["dthy_rad"].to_numpy()
    dt = np.diff(tb, prepend=tb[0])
    expect = np.cumsum(np.where(inside, rate * dt, 0.0))      # the increments ending inside
    lsb = grade.gyro.lsb
    assert np.all(np.abs(np.cumsum(dth) - expect) <= lsb * (1.0 + 1e-6))
    assert np.all(dth[tb < 40.0] == 0.0)
    # the airspeed holds its last reading before the onset, and only in the window
    ta = base["airspeed"]["t_s"].to_numpy()
    wa = (ta >= 50.0) & (ta < 70.0)
    last = base["airspeed"]["tas_mps"].to_numpy()[ta < 50.0][-1]
    assert np.all(got["airspeed"]["tas_mps"].to_numpy()[wa] == last)
    assert np.array_equal(got["airspeed"]["tas_mps"].to_numpy()[~wa], base["airspeed"]["tas_mps"].to_numpy()[~wa])
    # the magnetometer gains 25 uT on body z from 60 s on; x and y untouched
    tm = base["mag"]["t_s"].to_numpy()
    dz = got["mag"]["mz_uT"].to_numpy() - base["mag"]["mz_uT"].to_numpy()
    np.testing.assert_allclose(dz[tm >= 60.0], 25.0, atol=1e-9)
    assert np.all(dz[tm < 60.0] == 0.0)
    assert np.array_equal(got["mag"]["mx_uT"].to_numpy(), base["mag"]["mx_uT"].to_numpy())
    # every other stream is bit-identical: a fault changes no draw
    for k in ("gnss", "baro"):
        assert got[k].equals(base[k])
    assert [f["kind"] for f in errors["faults"]] == ["gyro_step", "airspeed_frozen", "mag_disturbance"]
    assert errors["faults"][1]["samples"] == int(wa.sum())


def test_a_stream_fault_needs_its_stream(flights):
    truth = _short(flights.get("maneuvering")[0], 30.0)
    suite = SensorSuite(imu=load_grade("industrial-mems"),
                        faults=parse_faults(["mag_disturbance,start_s=10"]))
    with pytest.raises(InputError, match="mag_disturbance: the run has no magnetometer"):
        sense(truth, suite, seed=1)


def test_a_platform_gyro_step_turns_only_that_platform(flights):
    """A z gyro step of rate w in the Schuler platform's increments from t0: the platform has
    no heading law, so its heading departs from the unfaulted run's by the integral of
    w cos(roll) / cos(pitch); every other platform's solution is bit-identical."""
    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig, navigate
    from testbed.rotations import euler_from_quat
    from testbed.sensors.gnss import GNSS_SPECS

    truth = _short(flights.get("maneuvering")[0], 240.0)
    grade = load_grade("industrial-mems")
    streams, _ = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=3)

    def nav(faults):
        return navigate(streams["imu"], streams["gnss"], streams["baro"],
                        NavConfig(prior=ImuPrior.from_grade(grade), grade=grade, master=False,
                                  faults=parse_faults(faults)))
    a = nav([])
    b = nav(["gyro_step,axis=z,start_s=150,size=10,target=schuler"])
    t = a.t_s
    for p in a.solutions:
        if p != "schuler":
            assert np.array_equal(a.solutions[p].q_nb, b.solutions[p].q_nb, equal_nan=True), p
    ya = np.unwrap(np.asarray(euler_from_quat(a.solutions["schuler"].q_nb[a.row0:]))[2])
    yb = np.unwrap(np.asarray(euler_from_quat(b.solutions["schuler"].q_nb[a.row0:]))[2])
    tt = t[a.row0:]
    w = 10.0 * grade.gyro.bias_instability
    # a turn about body z moves the Euler heading by cos(roll) / cos(pitch) of it
    r, q = (np.interp(tt, truth["t_s"], truth[c]) for c in ("roll_rad", "pitch_rad"))
    dt = np.diff(tt, prepend=tt[0])
    expect = np.cumsum(np.where(tt > 150.0, w * np.cos(r) / np.cos(q) * dt, 0.0))
    assert np.all(yb[tt < 150.0] == ya[tt < 150.0])
    late = tt > 170.0
    # within 1 % and a quarter second of the rate (measured: 0.2 % at the end, 7e-5 rad at
    # most early on; the projection uses the truth's attitude, the platform turns with its own)
    np.testing.assert_allclose(yb[late] - ya[late], expect[late], rtol=0.01, atol=0.25 * w)
    assert b.info["faults"][0]["target"] == "schuler"


def test_no_fault_run_convicts_no_healthy_platform(navigated):
    """The claim for runs without faults: no platform is convicted while inside its 3 sigma
    for more than 1 % of the run (maneuvering, industrial-mems, seed 1: measured 0 %)."""
    _, _, score = navigated.get(*MANEUVERING_RUN)
    fd = score["fault_detection"]
    assert set(fd["platforms"]) >= {"ekf", "scalar", "gnss_damped", "self_damped", "schuler"}
    for p, d in fd["platforms"].items():
        assert d["healthy_convicted_share"] <= 0.01, p
    assert fd["faults"] == []


FAULT_CAMPAIGN = """
[campaign]
name = "t"
draws = 2
[matrix]
missions = ["maneuvering"]
imu = ["book-mems"]
gnss = ["single"]
[[outage_schedules]]
name = "none"
outages = []
[[outage_schedules]]
name = "ekf-gyro"
outages = []
faults = ["gyro_step,axis=z,start_s=300,target=ekf"]
"""


def test_fault_schedules_are_a_campaign_axis(tmp_path):
    from testbed.campaign.spec import load_campaign
    p = tmp_path / "c.toml"
    p.write_text(FAULT_CAMPAIGN)
    c = load_campaign(p)
    p2 = tmp_path / "plain.toml"
    p2.write_text(FAULT_CAMPAIGN.split("[[outage_schedules]]\nname = \"ekf-gyro\"")[0])
    plain = load_campaign(p2)
    by = {r.schedule: [] for r in c.runs}
    for r in c.runs:
        by[r.schedule].append(r)
    # the schedule without faults keeps the ids it has without the fault schedule beside it
    assert [r.run_id for r in by["none"]] == [r.run_id for r in plain.runs]
    assert all(r.faults == () and "faults" not in r.params() for r in by["none"])
    assert all(r.params()["faults"] == ["gyro_step,start_s=300,axis=z,size=10,target=ekf"]
               for r in by["ekf-gyro"])
    assert c.manifest()["schedule_faults"] == {"ekf-gyro": ["gyro_step,start_s=300,axis=z,size=10,target=ekf"]}


def test_a_bad_fault_in_a_schedule_names_the_file_and_table(tmp_path):
    from testbed.campaign.spec import load_campaign
    p = tmp_path / "c.toml"
    p.write_text(FAULT_CAMPAIGN.replace("axis=z", "axis=q"))
    with pytest.raises(InputError) as e:
        load_campaign(p)
    assert f"{p}: outage_schedules[1]: faults[0]: axis 'q' is not a body axis" in str(e.value)


@pytest.mark.parametrize("fault, words", [
    ("gyro_step,axis=q,start_s=1", "--fault: faults[0]: axis 'q' is not a body axis"),
    ("gyro_step,start_s=5000", "faults: faults[0]: start_s 5000 is outside the flight"),
    ("gyro_step,start_s=100,target=nobody", "target 'nobody' is not a platform of this run"),
])
def test_run_rejects_a_bad_fault_with_exit_2(flights, tmp_path, capsys, fault, words):
    from testbed.cli import main
    flights.get("maneuvering")               # the flight is in the truth cache
    rc = main(["run", "maneuvering", "--imu", "industrial-mems", "--fault", fault,
               "--out", str(tmp_path / "r")])
    assert rc == 2 and words in capsys.readouterr().err


@pytest.mark.parametrize("crab_in_climb", [False, True])
def test_the_master_leaves_an_ekf_whose_heading_drifts(flights, crab_in_climb):
    """A 10x bias-instability z gyro step in the ekf's increments (book-mems: 0.3 deg/s) from
    300 s, maneuvering, seed 1, no air data.  The step comes as the aircraft enters an 80 s
    straight climb, where the zero-sideslip row is off (the P-factor sideslip).

    With the ekf's crab row off there (``crab_in_climb=False``), nothing observes its heading
    in the climb and it drifts (18 deg by the climb's end): the drift detector convicts it
    within 40 s, and the master leans on it for at most 15 s at a stretch while it is beyond
    its 3 sigma (measured: convicted after 38 s, longest exposure 12.8 s; 58 s without the
    detector, tuning seeds).  Its accusers are scalar and the free-inertial heading's change
    over 60 s (the rate witness): the free-inertial platforms' own sigma, tens of degrees
    after 300 s, lets them accuse nobody by value.

    With the crab row (the default) the ekf learns the step as a vertical gyro bias from the
    heading's drift against the GNSS track, once the row runs, 30 s into the climb (22 s
    after the onset: 6.6 deg of drift at 0.3 deg/s before it can act): its heading within
    8 deg (measured 5.8), nothing to convict, and the master's longest exposure within the
    same 15 s (measured 1.85 s)."""
    from testbed.nav.alignment import ImuPrior
    from testbed.nav.navigator import NavConfig, navigate
    from testbed.scoring import run_errors, score_run
    from testbed.sensors.gnss import GNSS_SPECS

    truth, _ = flights.get("maneuvering")
    grade = load_grade("book-mems")
    streams, _ = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"]), seed=1)
    run = navigate(streams["imu"], streams["gnss"], streams["baro"],
                   NavConfig(prior=ImuPrior.from_grade(grade), grade=grade,
                             params={"ekf": {"crab_in_climb": crab_in_climb}},
                             faults=parse_faults(["gyro_step,axis=z,start_s=300,target=ekf"])))
    fd = score_run(truth, run, [], mission="maneuvering", aircraft="c172x", imu="book-mems",
                   seed=1)["fault_detection"]
    f = fd["faults"][0]
    assert f["affected"] == ["ekf"]
    assert f["longest_exposure_s"] <= 15.0
    conv = f["platforms"]["ekf"]["convicted_after_s"]
    if not crab_in_climb:
        assert conv is not None and conv <= 40.0
    else:
        T, errs = run_errors(truth, run)
        after = T["t_s"].to_numpy(float) >= 300.0
        assert np.degrees(np.abs(errs["ekf"].rpy_rad[after, 2])).max() < 8.0
