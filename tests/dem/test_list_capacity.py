"""Fixed-capacity neighbour and wall-candidate lists (dem.collision.PairList, the solver's
wall lists): no array is replaced while the lists fit, an overflow grows the list without
changing the trajectory, and an unchecked overflow (the captured-graph path) leaves the
flag on the device and the old history intact until recover()."""

import numpy as np
import pytest
import warp as wp

from dem.builder import ModelBuilder
from dem.diagnostics import contact_counts
from dem.materials import Interaction, Material
from dem.placement import random_in_box
from dem.simulation import Simulation
from dem.solver import SolverOptions
from repeat_tolerance import assert_repeat_close

GRAIN = Material("grain", 2500.0, 1e7, 0.25)
STEEL = Material("steel", 7800.0, 1e7, 0.25)


def _pile(device, capacity=None, n=400, seed=3, **options):
    """Polydisperse spheres thrown down into an open box: the list is rebuilt every few
    steps and grows more than threefold as the pile forms (1500 steps); ``options`` are
    further SolverOptions (graph_steps, integrator)."""
    b = ModelBuilder()
    g = b.add_material(GRAIN)
    s = b.add_material(STEEL)
    b.set_interaction(g, g, Interaction(0.5, 0.1, 0.5))
    b.set_interaction(g, s, Interaction(0.5, 0.1, 0.5))
    w = b.add_world()
    rng = np.random.default_rng(seed)
    r = rng.uniform(2e-3, 4e-3, n)
    b.add_spheres(w, random_in_box(r, (-0.025, -0.025, 0.0), (0.025, 0.025, 0.09), rng=rng), r, g,
                  velocities=rng.normal(0.0, 0.1, (n, 3)) + (0.0, 0.0, -1.5))
    b.add_box(w, (0.0, 0.0, 0.05), (0.025, 0.025, 0.05), s, open_faces=("+z",))
    return Simulation(*b.finalize(device), SolverOptions(pair_capacity=capacity, **options))


def _arrays(obj, prefix):
    """(name, ptr) of every Warp array held by ``obj``, directly or in a Warp struct."""
    out = {}
    for name, v in vars(obj).items():
        if isinstance(v, wp.array):
            out[f"{prefix}.{name}"] = v.ptr
        elif hasattr(getattr(v, "_cls", None), "vars"):  # an instance of a @wp.struct
            for field in v._cls.vars:
                a = getattr(v, field)
                if isinstance(a, wp.array):
                    out[f"{prefix}.{name}.{field}"] = a.ptr
    return out


def _all_pointers(sim):
    sv = sim.solver
    ptrs = _arrays(sv.pairs, "pairs") | _arrays(sv, "solver")
    # the two states swap every step: compare the pair of them as a set of pointers
    states = {frozenset(_arrays(st, "state").items()) for st in (sim.state, sim._spare)}
    return ptrs, states


