"""Factory calibration (issue 7): table truth, noise model, estimates within their sigma, honest
sigmas, observability, the calibration file and ``testbed calibrate``."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

from testbed import cli
from testbed.calibration import coefficients as co
from testbed.calibration.calfile import Calibration, load_calibration, write_calibration
from testbed.calibration.estimate import _Group, _noise_cov, calibrate, calibration_run_seed
from testbed.calibration.table import PROCEDURES, face, schedule, table_truth
from testbed.errors import InputError
from testbed.io.schema import DTHETA_COLS, DV_COLS, FORCE_COLS, RATE_COLS
from testbed.sensors.grades import GRADES_DIR, SensorSpec, list_grades, load_grade
from testbed.sensors.imu import simulate_imu


def main(argv: list[str]) -> int:
    """``testbed calibrate ARGV``: the exit code."""
    return cli.main(["calibrate", *argv])


def _kind(x) -> str:
    return co.BY_NAME[x.name].kind


@functools.lru_cache(maxsize=None)
def _cal(grade: str, procedure: str, unit_seed: int):
    return calibrate(grade, procedure, unit_seed=unit_seed)


# ---------------------------------------------------------------------------
# the coefficients and the table
# ---------------------------------------------------------------------------

def test_coefficient_catalogue_matches_the_sensor_model():
    """42 coefficients of eq. 7.1; packing the realized values gives back the model's arrays."""
    assert len(co.COEFFICIENTS) == 42 and len(set(co.NAMES)) == 42
    assert sum(c.sensor == "accel" for c in co.COEFFICIENTS) == 12
    assert {c.name for c in co.COEFFICIENTS if c.kind == "g_sensitivity"} >= {"beta_xyz", "beta_zyx", "beta_yxx"}
    assert "beta_xxy" not in co.BY_NAME            # beta_iik: no term (rate about the gyro's own axis)
    tr = table_truth(schedule("six-position", 100.0))
    e = simulate_imu(tr.iloc[:10], load_grade("book-mems"), seed=1, unit_seed=4).errors
    p = co.pack({c.name: co.true_value(c, e) for c in co.COEFFICIENTS})
    assert np.array_equal(p["accel_matrix"], np.array(e["accel"]["error_matrix"]))
    assert np.array_equal(p["gyro_matrix"], np.array(e["gyro"]["error_matrix"]))
    assert np.array_equal(p["gyro_g_rad_per_mps2"], np.array(e["gyro"]["g_misalignment_rad_per_mps2"]))
    assert np.array_equal(p["gyro_bias_radps"], np.array(e["gyro"]["bias_fixed"]))


def test_table_truth_is_the_integral_of_rate_and_force():
    """Closed-form increments = numerical quadrature of w_ib^b(t), f^b(t) of the rotating table;
    moves end exactly on the next face; the static dwells are static_truth's."""
    from testbed import earth

    sch = schedule("rate-table", 100.0)
    tr = table_truth(sch)
    w_n, g_n = earth.earth_rate_n(sch.lat_rad), earth.gravity_j2_n(sch.lat_rad, sch.alt_m)
    C = sch.C_nb0.copy()
    checked = 0
    for r0, r1, s in sch.rows():
        if not s.static and s.used and checked < 3:
            e = np.asarray(s.axis_b)
            K = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
            for k in (0, 17, s.n - 1):                  # a few intervals of the segment
                tg, wg = np.polynomial.legendre.leggauss(16)
                tt = (k + 0.5 + 0.5 * tg) * sch.dt_s
                dth = np.zeros(3)
                dv = np.zeros(3)
                for ti, wi in zip(tt, wg):
                    a = s.rate_radps * ti
                    R = np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K
                    C_bn = (C @ R).T
                    dth += 0.5 * sch.dt_s * wi * (s.rate_radps * e + C_bn @ w_n)
                    dv += 0.5 * sch.dt_s * wi * (-C_bn @ g_n)
                assert np.allclose(tr.loc[r0 + k, DTHETA_COLS].to_numpy(float), dth, rtol=0, atol=1e-15)
                assert np.allclose(tr.loc[r0 + k, DV_COLS].to_numpy(float), dv, rtol=0, atol=1e-14)
            checked += 1
        if not s.static:
            C = C @ _rot(np.asarray(s.axis_b), s.rate_radps * s.n * sch.dt_s)
        else:                                           # a dwell: force = -C_bn g, rate = C_bn w_ie
            row = tr.loc[r0 + 1]
            assert np.allclose(row[FORCE_COLS].to_numpy(float), -C.T @ g_n, atol=1e-12)
            assert np.allclose(row[RATE_COLS].to_numpy(float), C.T @ w_n, atol=1e-18)
            assert min(np.abs(C - face(a, sg)).max() for a in range(3) for sg in (1, -1)) < 1e-9
    assert checked == 3


