"""The local campaign runner and its store: results, a failing run recorded, resume, and
the same results whatever the worker count."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pyarrow.parquet as pq
import pytest

from helpers import CampaignGate, stored_rows
from testbed.campaign import store
from testbed.campaign.engines import execute as _EXECUTE  # the real one, before any patching
from testbed.campaign.engines import GATE_ENV, run_campaign
from testbed.campaign.spec import load_campaign
from testbed.scoring import SCORE_KEYS

CAMPAIGN = """
[campaign]
name = "tiny"
draws = 2
base_seed = 7
[matrix]
missions = ["maneuvering"]
imu = ["industrial-mems"]
gnss = ["single"]
[[outage_schedules]]
name = "none"
outages = []
[[outage_schedules]]
name = "blackout"           # no GNSS at all: refused once the flight is known -> a failed run
outages = ["0:800"]
"""


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, flights):
    flights.get("maneuvering")                    # the truth cache holds the flight
    p = tmp_path_factory.mktemp("camp") / "tiny.toml"
    p.write_text(CAMPAIGN)
    return load_campaign(p)


@pytest.fixture(scope="module")
def two_workers(campaign, tmp_path_factory):
    out = tmp_path_factory.mktemp("out2")
    return out, run_campaign(campaign, out, workers=2)


def test_runs_stored_and_failure_recorded(campaign, two_workers):
    out, summary = two_workers
    assert summary == {**summary, "n_runs": 4, "skipped": 0, "ok": 2, "failed": 2}
    df = pd.read_parquet(out / "results")          # the dataset as pandas reads it
    assert set(df["run_id"]) == {r.run_id for r in campaign.runs}
    ok = df[df["status"] == "ok"]
    assert set(ok["schedule"]) == {"none"}
    assert set(SCORE_KEYS) <= set(df.columns)
    # every ok run has an "all" row per platform with finite RMS figures
    allrows = ok[ok["mode"] == "all"]
    assert len(allrows) == 2 * 6 and allrows["roll_rms_deg"].notna().all()
    bad = df[df["status"] == "failed"]
    # named before the sensors and the navigator run (issue 12), not as a late alignment failure
    assert len(bad) == 2 and bad["error"].str.contains(
        r"InputError: outages: outages\[0\] 0:800 covers the whole flight \(0 to \d+", regex=True).all()


def test_resume_skips_finished_runs(campaign, two_workers):
    out, _ = two_workers
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "results").glob("*.parquet")}
    again = run_campaign(campaign, out, workers=2)
    assert again["skipped"] == 4 and again["ok"] == again["failed"] == 0
    assert {p.name: p.stat().st_mtime_ns for p in (out / "results").glob("*.parquet")} == mtimes


def test_same_results_with_one_worker(campaign, two_workers, tmp_path):
    out2, _ = two_workers
    run_campaign(campaign, tmp_path, workers=1)
    pd.testing.assert_frame_equal(stored_rows(tmp_path), stored_rows(out2))


def test_other_campaign_in_the_directory_is_refused(campaign, two_workers, tmp_path):
    from testbed.errors import InputError
    out, _ = two_workers
    other = tmp_path / "other.toml"
    other.write_text(CAMPAIGN.replace("draws = 2", "draws = 3"))
    with pytest.raises(InputError, match="different campaign"):
        run_campaign(load_campaign(other), out)


def test_cli_campaign_json_and_bad_input(campaign, two_workers, capsys, tmp_path):
    from testbed import cli
    out, _ = two_workers
    assert cli.main(["campaign", campaign.path, "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["skipped"] == 4 and r["n_runs"] == 4
    bad = tmp_path / "bad.toml"
    bad.write_text(CAMPAIGN.replace("industrial-mems", "no-such-grade"))
    assert cli.main(["campaign", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "no-such-grade" in capsys.readouterr().err


def test_dask_local_cluster_gives_the_local_results(campaign, two_workers, tmp_path):
    """A real dask.distributed LocalCluster with 2 worker processes, not a mock."""
    out2, _ = two_workers
    r = run_campaign(campaign, tmp_path, engine="dask", workers=2)
    assert (r["ok"], r["failed"], r["flights"]) == (2, 2, 1)
    pd.testing.assert_frame_equal(stored_rows(tmp_path), stored_rows(out2))


def test_scheduler_needs_dask_engine(campaign, tmp_path, capsys):
    from testbed import cli
    assert cli.main(["campaign", campaign.path, "--out", str(tmp_path),
                     "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--engine dask" in capsys.readouterr().err


def test_cli_summarize_writes_the_report(campaign, two_workers, capsys, tmp_path):
    from testbed import cli
    out, _ = two_workers
    assert cli.main(["summarize", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["runs"] == {**s["runs"], "planned": 4, "ok": 2, "failed": 2}
    assert json.loads((out / "summary.json").read_text()) == s
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "src=\"http" not in html
    assert cli.main(["summarize", str(tmp_path / "nothing")]) == 2
    assert "no campaign" in capsys.readouterr().err


def test_duckdb_reads_the_store_as_it_is(two_workers):
    import duckdb                     # in the test extra
    out, _ = two_workers
    df = pd.read_parquet(out / "results")
    q = duckdb.sql(f"select status, count(*) n, avg(pos_h_rms_m) m from read_parquet('{out}/results/*.parquet') "
                   "group by status order by status").fetchall()
    want = df.groupby("status")["pos_h_rms_m"].agg(["size", "mean"])
    assert [(s, n) for s, n, _ in q] == [("failed", 2), ("ok", len(df) - 2)]
    assert q[1][2] == pytest.approx(want.loc["ok", "mean"], rel=1e-12) and q[0][2] is None


def _gated_with_pid(spec):
    """The real run, its worker's pid announced at the gate before the run is held there."""
    import os
    from pathlib import Path
    Path(os.environ[GATE_ENV], f"{spec['run_id']}.pid").write_text(str(os.getpid()))
    return _EXECUTE(spec)


