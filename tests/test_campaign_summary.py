"""Campaign summaries on synthetic stores whose distributions are known: exact statistics,
bootstrap intervals of the right place and width, the ANEES chi-square band, failed runs left
out, outage drift and mode detection, determinism, and a self-contained report."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from testbed.campaign import store
from testbed.campaign.summary import (RMS_KEYS, SUMMARY_KEYS, describe, format_summary, summarize,
                                      summary_json, write_summary)
from testbed.errors import InputError
from testbed.scoring import SCORE_KEYS

N_A, N_B, N_C = 20, 12, 3           # runs of the cells A (no outage), B (outage), C (other GNSS)


def _run(out, run_id, *, gnss="single", schedule="none", draw=0, pos_h=1.0, nees=9.0, acc=0.9,
         drift=None):
    """Store one ok run of mission m1, grade g1: platforms ekf (pos_h_rms_m = pos_h) and
    master (2 pos_h), modes cruise and turn (the same figures) and the whole run."""
    entry = dict.fromkeys(SCORE_KEYS, 1.0)
    per = {"ekf": dict(entry, pos_h_rms_m=pos_h), "master": dict(entry, pos_h_rms_m=2.0 * pos_h)}
    outages = [] if drift is None else [[300.0, 60.0]]
    score = {"modes": {"turn": per, "cruise": per}, "overall": per,
             "mode_detection": {"accuracy": acc},
             "outages": [{"start_s": 300.0, "duration_s": 60.0,
                          "drift_h_m": {p: drift for p in per}}] if drift else [],
             "nees": {"ekf": nees}}
    params = {"mission": "/x/missions/m1.toml", "aircraft": "c172x", "imu": "g1", "gnss": gnss,
              "schedule": schedule, "outages": outages, "draw": draw, "seed": draw,
              "flight_seed": draw}
    store.write_result(out, run_id, store.score_rows(run_id, params, score, wall_s=1.0))
    return run_id


@pytest.fixture(scope="module")
def camp(tmp_path_factory):
    out = tmp_path_factory.mktemp("summary")
    ids = []
    # A: pos_h 1..20 m, NEES alternating 9 -+ 0.3 (mean exactly 9), accuracy 0.80..0.99
    for i in range(N_A):
        ids.append(_run(out, f"a{i:02d}", draw=i, pos_h=float(i + 1), nees=9.0 + 0.3 * (-1) ** i,
                        acc=0.80 + 0.01 * i))
    # B: a 60 s outage, drift after 10/30/60 s known, none at 120 s (beyond the outage); NEES 20
    for i in range(N_B):
        d = {"10": float(i + 1), "30": 10.0 * (i + 1), "60": 100.0 * (i + 1), "120": None}
        ids.append(_run(out, f"b{i:02d}", schedule="mid-60", draw=i, pos_h=5.0, nees=20.0, drift=d))
    # C: another GNSS spec, its own groups
    for i in range(N_C):
        ids.append(_run(out, f"c{i:02d}", gnss="dual", draw=i, pos_h=100.0))
    # a failed run (in cell A) and a run never finished
    params = {"mission": "/x/missions/m1.toml", "aircraft": "c172x", "imu": "g1", "gnss": "single",
              "schedule": "none", "outages": [], "draw": 99, "seed": 99, "flight_seed": 99}
    store.write_result(out, "f00", store.failure_row(
        "f00", params, "AlignmentError: no GNSS fix in 600 s\nTraceback (most recent call last):", 2.0))
    ids += ["f00", "pending0"]
    store.open_store(out, {"name": "synthetic", "description": "known distributions",
                           "path": "campaigns/synthetic.toml", "n_runs": len(ids), "run_ids": ids,
                           "missions": ["/x/missions/m1.toml"], "imu": ["g1"],
                           "gnss": ["single", "dual"],
                           "outage_schedules": {"none": [], "mid-60": [[300.0, 60.0]]}})
    return out, summarize(out, n_boot=2000, seed=0)


def _group(s, **kw):
    hits = [g for g in s["groups"] if all(g[k] == v for k, v in kw.items())]
    assert len(hits) == 1, (kw, len(hits))
    return hits[0]


def test_keys_and_counts(camp):
    _, s = camp
    assert tuple(s) == SUMMARY_KEYS
    assert s["runs"] == {"planned": N_A + N_B + N_C + 2, "stored": N_A + N_B + N_C + 1,
                         "ok": N_A + N_B + N_C, "failed": 1, "pending": 1}
    assert s["failed"] == [{"run_id": "f00", "mission": "/x/missions/m1.toml", "imu": "g1", "calibration": "none",
                            "gnss": "single", "schedule": "none", "draw": 99,
                            "error": "AlignmentError: no GNSS fix in 600 s"}]
    assert set(s["metrics"]) == set(RMS_KEYS) and len(RMS_KEYS) == 6
    # cells x modes (cruise, turn, all in MODES order) x platforms; the gnss axis kept apart
    assert len(s["groups"]) == 3 * 3 * 2
    assert [g["mode"] for g in s["groups"][:6]] == ["cruise"] * 2 + ["turn"] * 2 + ["all"] * 2
    assert [g["gnss"] for g in s["groups"]][::6] == ["single", "single", "dual"]


def test_known_values_exact_and_failed_run_left_out(camp):
    _, s = camp
    g = _group(s, gnss="single", schedule="none", mode="all", platform="ekf")
    m = g["metrics"]["pos_h_rms_m"]
    x = np.arange(1.0, N_A + 1.0)
    assert g["n_runs"] == N_A and m["n"] == N_A           # the failed run is not a 21st value
    assert m["mean"] == pytest.approx(10.5) and m["median"] == pytest.approx(10.5)
    assert m["p95"] == pytest.approx(19.05) == np.percentile(x, 95)
    for k in ("mean", "median", "p95"):
        lo, hi = m[f"{k}_ci"]
        assert lo <= m[k] <= hi and lo >= 1.0 and hi <= 20.0
    # the mean's interval from the bootstrap's normal limit: 2 * 1.96 * sd / sqrt(n)
    lo, hi = m["mean_ci"]
    assert hi - lo == pytest.approx(2 * 1.96 * x.std(ddof=0) / np.sqrt(N_A), rel=0.15)
    master = _group(s, gnss="single", schedule="none", mode="cruise", platform="master")
    assert master["metrics"]["pos_h_rms_m"]["mean"] == pytest.approx(21.0)
    # a constant metric: the interval collapses onto the value
    assert g["metrics"]["roll_rms_deg"] == {"n": N_A, "mean": 1.0, "mean_ci": [1.0, 1.0],
                                            "median": 1.0, "median_ci": [1.0, 1.0],
                                            "p95": 1.0, "p95_ci": [1.0, 1.0]}


def test_bootstrap_interval_place_and_width():
    rng = np.random.default_rng(42)
    x = rng.normal(50.0, 5.0, 400)
    d = describe(x, n_boot=2000, seed=0)
    lo, hi = d["mean_ci"]
    assert lo < 50.0 < hi
    assert hi - lo == pytest.approx(2 * 1.96 * x.std(ddof=1) / np.sqrt(x.size), rel=0.10)
    assert d["median_ci"][0] < d["median"] < d["median_ci"][1]
    # coverage over independent samples of 30: the percentile bootstrap's intervals hold the
    # true mean about 95 % of the time (a little less at n = 30); 200 trials, binomial sd 1.6 %
    hits = [describe(rng.normal(50.0, 5.0, 30), n_boot=1000, seed=k)["mean_ci"] for k in range(200)]
    cover = np.mean([a < 50.0 < b for a, b in hits])
    assert 0.88 <= cover <= 0.99


def test_nan_values_and_empty_input():
    d = describe([1.0, np.nan, 3.0, np.inf])
    assert d["n"] == 2 and d["mean"] == 2.0
    assert describe([np.nan])["mean"] is None and describe([])["n"] == 0


def test_anees_band_and_verdict(camp):
    from scipy.stats import chi2          # here, not at the top: collecting does not load it

    _, s = camp
    a, b = (next(e for e in s["nees"] if e["schedule"] == sch and e["gnss"] == "single")
            for sch in ("none", "mid-60"))
    assert [e["platform"] for e in s["nees"]] == ["ekf"] * 3     # only ekf has a covariance
    assert a["n"] == N_A and a["dof"] == 9 and a["anees"] == pytest.approx(9.0)
    assert a["lo"] == pytest.approx(chi2.ppf(0.025, 9 * N_A) / N_A)
    assert a["hi"] == pytest.approx(chi2.ppf(0.975, 9 * N_A) / N_A)
    assert a["inside"] is True and a["lo"] < 9.0 < a["hi"]
    assert a["sd"] == pytest.approx(np.std([9.3, 8.7] * 10, ddof=1))
    assert b["anees"] == pytest.approx(20.0) and b["inside"] is False
    assert b["hi"] == pytest.approx(chi2.ppf(0.975, 9 * N_B) / N_B) and b["hi"] < 20.0


def test_outage_drift(camp):
    _, s = camp
    assert [(e["schedule"], e["platform"]) for e in s["drift"]] == [("mid-60", "ekf"),
                                                                  ("mid-60", "master")]
    e = s["drift"][0]
    x = np.arange(1.0, N_B + 1.0)
    assert e["after_s"] == [10, 30, 60, 120] and e["n"] == [N_B, N_B, N_B, 0]
    assert e["outage_duration_s"] == [60.0]
    for i, scale in enumerate((1.0, 10.0, 100.0)):
        assert e["mean"][i] == pytest.approx(scale * x.mean())
        for q in (5, 25, 50, 75, 95):
            assert e[f"p{q}"][i] == pytest.approx(scale * np.percentile(x, q))
    assert e["mean"][3] is None and e["p50"][3] is None


def test_mode_detection(camp):
    _, s = camp
    a = next(e for e in s["mode_detection"] if e["schedule"] == "none" and e["gnss"] == "single")
    assert a["n"] == N_A                                   # one value per run, not per row
    assert a["mean"] == pytest.approx(0.895) and a["min"] == pytest.approx(0.80)
    assert a["max"] == pytest.approx(0.99)
    assert a["mean_ci"][0] < 0.895 < a["mean_ci"][1]


def test_format_summary_tables(camp):
    _, s = camp
    md = format_summary(s)
    assert md.startswith("# Campaign synthetic\n")
    assert "37 runs planned, 36 stored: 35 ok, 1 failed, 1 pending." in md
    assert "f00 (m1 · g1 · single · none, draw 99): AlignmentError: no GNSS fix in 600 s" in md
    row = next(r for r in md.splitlines() if r.startswith("| all | ekf | 20 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[7].startswith("10.5 [")                 # pos_h m: the mean and its interval
    assert re.search(r"\| m1 · g1 · single · mid-60 \| ekf \| 12 \| 20 \[[\d.]+, [\d.]+\] \| "
                     r"[\d.]+ – [\d.]+ \| NO \|", md)
    assert "| m1 · g1 · single · mid-60 | ekf | 12 | 6.5 [1.55, " in md      # drift median [p5, ...


def test_deterministic_and_seeded(camp):
    out, s = camp
    assert summary_json(summarize(out, n_boot=2000, seed=0)) == summary_json(s)
    other = summarize(out, n_boot=2000, seed=1)
    g0, g1 = (_group(x, gnss="single", schedule="none", mode="all", platform="ekf")
              for x in (s, other))
    assert g0["metrics"]["pos_h_rms_m"]["mean_ci"] != g1["metrics"]["pos_h_rms_m"]["mean_ci"]


def test_written_files_and_self_contained_report(camp, tmp_path):
    import shutil
    out, s = camp
    d = tmp_path / "c"
    shutil.copytree(out, d)
    (d / "plots").mkdir()
    (d / "plots" / "box_stale.png").write_bytes(b"old")     # an earlier summary's figure
    (d / "plots" / "mine.png").write_bytes(b"keep")          # not ours: left alone
    w = write_summary(d, n_boot=2000, seed=0)
    first = (d / "summary.json").read_bytes()
    assert json.loads(first) == s and first.decode() == summary_json(s)
    assert (d / "summary.md").read_text() == format_summary(s)
    pngs = sorted(k for k in w if k.startswith("plots/"))
    # box plots: 2 metrics for the one (mission, grade); drift: the one cell with an outage
    assert pngs == ["plots/box_m1_g1_heading_rms_deg.png", "plots/box_m1_g1_pos_h_rms_m.png",
                    "plots/drift_m1_g1_single_mid-60.png", "plots/overview.png"]
    assert not (d / "plots" / "box_stale.png").exists() and (d / "plots" / "mine.png").exists()
    page = (d / "report.html").read_text()
    assert "<title>Campaign synthetic</title>" in page and "known distributions" in page
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page)
    assert "<link" not in page and "<script" not in page
    imgs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(imgs) == len(pngs)
    assert {base64.b64decode(i) for i in imgs} == {(d / p).read_bytes() for p in pngs}
    n_tables = sum(line.startswith("|---") for line in format_summary(s).splitlines())
    n_cells = len({(g["gnss"], g["schedule"]) for g in s["groups"]})          # one summary table each
    assert page.count("<table>") == n_tables + n_cells and '<td class="bad">NO</td>' in page
    # the page opens on the summary: the ekf is the best platform (half the master's RMS)
    assert page.index('id="summary"') < page.index("<h2>Runs</h2>")
    assert '<td class="t">all</td><td>20</td><td>ekf</td><td>10.5</td><td>21</td><td>2.00</td>' in page
    # cell C has 3 runs: marked, with the note; A (20) and B (12) are not
    assert '<td class="few">3†</td>' in page and '<td class="few">20' not in page and "fewer than 10 runs" in page
    write_summary(d, n_boot=2000, seed=0)
    assert (d / "summary.json").read_bytes() == first


def test_no_campaign_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no campaign"):
        summarize(tmp_path)


#: headless Chromium builds Playwright can drive by path (its own browser download cannot run
#: here; Debian's packages: chromium-headless-shell, chromium)
BROWSERS = ("/usr/bin/chromium-headless-shell", "/usr/lib/chromium/chromium-headless-shell", "/usr/bin/chromium")


def test_report_in_a_headless_browser(camp, tmp_path):
    """report.html in a real Chromium (Playwright, 800 x 900 px): no console error, no request
    but the file itself and its data: URIs, every image decodes, no sideways scrolling, and
    the summary comes first, inside the first screen."""
    import os
    import shutil
    from conftest import import_or_need, need
    sync_api = import_or_need("playwright.sync_api")
    exe = os.environ.get("TESTBED_CHROMIUM") or next((b for b in BROWSERS if os.path.exists(b)), None)
    if exe is None:
        need("a headless Chromium", f"none of {', '.join(BROWSERS)} (apt-get install chromium-headless-shell)")
    out, _ = camp
    d = tmp_path / "c"
    shutil.copytree(out, d)
    write_summary(d, n_boot=200, seed=0)
    url = (d / "report.html").as_uri()
    errors, requests = [], []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, headless=True)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(url, wait_until="load")
            images = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight])")
            widths = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.clientWidth,"
                                   " document.body.scrollWidth]")
            first_h2 = page.evaluate("document.querySelector('h2').textContent")
            top = page.evaluate("document.getElementById('summary').getBoundingClientRect().top")
        finally:
            browser.close()
    assert errors == []
    assert [u for u in requests if not (u == url or u.startswith("data:"))] == []
    assert len(images) == 4 and all(ok and w > 100 and h > 100 for ok, w, h in images)
    assert widths[0] <= widths[1] and widths[2] <= widths[1], widths          # no horizontal scroll
    assert first_h2 == "Summary" and top < 900
