"""Campaign summaries on synthetic stores whose distributions are known: exact statistics,
bootstrap intervals of the right place and width, the ANEES chi-square band, failed runs left
out, outage drift and mode detection, determinism, and a self-contained report."""

from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from testbed.campaign import store
from testbed.campaign.summary import (FEW, FEW_NOTE, FEW_RUNS, RMS_KEYS, SUMMARY_KEYS, describe,
                                      format_summary, glance, num, summarize, summary_json,
                                      write_summary)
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
    assert page.count("<table>") == n_tables + 2 and '<td class="bad">NO</td>' in page      # + the summary's two
    # the page opens on the summary: the ekf is the best platform in every mode (half the master's RMS)
    assert page.index('id="summary"') < page.index("<h2>Runs</h2>")
    assert ('<td class="t">m1 · g1 · single · none</td><td>20</td><td>2.00<small>ekf</small></td>'
            '<td>2.00<small>ekf</small></td><td>2.00<small>ekf</small></td></tr>') in page
    # cell C has 3 runs: marked, with the note; A (20) and B (12) are not
    assert '<td class="few">3†</td>' in page and '<td class="few">20' not in page and "fewer than 10 runs" in page
    assert _marking_problems(page, (d / "summary.md").read_text(), s) == []
    # the box plots and the overview draw cell C too; the drift plot only B (12 runs)
    assert {_caption_file(c): c.endswith(f"{FEW} ({_caption_file(c)})") for c in _Report(page).captions} == {
        "overview.png": True, "box_m1_g1_heading_rms_deg.png": True, "box_m1_g1_pos_h_rms_m.png": True,
        "drift_m1_g1_single_mid-60.png": False}
    write_summary(d, n_boot=2000, seed=0)
    assert (d / "summary.json").read_bytes() == first


def test_no_campaign_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no campaign"):
        summarize(tmp_path)


#: headless Chromium builds Playwright can drive by path (its own browser download cannot run
#: here; Debian's packages: chromium-headless-shell, chromium)
BROWSERS = ("/usr/bin/chromium-headless-shell", "/usr/lib/chromium/chromium-headless-shell", "/usr/bin/chromium")
#: a generated mission's name (the random-mission battery's): the real campaign's smooth-cruise
#: runs are relabelled with it, so its cell titles are as long as a random-mission campaign's
LONG_MISSION = "random-3008401835-8-30min"


@pytest.fixture(scope="module")
def real(regression_run, tmp_path_factory):
    """A real campaign's summary and report: the store of the committed regression campaign
    (conftest's regression_run, which the regression guard runs anyway: 32 runs of real scores,
    the six platforms, every truth mode the missions fly, outage drift, ANEES, mode detection,
    2 missions x 2 grades, 8 draws per cell), smooth-cruise relabelled as :data:`LONG_MISSION`.
    Its tables are as wide as a real campaign's: the report before its 800 px fix (44f8c59) was
    1130 px wide on it.  Returns (directory, summary, report.html text, files written)."""
    src = regression_run.out
    d = tmp_path_factory.mktemp("real") / "c"
    manifest = store.read_manifest(src)
    old = next(m for m in manifest["missions"] if m.endswith("smooth-cruise.toml"))
    new = old.replace("smooth-cruise.toml", f"{LONG_MISSION}.toml")
    store.open_store(d, {**manifest, "missions": [new if m == old else m for m in manifest["missions"]]})
    df = store.read_results(src)
    assert (df["status"] == "ok").all() and df["run_id"].nunique() == 32
    df["mission"] = df["mission"].replace(old, new)
    for rid, rows in df.groupby("run_id", sort=False):
        store.write_result(d, rid, rows.reset_index(drop=True))
    w = write_summary(d, n_boot=200, seed=0)
    return d, json.loads(w["summary.json"].read_text()), w["report.html"].read_text(), w