def _rot(e, ang):
    K = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def test_noise_covariance_equals_brute_force():
    """The observation covariance (white, Gauss-Markov, random walks, carried quantization) equals
    W^T C W with C the sample-level covariance of the process simulate_imu draws."""
    rng = np.random.default_rng(0)
    dt, n = 0.1, 60

    def orth(k, m):
        return np.linalg.qr(rng.standard_normal((k, m)))[0]
    groups = [_Group(1, np.full((10, 1), 10 ** -0.5)), _Group(11, orth(15, 3)), _Group(31, orth(15, 2)),
              _Group(46, np.full((15, 1), 15 ** -0.5))]
    W = np.zeros((n + 1, sum(g.W.shape[1] for g in groups)))
    c = 0
    for g in groups:
        W[g.s:g.e + 1, c:c + g.W.shape[1]] = g.W
        c += g.W.shape[1]
    k = np.arange(n + 1) - 1.0                          # interval index of each row
    D = np.eye(n + 1) - np.eye(n + 1, k=-1)             # increments' error r_k - r_{k-1}
    D[0] = 0.0
    V = np.eye(n + 1) / 12.0 * 0.01 ** 2
    V[0, 0] = 0.0
    cases = [(SensorSpec(bias_instability=0.3, bias_tau_s=1.5), 0.0,
              lambda s: s.gm_sigma ** 2 * math.exp(-dt / s.bias_tau_s) ** np.abs(k[:, None] - k[None, :])),
             (SensorSpec(bias_instability=0.3, bias_tau_s=2.0, bias_model="random-walk"), 0.0,
              lambda s: s.bias_instability ** 2 / s.bias_tau_s * dt * (np.minimum.outer(k, k) + 1)),
             (SensorSpec(rate_random_walk=0.2), 0.0, lambda s: 0.04 * dt * (np.minimum.outer(k, k) + 1)),
             (SensorSpec(lsb=0.01), 0.0, lambda s: D @ V @ D.T / dt ** 2),
             (SensorSpec(), 0.7, lambda s: np.eye(n + 1) * 0.49 / dt)]
    for spec, N, cov in cases:
        R = _noise_cov(groups, spec, N, dt)
        Rb = W.T @ cov(spec) @ W
        assert np.abs(R - Rb).max() <= 1e-12 * np.abs(Rb).max() + 1e-23


# ---------------------------------------------------------------------------
# estimates, sigmas, observability
# ---------------------------------------------------------------------------

HONEST_SEEDS = 6


def test_each_procedure_recovers_every_coefficient_within_3_sigma_and_sigmas_are_honest():
    """book-mems (in-run drift dominates) on every procedure, tactical (white noise dominates) on
    the full one, 6 parts each (unit seeds distinct per procedure, so draws are independent).

    z = (estimate - true)/sigma over n ~ 800 coefficient x part samples: if sigma is honest, z is
    N(0, 1).  Bounds: per procedure at most k exceedances of 3 sigma, k the 99.9 % quantile of
    Binomial(n_p, 0.0027) (about 4 for n_p = 250); |z| < 4.5 everywhere (6.8e-6 per sample, 0.5 % over
    all); the share inside 1 sigma 0.6827 +- 4 binomial sd (sd = sqrt(p (1-p) / n) = 0.017; 4 rather
    than 3 because the estimates within one calibration are correlated); chi^2/dof of the fits
    1 +- 0.05 on average.
    """
    from scipy.stats import binom

    zs, chi = [], []
    cases = [("book-mems", p) for p in PROCEDURES] + [("tactical", "full")]
    for c, (grade, proc) in enumerate(cases):
        zp = []
        for u in range(HONEST_SEEDS):
            r = _cal(grade, proc, 1000 + 100 * c + u)
            for x in r.coefficients:
                if x.observable:
                    assert x.sigma > 0 and math.isfinite(x.estimate)
                    zp.append(x.residual / x.sigma)
            chi += [f.chi2_per_dof for f in r.fits]
        zp = np.array(zp)
        k = binom.ppf(0.999, len(zp), 0.0027)
        assert np.sum(np.abs(zp) > 3) <= k, (grade, proc, np.sort(np.abs(zp))[-5:])
        zs.extend(zp)
    zs = np.array(zs)
    assert np.abs(zs).max() < 4.5
    share = np.mean(np.abs(zs) < 1)
    sd = math.sqrt(0.6827 * 0.3173 / len(zs))
    assert abs(share - 0.6827) < 4 * sd, (share, len(zs))
    assert abs(np.mean(chi) - 1.0) < 0.05


