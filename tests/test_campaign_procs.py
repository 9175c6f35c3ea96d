"""`testbed campaign` as a process (issue 12, points 5 and 9): Ctrl-C stops it promptly and
stores what finished, and no worker outlives it, even when it is killed with SIGKILL.

Every test holds runs at a gate the test controls ($TESTBED_CAMPAIGN_GATE, see
testbed.campaign.engines): a run, once computed, waits until the test lets it go, so the test
interrupts or kills the campaign at a run boundary it chose, whatever the machine's speed.  The
timeouts below are generous limits on a final state, not speed figures (those are printed by
bench/interrupt_bench.py)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from testbed.campaign.engines import GATE_ENV, run_campaign
from testbed.campaign.spec import load_campaign
from testbed.procs import session_pids
from helpers import CampaignGate, stored_rows

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals and sessions")
LINUX = Path("/proc/self/stat").exists()
linux_only = pytest.mark.skipif(not LINUX, reason="reads /proc")

CAMPAIGN = """
[campaign]
name = "procs"
draws = 4
base_seed = 7
[matrix]
missions = ["maneuvering"]
imu = ["industrial-mems"]
gnss = ["single"]
"""
TIMEOUT_S = 120.0
GONE_S = 60.0                 # how long a process may take to exit after its parent was killed


@pytest.fixture(scope="module")
def camp4(tmp_path_factory, flights):
    flights.get("maneuvering")                    # the truth cache holds the flight
    p = tmp_path_factory.mktemp("camp") / "procs.toml"
    p.write_text(CAMPAIGN)
    return load_campaign(p)


@pytest.fixture(scope="module")
def reference(camp4, tmp_path_factory):
    """The same campaign run in this process without interruption: the rows to match."""
    out = tmp_path_factory.mktemp("ref")
    run_campaign(camp4, out, workers=1)
    return stored_rows(out)


class Campaign(CampaignGate):
    """`testbed campaign` in its own session, its runs held at a gate."""

    TIMEOUT_S = TIMEOUT_S
    POLL_S = 0.05

    def __init__(self, tmp_path: Path, c, *args):
        super().__init__(tmp_path / "gate", tmp_path / "out")
        self.gate.mkdir()
        self.log = tmp_path / "stderr.txt"
        self.stdout = tmp_path / "stdout.txt"
        env = dict(os.environ, **{GATE_ENV: str(self.gate)})
        with open(self.log, "w") as err, open(self.stdout, "w") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "testbed.cli", "campaign", c.path, "--out", str(self.out), *args],
                env=env, start_new_session=True, stdin=subprocess.DEVNULL, stdout=out, stderr=err)

    def check(self, what: str) -> None:
        assert self.proc.poll() is None, f"campaign ended ({self.proc.returncode}) before {what}:\n" \
                                         + self.log.read_text()

    def details(self) -> str:
        return ":\n" + self.log.read_text()

    def wait_held(self, n: int) -> set[str]:
        self.wait_until(lambda: len(self.held()) >= n, f"{n} runs held")
        return self.held()

    def interrupt(self):
        os.killpg(self.proc.pid, signal.SIGINT)       # what a terminal's Ctrl-C does: the whole group

    def finish(self) -> int:
        try:
            return self.proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError("the campaign did not exit:\n" + self.log.read_text()) from None

    def kill(self):
        """SIGKILL the campaign's whole session, whatever is left of it."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        for pid in session_pids(self.proc.pid) if LINUX else ():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    def session(self) -> set[int]:
        return session_pids(self.proc.pid)


@pytest.fixture
def campaign_proc(tmp_path):
    procs = []

    def start(c, *args):
        procs.append(Campaign(tmp_path, c, *args))
        return procs[-1]
    yield start
    for p in procs:                  # whatever happened, leave nothing running
        p.kill()


def test_sigkill_mid_campaign_then_resume(camp4, reference, campaign_proc):
    """Kill the campaign (SIGKILL, no cleanup) when one run is stored and the next is in flight,
    restart it: the stored run is kept untouched, the one in flight and the rest are redone, no
    run is stored twice, and the rows equal an uninterrupted campaign's."""
    cp = campaign_proc(camp4, "--workers", "1")
    first = cp.wait_held(1).pop()
    cp.release(first)
    cp.wait_until(lambda: first in cp.stored(), "first run stored")
    cp.wait_until(lambda: len(cp.held()) == 2, "second run in flight")
    os.killpg(cp.proc.pid, signal.SIGKILL)
    assert cp.proc.wait() == -signal.SIGKILL
    res = cp.out / "results"
    before = {f.name: f.stat().st_mtime_ns for f in res.glob("*.parquet")}
    assert set(before) == {f"{first}.parquet"}
    # a run being written at the moment of the kill leaves only its temporary file
    (res / ".deadbeef0000.parquet.x1y2.tmp").write_bytes(b"partial")
    again = run_campaign(camp4, cp.out, workers=1)
    assert (again["skipped"], again["ok"], again["interrupted"]) == (1, 3, False)
    after = {f.name: f.stat().st_mtime_ns for f in res.glob("*.parquet")}
    assert {k: after[k] for k in before} == before and len(after) == 4
    assert not list(res.glob("*.tmp"))
    rows = stored_rows(cp.out)
    assert not rows.duplicated(["run_id", "mode", "platform"]).any()
    pd.testing.assert_frame_equal(rows, reference)


