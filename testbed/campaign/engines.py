"""Campaign runners: ``local`` (a process pool on this machine's cores) and ``dask``
(dask.distributed: a ``LocalCluster``, or an existing scheduler at ``tcp://host:port``).

Every run is independent and deterministic (its seeds come from the campaign file), so the
results do not depend on the engine, the worker count or the order of completion.

Both engines run the same schedule (:func:`run_campaign`): first one task per distinct
flight (mission, aircraft, flight seed; a mission without turbulence flies once for all its
draws), which flies it into the truth cache or finds it there; as each flight is ready, the
runs that use it are submitted, so a campaign over sensor seeds costs the navigator's time,
not JSBSim's.  Workers return each run's score rows and the parent writes them into the store
(atomically, one file per run), so workers need no access to the campaign directory; they
do need the mission and aircraft files at the paths the campaign names, and they share the
truth cache when they share its directory (``$TESTBED_CACHE_DIR``): a worker that does not
see it flies the flight itself, with the same result.

Resuming (:func:`testbed.campaign.store.resume`) trusts only result files that read back whole
and belong to the campaign; the rest are reported and set aside (a corrupt result is redone).

Ctrl-C (SIGINT; :class:`testbed.campaign.interrupt.Stop`): no run is submitted after it and the queued ones are
cancelled; the runs in flight may finish for ``grace_s`` seconds (they are stored), then they
are dropped explicitly (the pool's workers are terminated; a dask cluster's tasks cancelled); a
second Ctrl-C drops them at once.  :func:`run_campaign` then returns with ``interrupted`` set
and the counts, and the same command resumes.  Workers ignore SIGINT (the terminal sends it to
every process of the group; the parent decides) and die with the parent however it dies
(:mod:`testbed.procs`), so a killed campaign leaves no worker computing for nobody.

Test hook: with ``$TESTBED_CAMPAIGN_GATE`` set to a directory, every run, once computed and
before it returns, creates ``<dir>/<run_id>.held`` and waits until ``<dir>/<run_id>.go``
exists; a test holds runs in flight that way and kills or interrupts the campaign at a run
boundary it controls instead of racing the scheduler.
"""

from __future__ import annotations

import math
import os
import time
import traceback
from pathlib import Path

from testbed.campaign import store
from testbed.campaign.executors import NOT_STARTED, POLL_S, executor
from testbed.campaign.interrupt import Dropped, Stop, say

ENGINES = ("local", "dask")
GRACE_S = 5.0                 # how long Ctrl-C lets the runs in flight finish before dropping them
GATE_ENV = "TESTBED_CAMPAIGN_GATE"


def execute(spec: dict):
    """Run one campaign run; returns (run_id, status, rows DataFrame, wall_s).

    Any exception of the run (bad input it met, an alignment or flight failure) becomes a
    failed run's row with its message, so the campaign goes on."""
    from testbed.pipeline import run_mission

    t0 = time.perf_counter()
    params = {k: spec.get(k) for k in store.PARAM_COLS}
    try:
        r = run_mission(spec["mission"], aircraft=spec["aircraft"], imu=spec["imu"],
                        gnss=spec["gnss"], outages=[tuple(o) for o in spec["outages"]],
                        seed=spec["seed"], flight_seed=spec["flight_seed"],
                        calibration=spec.get("calibration", "none"),
                        faults=spec.get("faults") or ())
        df = store.score_rows(spec["run_id"], params, r.score, time.perf_counter() - t0)
        status = "ok"
    except Exception as e:            # recorded, not raised: the campaign goes on
        df = store.failure_row(spec["run_id"], params, _error_text(e), time.perf_counter() - t0)
        status = "failed"
    if os.environ.get(GATE_ENV):
        _hold(Path(os.environ[GATE_ENV]), spec["run_id"])
    return spec["run_id"], status, df, time.perf_counter() - t0


def _hold(gate: Path, run_id: str) -> None:
    """The test hook (see the module): announce the run computed, wait to be let go."""
    (gate / f"{run_id}.held").touch()
    go = gate / f"{run_id}.go"
    while not go.exists():
        time.sleep(0.02)


def _error_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=3)}"


def fly(mission: str, aircraft: str | None, flight_seed: int) -> None:
    """Fly one campaign flight into the truth cache (or find it there)."""
    from testbed.pipeline import load_truth
    load_truth(mission, aircraft, None, flight_seed)


def _spec_dict(r) -> dict:
    d = r.params()
    d["run_id"] = r.run_id
    return d


def flight_key(r) -> tuple:
    """(mission, aircraft, flight seed) a run flies: seed 0 unless the mission has turbulence
    (:func:`testbed.pipeline.mission_flight_seed`, the rule of run_mission)."""
    from testbed.flight.missions import load_mission
    from testbed.pipeline import mission_flight_seed
    return (r.mission, r.aircraft, mission_flight_seed(load_mission(r.mission, r.aircraft), r.flight_seed))


