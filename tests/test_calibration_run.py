"""The navigator compensating with a factory calibration (issue 7, point 3): the hook, the
run and campaign options, and the per-mode effect on the same sensor seed."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from testbed import cli
from testbed.calibration.calfile import Calibration
from testbed.nav.alignment import ImuPrior
from testbed.nav.calibration import apply_calibration
from testbed.nav.navigator import NavConfig, navigate
from testbed.sensors.grades import load_grade
from testbed.sensors.gnss import GNSS_SPECS
from testbed.sensors.sense import SensorSuite, sense

#: every term a factory calibration cannot remove, switched off
NON_CALIBRATABLE = ("bias_rtr", "bias_instability", "random_walk", "rate_random_walk",
                    "quantization", "jitter")


@pytest.fixture(scope="module")
def sensed(flights):
    truth, _ = flights.get("maneuvering")
    grade = load_grade("book-mems")
    streams, errors = sense(truth, SensorSuite(imu=grade, gnss=GNSS_SPECS["single"],
                                               imu_disabled=NON_CALIBRATABLE), seed=4)
    return truth, grade, streams, Calibration.from_imu_errors(errors["imu"])


def test_compensated_stream_is_the_truth(sensed):
    """With only calibratable errors and the true coefficients, what the platforms get is
    the truth's own increments (to the rounding of the exact inverse)."""
    truth, _, streams, cal = sensed
    raw = streams["imu"]
    comp = apply_calibration(raw, cal)
    cols = ["dthx_rad", "dthy_rad", "dthz_rad", "dvx_mps", "dvy_mps", "dvz_mps"]
    want = truth[cols].to_numpy()[1:]
    got, was = comp[cols].to_numpy()[1:], raw[cols].to_numpy()[1:]
    scale = np.abs(want).max(axis=0)
    assert np.max(np.abs(got - want) / scale) < 1e-9
    assert np.max(np.abs(was - want) / scale) > 1e-3          # the raw stream was not


def test_navigator_compensates_before_the_platforms(sensed):
    """navigate(raw, calibration) is navigate(compensated raw) to the bit: the hook is the
    book's ch. 4 compensation of the raw increments, applied before alignment."""
    _, grade, streams, cal = sensed
    prior = ImuPrior(**cal.residual_prior(grade))
    cfg = NavConfig(prior=prior, grade=grade, platforms=("schuler", "ekf"), master=False)
    a = navigate(streams["imu"], streams["gnss"], streams["baro"], dataclasses.replace(cfg, calibration=cal))
    b = navigate(apply_calibration(streams["imu"], cal), streams["gnss"], streams["baro"], cfg)
    for p in ("schuler", "ekf"):
        for x, y in zip(dataclasses.astuple(a.solutions[p]), dataclasses.astuple(b.solutions[p])):
            assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
    c = navigate(streams["imu"], streams["gnss"], streams["baro"], cfg)
    assert not np.array_equal(np.asarray(c.solutions["schuler"].q_nb), np.asarray(a.solutions["schuler"].q_nb))


def test_run_with_a_calibration_file(flights, tmp_path, capsys):
    """testbed run --calibration: the same seed with and without, the per-mode table of each;
    a file of another grade or part is refused (exit 2)."""
    flights.get("maneuvering")
    cal_file = tmp_path / "cal.json"
    assert cli.main(["calibrate", "book-mems", "--procedure", "six-position", "--seed", "1",
                     "--out", str(cal_file)]) == 0
    capsys.readouterr()
    args = ["run", "missions/maneuvering.toml", "--seed", "1", "--json"]
    assert cli.main(args + ["--out", str(tmp_path / "raw")]) == 0
    raw = json.loads(capsys.readouterr().out)
    assert cli.main(args + ["--calibration", str(cal_file), "--out", str(tmp_path / "cal")]) == 0
    cal = json.loads(capsys.readouterr().out)
    assert set(cal["modes"]) == set(raw["modes"]) and cal["modes"] != raw["modes"]
    errors = json.loads((tmp_path / "cal" / "errors.json").read_text())
    assert errors["imu"]["unit_seed"] == 1
    assert cli.main(args[:-1] + ["--imu", "industrial-mems", "--calibration", str(cal_file)]) == 2
    assert "grade: 'book-mems'" in capsys.readouterr().err
    assert cli.main(args[:-1] + ["--unit-seed", "2", "--calibration", str(cal_file)]) == 2
    assert "unit_seed: 1" in capsys.readouterr().err


def test_campaign_calibration_axis(tmp_path):
    from testbed.campaign.spec import load_campaign
    from testbed.errors import InputError
    text = """
[campaign]
name = "cal"
draws = 2
[matrix]
missions = ["maneuvering"]
imu = ["book-mems"]
gnss = ["single"]
"""
    p = tmp_path / "a.toml"
    p.write_text(text)
    plain = load_campaign(p)
    p.write_text(text + 'calibration = ["none", "six-position"]\n')
    both = load_campaign(p)
    assert len(both.runs) == 2 * len(plain.runs)
    # uncalibrated runs keep their ids; calibrated ones are new runs of the same draws
    assert {r.run_id for r in both.runs if r.calibration == "none"} == {r.run_id for r in plain.runs}
    cal = [r for r in both.runs if r.calibration == "six-position"]
    assert len(cal) == 2 and not {r.run_id for r in cal} & {r.run_id for r in plain.runs}
    assert both.manifest()["calibration"] == ["none", "six-position"]
    p.write_text(text + 'calibration = ["factory"]\n')
    with pytest.raises(InputError, match=r"calibration: unknown calibration 'factory' \(no such file\) "
                                         r"\(allowed: none, six-position"):
        load_campaign(p)


def test_campaign_with_one_calibrated_unit(tmp_path, flights, capsys):
    """testbed campaign --calibration FILE: every draw flies the file's part (one unit, many
    power-ons), compensated with it; a file of a grade the matrix does not fly is refused."""
    from testbed.campaign.spec import load_campaign
    from testbed.errors import InputError
    flights.get("maneuvering")
    cal_file = tmp_path / "cal.json"
    assert cli.main(["calibrate", "book-mems", "--procedure", "six-position", "--seed", "5",
                     "--out", str(cal_file)]) == 0
    camp = tmp_path / "c.toml"
    camp.write_text('[campaign]\nname = "unit"\ndraws = 2\n[matrix]\nmissions = ["maneuvering"]\n'
                    'imu = ["book-mems", "industrial-mems"]\ngnss = ["single"]\n')
    c = load_campaign(camp, calibration=str(cal_file))
    assert [r.imu for r in c.runs] == ["book-mems", "book-mems"]       # the file's grade only
    assert {r.calibration for r in c.runs} == {str(cal_file.resolve())}
    out = tmp_path / "out"
    assert cli.main(["campaign", str(camp), "--out", str(out), "--calibration", str(cal_file),
                     "--workers", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["ok"] == 2
    from testbed.campaign import store
    df = store.read_results(out)
    assert set(df["calibration"]) == {str(cal_file.resolve())} and set(df["status"]) == {"ok"}
    camp.write_text(camp.read_text().replace('"book-mems", "industrial-mems"', '"industrial-mems"'))
    with pytest.raises(InputError, match="is of grade 'book-mems', not one of the matrix's imu"):
        load_campaign(camp, calibration=str(cal_file))
