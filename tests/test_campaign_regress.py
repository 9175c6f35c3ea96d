"""Accuracy regression checks: the tolerance rule, failed runs, the CLI's exit codes, and the
committed regression campaign against its committed baseline (the CI guard)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from testbed import cli
from testbed.campaign import regress, store

PARAMS = {"mission": "/x/missions/maneuvering.toml", "aircraft": None, "imu": "book-mems",
          "gnss": "single", "schedule": "none", "outages": [], "seed": 0, "flight_seed": 0}


def _score(pos_h: float, heading: float, acc: float = 0.95, nees: float = 9.0) -> dict:
    from testbed.scoring import SCORE_KEYS
    entry = {k: 1.0 for k in SCORE_KEYS}
    entry.update(pos_h_rms_m=pos_h, heading_rms_deg=heading)
    return {"modes": {"cruise": {"ekf": dict(entry)}}, "overall": {"ekf": dict(entry), "master": dict(entry)},
            "mode_detection": {"accuracy": acc}, "nees": {"ekf": nees}, "outages": []}


def _rows(values_pos_h, heading=2.0, failed_draws=()) -> pd.DataFrame:
    frames = []
    for d, v in enumerate(values_pos_h):
        p = dict(PARAMS, draw=d, seed=d)
        if d in failed_draws:
            frames.append(store.failure_row(f"r{d}", p, "FlightError: stalled", 1.0))
        else:
            frames.append(store.score_rows(f"r{d}", p, _score(v, heading), 1.0))
    return pd.concat(frames, ignore_index=True)


MANIFEST = {"name": "t", "path": "campaigns/t.toml", "run_ids": ["r0", "r1", "r2", "r3"]}


def _figure(table: pd.DataFrame, mode: str, platform: str, metric: str) -> pd.Series:
    sel = table[(table["mode"] == mode) & (table["platform"] == platform) & (table["metric"] == metric)]
    assert len(sel) == 1
    return sel.iloc[0]


def test_baseline_statistics_on_the_log_scale():
    v = [1.0, 2.0, 4.0, 8.0]
    base = regress.baseline_from(_rows(v), MANIFEST)
    e = next(f for f in base["figures"] if f["mode"] == "all" and f["platform"] == "ekf"
             and f["metric"] == "pos_h_rms_m")
    logs = np.log(v)
    assert e["mission"] == "maneuvering" and e["scale"] == "log" and e["n"] == 4
    assert e["center"] == pytest.approx(logs.mean(), rel=1e-12)
    assert e["spread"] == pytest.approx(logs.std(ddof=1), rel=1e-12)
    assert e["mean"] == pytest.approx(3.75)
    acc = next(f for f in base["figures"] if f["metric"] == "mode_accuracy")
    assert acc["scale"] == "linear" and acc["direction"] == "higher" and acc["center"] == pytest.approx(0.95)
    nees = next(f for f in base["figures"] if f["metric"] == "nees_log_ratio")
    assert nees["center"] == pytest.approx(0.0, abs=1e-15)        # ANEES 9 = consistent


def test_same_figures_pass_and_the_band_edge_is_the_rule():
    v = np.array([1.0, 2.0, 4.0, 8.0])
    base = regress.baseline_from(_rows(v), MANIFEST)
    same = regress.compare(_rows(v), base)
    assert same.passed and (same.table["verdict"] == "same").all() and not same.missing
    s = np.log(v).std(ddof=1)
    tol = regress.K_SIGMA * s * math.sqrt(2 / 4) + math.log1p(regress.REL_FLOOR)
    # every draw scaled by exp(tol) * (1 -+ 1e-6): just inside, then just outside the band
    inside = regress.compare(_rows(v * math.exp(tol) * (1 - 1e-6)), base)
    outside = regress.compare(_rows(v * math.exp(tol) * (1 + 1e-6)), base)
    f_in = _figure(inside.table, "all", "ekf", "pos_h_rms_m")
    f_out = _figure(outside.table, "all", "ekf", "pos_h_rms_m")
    assert f_in["tolerance"] == pytest.approx(tol, rel=1e-12)
    assert f_in["verdict"] == "same" and f_out["verdict"] == "worse" and not outside.passed
    # heading did not move: unaffected
    assert _figure(outside.table, "all", "ekf", "heading_rms_deg")["verdict"] == "same"
    better = regress.compare(_rows(v / math.exp(tol) / (1 + 1e-6)), base)
    assert _figure(better.table, "cruise", "ekf", "pos_h_rms_m")["verdict"] == "better" and better.passed


def test_a_failed_run_fails_the_check():
    v = [1.0, 2.0, 4.0, 8.0]
    base = regress.baseline_from(_rows(v), MANIFEST)
    c = regress.compare(_rows(v, failed_draws=(2,)), base)
    assert not c.passed
    assert set(c.worse["verdict"]) == {"failed"}
    assert "FAILED" in regress.format_comparison(c)
    with pytest.raises(Exception, match="failed runs: r2"):
        regress.baseline_from(_rows(v, failed_draws=(2,)), MANIFEST)


def test_malformed_baseline_named(tmp_path):
    from testbed.errors import InputError
    p = tmp_path / "b.json"
    base = regress.baseline_from(_rows([1.0, 2.0]), MANIFEST)
    base["figures"][3]["scale"] = "cubic"
    p.write_text(json.dumps(base))
    with pytest.raises(InputError, match=r"figures\[3\]\.scale: 'cubic' \(allowed: log, linear\)"):
        regress.load_baseline(p)
    p.write_text("{")
    with pytest.raises(InputError, match="not JSON"):
        regress.load_baseline(p)


SMALL = """
[campaign]
name = "small-regression"
draws = 2
base_seed = 3
[matrix]
missions = ["maneuvering"]
imu = ["industrial-mems"]
gnss = ["single"]
"""


def test_cli_regress_update_pass_and_fail(tmp_path, flights, capsys):
    flights.get("maneuvering")
    camp = tmp_path / "small.toml"
    camp.write_text(SMALL)
    base = tmp_path / "base.json"
    args = ["regress", "--campaign", str(camp), "--baseline", str(base), "--workers", "1"]
    assert cli.main(args + ["--update"]) == 0
    assert cli.main(args) == 0
    assert "PASS" in capsys.readouterr().out
    # a baseline it should fail on: the EKF's horizontal position three times better than now,
    # and consistently so (log spread 0.05: tolerance 3.5 * 0.05 + ln 1.01 ~ x1.2)
    doc = json.loads(base.read_text())
    for f in doc["figures"]:
        if f["platform"] == "ekf" and f["metric"] == "pos_h_rms_m":
            f["center"] -= math.log(3.0)
            f["spread"] = 0.05
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    assert cli.main(args[:-4] + ["--baseline", str(bad), "--workers", "1", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert not out["passed"] and out["worse"]
    assert {(w["platform"], w["metric"]) for w in out["worse"]} == {("ekf", "pos_h_rms_m")}
    assert all(w["ratio"] == pytest.approx(3.0, rel=1e-9) for w in out["worse"])
    # a baseline of another campaign, and a results directory in use: bad input
    other = tmp_path / "other.toml"
    other.write_text(SMALL.replace("base_seed = 3", "base_seed = 4"))
    assert cli.main(["regress", "--campaign", str(other), "--baseline", str(base)]) == 2
    assert "another campaign" in capsys.readouterr().err


@pytest.mark.xdist_group("regression")
def test_committed_regression_campaign_is_within_its_baseline(regression_run):
    """The CI guard: campaigns/regression.toml run fresh against campaigns/regression-baseline.json
    (conftest's regression_run: ``testbed regress --out DIR``, whose store the report tests read)."""
    out = regression_run.stdout
    assert regression_run.rc == 0, out
    assert "0 worse" in out and "missing" not in out


@pytest.mark.slow
def test_other_realizations_stay_within_the_tolerance(flights, tmp_path):
    """The false-alarm side of the rule: the same code on other random draws (another base
    seed) is not flagged worse, and hardly any figure better (at most 1 % of them)."""
    from pathlib import Path

    from testbed.campaign.engines import run_campaign
    from testbed.campaign.spec import load_campaign
    repo = Path(__file__).resolve().parents[1]
    text = (repo / "campaigns" / "regression.toml").read_text()
    assert "base_seed = 20261214" in text
    p = tmp_path / "reseeded.toml"
    p.write_text(text.replace("base_seed = 20261214", "base_seed = 99"))
    run_campaign(load_campaign(p), tmp_path / "out")
    c = regress.compare(store.read_results(tmp_path / "out"),
                        regress.load_baseline(repo / "campaigns" / "regression-baseline.json"))
    assert c.worse.empty, regress.format_comparison(c)
    assert len(c.better) <= 0.01 * len(c.table) and len(c.table) > 800
