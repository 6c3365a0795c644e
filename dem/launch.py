"""Launch policy of the engine: how many threads a kernel gets, and how launches are replayed.

Every stage launches its kernels through a :class:`LaunchCache`, which owns the
device-dependent choices, so that kernel bodies and callers stay the same on every device:

- *chunked* kernels (last two arguments: element count and chunk) loop over ``chunk``
  elements per thread; :func:`chunk_size` is 1 on CUDA (one thread per element) and
  :data:`CPU_CHUNK` on the CPU, where every thread copies the kernel's arguments;
- *element-wise* kernels get one thread per element on every device;
- a step's first kernel clears the loads on CUDA (:func:`clears_in_begin_step`);
- pair forces by owner sphere (:func:`dem.contacts.pair_forces`, a chunk of owners per
  thread, the CPU's), by list slot (:func:`dem.contacts.pair_forces_slot`, one thread
  per slot, CUDA's) or by list slot into the slots and then by sphere
  (:func:`dem.contacts.pair_slot_loads`, :func:`dem.contacts.gather_pair_loads`):
  :func:`default_pair_threads`;
- ``block_dim`` (CUDA threads per block) applies to CUDA only;
- registers per thread of the heaviest kernels on CUDA (:func:`max_registers`);
- :func:`serial_threads`: on the CPU the threads of a launch run in order, so a stage may
  use a one-pass variant that relies on it (the neighbour list's count-and-fill);
- launches are recorded once per argument tuple and replayed (see :class:`LaunchCache`);
- runs of steps are captured as graphs and replayed, or launched eagerly
  (:class:`StepPolicy`, and the graph helpers of :class:`LaunchCache`).

Kernels launched over a list of fixed capacity whose length lives on the device (the
spheres near walls, say) are launched over the capacity and exit early past the device
count, so that no host value is needed when the list changes: the launch can be captured
in a graph.

Graphs. Warp captures on the CPU too: ``wp.ScopedCapture(device="cpu")`` records the
launches, copies, memsets, sorts and scans issued inside it into an operation stream that
``wp.capture_launch`` replays in C++, without Python (about 0.15 us per operation against
3 to 15 us for a Python launch); ``wp.capture_if`` and ``wp.capture_while`` record device
conditions whose bodies are Python callbacks run once at capture time. On CUDA the same
calls build a CUDA graph with conditional nodes (CUDA 12.4+). A step of the engine is
written once, as launches and device conditions (:meth:`LaunchCache.cond`); captured, a loop
of two steps replays any number of steps; eager, the same calls run at once (a condition is
then read on the host).
"""

import logging
import os

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

log = logging.getLogger(__name__)

SCAN_CHUNKS = 1024  # threads of the first and last pass of :meth:`LaunchCache.scan` (own kernels)
# steps per graph launch by default (StepPolicy): a launch of a one-sphere model takes some
# 10 ms on the CPU at this length, of a GPU model some 10 ms or more
GRAPH_STEPS = {"cpu": 2000, "cuda": 10000}


@wp.kernel
def _scan_chunk_sums(a: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.int32), n: int, chunk: int):
    t = wp.tid()
    s = wp.int32(0)
    for i in range(t * chunk, wp.min((t + 1) * chunk, n)):
        s += a[i]
    sums[t] = s


_SCAN_TILE = wp.constant(SCAN_CHUNKS)


@wp.kernel
def _scan_sums(sums: wp.array(dtype=wp.int32)):
    """Exclusive scan of the chunk sums in place, as one tile of one block (a single thread
    looping over them took some 90 us on a GPU); the entries past the scan's chunk count are
    scanned too and never read."""
    wp.tile_store(sums, wp.tile_scan_exclusive(wp.tile_load(sums, shape=_SCAN_TILE)))


@wp.kernel
def _scan_chunks(a: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.int32), n: int,
                 chunk: int):
    t = wp.tid()
    run = sums[t]
    for i in range(t * chunk, wp.min((t + 1) * chunk, n)):
        s = a[i]
        out[i] = run
        run += s

# Elements per CPU thread. Warp runs a CPU launch's threads one after the other, each first
# copying the kernel's arguments (some kB for the engine's structs): a few long threads cost
# less than many short ones, and the elements are visited in the same order whatever the
# chunk, so results do not depend on it.
CPU_CHUNK = 4096


def chunk_size(device) -> int:
    """Elements per thread: 1 on a GPU; on the CPU, where every thread copies the
    kernel's arguments, a chunk of elements amortises that copy."""
    return 1 if device.is_cuda else CPU_CHUNK