def test_noise_free_full_calibration_is_exact():
    """Every term calibration cannot remove switched off: the full procedure recovers all 42
    coefficients to rounding (the observations are exactly linear in them), with sigmas at the
    numerical floor that still cover the rounding."""
    off = ("bias_rtr", "bias_instability", "random_walk", "rate_random_walk", "quantization", "saturation")
    r = calibrate("book-mems", "full", unit_seed=4, disabled=off)
    assert all(c.observable for c in r.coefficients)
    assert max(abs(c.residual) / c.prior for c in r.coefficients) < 1e-9
    assert max(abs(c.residual) / c.sigma for c in r.coefficients) < 3
    # a notebook shows one line, not the fits and the error record
    assert repr(r).startswith("CalibrationResult(procedure='full', grade='book-mems'")
    assert "42 of 42 coefficients estimated" in repr(r) and "\n" not in repr(r) and len(repr(r)) < 200


def test_six_position_reports_what_it_cannot_separate():
    """Six faces at one heading: the accelerometers are fully determined; of the gyros only the
    biases; the rest (Earth rate is the only rate) is too weak or not separable, and given as
    such: no estimate, a reason.  The full procedure determines all 42."""
    r = _cal("book-mems", "six-position", 3)
    by = r.by_name()
    for c in co.COEFFICIENTS:
        x = by[c.name]
        if c.sensor == "accel" or c.kind == "bias":
            assert x.observable and x.estimate is not None, c.name
        else:
            assert not x.observable and x.estimate is None and x.sigma is None, c.name
            assert x.reason.startswith(("too weak in six-position", "not separable by six-position")), x.reason
    tied = [c for c in r.coefficients if c.reason and c.reason.startswith("not separable")]
    assert tied and all(_kind(c) == "g_sensitivity" for c in tied)
    weak = by["beta_xx"]
    assert weak.sigma_data > weak.prior                 # Earth rate cannot fix a 1 % scale factor
    j = r.as_json()
    assert j["coefficients"][co.NAMES.index("beta_xx")]["estimate"] is None
    full = _cal("book-mems", "full", 1000 + 100 * 3)
    assert all(x.observable for x in full.coefficients)
    # twelve positions (two headings) separate more of the gyro terms, but still too weakly
    tw = _cal("book-mems", "twelve-position", 3).by_name()
    assert not tw["beta_xx"].observable and tw["beta_xx"].reason.startswith("too weak")


def test_every_grade_and_procedure_calibrates():
    """Sane results for every shipped grade x procedure; a grade without a term holds it at 0
    (tactical: no g-sensitivity; perfect: nothing to calibrate)."""
    for grade in list_grades():
        for proc in PROCEDURES:
            if grade in ("book-mems", "tactical") and proc != "six-position":
                continue                                # covered by the honesty test
            r = _cal(grade, proc, 7)
            json.dumps(r.as_json(), allow_nan=False)
            for x in r.coefficients:
                if x.prior == 0:
                    assert not x.observable and x.reason.startswith("held at 0")
                elif x.observable:
                    assert 0 < x.sigma and abs(x.residual) < 5 * x.sigma, (grade, proc, x.name)
            if grade == "tactical":
                assert all(not x.observable for x in r.coefficients if _kind(x) == "g_sensitivity")


def test_calibration_run_is_not_the_flight_run():
    """The calibration run's seed is derived from the part, never equal to it: testbed run --seed N
    flies part N with run seed N, and sharing its turn-on bias would calibrate it away."""
    seeds = {calibration_run_seed(u) for u in range(200)}
    assert len(seeds) == 200 and not seeds & set(range(200))
    r = _cal("book-mems", "six-position", 3)
    assert r.seed == calibration_run_seed(3) and r.unit_seed == 3
    assert r.errors["unit_seed"] == 3 and r.errors["seed"] != 3