def run_campaign(campaign, out_dir, engine: str = "local", workers: int | None = None,
                 scheduler: str | None = None, progress: bool = False, grace_s: float = GRACE_S,
                 report=None) -> dict:
    """Run every run of ``campaign`` not yet in the store at ``out_dir``.

    engine : "local" or "dask"; workers : processes (None: this machine's cores; ignored
    with ``scheduler``, whose cluster has its own); scheduler : a dask scheduler address
    (``tcp://host:port``), engine "dask" only; progress : a progress bar (runs done, failed,
    ETA) on stderr; grace_s : seconds a Ctrl-C lets the runs in flight finish (see the module);
    report : where the lines about set-aside result files go (None: stderr).

    Returns {"n_runs", "skipped" (already stored), "ok", "failed", "lost" (runs whose worker
    died: not stored, redone on the next resume), "flights", "wall_s", "corrupt" (stored
    results that did not read back, redone), "foreign" (files in results/ not of this campaign,
    set aside), "interrupted" (Ctrl-C), "dropped" (runs in flight dropped at the interrupt),
    "not_started" (runs an interrupt left unsubmitted or cancelled)}."""
    from testbed.errors import InputError

    if engine not in ENGINES:
        raise InputError(f"--engine: {engine!r} unknown (allowed: {', '.join(ENGINES)})")
    if scheduler and engine != "dask":
        raise InputError("--scheduler: only with --engine dask")
    if not (isinstance(grace_s, (int, float)) and math.isfinite(grace_s) and grace_s >= 0):
        raise InputError(f"--grace: {grace_s!r} is not a number of seconds (allowed: 0 <= grace < inf)")
    t0 = time.perf_counter()
    manifest = campaign.manifest()
    cid = store.open_store(out_dir, manifest)
    done, rejected = store.resume(out_dir, manifest, report)
    todo = [r for r in campaign.runs if r.run_id not in done]
    by_flight: dict[tuple, list] = {}
    for r in todo:
        by_flight.setdefault(flight_key(r), []).append(r)
    by_id = {r.run_id: r for r in todo}
    counts = {"ok": 0, "failed": 0, "lost": 0}
    dropped = 0
    bar = _bar(campaign.name, len(todo)) if progress and todo else None

    def record(run_id, status, df):
        store.write_result(out_dir, run_id, df, cid)
        counts[status] += 1
        if bar:
            bar.set_postfix(failed=counts["failed"], refresh=False)
            bar.update()

    n = workers or os.cpu_count() or 1
    inline = engine == "local" and n == 1
    with Stop(float(grace_s), inline) as stop:
        if todo:
            with executor(engine, n, scheduler) as ex:
                pending = {ex.submit(fly, *k): ("flight", k) for k in by_flight}

                def submit_runs(runs):
                    for r in runs:
                        try:
                            pending[ex.submit(execute, _spec_dict(r))] = ("run", r.run_id)
                        except Exception as e:
                            if not _infrastructure(e):     # a broken pool takes no more work
                                raise
                            counts["lost"] += 1

                def collect(f, kind, what):
                    """Store a finished run; submit the runs of a finished flight."""
                    try:
                        res = f.result()
                    except Exception as e:
                        if _infrastructure(e):        # a worker died: redone on the next resume
                            counts["lost"] += 1 if kind == "run" else len(by_flight[what])
                            return
                        # the task raised outside its guard, or the flight failed: so does each of its runs
                        for r in [by_id[what]] if kind == "run" else by_flight[what]:
                            record(r.run_id, "failed", store.failure_row(r.run_id, r.params(), _error_text(e), 0.0))
                        return
                    if res == NOT_STARTED:
                        return
                    if kind == "run":
                        run_id, status, df, _ = res
                        record(run_id, status, df)
                    elif stop.at is None:
                        submit_runs(by_flight[what])

                noticed = False
                while pending:
                    if stop.at is not None:
                        for f in ex.cancel_queued(pending):
                            pending.pop(f)
                        if not noticed:
                            noticed = True
                            say(f"interrupt: the queued runs are cancelled; {len(pending)} tasks in flight\n")
                        if not pending or stop.dropping():
                            break
                    stop.in_run = inline
                    try:
                        ready = ex.wait_first(pending, POLL_S)
                    except Dropped:      # inline: the run executing was dropped, the rest never ran
                        kind, _ = pending.pop(next(iter(pending)))
                        dropped += kind == "run"
                        pending.clear()
                        break
                    finally:
                        stop.in_run = False
                    for f in ready:
                        collect(f, *pending.pop(f))
                    if bar:
                        bar.refresh()          # a line is due even while no run finishes
                if pending:               # only after an interrupt: the runs in flight are dropped
                    dropped += sum(kind == "run" for kind, _ in pending.values())
                    ex.drop(list(pending))
    if bar:
        bar.close()
    stored = counts["ok"] + counts["failed"]
    return {"n_runs": len(campaign.runs), "skipped": len(campaign.runs) - len(todo), **counts,
            "flights": len(by_flight), "wall_s": time.perf_counter() - t0,
            "corrupt": sum(r.kind == "corrupt" for r in rejected),
            "foreign": sum(r.kind == "foreign" for r in rejected),
            "interrupted": stop.at is not None, "dropped": dropped,
            "not_started": len(todo) - stored - counts["lost"] - dropped}


def _infrastructure(e: BaseException) -> bool:
    """A failure of the pool, not of the run (a killed worker process, a lost dask worker, a
    cancelled task): the run is not recorded, so resuming the campaign redoes it."""
    from concurrent.futures import CancelledError
    from concurrent.futures.process import BrokenProcessPool
    if isinstance(e, (BrokenProcessPool, CancelledError)):
        return True
    return type(e).__name__ in ("KilledWorker", "CancelledError", "CommClosedError")


def _bar(name: str, total: int):
    from testbed.progress import bar
    # on a terminal tqdm's own rate and remaining-time estimate is the ETA; elsewhere a line
    # every few seconds; failed runs in the postfix
    return bar(total=total, desc=name, unit="run")


__all__ = ["ENGINES", "execute", "flight_key", "fly", "run_campaign"]