def serial_threads(device) -> bool:
    """Whether a launch's threads run one after the other in thread order (Warp's CPU backend
    loops over them): a kernel may then pass a running cursor from thread to thread."""
    return not device.is_cuda


PAIR_THREADS = ("owner", "slot", "gather")


def default_pair_threads(device) -> str:
    """How the pair-force kernel's threads take the neighbour list on ``device``: "slot" on
    CUDA (one thread per list slot: neighbouring threads read neighbouring slots, and no
    thread loops over an owner's partners while the rest of its warp waits), "owner" on the
    CPU (a chunk of owner spheres per thread, each owner's loads summed before they are
    added: bitwise the same whatever the chunk). The environment variable
    SEGCAL_DEM_PAIR_THREADS (one of :data:`PAIR_THREADS`) replaces the default on every
    device, for measuring.

    >>> default_pair_threads("cpu")
    'owner'
    """
    forced = os.environ.get("SEGCAL_DEM_PAIR_THREADS")
    if forced is not None:
        if forced not in PAIR_THREADS:
            raise ValueError(f"SEGCAL_DEM_PAIR_THREADS = {forced!r} is not allowed; use one of {list(PAIR_THREADS)}")
        return forced
    return "slot" if wp.get_device(device).is_cuda else "owner"


# Registers per thread a CUDA kernel may use (``__maxnreg__``), by kernel name: fewer let more
# blocks share a multiprocessor, at the cost of spills to local memory (bench/NOTES.md). The
# environment variable SEGCAL_DEM_MAX_REGISTERS ("wall_forces=128,pair_forces_slot=96";
# "none": no cap) replaces the table, for measuring; it is read once, at import. wall_forces
# takes 220 registers in float64 (one 256-thread block per multiprocessor); at 128 (two blocks,
# 392 bytes of spills) it took 95 instead of 117 us per step in the 64-world paper-scale ledge on
# an H200 (session 23); a cap of 80 on pair_forces_slot (106) sped the loose 1e6 box by 10 % but
# slowed the dense ledge by 5 %: not taken.
MAX_REGISTERS: dict[str, int] = {"wall_forces": 128}
CAPPED_KERNELS = ("pair_forces", "pair_forces_slot", "pair_slot_loads", "wall_forces")


def parse_max_registers(text: str) -> dict[str, int]:
    """A registers table from ``"kernel=n,kernel=n"`` (or ``"none"``, an empty table).

    >>> parse_max_registers("wall_forces=128")
    {'wall_forces': 128}
    >>> parse_max_registers("wall_forces=12")
    Traceback (most recent call last):
    ...
    ValueError: SEGCAL_DEM_MAX_REGISTERS: wall_forces=12 is not allowed; use kernel=n with kernel one of ('pair_forces', 'pair_forces_slot', 'pair_slot_loads', 'wall_forces') and n an integer from 32 to 255
    """
    table: dict[str, int] = {}
    if text.strip().lower() == "none":
        return table
    for item in text.split(","):
        name, _, value = item.strip().partition("=")
        if name not in CAPPED_KERNELS or not value.isdigit() or not 32 <= int(value) <= 255:
            raise ValueError(f"SEGCAL_DEM_MAX_REGISTERS: {item.strip()} is not allowed; use kernel=n with kernel one "
                             f"of {CAPPED_KERNELS} and n an integer from 32 to 255")
        table[name] = int(value)
    return table


if "SEGCAL_DEM_MAX_REGISTERS" in os.environ:
    MAX_REGISTERS = parse_max_registers(os.environ["SEGCAL_DEM_MAX_REGISTERS"])


def registers_tag() -> str:
    """The registers table as one word for benchmark lines ("none" or "wall_forces:128+...")."""
    return "+".join(f"{k}:{v}" for k, v in sorted(MAX_REGISTERS.items())) or "none"


def max_registers(kernel: str) -> int | None:
    """Registers per thread allowed to ``kernel`` on CUDA (None: as many as the compiler
    takes); the CPU build ignores it."""
    return MAX_REGISTERS.get(kernel)


def clears_in_begin_step(device) -> bool:
    """Whether a step clears the loads its contacts add to inside its first kernel
    (:func:`dem.integrate.begin_step_clearing`): on CUDA, where each clear is otherwise a node
    of the step's graph (a few us each, a small model's step being a dozen nodes); the CPU
    clears them as memsets (a kernel over every body would cost more there)."""
    return wp.get_device(device).is_cuda


def chunked_dim(device, n: int) -> tuple[int, int]:
    """Threads and chunk size for a chunked kernel over ``n`` elements."""
    c = chunk_size(device)
    return (n + c - 1) // c, c


