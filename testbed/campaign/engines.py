"""Campaign runners.  ``local``: a process pool on this machine's cores.

Every run is independent and deterministic (its seeds come from the campaign file), so the
results do not depend on the engine, the worker count or the order of completion.  Flights
are flown once, in the parent, per (mission, aircraft, flight seed) before the runs are
dispatched (a mission without turbulence flies once for all its draws), so the workers read
the truth cache and cost the navigator's time, not JSBSim's.
"""

from __future__ import annotations

import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed

from testbed.campaign import store

ENGINES = ("local",)


def execute(spec: dict, out_dir: str) -> tuple[str, str, float]:
    """Run one campaign run and store its rows; returns (run_id, status, wall_s).

    Any exception of the run (bad input it met, an alignment or flight failure) is recorded
    as a failed run with its message, so the campaign goes on."""
    from testbed.pipeline import run_mission

    t0 = time.perf_counter()
    params = {k: spec[k] for k in store.PARAM_COLS}
    try:
        r = run_mission(spec["mission"], aircraft=spec["aircraft"], imu=spec["imu"],
                        gnss=spec["gnss"], outages=[tuple(o) for o in spec["outages"]],
                        seed=spec["seed"], flight_seed=spec["flight_seed"])
        df = store.score_rows(spec["run_id"], params, r.score, time.perf_counter() - t0)
        status = "ok"
    except Exception as e:            # recorded, not raised: the campaign goes on
        msg = f"{type(e).__name__}: {e}"
        tb = traceback.format_exc(limit=3)
        df = store.failure_row(spec["run_id"], params, f"{msg}\n{tb}", time.perf_counter() - t0)
        status = "failed"
    store.write_result(out_dir, spec["run_id"], df)
    return spec["run_id"], status, time.perf_counter() - t0


def _spec_dict(r) -> dict:
    d = r.params()
    d["run_id"] = r.run_id
    return d


def prefly(runs) -> int:
    """Fly (or find in the cache) every distinct flight the runs need; returns how many."""
    from testbed.flight.missions import load_mission
    from testbed.pipeline import load_truth

    keys = []
    for r in runs:
        m = load_mission(r.mission, r.aircraft)
        turb = m.wind is not None and m.wind.turbulence != "none"
        k = (r.mission, r.aircraft, r.flight_seed if turb else 0)
        if k not in keys:
            keys.append(k)
    for mission, aircraft, seed in keys:
        load_truth(mission, aircraft, None, seed)
    return len(keys)


def run_campaign(campaign, out_dir, engine: str = "local", workers: int | None = None,
                 progress: bool = False) -> dict:
    """Run every run of ``campaign`` not yet in the store at ``out_dir``.

    Returns {"n_runs", "skipped" (already stored), "ok", "failed", "flights", "wall_s"}."""
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} unknown (allowed: {', '.join(ENGINES)})")
    t0 = time.perf_counter()
    store.open_store(out_dir, campaign.manifest())
    done = store.finished_ids(out_dir)
    todo = [r for r in campaign.runs if r.run_id not in done]
    flights = prefly(todo) if todo else 0
    n = workers or os.cpu_count() or 1
    counts = {"ok": 0, "failed": 0}
    bar = None
    if progress and todo:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), unit="run", desc=campaign.name)
    if n == 1:
        results = (execute(_spec_dict(r), str(out_dir)) for r in todo)
        for _, status, _ in results:
            counts[status] += 1
            if bar:
                bar.set_postfix(failed=counts["failed"])
                bar.update()
    else:
        with ProcessPoolExecutor(max_workers=n) as pool:
            futs = [pool.submit(execute, _spec_dict(r), str(out_dir)) for r in todo]
            for f in as_completed(futs):
                _, status, _ = f.result()
                counts[status] += 1
                if bar:
                    bar.set_postfix(failed=counts["failed"])
                    bar.update()
    if bar:
        bar.close()
    return {"n_runs": len(campaign.runs), "skipped": len(campaign.runs) - len(todo), **counts,
            "flights": flights, "wall_s": time.perf_counter() - t0}
