"""Slow motions in float32: the drift x += v dt carries its rounding error into the next step
(dem.precision.COMPENSATED_DRIFT, Kinematics.body_x_carry).

A body creeping at 1 mm/s, 0.2 m from its world's origin, with the 34 us step of the
coarse-x2 rigs moves 3.4e-8 m per step: 2.3 units in the last place of a float32 position.
Rounding each step's sum alone would move it 2 ulp a step (12 % too slow) for as long as it
creeps; with the carry it travels v t to within an ulp. The engine's precision is fixed at
import, so the float32 case runs in a fresh process.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

V, X0, DT, STEPS = 1e-3, 0.2, 3.4e-5, 20000

# one sphere without gravity or contacts, drifting at V along x from X0 (a soft material, so
# that DT is within the Rayleigh bound); prints its final x, v and the time step as the engine
# holds them
_RUN = f"""
import json
import numpy as np
from dem.builder import ModelBuilder
from dem.materials import Interaction, Material
from dem.precision import PRECISION, np_real
from dem.simulation import Simulation
from dem.solver import SolverOptions
b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
m = b.add_material(Material("soft", 2500.0, 1e6, 0.25))
b.set_interaction(m, m, Interaction(0.5, 0.0, 0.5))
b.add_sphere(b.add_world(), ({X0}, 0.0, 0.0), 5e-3, m, velocity=({V}, 0.0, 0.0))
sim = Simulation(*b.finalize("cpu"), SolverOptions(dt={DT}))
sim.advance({STEPS})
print(json.dumps(dict(precision=PRECISION, x=float(sim.state.positions()[0, 0]), v=float(sim.state.velocities()[0, 0]),
                      dt=float(np_real(sim.dt)))))
"""


def _drift(precision: str) -> dict:
    env = dict(os.environ, SEGCAL_DEM_PRECISION=precision)
    r = subprocess.run([sys.executable, "-c", _RUN], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["precision"] == precision
    return out


def test_a_creeping_body_travels_v_t_in_float32():
    """In float32 the body ends within 2 ulp of X0 + STEPS fl(v dt) (each step's own
    increment rounded once, as the engine computes it); without the carry it is 5600 ulp
    (8e-5 m, 12 % of the travel) short."""
    out = _drift("float32")
    inc = np.float32(np.float32(out["v"]) * np.float32(out["dt"]))
    exact = float(np.float32(X0)) + STEPS * float(inc)
    ulp = float(np.spacing(np.float32(exact)))
    assert out["v"] == np.float32(V)
    assert abs(out["x"] - exact) <= 2 * ulp, (out["x"], exact, (out["x"] - exact) / ulp)


def test_a_creeping_body_travels_v_t_in_float64():
    """float64 needs no carry: the same drift ends within 1e-9 of its travel (2.9e-10 measured)."""
    out = _drift("float64")
    travel = STEPS * V * out["dt"]
    assert abs(out["x"] - (X0 + travel)) <= 1e-9 * travel