def test_ctrl_c_stores_what_finishes_and_drops_the_rest(camp4, reference, campaign_proc):
    """Two workers, two runs held in flight, two queued.  Ctrl-C: nothing new starts; a run let
    go during the grace period is stored; a second Ctrl-C drops the other one at once; exit 130
    with the counts; the same command then finishes the campaign with the reference rows."""
    cp = campaign_proc(camp4, "--workers", "2", "--grace", "600")
    a, b = sorted(cp.wait_held(2))
    cp.interrupt()
    cp.wait_until(lambda: "interrupt: no new runs" in cp.log.read_text(), "the interrupt noticed")
    cp.release(a)
    cp.wait_until(lambda: a in cp.stored(), "the released run stored")
    cp.interrupt()                                   # the second Ctrl-C: drop the rest now
    assert cp.finish() == 130, cp.log.read_text()
    out = cp.stdout.read_text()
    assert "interrupted: 1 stored, " in out and "resume with the same command" in out, out
    assert "dropping the runs in flight" in cp.log.read_text()
    assert cp.stored() == {a} and "Traceback" not in cp.log.read_text()
    assert cp.held() == {a, b}                        # no queued run started after the Ctrl-C
    again = run_campaign(camp4, cp.out, workers=2)
    assert (again["skipped"], again["ok"]) == (1, 3)
    pd.testing.assert_frame_equal(stored_rows(cp.out), reference)


@pytest.mark.parametrize("engine, workers", [("local", "1"), ("local", "2"), ("dask", "2")])
def test_ctrl_c_drops_runs_in_flight_after_the_grace_period(camp4, campaign_proc, engine, workers):
    """Runs that do not finish within --grace are dropped without a second Ctrl-C: the inline
    one-worker engine's (its run executes in the campaign process itself), the pool's, and a
    LocalCluster's (only the runs its workers execute count as dropped)."""
    cp = campaign_proc(camp4, "--engine", engine, "--workers", workers, "--grace", "0.5", "--json")
    held = cp.wait_held(int(workers))
    cp.interrupt()
    assert cp.finish() == 130, cp.log.read_text()
    r = json.loads(cp.stdout.read_text().splitlines()[-1])
    assert r["interrupted"] and r["ok"] + r["failed"] == 0 and r["dropped"] >= int(workers)
    assert r["dropped"] + r["not_started"] == 4
    if engine == "dask":
        assert r["dropped"] == 2
    assert "grace period is over" in cp.log.read_text() and "Traceback" not in cp.log.read_text()
    assert not cp.stored() and len(held) == int(workers)


@linux_only
@pytest.mark.parametrize("engine", ["local", "dask"])
def test_no_worker_outlives_a_killed_campaign(camp4, campaign_proc, engine):
    """SIGKILL of the campaign process alone (not its group): its pool or LocalCluster workers,
    busy with runs, exit too instead of living on as orphans."""
    cp = campaign_proc(camp4, "--workers", "2", "--engine", engine)
    cp.wait_held(2)
    workers = cp.session() - {cp.proc.pid}
    assert len(workers) >= 2, workers                # the two workers exist, holding their runs
    os.kill(cp.proc.pid, signal.SIGKILL)
    assert cp.proc.wait() == -signal.SIGKILL
    deadline = time.monotonic() + GONE_S
    while cp.session() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not cp.session(), f"still alive after the parent's SIGKILL: {cp.session()}"


@linux_only
def test_a_helper_started_with_popen_die_with_parent_dies_with_it(tmp_path):
    """The helper for subprocesses (MAVProxy in tests/test_stream.py): a child started with it
    exits when its parent is killed with SIGKILL."""
    script = tmp_path / "parent.py"
    script.write_text(
        "import subprocess, sys, time\n"
        "from testbed.procs import popen_die_with_parent\n"
        "c = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)'], **popen_die_with_parent())\n"
        "print(c.pid, flush=True)\n"
        "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        child = int(parent.stdout.readline())
        assert session_pids(parent.pid) == {parent.pid, child}
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + GONE_S
        while session_pids(parent.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not session_pids(parent.pid)
    finally:
        for pid in session_pids(parent.pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        parent.stdout.close()
