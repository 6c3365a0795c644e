"""Executors: where batches of runs are simulated.

The unit of work is a :class:`BatchWork`: runs of one rig at one scale, simulated as
worlds of one model by :func:`calibrate.rigs.run_batch` (a single run is a batch of one).
:func:`execute_batch` does one batch anywhere (it imports the rigs, hence Warp, where it
runs) and returns plain dicts, one per run. An executor has ``slots`` (batches it runs at
once), ``submit(work)`` and ``poll(timeout)`` (the batches finished since, with their
results); it knows nothing of the ledger.

- :class:`SerialExecutor`: in this process, one batch at a time (``batch``: the same, with
  K worlds per batch, for a GPU).
- :class:`ProcessExecutor`: one spawned worker process per slot (Warp's CPU kernels use one
  core: one process per core); a batch past its wall limit is killed and its runs fail.
- :class:`DaskExecutor`: one task per batch on a ``dask.distributed`` cluster (a
  LocalCluster by default, or an existing scheduler's address).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing.connection import wait as _wait_connections

log = logging.getLogger(__name__)

#: Environment variable naming a worker's own device (e.g. ``cuda:1``) when the campaign's
#: device is ``cuda``; each Dask worker of a GPU LocalCluster gets its own.
DEVICE_ENV = "SEGCAL_DEVICE"

#: Seconds past a batch's wall limit after which a worker process (or Dask task) that has not
#: answered is killed (cancelled): the batch itself fails its unfinished worlds at the limit.
KILL_GRACE_S = 60.0


@dataclass(frozen=True)
class BatchWork:
    """A batch: ``runs`` are (run id, params dict with its ``seed``) of one rig, scale and scene."""

    label: str
    rig: str
    runs: tuple
    coarse: float
    scene: str | None
    device: str
    timeout_s: float = field(default=3600.0, compare=False)


def resolve_device(device: str) -> str:
    """The device a worker uses: ``cuda`` means the worker's own (``$SEGCAL_DEVICE``, else ``cuda:0``)."""
    if device == "cuda":
        return os.environ.get(DEVICE_ENV, "cuda:0")
    return device


def _params(rig, values: dict):
    from calibrate.rigs import Friction

    values = dict(values)
    if rig.name == "bin_mixture":
        for key in ("pellet", "sinter", "pellet_sinter"):
            values[key] = Friction(*values[key])
    return rig.Params(**values)


def _failed(work: BatchWork, error: str, device: str | None = None) -> list[dict]:
    return [dict(run_id=run_id, status="failed", rig_status=None, warnings=[], kpis=None, error=error, wall_s=None,
                 sim_time=None, steps=None, n_particles=None, device=device or work.device) for run_id, _ in work.runs]


def execute_batch(work: BatchWork) -> list[dict]:
    """Simulate one batch; one dict per run (``run_id``, ``status``, ``rig_status``,
    ``warnings``, ``kpis``, ``error``, ``wall_s``, ``sim_time``, ``steps``, ``n_particles``,
    ``device``).

    ``status`` is ``"ok"`` when the world's KPIs were measured, also for a rig status
    ``"suspect"`` (a stage hit its time cap; ``warnings`` says which), else ``"failed"``.
    A batch that raises fails all its runs with the exception as the error; a world that
    diverged fails alone (the rigs report it).
    """
    device = resolve_device(work.device)
    try:
        from calibrate.rigs import get_rig, run_batch

        rig = get_rig(work.rig)
        params = [_params(rig, values) for _, values in work.runs]
        t0 = time.perf_counter()
        results = run_batch(rig, params, device=device, coarse=work.coarse, scene=work.scene,
                            wall_limit_s=work.timeout_s)
        wall = time.perf_counter() - t0
    except Exception as exc:  # a batch that raised: its runs fail, the campaign goes on
        log.warning("batch %s raised: %s", work.label, exc)
        return _failed(work, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}", device)
    out = []
    for (run_id, _), res in zip(work.runs, results):
        kpis = {k: float(v) for k, v in (res.kpis or {}).items() if isinstance(v, (int, float))}
        failed = res.status == "failed" or not kpis
        out.append(dict(run_id=run_id, status="failed" if failed else "ok", rig_status=res.status,
                        warnings=list(getattr(res, "warnings", None) or []), kpis=kpis,
                        error=(res.error or f"rig status {res.status!r} and no KPIs") if failed else None,
                        wall_s=float(res.wall_s) if res.wall_s is not None else wall,
                        sim_time=None if res.sim_time is None else float(res.sim_time),
                        steps=None if res.steps is None else int(res.steps),
                        n_particles=None if res.n_particles is None else int(res.n_particles), device=device))
    return out