def test_bias_residual_is_the_turn_on_bias():
    """What a bias estimate misses is this run's turn-on bias (plus in-run drift and noise): its
    residual tracks run_to_run within the data's own sigma."""
    r = _cal("book-mems", "full", 1000 + 100 * 3)
    for x in r.coefficients:
        if x.name in ("alpha_x", "beta_y"):
            assert abs(x.residual - x.run_to_run) < 4 * x.sigma_data


# ---------------------------------------------------------------------------
# calibration files
# ---------------------------------------------------------------------------

def test_calibration_file_round_trip(tmp_path):
    r = _cal("book-mems", "six-position", 3)
    p = write_calibration(r.calibration(), tmp_path / "cal.json")
    c = load_calibration(p)
    assert (c.grade, c.procedure, c.seed, c.unit_seed) == ("book-mems", "six-position", r.seed, 3)
    assert set(c.coefficients) == set(co.NAMES)
    by = r.by_name()
    for name, e in c.coefficients.items():
        assert e.estimate == by[name].estimate and e.sigma == by[name].sigma and e.unit == by[name].unit
        assert (e.reason is None) == by[name].observable
    assert "true" not in p.read_text()                   # a calibration file carries no truth
    assert np.array_equal(c.arrays()["accel_matrix"],
                          co.pack({n: x.estimate for n, x in by.items()})["accel_matrix"])


def _good():
    return {"format": "testbed-calibration", "version": 1, "grade": "book-mems", "procedure": "full",
            "seed": 5, "unit_seed": 1, "date": "2026-01-31T12:00:00Z",
            "coefficients": [{"name": "alpha_x", "unit": "m/s^2", "estimate": 0.1, "sigma": 0.01},
                             {"name": "beta_xx", "unit": "-", "estimate": None, "sigma": None,
                              "reason": "too weak"}]}


BAD = [
    (lambda d: d.update(format="other"), "format: 'other' is not allowed (allowed: testbed-calibration)"),
    (lambda d: d.update(version=2), "version: 2 is out of range (allowed: 1 <= version <= 1)"),
    (lambda d: d.update(procedure="six-positon"), "procedure: unknown procedure 'six-positon' (did you mean "
                                                  "'six-position'?) (allowed: six-position,"),
    (lambda d: d.pop("date"), "date: missing required field"),
    (lambda d: d.update(date="yesterday"), "date: 'yesterday' is not an ISO 8601 date"),
    (lambda d: d.update(unit_seed=-1), "unit_seed: -1 is out of range (allowed: 0 <= unit_seed)"),
    (lambda d: d.update(colour=1), "colour: unknown key"),
    (lambda d: d["coefficients"][0].update(name="alpha_q"), "coefficients[0].name: unknown coefficient 'alpha_q'"),
    (lambda d: d["coefficients"][0].update(unit="mg"), "coefficients[0].unit: 'mg' is not allowed (allowed: m/s^2)"),
    (lambda d: d["coefficients"][0].update(sigma=-1.0), "coefficients[0].sigma: -1 is out of range (allowed: 0 <= sigma)"),
    (lambda d: d["coefficients"][0].update(estimate="big"), "coefficients[0].estimate: expected a number, got string 'big'"),
    (lambda d: d["coefficients"][0].pop("sigma"), "coefficients[0].sigma: missing for an estimated coefficient"),
    (lambda d: d["coefficients"][1].update(sigma=0.1), "coefficients[1].sigma: given for a coefficient without an estimate"),
    (lambda d: d["coefficients"][1].update(name="alpha_x", unit="m/s^2"),
     "coefficients[1].name: 'alpha_x' given twice (first in coefficients[0])"),
    (lambda d: d.update(coefficients=[3]), "coefficients[0]: expected a table, got integer 3"),
    (lambda d: d["coefficients"][0].update(extra=1), "coefficients[0].extra: unknown key"),
]


@pytest.mark.parametrize("edit,message", BAD)
def test_bad_calibration_file_is_named(tmp_path, edit, message):
    d = _good()
    edit(d)
    p = tmp_path / "cal.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputError) as e:
        load_calibration(p)
    assert f"{p}: {message}" in str(e.value), str(e.value)


