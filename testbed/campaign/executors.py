"""The pools a campaign runs on (:mod:`testbed.campaign.engines`): this process (one worker),
a local process pool, a dask cluster.  Each offers ``submit``, ``wait_first(futures, timeout)``,
``cancel_queued(futures)`` (after a Ctrl-C: cancel what has not started, return it) and
``drop(futures)`` (end the runs in flight).  Pool and LocalCluster workers die with this process
and leave Ctrl-C to it (:func:`testbed.procs.worker_init`)."""

from __future__ import annotations

import contextlib
import os

from testbed import procs

POLL_S = 0.25                 # how often the scheduler looks at a Ctrl-C while it waits
#: How long to try to reach a --scheduler before giving up, s (dask's default is 30 s).
SCHEDULER_TIMEOUT_S = 5.0


class Inline:
    """A one-worker 'pool' in this process: each task runs when the scheduler waits for it,
    in submission order, so every run is recorded as soon as it ends (not when the batch
    it was submitted with ends)."""

    class _Lazy:
        def __init__(self, fn, args):
            self.fn, self.args, self.ran = fn, args, False

        def run(self):
            try:
                self._r, self._e = self.fn(*self.args), None
            except Exception as e:
                self._r, self._e = None, e
            self.ran = True

        def result(self):
            if self._e is not None:
                raise self._e
            return self._r

    def submit(self, fn, *args):
        return self._Lazy(fn, args)

    @staticmethod
    def wait_first(futs, timeout):
        f = next(iter(futs))          # the pending dict keeps submission order
        if not f.ran:
            f.run()
        return [f]

    @staticmethod
    def cancel_queued(futs) -> list:
        return [f for f in futs if not f.ran]

    def drop(self, futs) -> None:
        pass                          # the run in flight was dropped by interrupt.Stop


NOT_STARTED = "not started"       # what a pool task returns when it meets the stop flag
_stop_flag = None                 # in a pool worker: the parent's stop Event (_pool_init)


def _pool_init(parent_pid: int, stop_flag) -> None:
    global _stop_flag
    procs.worker_init(parent_pid)
    _stop_flag = stop_flag


def _unless_stopped(fn, *args):
    """A pool task: ``fn(*args)``, unless the parent has stopped (a run that waited in the
    pool's call queue when Ctrl-C came, where it can no longer be cancelled, does not start)."""
    if _stop_flag is not None and _stop_flag.is_set():
        return NOT_STARTED
    return fn(*args)


class Concurrent:
    def __init__(self, pool, stop_flag):
        self.pool, self.stop_flag = pool, stop_flag

    def submit(self, fn, *args):
        return self.pool.submit(_unless_stopped, fn, *args)

    @staticmethod
    def wait_first(futs, timeout):
        from concurrent.futures import FIRST_COMPLETED, wait
        return list(wait(futs, timeout=timeout, return_when=FIRST_COMPLETED).done)

    def cancel_queued(self, futs) -> list:
        # a future the pool has handed to its call queue is "running" and cannot be cancelled:
        # the stop flag keeps it from starting
        self.stop_flag.set()
        return [f for f in futs if f.cancel()]

    def drop(self, futs) -> None:
        """Terminate the workers (the runs in flight with them); the pool is broken after."""
        kill = getattr(self.pool, "terminate_workers", None)        # Python >= 3.14
        if kill is not None:
            kill()
            return
        for p in list((getattr(self.pool, "_processes", None) or {}).values()):
            with contextlib.suppress(OSError, ValueError):
                p.terminate()


class Dask:
    def __init__(self, client, cluster=None):
        self.client, self.cluster = client, cluster

    def submit(self, fn, *args):
        # pure=False: dask must not merge two submissions it thinks are the same call
        return self.client.submit(fn, *args, pure=False)

    @staticmethod
    def wait_first(futs, timeout):
        from distributed import wait
        try:
            return list(wait(list(futs), timeout=timeout, return_when="FIRST_COMPLETED").done)
        except TimeoutError:
            return []

    def cancel_queued(self, futs) -> list:
        """Cancel the tasks no worker is executing (finished ones are kept: they are stored;
        a worker may hold a task queued behind the one it executes: that one is cancelled)."""
        try:
            busy = {k for keys in self.client.run(_executing).values() for k in keys}
        except Exception:             # a worker that does not answer: keep all it was given
            busy = {k for keys in self.client.processing().values() for k in keys}
        queued = [f for f in futs if not f.done() and f.key not in busy]
        if queued:
            self.client.cancel(queued)
        return queued

    def drop(self, futs) -> None:
        """Cancel the tasks; end the workers of our own LocalCluster at once (a task executing
        in a worker thread cannot be interrupted; a remote cluster's finish theirs, unused)."""
        if futs:
            self.client.cancel(list(futs), force=True)
        if self.cluster is not None:
            # the workers are ended on purpose: one whose heartbeat meets the closing scheduler
            # would log distributed's "Failed to communicate with scheduler during heartbeat"
            # with its traceback (a loaded fresh-clone run of the suite's Ctrl-C test)
            with contextlib.suppress(Exception):
                self.client.run(_quiet_worker_logs)
            # a nanny waits 0.8 x its timeout (default 5 s) for a busy worker before killing it
            self.cluster.sync(_close_nannies, list(self.cluster.workers.values()), POLL_S)


def _quiet_worker_logs() -> None:
    """(on a dask worker about to be ended) distributed's own logs to critical only."""
    import logging
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]
    for name in ["distributed", *names]:
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _executing(dask_worker) -> list:
    """(on a dask worker) the keys of the tasks its threads execute now."""
    return [ts.key for ts in dask_worker.state.executing]


async def _close_nannies(nannies, timeout_s: float) -> None:
    import asyncio
    await asyncio.gather(*(n.close(timeout=timeout_s) for n in nannies), return_exceptions=True)


def _die_with_parent_plugin(parent_pid: int):
    """A dask worker plugin calling :func:`testbed.procs.worker_init` in every worker process."""
    from distributed import WorkerPlugin

    class DieWithParent(WorkerPlugin):
        name = "testbed-die-with-parent"

        def setup(self, worker):
            procs.worker_init(parent_pid)

    return DieWithParent()


@contextlib.contextmanager
def executor(engine: str, workers: int, scheduler: str | None):
    """The pool of ``engine`` ("local", "dask") with ``workers`` processes, or the dask cluster
    at ``scheduler``; on leaving it nothing queued is waited for."""
    if engine == "local":
        if workers == 1:
            yield Inline()
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        ctx = multiprocessing.get_context()
        flag = ctx.Event()
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_pool_init,
                                   initargs=(os.getpid(), flag))
        ex = Concurrent(pool, flag)
        try:
            yield ex
        except BaseException:
            ex.drop(())               # never wait for queued runs on the way out of an error
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError, TypeError) as e:
            from testbed.errors import InputError
            raise InputError(f"--scheduler: cannot connect to {scheduler!r} within "
                             f"{SCHEDULER_TIMEOUT_S:g} s: {e} (allowed: the address of a running "
                             f"dask scheduler, e.g. tcp://host:8786)") from None
        with client:
            yield Dask(client)
        return
    # one single-threaded worker process per core: the navigator holds the GIL
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.register_plugin(_die_with_parent_plugin(os.getpid()))
        yield Dask(client, cluster)


__all__ = ["NOT_STARTED", "POLL_S", "SCHEDULER_TIMEOUT_S", "Concurrent", "Dask", "Inline", "executor"]