class _Gate(CampaignGate):
    """The gate of an in-process campaign, with the runs it has and their workers' pids."""

    def __init__(self, gate, out, run_ids):
        super().__init__(gate, out)
        self.run_ids = run_ids

    def release_all(self):
        for r in self.run_ids:
            self.release(r)

    def pid(self, run_id) -> int:
        return int((self.gate / f"{run_id}.pid").read_text())


def test_a_dead_worker_loses_runs_that_a_resume_redoes(campaign, two_workers, tmp_path, monkeypatch):
    """A worker process killed (SIGKILL, as an OOM kill would) at a run boundary the test
    chooses: two workers hold runs A and B at the gate; A is let go and stored, its worker
    takes run C and holds it; then B's worker is killed.  The pool is broken: B and C (in
    flight) and D (queued) are lost, not failed, A alone is stored; a resume redoes exactly
    the three, and the rows equal an uninterrupted campaign's."""
    import os
    import signal
    import threading

    from testbed.campaign import engines
    out2, _ = two_workers
    gate = tmp_path / "gate"
    gate.mkdir()
    g = _Gate(gate, tmp_path / "out", [r.run_id for r in campaign.runs])
    failure = []

    def drive():
        try:
            g.wait_until(lambda: len(g.held()) == 2, "two runs held")
            a, b = sorted(g.held())
            g.release(a)
            g.wait_until(lambda: g.stored() == {a}, "the released run stored")
            g.wait_until(lambda: len(g.held()) == 3, "a third run held by the freed worker")
            failure.append(("stored, killed", a, b))
            os.kill(g.pid(b), signal.SIGKILL)
        except BaseException as e:               # reported by the test below, not lost in the thread
            failure.append(e)
            g.release_all()                      # never leave the campaign waiting at the gate

    monkeypatch.setenv(GATE_ENV, str(gate))             # forked workers inherit it
    monkeypatch.setattr(engines, "execute", _gated_with_pid)
    driver = threading.Thread(target=drive, daemon=True)
    driver.start()
    try:
        r = run_campaign(campaign, g.out, workers=2)
    finally:
        g.release_all()                          # whatever happened, no worker waits on
        driver.join(g.TIMEOUT_S)
    assert len(failure) == 1 and isinstance(failure[0], tuple), failure
    _, a, b = failure[0]
    assert (r["ok"] + r["failed"], r["lost"]) == (1, 3), r
    assert store.finished_ids(g.out) == {a}
    monkeypatch.delenv(GATE_ENV)
    monkeypatch.setattr(engines, "execute", _EXECUTE)
    again = run_campaign(campaign, g.out, workers=2)
    assert (again["skipped"], again["ok"] + again["failed"], again["lost"]) == (1, 3, 0), again
    pd.testing.assert_frame_equal(stored_rows(g.out), stored_rows(out2))


# ---------------------------------------------------------------------------
# a store that verifies itself (issue 12, point 5)
# ---------------------------------------------------------------------------

def _copy_store(two_workers, tmp_path):
    out, _ = two_workers
    dst = tmp_path / "copy"
    shutil.copytree(out, dst)
    for extra in ("summary.json", "summary.md", "report.html", "plots"):   # other tests' outputs
        p = dst / extra
        shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
    return dst


def _ok_files(out):
    df = store.read_results(out)
    return sorted(out / "results" / f"{r}.parquet" for r in set(df.loc[df["status"] == "ok", "run_id"]))


