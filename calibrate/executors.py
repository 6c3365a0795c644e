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
  LocalCluster by default, or an existing scheduler's address); with ``cards``
  (:func:`select_gpus`, ``--gpus``) a local cluster of one worker process per GPU, pinned to
  it by ``CUDA_VISIBLE_DEVICES``, batches split to fit a card (:func:`gpu_batch_size`).
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import threading
import time
import traceback
from dataclasses import dataclass, field, replace
from multiprocessing.connection import wait as _wait_connections

log = logging.getLogger(__name__)

#: Environment variable naming a worker's own device (e.g. ``cuda:1``) when the campaign's
#: device is ``cuda`` (default ``cuda:0``); a worker of :func:`pinned_cluster` sees its card
#: alone (``CUDA_VISIBLE_DEVICES``) and has ``cuda:0`` here.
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
    ``device``: the device and the engine's precision, e.g. ``"cuda:0 float32"``).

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
        from dem.precision import PRECISION

        device_label = f"{device} {PRECISION}"  # the ledger's device column: where and in which precision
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
                        n_particles=None if res.n_particles is None else int(res.n_particles), device=device_label))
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
#: Fraction of a card's free memory (measured by its worker once Warp holds its context)
#: that one batch may take: the rest is for Warp's temporaries and the contact lists' growth.
GPU_HEADROOM = 0.8

#: Bytes a body takes in a packed bed per byte it takes in the freshly built model: the
#: contact list starts at one partner slot per sphere and grows (x1.5 on overflow) to the
#: partners of a packed bed, and a batch's hash grid and Warp's scratch come on top.
PACKED_GROWTH = 4.0


class GpuError(ValueError):
    """A ``--gpus`` value this host cannot give, or a batch one world of which does not fit a card."""


def cuda_cards() -> list[str]:
    """This host's CUDA GPUs as the ``CUDA_VISIBLE_DEVICES`` entries that name them (``"0"``,
    ``"1"``, ...; this process's own ``CUDA_VISIBLE_DEVICES`` entries when it has one); ``[]``
    where there is no CUDA driver or no GPU.

    Asks the driver (``cuInit``, ``cuDeviceGetCount``) through ctypes: no context is made and
    Warp is not imported here, so the workers are the only processes holding the cards.
    """
    import ctypes

    try:
        lib = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return []
    count = ctypes.c_int(0)
    if lib.cuInit(0) != 0 or lib.cuDeviceGetCount(ctypes.byref(count)) != 0:
        return []
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is None:
        return [str(i) for i in range(count.value)]
    return [v.strip() for v in visible.split(",") if v.strip()][:count.value]


def select_gpus(value, cards=None) -> list[str]:
    """The cards ``--gpus VALUE`` takes: ``"all"`` or a count ``1..N`` of this host's
    ``cards`` (default :func:`cuda_cards`); anything else raises :class:`GpuError` naming the
    value and what is allowed.

    Examples
    --------
    >>> select_gpus("all", ["0", "1", "2"])
    ['0', '1', '2']
    >>> select_gpus(2, ["0", "1", "2"])
    ['0', '1']
    >>> select_gpus("4", ["0", "1"])
    Traceback (most recent call last):
    ...
    calibrate.executors.GpuError: --gpus 4 is not allowed: this host has 2 CUDA GPU(s); allowed: 'all' or a count 1..2
    >>> select_gpus("all", [])
    Traceback (most recent call last):
    ...
    calibrate.executors.GpuError: --gpus all is not allowed: this host has no CUDA GPU (no driver or no card found); leave --gpus out to run on the CPU
    """
    cards = cuda_cards() if cards is None else list(cards)
    text = str(value).strip().lower()
    if cards:
        allowed = f"this host has {len(cards)} CUDA GPU(s); allowed: 'all' or a count 1..{len(cards)}"
    else:
        allowed = "this host has no CUDA GPU (no driver or no card found); leave --gpus out to run on the CPU"
    if text == "all" and cards:
        return cards
    try:
        k = int(text)
    except ValueError:
        k = None
    if k is None or not 1 <= k <= len(cards):
        raise GpuError(f"--gpus {value} is not allowed: {allowed}")
    return cards[:k]