class SerialExecutor:
    """Batches in this process, one at a time (a batch's worlds still running at its wall
    limit, ``timeout_s``, fail as timed out; the others keep their results)."""

    slots = 1

    def __init__(self):
        self._queue = []

    def submit(self, work: BatchWork):
        """Queue a batch; :meth:`poll` runs it."""
        self._queue.append(work)

    def poll(self, timeout: float) -> list:
        """Run the next queued batch; ``[(work, results)]``."""
        if not self._queue:
            return []
        work = self._queue.pop(0)
        return [(work, execute_batch(work))]

    def close(self):
        """Nothing to release."""


# ------------------------------------------------------------------ processes
def _watch_parent(parent_pid: int):
    while True:
        time.sleep(0.5)
        if os.getppid() != parent_pid:
            os._exit(1)


def _worker_main(conn, parent_pid: int):
    """A process worker: batches in, results out, until told to stop or orphaned.

    Its log records go nowhere (not to the terminal, where they would break through the
    campaign's progress bar): what a world reports (stage caps, failures) comes back with
    its result and is kept in the ledger and the campaign's log."""
    logging.getLogger().addHandler(logging.NullHandler())
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    while True:
        try:
            work = conn.recv()
        except EOFError:
            return
        if work is None:
            return
        conn.send(execute_batch(work))


class _Worker:
    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.work = None
        self.deadline = None


class ProcessExecutor:
    """A pool of spawned worker processes, one batch each at a time.

    Parameters
    ----------
    workers : int
        Processes (0 = one per core).
    """

    def __init__(self, workers: int = 0):
        self.slots = workers or os.cpu_count() or 1
        self._ctx = multiprocessing.get_context("spawn")
        self._workers = []

    def submit(self, work: BatchWork):
        """Hand a batch to an idle worker (starting one if fewer than ``slots`` run)."""
        idle = [w for w in self._workers if w.work is None]
        if idle:
            worker = idle[0]
        elif len(self._workers) < self.slots:
            worker = _Worker(self._ctx)
            self._workers.append(worker)
        else:
            raise RuntimeError("no free worker: submit at most `slots` batches at a time")
        worker.work = work
        # the batch stops its own worlds at timeout_s (keeping the finished ones); the kill
        # is the backstop for a worker that hangs
        worker.deadline = time.monotonic() + work.timeout_s + KILL_GRACE_S
        worker.conn.send(work)

    def _replace(self, worker, reason):
        work = worker.work
        if worker.proc.is_alive():
            worker.proc.kill()
        worker.proc.join()
        self._workers.remove(worker)
        log.warning("batch %s: %s", work.label, reason)
        return work, _failed(work, reason)

    def poll(self, timeout: float) -> list:
        """Batches finished within ``timeout`` s (or killed past their wall limit)."""
        busy = [w for w in self._workers if w.work is not None]
        if not busy:
            return []
        now = time.monotonic()
        wait_s = max(0.0, min([timeout] + [w.deadline - now for w in busy]))
        ready = _wait_connections([w.conn for w in busy] + [w.proc.sentinel for w in busy], wait_s)
        done = []
        for worker in busy:
            if worker.conn in ready:
                try:
                    results = worker.conn.recv()
                except EOFError:
                    done.append(self._replace(worker, f"worker process died (exit code {worker.proc.exitcode})"))
                    continue
                done.append((worker.work, results))
                worker.work = None
            elif worker.proc.sentinel in ready:
                worker.proc.join()
                done.append(self._replace(worker, f"worker process died (exit code {worker.proc.exitcode})"))
            elif time.monotonic() > worker.deadline:
                done.append(self._replace(worker, f"timed out after {worker.work.timeout_s:g} s (killed "
                                                  f"{KILL_GRACE_S:g} s later)"))
        return done

    def close(self):
        """Stop the workers."""
        for worker in self._workers:
            try:
                worker.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for worker in self._workers:
            worker.proc.join(timeout=5)
            if worker.proc.is_alive():
                worker.proc.kill()
        self._workers = []


