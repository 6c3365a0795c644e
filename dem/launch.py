"""Launch policy of the engine: how many threads a kernel gets, and how launches are replayed.

Every stage launches its kernels through a :class:`LaunchCache`, which owns the
device-dependent choices, so that kernel bodies and callers stay the same on every device:

- *chunked* kernels (last two arguments: element count and chunk) loop over ``chunk``
  elements per thread; :func:`chunk_size` is 1 on CUDA (one thread per element) and
  :data:`CPU_CHUNK` on the CPU, where every thread copies the kernel's arguments;
- *element-wise* kernels get one thread per element on every device;
- ``block_dim`` (CUDA threads per block) applies to CUDA only;
- :func:`serial_threads`: on the CPU the threads of a launch run in order, so a stage may
  use a one-pass variant that relies on it (the neighbour list's count-and-fill);
- launches are recorded once per argument tuple and replayed (see :class:`LaunchCache`).

Kernels launched over a list of fixed capacity whose length lives on the device (the
spheres near walls, say) are launched over the capacity and exit early past the device
count, so that no host value is needed when the list changes: the launch can be captured
in a CUDA graph. A graph policy (capture k steps, replay) belongs here as well.
"""

import warp as wp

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

    @staticmethod
    def _signature(inputs, vary) -> tuple:
        return tuple([None if i == vary else a if isinstance(a, (int, float)) else id(a)
                      for i, a in enumerate(inputs)])

    def launch(self, kernel, dim, inputs: list, vary: int | None = None):
        """Launch ``kernel`` over ``dim`` threads (one per element); ``vary`` is the index
        of a scalar argument (a time, say) that changes from call to call: it is left out
        of the recording's key and set anew at every replay."""
        key = (kernel.key, dim, self._signature(inputs, vary))
        hit = self._cmds.get(key)
        if hit is None:
            hit = (wp.launch(kernel, dim, inputs=inputs, device=self.device, record_cmd=True, **self._block), inputs)
            self._cmds[key] = hit  # the inputs stay referenced so that their ids stay unique
        elif vary is not None:
            hit[0].set_param_at_index(vary, inputs[vary])
        hit[0].launch()

    def clear(self):
        """Forget all recordings (call when arrays were replaced, to free the old ones)."""
        self._cmds.clear()

    def chunked(self, kernel, n: int, inputs: list):
        """As :func:`launch_chunked`, through the cache."""
        dim, c = chunked_dim(self.device, n)
        if n > 0:
            self.launch(kernel, dim, inputs + [n, c])
