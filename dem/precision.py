"""Floating-point precision of the engine, fixed at import time.

Set the environment variable ``SEGCAL_DEM_PRECISION`` to ``float32`` or ``float64``
(default) before importing :mod:`dem`. Every kernel, array and constant uses the
aliases defined here, so one switch changes the whole engine.
"""

import os

import numpy as np
import warp as wp

# Warp's start-up and module-load messages are noise for users of the engine;
# SEGCAL_WARP_VERBOSE=1 shows them.
if os.environ.get("SEGCAL_WARP_VERBOSE", "0") != "1":
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING

_ALLOWED = ("float32", "float64")
PRECISION = os.environ.get("SEGCAL_DEM_PRECISION", "float64")
if PRECISION not in _ALLOWED:
    raise ValueError(f"SEGCAL_DEM_PRECISION={PRECISION!r} is not allowed; use one of {_ALLOWED}")

if PRECISION == "float64":
    real = wp.float64
    np_real = np.float64
else:
    real = wp.float32
    np_real = np.float32

vec3 = wp.types.vector(length=3, dtype=real)
quat = wp.types.quaternion(dtype=real)
mat33 = wp.types.matrix(shape=(3, 3), dtype=real)