def test_no_array_is_reallocated_over_1000_steps_without_overflow(device):
    """A settling pile with walls: after 1000 steps, with the neighbour and wall lists rebuilt
    many times, every array of the pair list, the solver's wall lists and both states is the
    one that was there before (same pointer)."""
    sim = _pile(device, capacity=4000)
    sim.advance(20)
    before, states_before = _all_pointers(sim)
    builds = sim.solver.pairs.builds
    sim.advance(1000)
    after, states_after = _all_pointers(sim)
    pl = sim.solver.pairs
    assert pl.builds - builds >= 10  # the lists were rebuilt
    assert pl.overflows == 0 and pl.capacity == 4000
    assert pl.total > 500 and contact_counts(sim)[1] > 30  # pair and wall contacts
    assert len(before) >= 20 and len(next(iter(states_before))) >= 12  # wall history: count and one record array
    assert {k for k in before if before[k] != after.get(k)} == set()
    assert states_after == states_before


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_overflow_grows_the_list_and_keeps_the_trajectory(device, integrator):
    """A list that starts with 16 slots overflows as the pile forms; it grows and gives the
    trajectory (positions, spins, pair history, loads, wall forces) of a run that had room
    from the start (the overflowing step's kernels ran on the slots that fit, into arrays that
    the retaken step computes anew)."""
    small, large = _pile(device, capacity=16, integrator=integrator), _pile(device, capacity=20000,
                                                                            integrator=integrator)
    for sim in (small, large):
        sim.advance(1500)
    ps, pl = small.solver.pairs, large.solver.pairs
    assert ps.overflows >= 2 and ps.capacity > ps.total > 800  # one overflow at the first build, one later
    assert pl.overflows == 0 and pl.capacity == 20000
    assert ps.builds == pl.builds
    assert np.array_equal(ps.pairs(), pl.pairs())
    n = ps.total
    got, ref = ([sim.state.positions(), sim.state.angular_velocities(), sim.state.pair_xi.numpy()[:n],
                 sim.state.pair_mr.numpy()[:n], sim.state.loads.f.numpy(), sim.model.wall_force()]
                for sim in (small, large))
    assert np.count_nonzero(np.linalg.norm(ref[2], axis=1)) > 30  # tangential history was carried
    if device == "cpu":
        for a, c in zip(got, ref):
            assert np.array_equal(a, c)
    else:  # the motion and histories (the loads follow each overlap's round-off, see repeat_tolerance)
        for a, c in zip(got[:4], ref[:4]):
            assert_repeat_close(a, c)


def _history(sim):
    pl = sim.solver.pairs
    n = pl.total
    xi, mr = sim.state.pair_xi.numpy()[:n], sim.state.pair_mr.numpy()[:n]
    return {tuple(p): (tuple(a), tuple(c)) for p, a, c in zip(pl.pairs().tolist(), xi, mr)}


def test_unchecked_overflow_waits_on_the_device_for_recover(device):
    """rebuild(check=False) with a list too small (the captured-graph path; here a skin four
    times larger than the list was sized for): the overflow flag and the needed length are
    set on the device and the capacity is unchanged; recover() grows the list, and every pair
    of the old list keeps its history exactly, the new pairs start without."""
    sim = _pile(device, capacity=16)
    sim.advance(1500)
    pl = sim.solver.pairs
    old = _history(sim)
    with_history = {p: h for p, h in old.items() if any(h[0]) or any(h[1])}
    assert len(with_history) >= 30
    capacity = pl.capacity
    pl.skin *= 4.0
    assert pl.rebuild(sim.state, check=False) is False
    need, overflow = pl.status.numpy()
    assert overflow == 1 and need > capacity == pl.capacity

    assert pl.recover(sim.state) is True
    assert pl.capacity >= need and list(pl.status.numpy()) == [need, 0] and pl.overflows >= 1
    new = _history(sim)
    assert len(new) == need
    assert all(new[p] == h for p, h in with_history.items())
    assert {p for p, h in new.items() if any(h[0]) or any(h[1])} == set(with_history)


def test_one_pass_and_count_scan_fill_builds_are_the_same(device):
    """The one-pass build at a running cursor (serial threads, the CPU's policy) and the
    count-scan-fill build (the GPU's) give the same offsets, partners and carried history,
    slot for slot, at the same positions."""
    sim = _pile(device)
    sim.advance(1500)
    pl = sim.solver.pairs
    if not pl.launcher.serial:
        pytest.skip("the one-pass build needs threads that run in order (the CPU)")
    runs = []
    for serial in (True, False):
        pl.launcher.serial = serial
        pl.rebuild(sim.state)
        n = pl.total
        runs.append([pl.offsets.numpy(), pl.counts.numpy(), pl.nbr.numpy()[:n],
                     sim.state.pair_xi.numpy()[:n], sim.state.pair_mr.numpy()[:n]])
    pl.launcher.serial = True
    a, b = runs
    assert len(a[2]) > 800 and np.count_nonzero(np.linalg.norm(a[3], axis=1)) >= 30
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
