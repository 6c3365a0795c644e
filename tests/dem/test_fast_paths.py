"""The single-sphere fast path of the integration (dem.integrate.advance_bodies) against
closed forms and against the general (clump) path.

A free sphere under gravity with a constant spin: symplectic Euler's closed-form
trajectory, the exact rotation by n |w| dt about w, and the sphere at its body's
centre. Clumps interleaved with spheres (so that both paths share the kernel's
blocks of bodies) move exactly as the same clumps alone in their own model.
"""

import math

import numpy as np

from dem.builder import ModelBuilder
from dem.clump import sinter_template
from dem.materials import Interaction, Material
from dem.simulation import Simulation
from dem.solver import SolverOptions

G = np.array([0.0, 0.0, -9.81])
R = 5e-3
DT, STEPS = 1e-4, 400
SPACING = 0.1  # bodies far apart: no contacts


def _quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + bw * ax + ay * bz - by * az, aw * by + bw * ay + az * bx - bz * ax,
                     aw * bz + bw * az + ax * by - bx * ay, aw * bw - ax * bx - ay * by - az * bz])


def _builder():
    b = ModelBuilder(gravity=tuple(G))
    m = b.add_material(Material("m", 3985.0, 1e8, 0.25))
    b.set_interaction(m, m, Interaction(0.5, 0.3, 0.5))
    return b, m


def _clump_motion(i):
    """Position, orientation, velocity and spin of the i-th clump of the mixed model."""
    a = 0.3 * i
    q = np.array([math.sin(a / 2) / math.sqrt(2), 0.0, math.sin(a / 2) / math.sqrt(2), math.cos(a / 2)])
    return (np.array([SPACING * i, 1.0, 0.0]), q, np.array([0.1 * i, -0.2, 0.5]),
            np.array([3.0 - i, 20.0 + i, -7.0]))


def _add_clump(b, world, tpl, m, i):
    x, q, v, w = _clump_motion(i)
    return b.add_clumps(world, tpl, [tuple(x)], [R], m, orientations=[q], velocities=[tuple(v)],
                        omegas=[tuple(w)])[0]


def test_single_spheres_follow_the_closed_form_and_clumps_the_general_path(device):
    """Spheres and clumps alternate (more bodies than one block). Spheres: x_n = x0 + v0 t +
    g dt^2 n (n + 1) / 2, v_n = v0 + g t, w constant, q_n the rotation by n |w| dt about w of
    q0, sphere centre = body centre bit for bit. Clumps: the same trajectory, bit for bit, as
    each clump alone in a model of its own."""
    off, rad = sinter_template()
    b, m = _builder()
    world = b.add_world()
    tpl = b.add_template("sinter", off, rad)
    spheres, clumps = [], []
    rng = np.random.default_rng(3)
    n_pairs = 40
    sphere_v = rng.uniform(-1.0, 1.0, (n_pairs, 3))
    sphere_w = rng.uniform(-60.0, 60.0, (n_pairs, 3))
    for i in range(n_pairs):
        x0 = (SPACING * i, 0.0, 0.0)
        spheres.append(b.add_spheres(world, [x0], R, m, velocities=sphere_v[i:i + 1], omegas=sphere_w[i:i + 1])[0])
        clumps.append(_add_clump(b, world, tpl, m, i))
    model, state = b.finalize(device)
    q0 = state.orientations()[spheres]
    sim = Simulation(model, state, SolverOptions(dt=DT, force_dt=True))
    sim.advance(STEPS)
    s = sim.state
    t = STEPS * DT
    x0s = np.column_stack([SPACING * np.arange(n_pairs), np.zeros(n_pairs), np.zeros(n_pairs)])
    x = s.positions()[spheres]
    assert np.allclose(x - (x0s + sphere_v * t + 0.5 * G * t * t), 0.5 * G * t * DT, rtol=0, atol=1e-12)
    assert np.allclose(s.velocities()[spheres], sphere_v + G * t, rtol=0, atol=1e-12)
    assert np.allclose(s.angular_velocities()[spheres], sphere_w, rtol=1e-14, atol=0)  # L / I, no torque
    starts = model.bodies.sphere_start.numpy()
    assert np.array_equal(s.sphere_positions()[starts[spheres]], x)
    for k in range(n_pairs):
        w = sphere_w[k]
        angle = np.linalg.norm(w) * t
        r = np.concatenate([w / np.linalg.norm(w) * math.sin(angle / 2), [math.cos(angle / 2)]])
        assert np.allclose(s.orientations()[spheres[k]], _quat_mul(r, q0[k]), rtol=0, atol=1e-12)

    for i in (0, 1, 31, 32, n_pairs - 1):
        ba, ma = _builder()
        wa = ba.add_world()
        ta = ba.add_template("sinter", off, rad)
        alone = _add_clump(ba, wa, ta, ma, i)
        sa = Simulation(*ba.finalize(device), SolverOptions(dt=DT, force_dt=True))
        sa.advance(STEPS)
        c = clumps[i]
        for got, ref in ((s.positions(), sa.state.positions()), (s.orientations(), sa.state.orientations()),
                         (s.velocities(), sa.state.velocities()),
                         (s.angular_velocities(), sa.state.angular_velocities())):
            assert np.array_equal(got[c], ref[alone])
        ms = starts[c]
        assert np.array_equal(s.sphere_positions()[ms:ms + 3], sa.state.sphere_positions()[:3])


def test_single_sphere_bodies_sit_at_their_centre_of_mass(device):
    """The fast path places a one-sphere body's sphere at the body's position: the builder
    must give every such body (free spheres and clumps of a one-sphere template) a zero
    offset and isotropic inertia, so that the general path would place it there too."""
    b, m = _builder()
    w = b.add_world()
    b.add_spheres(w, [(0.0, 0.0, 0.0), (0.1, 0.0, 0.0)], [R, 2 * R], m)
    one = b.add_template("one", [(0.3, -0.2, 0.7)], [1.0])
    b.add_clumps(w, one, [(0.2, 0.0, 0.0)], [R], m, orientations=[(0.0, 0.6, 0.0, 0.8)])
    model, _ = b.finalize(device)
    count = model.bodies.sphere_count.numpy()
    assert np.all(count == 1)
    assert np.all(model.spheres.offset.numpy() == 0.0)
    inv_i = model.bodies.inv_inertia.numpy()
    assert np.all(inv_i == inv_i[:, :1])
