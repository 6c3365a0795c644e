"""Slow motions in float32: the drift x += v dt and a clump's turn carry their rounding errors
into the next step (dem.precision.COMPENSATED_DRIFT, Kinematics.body_x_carry and body_q_carry).

A body creeping at 1 mm/s, 0.2 m from its world's origin, with the 34 us step of the
coarse-x2 rigs moves 3.4e-8 m per step: 2.3 units in the last place of a float32 position.
Rounding each step's sum alone would move it 2 ulp a step (12 % too slow) for as long as it
creeps; with the carry it travels v t to within an ulp. A sinter clump at an arbitrary
orientation (quaternion components ~0.5, ulp 6e-8) turning at 0.01 rad/s turns by 1.7e-7 rad
a step, 1-2 ulp of its components: rounding each product alone turned it 0.9-3 % short; with
the turn summed as an increment and its rounding carried, it turns w t. The engine's precision
is fixed at import, so the float32 cases run in a fresh process.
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


def _run(code: str, precision: str) -> dict:
    """Run ``code`` in a fresh process with the engine in ``precision``; its last line's JSON."""
    env = dict(os.environ, SEGCAL_DEM_PRECISION=precision)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["precision"] == precision
    return out


def test_a_creeping_body_travels_v_t_in_float32():
    """In float32 the body ends within 2 ulp of X0 + STEPS fl(v dt) (each step's own
    increment rounded once, as the engine computes it); without the carry it is 5600 ulp
    (8e-5 m, 12 % of the travel) short."""
    out = _run(_RUN, "float32")
    inc = np.float32(np.float32(out["v"]) * np.float32(out["dt"]))
    exact = float(np.float32(X0)) + STEPS * float(inc)
    ulp = float(np.spacing(np.float32(exact)))
    assert out["v"] == np.float32(V)
    assert abs(out["x"] - exact) <= 2 * ulp, (out["x"], exact, (out["x"] - exact) / ulp)


def test_a_creeping_body_travels_v_t_in_float64():
    """float64 needs no carry: the same drift ends within 1e-9 of its travel (2.9e-10 measured)."""
    out = _run(_RUN, "float64")
    travel = STEPS * V * out["dt"]
    assert abs(out["x"] - (X0 + travel)) <= 1e-9 * travel


W, TURN_STEPS = 0.01, 20000

# a sinter clump (scaled x10) tilted arbitrarily, spinning at W about each of its principal axes
# in turn (a free body turns steadily about a principal axis); prints the angle turned
_TURN = f"""
import json
import numpy as np
from dem.builder import ModelBuilder, quat_to_matrix
from dem.clump import sinter_template
from dem.materials import Interaction, Material
from dem.precision import PRECISION, np_real
from dem.simulation import Simulation
from dem.solver import SolverOptions

def build(omega):
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    m = b.add_material(Material("soft", 2500.0, 1e6, 0.25))
    b.set_interaction(m, m, Interaction(0.5, 0.0, 0.5))
    t = b.add_template("sinter", *sinter_template())
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    b.add_clumps(b.add_world(), t, [(0.2, 0.1, 0.05)], [10.0], m, orientations=[np.r_[axis * np.sin(1.0), np.cos(1.0)]],
                 omegas=[omega])
    return Simulation(*b.finalize("cpu"), SolverOptions(dt={DT}))

R = quat_to_matrix(build((0.0, 0.0, 0.0)).state.orientations()[None, 0].astype(float))[0]
out = []
for k in range(3):
    sim = build(tuple({W} * R[:, k]))
    q1 = sim.state.orientations()[0].astype(float)
    sim.advance({TURN_STEPS})
    q2 = sim.state.orientations()[0].astype(float)
    # the angle of q2 q1^-1 (x, y, z, w): from the scalar and vector parts of the product
    v1, s1, v2, s2 = -q1[:3], q1[3], q2[:3], q2[3]
    v = s2 * v1 + s1 * v2 + np.cross(v2, v1)
    s = s2 * s1 - v2 @ v1
    out.append(2.0 * np.arctan2(np.linalg.norm(v), abs(s)))
print(json.dumps(dict(precision=PRECISION, angles=out, dt=float(np_real(sim.dt)))))
"""


def test_a_slowly_turning_clump_turns_w_t_in_float32():
    """About each principal axis the clump turns W t to within 1e-5 (2.5e-6 measured; without
    the carried turn 0.9 to 3.0 % short)."""
    out = _run(_TURN, "float32")
    exact = W * TURN_STEPS * out["dt"]
    for angle in out["angles"]:
        assert abs(angle / exact - 1.0) < 1e-5, (angle, exact)


def test_a_slowly_turning_clump_turns_w_t_in_float64():
    """float64 needs no carry: within 1e-8 of W t (4e-10 measured)."""
    out = _run(_TURN, "float64")
    exact = W * TURN_STEPS * out["dt"]
    for angle in out["angles"]:
        assert abs(angle / exact - 1.0) < 1e-8, (angle, exact)
