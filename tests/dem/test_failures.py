"""Feature tests of failure handling: non-finite states, bodies leaving the domain, and
the time-step limit and default."""

import math

import numpy as np
import pytest
import warp as wp

from dem.builder import ModelBuilder
from dem.clump import sinter_template
from dem.materials import Interaction, Material
from dem.simulation import Simulation
from dem.solver import NonFiniteStateError, SolverOptions

GRAIN = Material("grain", 2500.0, 1e7, 0.25)
PELLET = Material("pellet", 3985.0, 1e8, 0.25)
STEEL = Material("steel", 7800.0, 8e10, 0.3)


def _builder(gravity=(0.0, 0.0, -9.81)):
    b = ModelBuilder(gravity=gravity)
    g = b.add_material(GRAIN)
    p = b.add_material(PELLET)
    s = b.add_material(STEEL)
    for a in (g, p, s):
        for c in (g, p, s):
            b.set_interaction(a, c, Interaction(0.5, 0.1, 0.5))
    return b, g, p, s


def rayleigh_reference(radius, m: Material):
    """T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766)."""
    return math.pi * radius * math.sqrt(m.density / m.shear_modulus) / (0.1631 * m.poisson + 0.8766)


# ---------------------------------------------------------------------------- non-finite states
def test_overlap_with_a_huge_dt_raises_naming_step_world_body(device):
    """Two spheres placed nearly on top of each other in world 1 with dt = 1e200 s
    (force_dt): the repulsion launches them to infinite positions in the first step."""
    b, g, _, _ = _builder(gravity=(0.0, 0.0, 0.0))
    w0 = b.add_world()
    b.add_sphere(w0, (0.0, 0.0, 0.0), 0.005, g)  # body 0: alone, stays finite
    w1 = b.add_world()
    b.add_spheres(w1, [[0.0, 0.0, 0.0], [1e-4, 0.0, 0.0]], 0.005, g)  # bodies 1, 2
    sim = Simulation(*b.finalize(device), SolverOptions(dt=1e200, force_dt=True))
    x0 = sim.state.positions()
    with pytest.raises(NonFiniteStateError) as exc:
        sim.advance(3)
    msg = str(exc.value)
    assert "step 1 " in msg and "world 1, body 1" in msg
    assert sim.state.step == 0 and np.array_equal(sim.state.positions(), x0)  # the last finite state is kept


def test_nan_velocity_raises_naming_step_world_body(device):
    """A NaN written into the velocity of body 4 (world 2) after 10 steps: step 11 fails."""
    b, g, _, s = _builder()
    for k in range(3):
        w = b.add_world()
        b.add_spheres(w, [[0.0, 0.0, 0.01], [0.02, 0.0, 0.01]], 0.005, g)
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s)
    sim = Simulation(*b.finalize(device))
    sim.advance(10)
    v = sim.state.velocities()
    v[4, 1] = np.nan
    sim.state.kin.body_v.assign(wp.array(v, dtype=sim.state.kin.body_v.dtype, device=sim.model.device))
    with pytest.raises(NonFiniteStateError) as exc:
        sim.advance(5)
    msg = str(exc.value)
    assert "step 11 " in msg and "world 2, body 4" in msg
    assert sim.state.step == 10


# ---------------------------------------------------------------------------- leaving the domain
def test_bodies_leaving_the_domain_are_removed_counted_and_frozen(device):
    """Free fall from z0 = 0.05 m (symplectic Euler: z_n = z0 - g dt^2 n (n + 1) / 2) out of
    a domain with lo_z = 0 in world 0 and lo_z = -0.02 in world 1: each sphere is removed at
    the first step with z_n < lo_z, counted in its world, and stays where it was removed."""
    g_acc = 9.81
    b, g, _, _ = _builder(gravity=(0.0, 0.0, -g_acc))
    lows = [0.0, -0.02]
    n_per_world = [2, 3]
    for lo, n in zip(lows, n_per_world):
        w = b.add_world(domain_lo=(-1.0, -1.0, lo), domain_hi=(1.0, 1.0, 1.0))
        b.add_spheres(w, [[0.02 * k, 0.0, 0.05] for k in range(n)], 0.002, g)
    dt = 4e-5  # < 0.4 T_R(2 mm) = 43 us
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt))
    world = sim.model.host["body_world"]

    def z(n):
        return 0.05 - g_acc * dt * dt * n * (n + 1) / 2

    n_out = [next(n for n in range(1, 10**6) if z(n) < lo) for lo in lows]
    for lo, n in zip(lows, n_out):
        assert min(abs(z(n) - lo), abs(z(n - 1) - lo)) > 1e-9  # no round-off tie at the boundary
    assert n_out[0] < n_out[1]
    sim.advance(n_out[0] - 1)
    assert list(sim.state.removed_counts()) == [0, 0] and sim.state.active().all()
    sim.advance(1)
    assert list(sim.state.removed_counts()) == [2, 0]
    assert list(sim.state.active()) == [False, False, True, True, True]
    frozen = sim.state.positions()[:2].copy()
    np.testing.assert_allclose(frozen[:, 2], z(n_out[0]), rtol=0, atol=1e-12)
    sim.advance(n_out[1] - n_out[0])
    assert list(sim.state.removed_counts()) == [2, 3] and not sim.state.active().any()
    sim.advance(100)
    assert np.array_equal(sim.state.positions()[:2], frozen)  # removed bodies stop moving
    np.testing.assert_allclose(sim.state.positions()[world == 1, 2], z(n_out[1]), rtol=0, atol=1e-12)
    assert list(sim.state.removed_counts()) == [2, 3]  # counted once