def _flip_a_data_byte(path, column="pos_h_rms_m"):
    """Flip the last byte of a column chunk (inside its last page's data, not the footer)."""
    pf = pq.ParquetFile(path)
    cc = pf.metadata.row_group(0).column(pf.schema_arrow.get_field_index(column))
    start = cc.dictionary_page_offset if cc.has_dictionary_page else cc.data_page_offset
    b = bytearray(path.read_bytes())
    b[start + cc.total_compressed_size - 1] ^= 0xFF
    path.write_bytes(bytes(b))


def test_a_result_file_describes_itself_and_reads_back_as_written(campaign, two_workers, tmp_path):
    out, _ = two_workers
    f = _ok_files(out)[0]
    tags = pq.ParquetFile(f).schema_arrow.metadata
    df = pd.read_parquet(f)
    assert tags[b"testbed.run_id"].decode() == f.stem and tags[b"testbed.rows"] == str(len(df)).encode()
    assert tags[b"testbed.campaign_id"].decode() == store.campaign_id(campaign.manifest())
    assert store.read_manifest(out)["campaign_id"] == store.campaign_id(campaign.manifest())
    p = store.write_result(tmp_path, "x", df.assign(run_id="x"), campaign="c1")
    pd.testing.assert_frame_equal(store.read_result(p, "c1", {"x"})[0], df.assign(run_id="x"))
    assert store.read_result(p, "c2", {"x"})[1].kind == "foreign"
    assert store.read_result(p, "c1", {"y"})[1].kind == "foreign"


def test_corrupt_results_are_reported_set_aside_and_redone(campaign, two_workers, tmp_path):
    """A truncated result and one with a flipped byte in a page: on resume each is named with
    why, moved to quarantine/ (not deleted) and its run redone; the rows equal the original's."""
    out2, _ = two_workers
    out = _copy_store(two_workers, tmp_path)
    cut, flipped = _ok_files(out)
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    _flip_a_data_byte(flipped)
    lines = []
    r = run_campaign(campaign, out, workers=1, report=lines.append)
    assert (r["corrupt"], r["foreign"], r["skipped"], r["ok"]) == (2, 0, 2, 2)
    assert len(lines) == 2 and all("corrupt" in s and "the run is redone" in s for s in lines)
    assert any(str(cut) in s and "does not read back" in s for s in lines)
    assert any(str(flipped) in s and "checksum" in s.lower() for s in lines)
    assert sorted(p.name for p in (out / "quarantine").iterdir()) == sorted([cut.name, flipped.name])
    pd.testing.assert_frame_equal(stored_rows(out), stored_rows(out2))


def test_foreign_files_are_named_set_aside_and_not_counted(campaign, two_workers, tmp_path, capsys):
    """A Parquet file that is no run of the campaign is not counted by summarize (it once gave
    "4 planned, 5 stored") and is set aside by a resume; a planned run's file written by another
    campaign is foreign too, and its run redone."""
    from testbed import cli
    out2, _ = two_workers
    out = _copy_store(two_workers, tmp_path)
    pd.DataFrame({"x": [1, 2, 3]}).to_parquet(out / "results" / "notes.parquet")
    assert cli.main(["summarize", str(out), "--json", "--no-plots"]) == 0
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert (s["runs"]["planned"], s["runs"]["stored"], s["runs"]["pending"]) == (4, 4, 0)
    assert "notes.parquet: not a result of this campaign" in cap.err and "skipped" in cap.err
    other = _ok_files(out)[0]
    store.write_result(out, other.stem, pd.read_parquet(other), campaign="0123456789abcdef")
    lines = []
    r = run_campaign(campaign, out, workers=1, report=lines.append)
    assert (r["foreign"], r["corrupt"], r["skipped"], r["ok"]) == (2, 0, 3, 1)
    assert any("notes.parquet: not a result of this campaign (its name is not a run" in s for s in lines)
    assert any(f"{other.stem}.parquet: not a result of this campaign (written by another campaign" in s
               for s in lines)
    assert {p.name for p in (out / "quarantine").iterdir()} == {"notes.parquet", other.name}
    pd.testing.assert_frame_equal(stored_rows(out), stored_rows(out2))


def test_summarize_skips_and_names_an_unreadable_result(two_workers, tmp_path, capsys):
    from testbed import cli
    out = _copy_store(two_workers, tmp_path)
    cut = _ok_files(out)[0]
    cut.write_bytes(cut.read_bytes()[:100])
    assert cli.main(["summarize", str(out), "--json", "--no-plots"]) == 0
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert (s["runs"]["stored"], s["runs"]["ok"], s["runs"]["pending"]) == (3, 1, 1)
    assert f"{cut}: corrupt (does not read back" in cap.err
    assert cut.exists()                     # a reader leaves the store as it is