@pytest.mark.xdist_group("regression")
def test_report_in_a_headless_browser(real):
    """The real campaign's report.html in a real Chromium (Playwright, 800 x 900 px): no
    sideways scrolling, no console error, no request but the file itself and its data: URIs,
    every image decodes, and the summary comes first, the whole of it on the first screen."""
    import os
    from conftest import import_or_need, need
    sync_api = import_or_need("playwright.sync_api")
    exe = os.environ.get("TESTBED_CHROMIUM") or next((b for b in BROWSERS if os.path.exists(b)), None)
    if exe is None:
        need("a headless Chromium", f"none of {', '.join(BROWSERS)} (apt-get install chromium-headless-shell)")
    d, _, _, written = real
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
            widths = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.clientWidth,"
                                   " document.body.scrollWidth]")
            widest = page.evaluate("Math.max(...Array.from(document.querySelectorAll('table'),"
                                   " t => t.getBoundingClientRect().width))")
            images = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight])")
            first_h2 = page.evaluate("document.querySelector('h2')?.textContent")
            box = page.evaluate("(b => b && [b.top, b.bottom])(document.getElementById('summary')?.getBoundingClientRect())")
        finally:
            browser.close()
    # no horizontal scroll at 800 px, though the page's widest table is wider than that (it
    # scrolls in its own box): the content is as wide as the real campaign's that overflowed
    assert widths[0] <= widths[1] and widths[2] <= widths[1], widths
    assert widest > 800.0
    assert errors == []
    assert [u for u in requests if not (u == url or u.startswith("data:"))] == []
    n_png = sum(k.startswith("plots/") for k in written)
    assert n_png == 1 + 2 * 2 * 2 + 2 * 2                  # overview, box (missions x grades x 2), drift
    assert len(images) == n_png and all(ok and w > 100 and h > 100 for ok, w, h in images)
    # the summary comes first and the whole of it, its chart included, is on the first screen
    assert first_h2 == "Summary" and box is not None and box[1] <= 900, box


class _Report(HTMLParser):
    """report.html as the marking tests read it: its tables (``{"summary": in the opening
    summary, "head": [th texts], "rows": [[(td class, text)]]}``), every paragraph, those of
    the opening summary, the figure captions."""

    CAPTURE = ("th", "td", "p", "figcaption")

    def __init__(self, text: str):
        super().__init__()
        self.tables, self.glance, self.paragraphs, self.captions = [], [], [], []
        self._in_summary, self._cell, self._buf = False, None, None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section" and a.get("id") == "summary":
            self._in_summary = True
        elif tag == "table":
            self.tables.append({"summary": self._in_summary, "head": [], "rows": []})
        elif tag == "tr":
            self._row = []
        if tag in self.CAPTURE:
            self._cell, self._buf = (tag, a.get("class") or ""), []

    def handle_data(self, data):
        if self._buf is not None:
            self._buf.append(data)

    def handle_endtag(self, tag):
        if tag == "section":
            self._in_summary = False
        elif tag == "tr" and self._row:
            self.tables[-1]["rows"].append(self._row)
        if self._cell is None or tag != self._cell[0]:
            return
        text, cls = "".join(self._buf).strip(), self._cell[1]
        self._cell, self._buf = None, None
        if tag == "th":
            self.tables[-1]["head"].append(text)
        elif tag == "td":
            self._row.append((cls, text))
        elif tag == "p":
            self.paragraphs.append(text)
            if self._in_summary:
                self.glance.append(text)
        else:
            self.captions.append(text)


def _caption_file(caption: str) -> str:
    return re.search(r"\(([^()]+\.png)\)$", caption).group(1)


def _md_tables(md: str) -> list[tuple[list[str], list[list[str]]]]:
    """summary.md's tables: (head, rows of cells)."""
    lines, out = md.splitlines(), []
    for i, line in enumerate(lines[1:], 1):
        if line.startswith("|---"):
            def cells(x):
                return [c.strip() for c in x.strip().strip("|").split("|")]
            rows = []
            for r in lines[i + 1:]:
                if not r.startswith("|"):
                    break
                rows.append(cells(r))
            out.append((cells(lines[i - 1]), rows))
    return out