def test_a_body_leaving_the_domain_exerts_nothing_and_asks_for_no_new_lists(device):
    """No gravity; two 2 mm grains move along +x at 0.1 m/s, 0.2 mm apart, towards the
    domain's end at x = 10 mm. The leading one leaves it at step 250 and stays there; the
    other runs into its place and passes on at exactly its speed (the list still holds the
    pair: a 10 mm skin, so no grain moves half the skin and no list is built after the
    first)."""
    b, g, _, _ = _builder(gravity=(0.0, 0.0, 0.0))
    w = b.add_world(domain_lo=(-1.0, -1.0, -1.0), domain_hi=(0.01, 1.0, 1.0))
    r, v = 0.002, 0.1
    b.add_sphere(w, (0.009 - 2 * r - 2e-4, 0.0, 0.0), r, g, velocity=(v, 0.0, 0.0))
    b.add_sphere(w, (0.009, 0.0, 0.0), r, g, velocity=(v, 0.0, 0.0))
    dt = 4e-5
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, skin=0.01))
    sim.advance(251)  # 0.009 + 251 dt v > 0.01
    assert sim.state.active().tolist() == [True, False]
    x_gone = sim.state.positions()[1, 0]
    assert 0.01 < x_gone < 0.01 + 2 * dt * v
    sim.advance(250)  # the trailing grain has gone 1.0 mm more: 0.8 mm into the removed one's place
    x = sim.state.positions()[0, 0]
    assert x - (x_gone - 2 * r) > 5e-4  # overlapping where the removed grain rests
    assert sim.state.velocities()[0].tolist() == [v, 0.0, 0.0]  # no force at all
    assert sim.state.positions()[1, 0] == x_gone
    assert sim.solver.pairs.builds == 1 and sim.solver.pairs.counts.numpy().sum() == 1


def test_a_removed_body_moved_by_the_host_stays_where_it_was_put(device):
    """Bodies out of the run are copied between the state's two buffers only in a run's first
    step: a removed grain that the host moves (an edited state) is at its new place after one,
    two and three more steps, never back at the old one in the other buffer."""
    b, g, _, _ = _builder(gravity=(0.0, 0.0, -9.81))
    w = b.add_world(domain_lo=(-1.0, -1.0, 0.0), domain_hi=(1.0, 1.0, 1.0))
    b.add_sphere(w, (0.0, 0.0, 0.001), 0.002, g, velocity=(0.0, 0.0, -1.0))
    b.add_sphere(w, (0.1, 0.0, 0.5), 0.002, g)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=4e-5))
    sim.advance(100)  # the first grain fell out at its 26th step; the other falls on
    assert sim.state.active().tolist() == [False, True]
    x = sim.state.kin.body_x.numpy()
    x[0] = (0.5, 0.5, -0.5)
    sim.state.kin.body_x.assign(x)
    sim.solver.invalidate()
    for _ in range(3):
        sim.advance(1)
        assert sim.state.positions()[0].tolist() == [0.5, 0.5, -0.5]



# ---------------------------------------------------------------------------- the time step
def test_dt_above_the_rayleigh_limit_needs_force_dt(device):
    """dt = 0.41 T_R is refused with a ValueError naming the limit; 0.39 T_R and 0.41 T_R with
    force_dt are accepted as given."""
    b, g, _, _ = _builder()
    b.add_sphere(b.add_world(), (0.0, 0.0, 0.0), 0.004, g)
    model, state = b.finalize(device)
    t_r = rayleigh_reference(0.004, GRAIN)
    with pytest.raises(ValueError, match=r"exceeds 0\.4 T_R .*force_dt=True"):
        Simulation(model, state, SolverOptions(dt=0.41 * t_r))
    assert Simulation(model, state, SolverOptions(dt=0.39 * t_r)).dt == 0.39 * t_r
    assert Simulation(model, state, SolverOptions(dt=0.41 * t_r, force_dt=True)).dt == 0.41 * t_r


def test_default_dt_is_a_fifth_of_the_smallest_rayleigh_time(device):
    """Spheres of two materials and a sinter clump whose members (radius 1.5 mm) are the
    smallest spheres: dt = 0.2 T_R of a clump member, not of the smaller free sphere."""
    b, g, p, s = _builder()
    w = b.add_world()
    b.add_sphere(w, (0.0, 0.0, 0.1), 0.003, p)  # stiff pellet: T_R(3 mm) = 64.9 us
    b.add_sphere(w, (0.1, 0.0, 0.1), 0.002, g)  # soft grain: T_R(2 mm) = 108 us
    t = b.add_template("sinter", *sinter_template())
    b.add_clumps(w, t, [[0.2, 0.0, 0.1]], 0.0015, p)  # pellet members of radius 1.5 mm
    b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s)
    sim = Simulation(*b.finalize(device))
    want = 0.2 * rayleigh_reference(0.0015, PELLET)
    assert sim.dt == pytest.approx(want, rel=1e-14)
    assert sim.model.rayleigh_time() == pytest.approx(want / 0.2, rel=1e-14)
    assert min(rayleigh_reference(0.003, PELLET), rayleigh_reference(0.002, GRAIN)) > want / 0.2 * 1.5


def test_model_without_particles_needs_a_dt(device):
    b, _, _, s = _builder()
    b.add_plane(b.add_world(), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s)
    model, state = b.finalize(device)
    with pytest.raises(ValueError, match="dt must be given"):
        Simulation(model, state)
    assert Simulation(model, state, SolverOptions(dt=1e-4)).dt == 1e-4
