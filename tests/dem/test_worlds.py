"""Feature tests of independent worlds advanced in the same launches: replicas agree with
a single-world run, per-world parameters act in their world only, worlds never
interact, and removal is counted per world against each world's own domain."""

import math

import numpy as np

from dem.builder import ModelBuilder
from dem.diagnostics import contact_counts
from dem.materials import Interaction, Material, effective_youngs
from dem.placement import random_in_box
from dem.simulation import Simulation
from dem.solver import SolverOptions
from dem.timestep import hertz_contact
from repeat_tolerance import assert_repeat_close

G = 9.81
GRAIN = Material("grain", 2500.0, 1e7, 0.25)
STEEL = Material("steel", 7800.0, 1e7, 0.25)


def _materials(b, e=0.5):
    g = b.add_material(GRAIN)
    s = b.add_material(STEEL)
    b.set_interaction(g, g, Interaction(0.5, 0.2, e))
    b.set_interaction(g, s, Interaction(0.4, 0.1, e))
    return g, s


def _pile(b, w, g, s, seed=5, n=80):
    """n polydisperse spheres with random velocities dropped into an open box."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(2e-3, 4e-3, n)
    pos = random_in_box(r, (-0.02, -0.02, 0.0), (0.02, 0.02, 0.04), rng=rng)
    b.add_spheres(w, pos, r, g, velocities=rng.normal(0.0, 0.1, (n, 3)))
    b.add_box(w, (0.0, 0.0, 0.05), (0.02, 0.02, 0.05), s, open_faces=("+z",))


def _run(device, n_worlds, steps=4000):
    b = ModelBuilder()
    g, s = _materials(b)
    for _ in range(n_worlds):
        w = b.add_world()
        _pile(b, w, g, s)
    sim = Simulation(*b.finalize(device))
    sim.advance(steps)
    return sim


def _assert_equal(device, a, b, scale):
    if device == "cpu":
        assert np.max(np.abs(a - b)) == 0.0
    else:
        assert_repeat_close(a, b, scale)


def test_identical_worlds_match_a_single_world_run(device):
    """Four replicas of one pile and a one-world run of it: the same trajectory in every world."""
    steps, W = 4000, 4
    one = _run(device, 1, steps)
    many = _run(device, W, steps)
    n = one.model.n_bodies
    assert many.model.n_bodies == W * n
    # a pile with many pair contacts, not free flight (27 pair + 23 wall contacts at step 4000 with the
    # default Coulomb test on the spring force; the pile is still forming, the count depends on the variant)
    assert contact_counts(one)[0] >= 25
    x1, v1, w1 = one.state.positions(), one.state.velocities(), one.state.angular_velocities()
    xw, vw, ww = (a.reshape(W, n, 3) for a in (many.state.positions(), many.state.velocities(),
                                               many.state.angular_velocities()))
    for k in range(W):
        _assert_equal(device, xw[k], x1, 0.05)
        _assert_equal(device, vw[k], v1, 1.0)
        _assert_equal(device, ww[k], w1, 100.0)
    assert np.array_equal(many.model.host["body_world"], np.repeat(np.arange(W), n))


def _bounce(device, restitutions, global_e=0.5):
    """World k: a sphere hitting a plane at 1 m/s (no gravity) with restitution
    restitutions[k] set for world k (None: the global value)."""
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    g, s = _materials(b, e=global_e)
    r, v0 = 0.005, 1.0
    mass = GRAIN.density * 4.0 / 3.0 * math.pi * r**3
    tc = hertz_contact(mass, r, effective_youngs(GRAIN, STEEL), v0)[0]
    dt = tc / 200  # resolve the contact (the default 0.2 T_R gives ~ 4 steps per contact)
    for e in restitutions:
        w = b.add_world()
        if e is not None:
            b.set_interaction(g, s, Interaction(0.4, 0.1, e), world=w)
        b.add_sphere(w, (0.0, 0.0, r + 2 * v0 * dt), r, g, velocity=(0.0, 0.0, -v0))
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt))
    sim.advance(int(1.5 * tc / dt))
    assert np.all(sim.state.positions()[:, 2] > r)  # left the plane
    return sim.state.velocities()[:, 2] / v0


def test_restitution_set_per_world(device):
    """Rebound ratio v_out / v_in of each world equals that world's e (Tsuji damping with
    beta(e); attraction allowed at the end of the contact)."""
    es = [None, 0.2, 0.6, 0.95]
    ratio = _bounce(device, es)
    want = np.array([0.5 if e is None else e for e in es])
    np.testing.assert_allclose(ratio, want, rtol=2e-2)


def test_worlds_at_the_same_coordinates_never_interact(device):
    """Spheres of two worlds at the very same coordinates, a third world's sphere
    overlapping them, and a third world's wall through the first two spheres: no pair is
    listed, no force acts, nothing moves. The same placement within one world (control)
    is a contact that pushes the spheres apart."""
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    g, s = _materials(b)
    r = 0.004
    c0, c1 = np.array([0.0, 0.0, 0.0]), np.array([0.006, 0.0, 0.0])  # 2 mm overlap if in one world
    w0, w1, w2, w3 = (b.add_world() for _ in range(4))
    b.add_sphere(w0, tuple(c0), r, g)
    b.add_sphere(w1, tuple(c0), r, g)
    b.add_sphere(w2, tuple(c1), r, g)
    rect = b.add_rect(w2, tuple(c0), (1, 0, 0), (0, 1, 0), 0.001, 0.001, s)  # through spheres 0 and 1
    plane = b.add_plane(w1, tuple(c1), (1.0, 0.0, 0.0), s)  # through sphere 2; 6 mm behind sphere 1
    b.add_spheres(w3, [c0, c1], r, g)
    sim = Simulation(*b.finalize(device))
    sim.advance(1)
    pairs = sim.solver.pairs.pairs()
    world = sim.model.host["sphere_world"]
    assert len(pairs) == 1 and world[pairs[0, 0]] == world[pairs[0, 1]] == w3
    sim.advance(49)
    x, v = sim.state.positions(), sim.state.velocities()
    np.testing.assert_array_equal(x[:3], [c0, c0, c1])
    np.testing.assert_array_equal(v[:3], np.zeros((3, 3)))
    np.testing.assert_array_equal(sim.state.angular_velocities()[:3], np.zeros((3, 3)))
    np.testing.assert_array_equal(sim.model.wall_force()[[rect, plane]], np.zeros((2, 3)))
    assert v[3, 0] < 0.0 < v[4, 0]  # the control pair repels along x
    assert np.count_nonzero(sim.state.wall_hist.count.numpy()) == 0


def test_removal_counted_per_world_against_its_domain(device):
    """World k has the domain [-L_k, L_k]^3. Spheres in free flight (no gravity) leave it when
    |x0 + v t| > L_k in some coordinate; the removed count of each world is the number of its
    spheres that crossed its own domain, and other worlds' domains do not matter."""
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    g, s = _materials(b)
    L = [0.1, 0.3, 1.0]
    # speeds along y; flight time 0.5 s: world k loses the spheres with |vy| > 2 L_k
    vys = [[-0.9, -0.3, 0.1, 0.5], [-0.95, -0.5, -0.2, 0.0, 0.25, 0.55, 0.8], np.linspace(-1.9, 1.9, 10)]
    vel_by_world = []
    for Lk, vy in zip(L, vys):
        w = b.add_world(domain_lo=(-Lk,) * 3, domain_hi=(Lk,) * 3)
        n = len(vy)
        pos = np.column_stack([np.linspace(-0.05, 0.05, n), np.zeros(n), np.zeros(n)])  # >= 0.01 apart
        vel = np.column_stack([np.zeros(n), vy, 0.05 * np.asarray(vy)])  # parallel flights: never meet
        b.add_spheres(w, pos, 0.001, g, velocities=vel)
        vel_by_world.append((pos, vel))
    sim = Simulation(*b.finalize(device), SolverOptions(dt=1e-3, force_dt=True))  # nothing ever touches
    T = 0.5
    steps = int(T / sim.dt)
    sim.advance(steps)
    t = sim.state.time
    want = []
    for (pos, vel), Lk in zip(vel_by_world, L):
        final = pos + vel * t
        want.append(int(np.sum(np.any(np.abs(final) > Lk, axis=1))))
    got = sim.state.removed_counts()
    assert list(got) == want
    assert want == [3, 2, 0]
    world = sim.model.host["body_world"]
    assert [int(np.sum(~sim.state.active() & (world == k))) for k in range(3)] == want