def launch_chunked(kernel, n: int, inputs: list, device):
    """Launch ``kernel``, whose last two arguments are the element count and the
    chunk size, over ``n`` elements (without recording)."""
    dim, c = chunked_dim(device, n)
    if n > 0:
        wp.launch(kernel, dim, inputs=inputs + [n, c], device=device)


class LaunchCache:
    """Replays recorded launches whose arguments are unchanged.

    Packing the arguments of a launch costs Python time on every call; a step of
    the engine issues the same few launches again and again with the same arrays,
    so each launch is recorded once per distinct argument tuple (arrays and
    structs compared by identity, scalars by value) and replayed afterwards.
    ``block_dim`` (threads per block) applies on CUDA devices only: on the CPU a
    different block size would only compile the module again.
    """

    def __init__(self, device, block_dim: int = 256):
        self.device = wp.get_device(device)
        self._block = {"block_dim": block_dim} if self.device.is_cuda else {}
        self.serial = serial_threads(self.device)
        self._cmds: dict = {}
        self.graphs: dict = {}  # the caller's captured graphs, dropped with the recordings
        self.captures = 0  # graphs captured so far
        self.replays = 0  # graph launches so far
        # exclusive scans by the engine's own kernels (CUDA: Warp's array_scan takes temporary
        # storage per call, an allocation that a graph's conditional body cannot hold); on the
        # CPU Warp's scan is recorded into the graph as it is
        self._chunk_sums = None
        self.own_scan = self.device.is_cuda
        self._capturing = False
        self._views: dict = {}  # host views of condition flags (CPU)
        self._heads: dict = {}  # first-element views of condition records (CUDA)

    @staticmethod
    def _signature(inputs, vary) -> tuple:
        return tuple([None if i == vary else a if isinstance(a, (int, float)) else id(a)
                      for i, a in enumerate(inputs)])

    def launch(self, kernel, dim, inputs: list, vary: int | None = None, tile_block: int | None = None):
        """Launch ``kernel`` over ``dim`` threads (one per element); ``vary`` is the index
        of a scalar argument (a time, say) that changes from call to call: it is left out
        of the recording's key and set anew at every replay (not inside a captured graph,
        which keeps the value it was captured with: the engine keeps such values on the
        device). ``tile_block``: a tile kernel, ``dim`` blocks of that many threads."""
        key = (kernel.key, dim, self._signature(inputs, vary))
        hit = self._cmds.get(key)
        if hit is None:
            if tile_block is None:
                cmd = wp.launch(kernel, dim, inputs=inputs, device=self.device, record_cmd=True, **self._block)
            else:
                cmd = wp.launch_tiled(kernel, dim=dim, inputs=inputs, device=self.device, record_cmd=True,
                                      block_dim=tile_block)
            hit = (cmd, inputs)
            self._cmds[key] = hit  # the inputs stay referenced so that their ids stay unique
        elif vary is not None:
            hit[0].set_param_at_index(vary, inputs[vary])
        hit[0].launch()

    def clear(self):
        """Forget all recordings and captured graphs (call when arrays were replaced, to free
        the old ones: a graph holds the arrays it was captured with)."""
        self._cmds.clear()
        self.graphs.clear()

    @property
    def own_scan(self) -> bool:
        """Whether :meth:`scan` uses the engine's own kernels (the default on CUDA)."""
        return self._chunk_sums is not None

    @own_scan.setter
    def own_scan(self, on: bool):
        # the chunk sums of every scan (at most SCAN_CHUNKS of them, whatever the length), allocated
        # here: an array allocated lazily inside a capture (a graph's first launch after a restored
        # snapshot, before any eager rebuild) fails the capture and leaves a dangling pointer
        self._chunk_sums = wp.zeros(SCAN_CHUNKS, dtype=wp.int32, device=self.device) if on else None

    def scan(self, a, out):
        """Exclusive scan of the int32 array ``a`` into ``out`` (same length), capturable on
        every device: Warp's ``array_scan`` on the CPU; with :attr:`own_scan` (CUDA), three
        launches of the engine's own (chunk sums, their scan, the chunks), no allocation."""
        n = a.shape[0]
        if not self.own_scan:
            wp.utils.array_scan(a, out, inclusive=False)
            return
        if n == 0:
            return
        chunk = (n + SCAN_CHUNKS - 1) // SCAN_CHUNKS
        threads = (n + chunk - 1) // chunk
        sums = self._chunk_sums
        self.launch(_scan_chunk_sums, threads, [a, sums, n, chunk])
        self.launch(_scan_sums, 1, [sums], tile_block=SCAN_CHUNKS)
        self.launch(_scan_chunks, threads, [a, sums, out, n, chunk])

    # ---------------------------------------------------------------- graphs
    def cond(self, flag, body, **kwargs):
        """``body(**kwargs)`` if ``flag[0]`` is nonzero: a device condition when captured, a
        host read of the flag otherwise (on the CPU through a NumPy view of its memory)."""
        if self._capturing or not self.device.is_cpu:
            wp.capture_if(self._head(flag), on_true=body, **kwargs)
            return
        view = self._views.get(id(flag))
        if view is None or view[0] is not flag:
            view = self._views[id(flag)] = (flag, flag.numpy())
        if view[1][0]:
            body(**kwargs)

    def loop(self, flag, body, **kwargs):
        """``body(**kwargs)`` while ``flag[0]`` is nonzero (the body clears it)."""
        wp.capture_while(self._head(flag), body, **kwargs)

    def _head(self, flag):
        """``flag[0:1]``, kept per flag: Warp reads an uncaptured CUDA condition by copying the
        whole array into a one-element host buffer, so a record of several slots (the
        solver's run record) must be passed as its first element only."""
        if self.device.is_cpu or flag.shape[0] == 1:
            return flag
        hit = self._heads.get(id(flag))
        if hit is None or hit[0] is not flag:
            hit = self._heads[id(flag)] = (flag, flag[0:1])
        return hit[1]

    def capture(self, issue):
        """The graph of what ``issue()`` launches (nothing runs now)."""
        self._capturing = True
        try:
            with wp.ScopedCapture(device=self.device) as cap:
                issue()
        finally:
            self._capturing = False
        self.captures += 1
        return cap.graph

    def replay(self, graph):
        wp.capture_launch(graph)
        self.replays += 1

    def chunked(self, kernel, n: int, inputs: list):
        """As :func:`launch_chunked`, through the cache."""
        dim, c = chunked_dim(self.device, n)
        if n > 0:
            self.launch(kernel, dim, inputs + [n, c])


