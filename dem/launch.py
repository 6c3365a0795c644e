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