# ------------------------------------------------------------------ dask
def _set_worker_device(device: str):
    os.environ[DEVICE_ENV] = device
    return device


class DaskExecutor:
    """One task per batch on a Dask cluster.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (e.g. ``tcp://head:8786``, or one that
        dask-jobqueue's ``SLURMCluster`` started); None starts a LocalCluster.
    workers : int
        LocalCluster workers (0 = one per core); each has one thread.
    device : str
        The campaign's device; with ``cuda`` each LocalCluster worker gets its own card.
    processes : bool
        LocalCluster workers as processes (True) or threads of this process.
    """

    def __init__(self, scheduler: str | None = None, workers: int = 0, device: str = "cpu", processes: bool = True):
        from dask.distributed import Client, LocalCluster

        self._cluster = None
        if scheduler is None:
            n = workers or os.cpu_count() or 1
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                                         dashboard_address=None)
            self.client = Client(self._cluster)
            if device == "cuda":
                self._assign_cards()
        else:
            self.client = Client(scheduler)
        info = self.client.scheduler_info()
        self.slots = max(1, sum(w.get("nthreads", 1) for w in info["workers"].values()))
        self._futures = {}

    def _assign_cards(self):
        import warp as wp

        wp.init()
        cards = max(1, wp.get_cuda_device_count())
        for i, address in enumerate(sorted(self.client.scheduler_info()["workers"])):
            self.client.run(_set_worker_device, f"cuda:{i % cards}", workers=[address])

    def submit(self, work: BatchWork):
        """Submit a batch as one task."""
        future = self.client.submit(execute_batch, work, pure=False, key=f"batch-{work.label}")
        self._futures[future] = (work, time.monotonic() + work.timeout_s + KILL_GRACE_S)

    def poll(self, timeout: float) -> list:
        """Tasks finished within ``timeout`` s, or cancelled past their wall limit."""
        from dask.distributed import wait

        if not self._futures:
            return []
        now = time.monotonic()
        wait_s = max(0.0, min([timeout] + [d - now for _, d in self._futures.values()]))
        try:
            wait(list(self._futures), timeout=wait_s, return_when="FIRST_COMPLETED")
        except TimeoutError:  # nothing finished in time
            pass
        done_set = {f for f in self._futures if f.done()}
        out = []
        for future in list(self._futures):
            work, deadline = self._futures[future]
            if future in done_set:
                del self._futures[future]
                try:
                    out.append((work, future.result()))
                except Exception as exc:  # a worker lost or a task that raised
                    out.append((work, _failed(work, f"dask task failed: {type(exc).__name__}: {exc}")))
            elif time.monotonic() > deadline:
                del self._futures[future]
                future.cancel()
                out.append((work, _failed(work, f"timed out after {work.timeout_s:g} s")))
        return out

    def close(self):
        """Close the client (and the LocalCluster it started)."""
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(kind: str, *, workers: int = 0, device: str = "cpu", scheduler: str | None = None):
    """The executor named ``kind`` (``serial``, ``batch``, ``processes`` or ``dask``)."""
    if kind in ("serial", "batch"):
        return SerialExecutor()
    if kind == "processes":
        return ProcessExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers, device)
    raise ValueError(f"executor {kind!r} is not allowed; one of serial, processes, batch, dask")
