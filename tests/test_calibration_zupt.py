"""Appendix A: accelerometer scale factors from the zero-velocity stops of a land vehicle."""

from __future__ import annotations

import math

import numpy as np

from testbed.calibration.calfile import load_calibration, write_calibration
from testbed.calibration.zupt import Route, calibrate_zupt, vehicle_truth
from testbed.io.schema import TRUTH_COLS
from testbed.sensors.grades import load_grade


def test_vehicle_truth_and_closure():
    """The kinematic truth is in the truth schema, stops at rest, and closes: a perfect IMU through
    the project's strapdown lands on the surveyed stops (scale factor ~1e-11, cross slope too)."""
    route = Route(legs=3)
    tr, stops = vehicle_truth(route, math.pi / 2)
    assert list(tr.columns) == TRUTH_COLS and (tr["mode"] == "ground").all()
    assert len(stops) == 4 and stops[0][2] == 0
    for r0, r1, _ in stops:
        assert np.all(tr["ve_mps"].to_numpy()[r0 - 1:r1 + 1] == 0.0)
    assert abs(tr["ve_mps"].max() - route.speed_mps) < 1e-9
    r = calibrate_zupt("perfect", route=Route(legs=4))
    for s in r.stages:
        assert abs(s.estimate) < 1e-8 and abs(s.cross_slope) < 1e-8 and s.true == 0.0


def test_zupt_scale_factors_within_their_sigma():
    """book-mems and industrial-mems parts: each stage's scale factor (x: IMU x along the vehicle;
    y: the IMU turned 90 deg) within 3 sigma of the part's true one, and sigma well below the
    grade's spread (the procedure tells something: measured sigma ~0.25 % against 1 % for
    book-mems, ~180 ppm against 2500 ppm for industrial-mems); the sigma from the scatter of 16
    legs is honest (|z| < 3 in all 10 stages here)."""
    zs = []
    for grade, parts, ratio in (("book-mems", (0, 1, 2), 0.4), ("industrial-mems", (0, 1), 0.15)):
        prior = load_grade(grade).accel.scale_factor
        for u in parts:
            r = calibrate_zupt(grade, unit_seed=u)
            assert [s.name for s in r.stages] == ["alpha_xx", "alpha_yy"]
            for s in r.stages:
                assert len(s.legs) == 16 and s.sigma < ratio * prior, (grade, u, s.name, s.sigma)
                zs.append(s.residual / s.sigma)
                assert s.true == r.stages[0].true or s.name == "alpha_yy"
    assert np.abs(zs).max() < 3, zs


def test_zupt_calibration_file(tmp_path):
    r = calibrate_zupt("industrial-mems", unit_seed=3, route=Route(legs=6))
    p = write_calibration(r.calibration(), tmp_path / "zupt.json")
    c = load_calibration(p)
    assert c.procedure == "zupt" and c.unit_seed == 3 and set(c.coefficients) == {"alpha_xx", "alpha_yy"}
    assert c.arrays()["accel_matrix"][1, 1] == r.stages[1].estimate
    assert r.as_json()["coefficients"][0]["true"] == r.stages[0].true