def gpu_batch_size(runs: int, gpus: int, free_bytes: float, bodies_per_world: float, bytes_per_body: float,
                   headroom: float = GPU_HEADROOM) -> int:
    """Worlds per batch for ``runs`` runs on ``gpus`` cards of ``free_bytes`` free memory each,
    a world of ``bodies_per_world`` bodies taking ``bytes_per_body`` each.

    A card holds at most ``floor(headroom * free_bytes / (bodies_per_world * bytes_per_body))``
    worlds; the runs go in as few rounds of one batch per card as that allows, split evenly,
    so that every card has a batch in every round and the last round ends on all cards
    together (no card left working alone at the end of a stage). Raises :class:`GpuError` when
    one world does not fit.

    Examples
    --------
    147 runs on 8 cards of 70 GiB free, 150000 bodies of 40 kB a world (6 GB: 10 worlds fit
    0.8 of a card): 2 rounds of a batch per card, batches of 10 (15 of them, the last of 7).

    >>> gpu_batch_size(147, 8, 70 * 2**30, 150_000, 40_000)
    10
    >>> gpu_batch_size(147, 8, 700 * 2**30, 150_000, 40_000)   # 19 fit: one round
    19
    >>> gpu_batch_size(6, 8, 70 * 2**30, 150_000, 40_000)      # fewer runs than cards
    1
    """
    per_world = float(bodies_per_world) * float(bytes_per_body)
    if runs < 1 or gpus < 1:
        raise GpuError(f"{runs} run(s) on {gpus} GPU(s): at least one of each is needed")
    fits = int(headroom * float(free_bytes) // per_world) if per_world > 0 else runs
    if fits < 1:
        raise GpuError(f"one world of {bodies_per_world:.0f} bodies x {bytes_per_body:.0f} B = {per_world / 2**30:.2f} GiB "
                       f"does not fit {headroom:g} of a card's {float(free_bytes) / 2**30:.2f} GiB free")
    rounds = math.ceil(runs / (gpus * fits))
    return math.ceil(runs / (rounds * gpus))


def split_runs(runs: tuple, size: int) -> list:
    """``runs`` in ``ceil(len / size)`` consecutive parts of at most ``size``, their lengths
    differing by at most one.

    >>> [len(p) for p in split_runs(tuple(range(19)), 10)]
    [10, 9]
    >>> [len(p) for p in split_runs(tuple(range(21)), 10)]
    [7, 7, 7]
    """
    k = max(1, math.ceil(len(runs) / max(1, size)))
    q, r = divmod(len(runs), k)
    parts, i = [], 0
    for j in range(k):
        n = q + (j < r)
        parts.append(runs[i:i + n])
        i += n
    return [p for p in parts if p]


def _array_bytes(obj, seen: set, depth: int = 3) -> int:
    """Bytes of the Warp arrays reachable from ``obj``'s attributes (``depth`` levels down)."""
    import warp as wp

    total = 0
    for value in list(vars(obj).values()) if hasattr(obj, "__dict__") else []:
        if isinstance(value, wp.array):
            if value.ptr is not None and value.ptr not in seen:
                seen.add(value.ptr)
                total += int(value.capacity or 0)
        elif depth > 0 and hasattr(value, "__dict__") and type(value).__module__.split(".")[0] in ("dem", "calibrate"):
            if id(value) not in seen:
                seen.add(id(value))
                total += _array_bytes(value, seen, depth - 1)
    return total


def world_footprint(rig_name: str, params: dict, coarse: float, scene: str | None) -> dict:
    """One world of ``rig_name`` built on the CPU (not stepped): ``bodies``, ``spheres``,
    ``bytes`` (its Warp arrays as built) and ``bytes_per_body`` (those bytes per body times
    :data:`PACKED_GROWTH`, the estimate a card's batches are sized with)."""
    from calibrate.rigs import get_rig
    from calibrate.rigs.batch import base_config, build_batch

    rig = get_rig(rig_name)
    batch = build_batch(rig, [_params(rig, params)], base_config(rig, scene, coarse), device="cpu")
    model = batch.sim.model if hasattr(batch.sim, "model") else None
    bodies = int(model.n_bodies) if model is not None else 0
    spheres = int(model.n_spheres) if model is not None else 0
    nbytes = _array_bytes(batch.sim, set())
    return dict(bodies=bodies, spheres=spheres, bytes=nbytes,
                bytes_per_body=PACKED_GROWTH * nbytes / max(1, bodies))


def _gpu_memory(device: str = "cuda") -> dict:
    """In a worker: the free and total bytes of its card (``device`` as the campaign names
    it, :func:`resolve_device`) as Warp sees them, its context made."""
    import warp as wp

    wp.init()
    device = wp.get_device(resolve_device(device))
    return dict(device=str(device), name=getattr(device, "name", ""), free=int(device.free_memory),
                total=int(device.total_memory), visible=os.environ.get("CUDA_VISIBLE_DEVICES"))


def _run_part(work: BatchWork) -> tuple:
    """A Dask task: the batch's results and where it ran (``host``, ``pid``, the worker's
    ``CUDA_VISIBLE_DEVICES``, ``start`` epoch s and ``wall_s``)."""
    import socket

    start = time.time()
    results = execute_batch(work)
    return results, dict(host=socket.gethostname(), pid=os.getpid(), visible=os.environ.get("CUDA_VISIBLE_DEVICES"),
                         start=start, wall_s=time.time() - start)


def pinned_cluster(cards, **scheduler_options):
    """A local Dask cluster of one worker process per card of ``cards`` (one thread each),
    the worker's ``CUDA_VISIBLE_DEVICES`` its card alone, so that ``cuda:0`` inside it is its
    card; its Nanny sets it before the worker starts (and again when it restarts a worker
    that died), so before Warp makes a CUDA context. The workers share the host's memory
    equally (a worker past 95% of its share is restarted by its Nanny, its batch run again)."""
    from dask.distributed import Nanny, Scheduler, SpecCluster
    from distributed.system import MEMORY_LIMIT

    # the host's memory shared by the workers (a Nanny's "auto" would give a 1-thread worker
    # its share of the cores, 1/16 of the memory on a 16-core host, and kill it past that)
    memory = int(MEMORY_LIMIT // max(1, len(cards)))
    workers = {f"gpu-{i}": {"cls": Nanny, "options": {"nthreads": 1, "memory_limit": memory,
                                                      "env": {"CUDA_VISIBLE_DEVICES": str(card), DEVICE_ENV: "cuda:0"}}}
               for i, card in enumerate(cards)}
    scheduler = {"cls": Scheduler, "options": dict(dict(dashboard_address=None), **scheduler_options)}
    return SpecCluster(workers=workers, scheduler=scheduler, silence_logs=logging.WARNING)


def _workers(client) -> dict:
    """Every worker of the client's cluster (some versions of ``scheduler_info`` list 5 unless asked for all)."""
    try:
        return client.scheduler_info(n_workers=-1)["workers"]
    except TypeError:  # before the n_workers argument: all of them
        return client.scheduler_info()["workers"]


@dataclass
class _Job:
    work: BatchWork
    parts: list          # [(future, part BatchWork)]
    deadline: float
    results: dict = field(default_factory=dict)   # part index -> results


class DaskExecutor:
    """Batches as tasks on a Dask cluster; a worker takes a whole batch (a task) at a time.

    A task is retried by Dask on another worker when the worker running it dies (up to
    ``distributed.scheduler.allowed-failures`` times): results reach the ledger only through
    this process, so a lost worker loses nothing and records nothing twice.

    On GPUs (``device`` ``cuda``), every worker's card is measured when the executor starts
    (free memory with Warp's context made) and a batch bigger than the smallest card holds is
    split into equal parts (:func:`gpu_batch_size`, :func:`world_footprint`), one task each;
    its results go back together.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (e.g. ``tcp://head:8786``, or one that
        dask-jobqueue's ``SLURMCluster`` started); None starts a local cluster.
    workers : int
        LocalCluster workers on the CPU (0 = one per core); each has one thread.
    device : str
        The campaign's device; ``cuda``: each worker its own card (``cuda:0`` of a worker
        pinned by ``CUDA_VISIBLE_DEVICES``, or ``$SEGCAL_DEVICE``).
    processes : bool
        CPU LocalCluster workers as processes (True) or threads of this process.
    cards : list of str, optional
        ``CUDA_VISIBLE_DEVICES`` entries (see :func:`select_gpus`): a local cluster of one
        worker process per card, pinned to it (:func:`pinned_cluster`).
    bytes_per_body : float, optional
        Bytes a body takes on a card (default: :func:`world_footprint`'s estimate per rig).
    """

    def __init__(self, scheduler: str | None = None, workers: int = 0, device: str = "cpu", processes: bool = True,
                 cards=None, bytes_per_body: float | None = None):
        from dask.distributed import Client, LocalCluster

        self._cluster = None
        if cards is not None and scheduler is not None:
            raise GpuError("--gpus starts one local worker per GPU; with --scheduler the cluster's workers are "
                           "used as they were started (one per GPU, see docs/calibration.md)")
        if scheduler is not None:
            self.client = Client(scheduler)
        elif cards is not None:
            if not cards:
                raise GpuError("no GPU to start a worker on")
            self._cluster = pinned_cluster(list(cards))
            self.client = Client(self._cluster)
            self.client.wait_for_workers(len(cards))
        else:
            n = workers or os.cpu_count() or 1
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                                         dashboard_address=None)
            self.client = Client(self._cluster)
        self.slots = max(1, sum(w.get("nthreads", 1) for w in _workers(self.client).values()))
        self.device = device
        self.bytes_per_body = bytes_per_body
        self.cards = {}          # worker address -> _gpu_memory() of its card
        self.free_bytes = None   # the smallest card's free bytes
        self.ran_on = {}         # task label -> where it ran, last attempt (see _run_part)
        self._footprints = {}
        self._jobs = {}
        if device.startswith("cuda"):
            self._measure_cards()

    def _measure_cards(self):
        try:
            self.cards = self.client.run(_gpu_memory, self.device)
        except Exception as exc:  # a worker without CUDA: batches go unsplit
            log.warning("could not measure the workers' GPUs (%s: %s); batches are not sized to them",
                        type(exc).__name__, exc)
            return
        for address, card in sorted(self.cards.items()):
            log.info("worker %s: %s %s, %.1f of %.1f GiB free (CUDA_VISIBLE_DEVICES=%s)", address, card["device"],
                     card["name"], card["free"] / 2**30, card["total"] / 2**30, card["visible"])
        if self.cards:
            self.free_bytes = min(c["free"] for c in self.cards.values())

    def footprint(self, work: BatchWork) -> dict:
        """:func:`world_footprint` of the batch's rig, scale and material (built once on a worker)."""
        values = dict(work.runs[0][1])
        key = (work.rig, work.coarse, work.scene, values.get("material"))
        if key not in self._footprints:
            # ahead of the batches queued on the workers (a build, seconds)
            fp = self.client.submit(world_footprint, work.rig, values, work.coarse, work.scene, pure=False,
                                    priority=100).result()
            self._footprints[key] = fp
            per_world = fp["bodies"] * (self.bytes_per_body or fp["bytes_per_body"])
            log.info("%s x%g %s: %d bodies a world, %.1f MB a world estimated (%d B as built x %g); "
                     "%s worlds fit the smallest card", work.rig, work.coarse, values.get("material") or "", fp["bodies"],
                     per_world / 1e6, fp["bytes"], PACKED_GROWTH,
                     "?" if self.free_bytes is None else int(GPU_HEADROOM * self.free_bytes // max(per_world, 1)))
        return self._footprints[key]

    def parts(self, work: BatchWork) -> list:
        """The batch as the tasks it goes in: itself, or on GPUs its parts that fit a card."""
        if self.free_bytes is None or len(work.runs) < 2:
            return [work]
        fp = self.footprint(work)
        try:
            size = gpu_batch_size(len(work.runs), 1, self.free_bytes, fp["bodies"],
                                  self.bytes_per_body or fp["bytes_per_body"])
        except GpuError as exc:  # an estimate: the card may still hold one world
            log.warning("batch %s: %s; its worlds go one a task", work.label, exc)
            size = 1
        chunks = split_runs(work.runs, size)
        if len(chunks) == 1:
            return [work]
        log.info("batch %s: %d worlds of %d bodies, %d a card: %d parts", work.label, len(work.runs), fp["bodies"],
                 size, len(chunks))
        return [replace(work, runs=c, label=f"{work.label}.{i}") for i, c in enumerate(chunks)]

    def submit(self, work: BatchWork):
        """Submit a batch as one task (or, on GPUs, as its parts that fit a card)."""
        try:
            parts = self.parts(work)
        except Exception as exc:  # the footprint could not be built: the batch goes whole
            log.warning("batch %s: no footprint (%s: %s); submitted whole", work.label, type(exc).__name__, exc)
            parts = [work]
        futures = [(self.client.submit(_run_part, p, pure=False, key=f"batch-{p.label}"), p) for p in parts]
        # parts may queue behind each other on one worker: each gets its own wall limit
        deadline = time.monotonic() + len(parts) * (work.timeout_s + KILL_GRACE_S)
        self._jobs[work.label] = _Job(work, futures, deadline)

    def poll(self, timeout: float) -> list:
        """Batches whose tasks all finished within ``timeout`` s, or cancelled past their wall limit."""
        from dask.distributed import wait

        pending = [f for job in self._jobs.values() for i, (f, _) in enumerate(job.parts) if i not in job.results]
        if not pending:
            return []
        now = time.monotonic()
        wait_s = max(0.0, min([timeout] + [j.deadline - now for j in self._jobs.values()]))
        try:
            wait(pending, timeout=wait_s, return_when="FIRST_COMPLETED")
        except TimeoutError:  # nothing finished in time
            pass
        out = []
        for label, job in list(self._jobs.items()):
            for i, (future, part) in enumerate(job.parts):
                if i in job.results or not future.done():
                    continue
                try:
                    results, where = future.result()
                    self.ran_on[part.label] = where
                    job.results[i] = results
                except Exception as exc:  # a task that raised, or killed its workers too often
                    job.results[i] = _failed(part, f"dask task failed: {type(exc).__name__}: {exc}")
            if len(job.results) < len(job.parts) and time.monotonic() > job.deadline:
                for i, (future, part) in enumerate(job.parts):
                    if i not in job.results:
                        future.cancel()
                        job.results[i] = _failed(part, f"timed out after {part.timeout_s:g} s")
            if len(job.results) == len(job.parts):
                del self._jobs[label]
                out.append((job.work, [r for i in range(len(job.parts)) for r in job.results[i]]))
        return out

    def close(self):
        """Close the client (and the local cluster it started)."""
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(kind: str, *, workers: int = 0, device: str = "cpu", scheduler: str | None = None, gpus=None):
    """The executor named ``kind`` (``serial``, ``batch``, ``processes`` or ``dask``).

    ``gpus`` (``"all"`` or a count, :func:`select_gpus`): a local Dask cluster of one worker
    per GPU, pinned to it; ``device`` is then ``cuda``. With the Dask executor, no scheduler
    and ``device = "cuda"``, it is ``"all"``.
    """
    if gpus is not None and kind != "dask":
        raise GpuError(f"--gpus {gpus} needs --executor dask (one Dask worker per GPU), not {kind!r}")
    if kind in ("serial", "batch"):
        return SerialExecutor()
    if kind == "processes":
        return ProcessExecutor(workers)
    if kind == "dask":
        if gpus is not None or (device == "cuda" and scheduler is None):
            if gpus is not None and scheduler is not None:
                raise GpuError(f"--gpus {gpus} starts one local worker per GPU; with --scheduler the cluster's workers "
                               "are used as they were started (one per GPU, see docs/calibration.md)")
            if device not in ("cuda", "cpu") and gpus is not None:
                raise GpuError(f"--gpus {gpus} pins every worker to its card (cuda:0 inside it); --device {device} "
                               "is not allowed with it: leave --device out or give cuda")
            try:
                cards = select_gpus("all" if gpus is None else gpus)
            except GpuError as exc:
                if gpus is not None:
                    raise
                raise GpuError(f"--device cuda with --executor dask and no --scheduler starts one worker per GPU, "
                               f"as --gpus all: {str(exc).split(': ', 1)[1].replace('leave --gpus out', 'give --device cpu')}") from None
            return DaskExecutor(device="cuda", cards=cards)
        return DaskExecutor(scheduler, workers, device)
    raise ValueError(f"executor {kind!r} is not allowed; one of serial, processes, batch, dask")
