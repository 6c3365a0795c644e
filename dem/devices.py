"""Choosing the device a run uses: Warp initialised once, quietly on the CPU."""

import os
import sys


def init_warp(device: str = "cpu"):
    """Initialise Warp; for a CPU run with its native stderr silenced (a CPU run needs no
    CUDA driver, so Warp's "could not find or load the NVIDIA CUDA driver" is noise there)."""
    import warp as wp

    from . import precision  # noqa: F401  (quiets Warp's banner before it initialises)

    if device != "cpu":
        wp.init()
        return wp
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return wp


def check_device(value: str) -> str:
    """``value`` if it names a device present here ("cpu", "cuda:N"), else a ValueError
    that lists the devices present."""
    wp = init_warp(value)
    allowed = ["cpu"] + [d.alias for d in wp.get_cuda_devices()]
    if value not in allowed:
        raise ValueError(f"{value!r} is not available here; choose one of {allowed}")
    return value