def test_malformed_calibration_file_is_named(tmp_path):
    p = tmp_path / "cal.json"
    p.write_text('{"format": "testbed-calibration",\n "version": 1,,}')
    with pytest.raises(InputError, match=r"cal.json: line 2, column 15: JSON syntax error"):
        load_calibration(p)
    p.write_text(json.dumps(_good()).replace("0.01", "NaN"))
    with pytest.raises(InputError, match="NaN is not a JSON number"):
        load_calibration(p)
    p.write_text("[1, 2]")
    with pytest.raises(InputError, match="expected a JSON object, got array"):
        load_calibration(p)
    with pytest.raises(InputError, match="cannot read file"):
        load_calibration(tmp_path / "missing.json")
    p.write_text(json.dumps(_good()))
    assert load_calibration(p).coefficients["beta_xx"].estimate is None


def test_true_calibration_and_residual_prior():
    e = simulate_imu(table_truth(schedule("six-position", 100.0)).iloc[:5],
                     load_grade("book-mems"), seed=1, unit_seed=2).errors
    c = Calibration.from_imu_errors(e)
    assert c.procedure == "truth" and c.unit_seed == 2 and all(x.sigma == 0 for x in c.coefficients.values())
    g = load_grade("book-mems")
    pr = c.residual_prior(g)
    assert pr["accel_scale_misalignment"] == 0 and pr["gyro_scale_misalignment"] == 0
    assert pr["gyro_bias_radps"] == pytest.approx(math.hypot(g.gyro.bias_rtr, g.gyro.gm_sigma))
    raw = Calibration("book-mems", "six-position", "2026-01-01T00:00:00Z").residual_prior(g)
    assert raw["gyro_scale_misalignment"] == pytest.approx(math.hypot(g.gyro.scale_factor, g.gyro.misalignment))


# ---------------------------------------------------------------------------
# testbed calibrate
# ---------------------------------------------------------------------------

def test_cli_json_and_file(tmp_path, capsys):
    out = tmp_path / "cal.json"
    assert main(["book-mems", "--procedure", "six-position", "--seed", "3", "--json", "--out", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["grade"] == "book-mems" and d["procedure"] == "six-position" and d["unit_seed"] == 3
    assert [c["name"] for c in d["coefficients"]] == list(co.NAMES)
    for c in d["coefficients"]:
        assert {"name", "unit", "true", "estimate", "sigma"} <= set(c)
    ref = _cal("book-mems", "six-position", 3).by_name()
    assert all(c["estimate"] == ref[c["name"]].estimate for c in d["coefficients"])
    assert load_calibration(out).unit_seed == 3


def test_cli_text_table(capsys):
    assert main(["perfect", "--procedure", "six-position"]) == 0
    text = capsys.readouterr().out
    assert "coefficient" in text and "residual" in text and "beta_zyz" in text
    assert "held at 0 (the grade has no such term)" in text


def test_cli_bad_input(capsys):
    assert main(["no-such-grade"]) == 2
    assert "unknown IMU grade 'no-such-grade'" in capsys.readouterr().err
    assert main(["book-mems", "--seed", "-1"]) == 2
    with pytest.raises(SystemExit) as e:
        main(["book-mems", "--procedure", "sixteen-position"])
    assert e.value.code == 2
    with pytest.raises(InputError, match="procedure: unknown 'x'"):
        calibrate("book-mems", "x")


def test_calibrate_is_a_testbed_command(capsys):
    """testbed's parser wires calibrate to its command: parse, then a.func(a)."""
    p = cli.build_parser()
    a = p.parse_args(["calibrate", "perfect", "--procedure", "six-position", "--json"])
    assert a.func is cli.cmd_calibrate and a.func(a) == 0
    assert json.loads(capsys.readouterr().out)["procedure"] == "six-position"
    with pytest.raises(SystemExit) as e:
        p.parse_args(["calibrate", "book-mems", "--seed", "one"])
    assert e.value.code == 2


def test_degenerate_grade_is_a_message(tmp_path, capsys):
    """A grade whose gyro saturates in every static position (range 0.001 deg/s): the
    calibration says so, naming the grade file and the field, instead of failing inside the fit."""
    g = tmp_path / "narrow.toml"
    g.write_text((GRADES_DIR / "book-mems.toml").read_text().replace("range_dps = 300.0", "range_dps = 0.001"))
    assert main([str(g), "--procedure", "six-position"]) == 2
    err = capsys.readouterr().err
    assert f"{g}: gyro.range_dps: every six-position observation saturates (range_dps 0.001)" in err