def graphs_supported(device) -> bool:
    """Whether runs of steps can be captured on ``device``: always on the CPU (Warp's APIC
    recording), on CUDA where the driver has conditional graph nodes (CUDA 12.4+)."""
    d = wp.get_device(device)
    return d.is_cpu or wp.is_conditional_graph_supported()


class StepPolicy:
    """How :meth:`dem.simulation.Simulation.advance` issues its steps.

    Captured (the default where :func:`graphs_supported`): a run of steps is one graph
    launch, a loop of two steps (A -> B -> A, so that the graph replays from the buffer it
    started in) whose every step is a device condition on the run's flag; the host writes
    the run's record before the launch and reads it after (one read per launch). Eager:
    every kernel is launched from Python and the run's flag read after every step. The
    trajectory is the same (bit for bit on the CPU); a per-step callback forces eager
    stepping, since it needs the host after every step.

    Parameters
    ----------
    device : warp device
    graph_steps : int, optional
        None: captured, at most :data:`GRAPH_STEPS` of the device kind per launch; 0: eager;
        k > 0: captured, at most k steps per launch.

    A launch returns to Python only at its end, so the cap bounds how long a Ctrl-C or a
    log line waits; the host's cost per launch (write the record, replay, read it back:
    some 10 us on the CPU, a few tens with a GPU's copies and synchronisation) is below a
    percent of a launch of the default length for any model.
    """

    def __init__(self, device, graph_steps: int | None = None):
        self.device = wp.get_device(device)
        if graph_steps is None:
            graph_steps = GRAPH_STEPS["cuda" if self.device.is_cuda else "cpu"]
        self.graph_steps = graph_steps
        self.captured = graph_steps != 0 and graphs_supported(self.device)

    @property
    def host_steps(self) -> int:
        """Steps after which a long run should come back to the host (to answer a stop
        request or a wall-time limit): a launch's cap when captured; eager, the cap a
        captured run would have on this device kind."""
        if self.captured:
            return self.graph_steps
        return GRAPH_STEPS["cuda" if self.device.is_cuda else "cpu"]

    def steps_per_launch(self, remaining: int) -> int:
        """Steps the next launch takes out of ``remaining``."""
        if self.captured:
            return min(remaining, self.graph_steps)
        return remaining

    def fall_back(self, error: Exception):
        """A capture failed on this device: step eagerly from now on."""
        log.warning("graph capture failed on %s (%s: %s); stepping eagerly", self.device, type(error).__name__, error)
        self.captured = False
