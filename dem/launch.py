"""Kernel launch helpers shared by the engine's stages."""

import warp as wp


def chunk_size(device) -> int:
    """Elements per thread: 1 on a GPU; on the CPU, where every thread copies the
    kernel's arguments, a chunk of elements amortises that copy."""
    return 1 if device.is_cuda else 64


def launch_chunked(kernel, n: int, inputs: list, device):
    """Launch ``kernel``, whose last two arguments are the element count and the
    chunk size, over ``n`` elements."""
    c = chunk_size(device)
    if n > 0:
        wp.launch(kernel, (n + c - 1) // c, inputs=inputs + [n, c], device=device)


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
        self.device = device
        self._block = {"block_dim": block_dim} if device.is_cuda else {}
        self._cmds: dict = {}

    @staticmethod
    def _signature(inputs, vary) -> tuple:
        return tuple([None if i == vary else a if isinstance(a, (int, float)) else id(a)
                      for i, a in enumerate(inputs)])

    def launch(self, kernel, dim, inputs: list, vary: int | None = None):
        """Launch ``kernel`` over ``dim`` threads; ``vary`` is the index of a scalar
        argument (a time, say) that changes from call to call: it is left out of the
        recording's key and set anew at every replay."""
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
        c = chunk_size(self.device)
        if n > 0:
            self.launch(kernel, (n + c - 1) // c, inputs + [n, c])