def _marking_problems(page: str, md: str, summary: dict) -> list[str]:
    """Where report.html and summary.md do not mark a statistic from fewer than FEW_RUNS runs
    with FEW, or mark one from FEW_RUNS or more: every table (each has a runs column: its
    statistics are over that many runs; in the page the cell's class is "few" too), in the
    opening summary each mode's ratio and each ANEES and drift figure by its own runs, and the
    note in both files (and the opening summary) exactly when something is marked.  [] when
    all is right."""
    bad = []

    def check(where, head, rows):
        if "runs" not in head:
            bad.append(f"{where} table {head}: no runs column")
            return
        k = head.index("runs")
        for row in rows:
            cls, text = row[k] if isinstance(row[k], tuple) else (None, row[k])
            few = 0 < int(text.rstrip(FEW)) < FEW_RUNS
            if text.endswith(FEW) != few or (cls is not None and (cls == "few") != few):
                bad.append(f"{where} table {head}: row {row} {'not ' if few else ''}marked")
    r = _Report(page)
    for t in r.tables:
        check("report.html", t["head"], t["rows"])
    for head, rows in _md_tables(md):
        check("summary.md", head, rows)
    ratios, consistency = [t for t in r.tables if t["summary"]]

    def texts(table, cell):           # {column head: text} of the cell's row
        return dict(zip(table["head"], (t for _, t in next(x for x in table["rows"] if x[0][1] == cell))))
    for c in glance(summary):
        row = texts(ratios, c["cell"])
        bits = [(f"ratio {m['mode']}", row[m["mode"]], f"{m['ratio']:.2f}", m["runs"])
                for m in c["modes"] if m["ratio"] is not None]
        row = texts(consistency, c["cell"])
        bits += [(f"ANEES {p}", row["ANEES"], f"{p} {num(a)}", n) for p, (a, _, n) in c["anees"].items()]
        for p, (_, p50, p95, n) in c["drift"].items():
            column = "master" if p == "master" else "best other"
            if p == "master" or row[column].endswith(p):
                bits.append((f"drift {p}", row[column], f"{num(p50)} / {num(p95)}", n))
        for what, text, fig, n in bits:
            few = 0 < n < FEW_RUNS
            if fig not in text or (fig + FEW in text) != few:
                bad.append(f"summary {c['cell']}: {what} ({n} runs) {'not ' if few else ''}marked: {text!r}")
    marked = any(FEW in t for tab in r.tables for row in tab["rows"] for _, t in row)
    if (FEW_NOTE in r.paragraphs) != marked or (FEW_NOTE in md.splitlines()) != marked:
        bad.append(f"the note: {marked=}, in the page {FEW_NOTE in r.paragraphs}, in summary.md {FEW_NOTE in md}")
    if marked and FEW_NOTE not in r.glance:
        bad.append("the note is not in the opening summary")
    if summary["settings"]["few_runs"] != FEW_RUNS:
        bad.append(f"summary.json: settings.few_runs {summary['settings']['few_runs']}")
    return bad


@pytest.mark.xdist_group("regression")
def test_few_runs_marked_in_a_real_campaign(real):
    """Every statistic of the real campaign (8 runs per cell) is marked as from fewer than 10
    runs: every row of every table of report.html and summary.md, the opening summary's ANEES
    and drift figures, every figure's caption; and the note says what the mark means."""
    d, s, page, _ = real
    assert {g["n_runs"] for g in s["groups"]} == {8} and {e["n"] for e in s["nees"]} == {8}
    md = (d / "summary.md").read_text()
    assert _marking_problems(page, md, s) == []
    r = _Report(page)
    rows = [row for t in r.tables for row in t["rows"]]
    # the summary's two, RMS and whole run per cell, ANEES, drift, detection
    assert len(r.tables) == 2 + 2 * 4 + 3 and len(rows) > 100
    assert all(any(c == ("few", "8†") for c in row) for row in rows)
    assert len(_md_tables(md)) == 2 * 4 + 3
    assert r.captions and all(c.endswith(f"{FEW} ({_caption_file(c)})") for c in r.captions)


def test_few_runs_marking_at_its_boundary(tmp_path):
    """9 runs are marked, 10 are not: a cell of each (with an outage: drift; the ekf's ANEES); per
    cell the summary's two rows, RMS (3 modes x 2 platforms), whole-run (2 platforms x median,
    p95), ANEES, drift (2 platforms) and detection rows."""
    ids = [_run(tmp_path, f"{g}{i:02d}", gnss=g, schedule="mid-60", draw=i, pos_h=1.0 + i,
                drift={"10": 1.0 + i, "30": 2.0 + i, "60": 3.0 + i, "120": None})
           for g, n in (("nine", 9), ("ten", 10)) for i in range(n)]
    store.open_store(tmp_path, {"name": "boundary", "n_runs": len(ids), "run_ids": ids,
                                "missions": ["/x/missions/m1.toml"], "imu": ["g1"], "gnss": ["nine", "ten"],
                                "outage_schedules": {"mid-60": [[300.0, 60.0]]}})
    w = write_summary(tmp_path, n_boot=200, seed=0, plots=False)
    s = json.loads(w["summary.json"].read_text())
    page, md = w["report.html"].read_text(), w["summary.md"].read_text()
    assert _marking_problems(page, md, s) == []
    runs = [row[t["head"].index("runs")] for t in _Report(page).tables for row in t["rows"]]
    assert set(runs) == {("few", "9†"), ("", "10")} and len(runs) == 2 * (2 + 3 * 2 + 2 * 2 + 1 + 2 + 1)
