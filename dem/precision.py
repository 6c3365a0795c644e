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
#: Whether the drift x += v dt (and a clump's turn, :func:`dem.integrate.orientation_increment`)
#: carries its rounding error into the next step (:func:`dem.integrate.advance_bodies`,
#: ``Kinematics.body_x_carry`` and ``body_q_carry``): in float32 a slow
#: motion's step is a few units in the last place of a position (1e-3 m/s over a 3e-5 s step at
#: 0.2 m: 2.3 ulp), and rounding each step's sum alone loses a fixed share of it, step after
#: step (a creeping bed moves 10 % slower, a resting one cannot move at all); float64 needs none.
COMPENSATED_DRIFT = PRECISION == "float32"
quat = wp.types.quaternion(dtype=real)
mat33 = wp.types.matrix(shape=(3, 3), dtype=real)