def test_kinetic_energy_per_kg_per_world_on_the_device(device):
    """Spheres and clumps moving in three worlds (one with an inactive body, one empty of
    active bodies) after a few hundred steps: the device sum equals the host's energies
    divided by the active mass of each world."""
    from dem.clump import sinter_template
    from dem.diagnostics import kinetic_energy, kinetic_energy_per_kg

    b = ModelBuilder()
    g, s = _materials(b)
    rng = np.random.default_rng(2)
    worlds = [b.add_world() for _ in range(3)]
    b.add_spheres(worlds[0], rng.uniform(-0.05, 0.05, (6, 3)) * (1, 1, 0) + (0, 0, 0.1) + np.arange(6)[:, None] * (0, 0, 0.03),
                  np.full(6, 0.01), g, velocities=rng.normal(0, 1, (6, 3)), omegas=rng.normal(0, 20, (6, 3)))
    off, rad = sinter_template()
    t = b.add_template("sinter", off, rad)
    b.add_clumps(worlds[1], t, [(0.0, 0.0, 0.1), (0.0, 0.0, 0.2)], [0.01, 0.012], g,
                 velocities=[(1.5, 0.0, 0.0), (0.0, -2.0, 0.5)], omegas=[(0.0, 0.0, 30.0), (10.0, 0.0, 0.0)])
    b.add_spheres(worlds[1], [(0.1, 0.1, 0.3)], [0.01], g, velocities=[(0, 0, -3.0)], active=False)
    b.add_spheres(worlds[2], [(0.0, 0.0, 0.3)], [0.01], g, active=False)
    sim = Simulation(*b.finalize(device))
    sim.advance(300)
    m, st = sim.model, sim.state
    act = st.active()
    mass = np.bincount(m.host["body_world"][act], weights=m.host["body_mass"][act], minlength=3)
    expected = kinetic_energy(m, st, per_world=True)[:2] / mass[:2]
    got = kinetic_energy_per_kg(m, st)
    assert expected.min() > 1.0                                   # both worlds really move
    np.testing.assert_allclose(got[:2], expected, rtol=1e-5 if device != "cpu" else 1e-12)
    assert got[2] == 0.0
