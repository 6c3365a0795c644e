"""Feature tests of the broad phase (dem.collision.PairList): the listed pairs against a
brute-force O(n^2) reference, the owner rule, worlds, and the transfer of contact
history when the list is rebuilt."""

import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.clump import sinter_template
from dem.collision import PairList
from dem.diagnostics import contact_counts
from dem.materials import Interaction, Material
from dem.placement import random_in_box
from dem.simulation import Simulation

GRAIN = Material("grain", 2500.0, 1e7, 0.25)
STEEL = Material("steel", 7800.0, 1e7, 0.25)


def _materials(b):
    g = b.add_material(GRAIN)
    s = b.add_material(STEEL)
    b.set_interaction(g, g, Interaction(0.5, 0.1, 0.5))
    b.set_interaction(g, s, Interaction(0.5, 0.1, 0.5))
    return g, s


def _packing(b, w, g, seed=11):
    """Random (overlapping) positions around the origin (negative coordinates included):
    300 spheres with radii 1-5 mm, 40 spheres of one shared radius (ties), 40 sinter
    clumps at two scales, 10 waiting (inactive) spheres among them."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-0.03, -0.02, -0.02]), np.array([0.02, 0.03, 0.02])
    b.add_spheres(w, rng.uniform(lo, hi, (300, 3)), rng.uniform(1e-3, 5e-3, 300), g)
    b.add_spheres(w, rng.uniform(lo, hi, (40, 3)), 2.5e-3, g)
    t = b.add_template("sinter", *sinter_template()) if not b.templates else 0
    b.add_clumps(w, t, rng.uniform(lo, hi, (40, 3)), rng.choice([1.5e-3, 3e-3], 40), g,
                 orientations=rng.normal(size=(40, 4)))
    b.add_spheres(w, rng.uniform(lo, hi, (10, 3)), 3e-3, g, active=False)


def brute_force_pairs(model, state, skin):
    """Unordered pairs {i, j} of active spheres of one world and different bodies with
    |x_i - x_j| < r_i + r_j + skin, as a set of (min, max)."""
    x = state.sphere_positions()
    r = model.host["sphere_radius"]
    body = model.host["sphere_body"]
    world = model.host["sphere_world"]
    active = state.active()[body]
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    near = (d < r[:, None] + r[None, :] + skin) & (body[:, None] != body[None, :]) & (world[:, None] == world[None, :])
    near &= active[:, None] & active[None, :]
    i, j = np.nonzero(np.triu(near, 1))
    return set(zip(i.tolist(), j.tolist()))


def _check_list(model, state, pl, skin):
    listed = pl.pairs()
    assert listed.shape == (pl.total, 2)
    assert np.array_equal(pl.owner.numpy()[: pl.total], listed[:, 0]), "each slot's owner as the counts give it"
    unordered = [tuple(sorted(p)) for p in listed.tolist()]
    assert len(unordered) == len(set(unordered)), "a pair is listed twice"
    ref = brute_force_pairs(model, state, skin)
    assert set(unordered) == ref
    r = model.host["sphere_radius"]
    i, j = listed[:, 0], listed[:, 1]
    assert np.all((r[i] > r[j]) | ((r[i] == r[j]) & (i < j))), "owner is the larger sphere, or the lower index"
    return ref


@pytest.mark.parametrize("cell_factor", [None, 0.3, 3.0], ids=["default-cell", "small-cells", "large-cells"])
def test_pair_list_matches_brute_force(device, cell_factor):
    """Polydisperse packing (radii over a factor 5, ties, clumps, waiting bodies): the listed
    pairs are exactly the brute-force pairs within r_i + r_j + skin (no same-clump pair), each
    once, stored by its owner; for the default grid cell, for cells much smaller than the
    smallest sphere and much larger than the largest."""
    b = ModelBuilder()
    g, _ = _materials(b)
    w = b.add_world()
    _packing(b, w, g)
    model, state = b.finalize(device)
    skin = 0.4e-3
    cell = None if cell_factor is None else cell_factor * 2 * 5e-3
    pl = PairList(model, skin, cell)
    pl.rebuild(state)
    ref = _check_list(model, state, pl, skin)
    assert len(ref) > 500  # dense enough to mean something
    body = model.host["sphere_body"]
    assert any(model.host["body_sphere_count"][body[i]] == 3 for i, _ in ref)  # clump members have partners


def test_pair_list_across_worlds_at_coincident_coordinates(device):
    """Three worlds holding the same packing at the same coordinates: each world lists its own
    pairs (the one-world reference, shifted by the world's sphere offset), none across worlds."""
    b = ModelBuilder()
    g, _ = _materials(b)
    for _ in range(3):
        _packing(b, b.add_world(), g)
    model, state = b.finalize(device)
    skin = 0.4e-3
    pl = PairList(model, skin)
    pl.rebuild(state)
    ref = _check_list(model, state, pl, skin)
    n = model.n_spheres // 3
    world = model.host["sphere_world"]
    per_world = [{(i - k * n, j - k * n) for i, j in ref if world[i] == k} for k in range(3)]
    assert per_world[0] == per_world[1] == per_world[2] and len(per_world[0]) * 3 == len(ref)
    assert all(world[i] == world[j] for i, j in pl.pairs())


def test_pair_list_after_motion_and_rebuild(device):
    """After a settling run (the solver rebuilt the list many times as spheres moved), the
    current list still equals the brute-force list at the positions of its last build."""
    b = ModelBuilder()
    g, s = _materials(b)
    w = b.add_world()
    rng = np.random.default_rng(2)
    r = rng.uniform(1e-3, 5e-3, 150)
    b.add_spheres(w, random_in_box(r, (-0.02, -0.02, 0.0), (0.02, 0.02, 0.06), rng=rng), r, g,
                  velocities=rng.normal(0.0, 0.2, (150, 3)))
    b.add_box(w, (0.0, 0.0, 0.05), (0.02, 0.02, 0.05), s, open_faces=("+z",))
    sim = Simulation(*b.finalize(device))
    sim.advance(1500)
    pl = sim.solver.pairs
    assert pl.builds >= 10
    sim.solver.invalidate()
    sim.advance(1)  # the rebuild happens at the start of the step: the list is for the state before it
    x_ref = pl.x_ref.numpy()
    moved = np.max(np.linalg.norm(sim.state.sphere_positions() - x_ref, axis=1))
    assert 0.0 < moved < 0.5 * pl.skin

    class AtBuild:  # the state at the last build
        def sphere_positions(self):
            return x_ref

        def active(self):
            return sim.state.active()

    _check_list(sim.model, AtBuild(), pl, pl.skin)


def _settled_pile(device, steps=2500):
    b = ModelBuilder()
    g, s = _materials(b)
    w = b.add_world()
    rng = np.random.default_rng(3)
    r = rng.uniform(2e-3, 4e-3, 200)
    b.add_spheres(w, random_in_box(r, (-0.025, -0.025, 0.0), (0.025, 0.025, 0.04), rng=rng), r, g,
                  velocities=rng.normal(0.0, 0.05, (200, 3)))
    b.add_box(w, (0.0, 0.0, 0.05), (0.025, 0.025, 0.05), s, open_faces=("+z",))
    sim = Simulation(*b.finalize(device))
    sim.advance(steps)
    return sim


def _history(sim):
    pl = sim.solver.pairs
    pairs = [tuple(p) for p in pl.pairs().tolist()]
    xi = sim.state.pair_xi.numpy()[: pl.total]
    mr = sim.state.pair_mr.numpy()[: pl.total]
    return {p: (tuple(a), tuple(c)) for p, a, c in zip(pairs, xi, mr)}


def test_rebuild_carries_contact_history_by_partner(device):
    """A settled pile: rebuild the list at the current positions. Every pair keeps exactly
    its tangential spring and rolling torque, although the slots moved."""
    sim = _settled_pile(device)
    before = _history(sim)
    slots_before = sim.solver.pairs.pairs()
    active = {p: h for p, h in before.items() if any(h[0]) or any(h[1])}
    assert len(active) >= 50
    sim.solver.pairs.rebuild(sim.state)
    after = _history(sim)
    assert not np.array_equal(sim.solver.pairs.pairs(), slots_before)  # a slot-wise copy would fail
    for p, h in active.items():
        assert after[p] == h, p
    assert {p for p, h in after.items() if any(h[0]) or any(h[1])} == set(active)  # no history invented


def test_forced_rebuild_every_step_leaves_the_trajectory_unchanged(device):
    """Small spheres sliding and rolling off larger ones resting on a floor (one pair contact
    per sphere, so the summation order cannot change): a run with the list rebuilt at every
    step (solver.invalidate()) gives exactly the positions of a run without."""
    def build():
        b = ModelBuilder()
        g, s = _materials(b)
        w = b.add_world()
        for k, (dx, vx) in enumerate([(0.001, 0.05), (-0.0015, 0.0), (0.0, -0.1)]):
            c = 0.05 * k
            b.add_sphere(w, (c, 0.0, 0.01), 0.01, g)
            b.add_sphere(w, (c + dx, 0.0, 0.024), 0.004, g, velocity=(vx, 0.02, 0.0))
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s)
        return Simulation(*b.finalize(device))

    plain, forced = build(), build()
    steps = 3000
    seen_xi = 0.0
    for _ in range(steps):
        forced.solver.invalidate()
        forced.advance(1)
        plain.advance(1)
        if plain.state.step % 100 == 0:
            seen_xi = max(seen_xi, float(np.max(np.abs(plain.state.pair_xi.numpy()))))
    assert forced.solver.pairs.builds == steps and plain.solver.pairs.builds < steps / 10
    assert seen_xi > 1e-7  # the pair contacts had tangential springs
    assert contact_counts(plain)[0] >= 1
    for a, c in ((plain.state.positions(), forced.state.positions()),
                 (plain.state.angular_velocities(), forced.state.angular_velocities())):
        if device == "cpu":
            assert np.max(np.abs(a - c)) == 0.0
        else:
            assert np.max(np.abs(a - c)) <= 1e-12 * max(1.0, np.max(np.abs(a)))
