"""The CUDA launch policies of dem.launch, run on every device against the CPU's: the
pair-force kernel's two ways of taking the neighbour list (dem.launch.PAIR_THREADS: by owner
sphere, the CPU's default, and by list slot, CUDA's) give the same trajectory to round-off;
the loads cleared in the step's first kernel (CUDA's) give it to the bit. Both through doors,
insertions, a removed wall and a frozen world."""

import numpy as np
import pytest

import dem.solver
from dem.diagnostics import contact_counts
from dem.launch import default_pair_threads
from dem.solver import SolverOptions
from repeat_tolerance import GPU_REPEAT_RTOL, assert_repeat_close
from test_capture import _scene, _script, _snapshot

# the CPU, measured: the two orders of the owner's sums 1e-16 (positions) to 6e-14 (wall
# history) apart after the script's 400 steps
CPU_RTOL = 1e-10


@pytest.mark.parametrize("threads", ["slot", "gather"])
@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_slot_threads_give_the_owner_threads_trajectory(device, integrator, threads):
    """The two-world scene's 400 steps (spheres and clumps, pair and wall history, doors
    started, bodies taken out and inserted, a world frozen) with one thread per list slot
    (adding to the loads per slot, or writing each slot's contact and summing them per
    sphere) and with a chunk of owners per thread: the same lists, and positions,
    orientations, velocities, loads and histories within round-off (the loads summed in
    another order)."""
    runs = {}
    for t in ("owner", threads):
        sim, ids = _scene(device, SolverOptions(integrator=integrator, pair_threads=t))
        assert sim.solver.pair_threads == t
        _script(sim, ids)
        runs[t] = sim
    owner, slot = runs["owner"], runs[threads]
    ref, got = _snapshot(owner), _snapshot(slot)
    assert contact_counts(owner)[0] > 15 and contact_counts(owner)[1] > 8
    assert np.count_nonzero(np.linalg.norm(ref["xi"], axis=1)) > 15
    cpu = device == "cpu"
    if cpu:
        assert slot.solver.pairs.builds == owner.solver.pairs.builds
        assert np.array_equal(slot.solver.pairs.pairs(), owner.solver.pairs.pairs())
    for key in ref:
        if got[key].shape != ref[key].shape:  # a GPU: a rebuild a step apart lists otherwise
            assert not cpu, key
            continue
        if ref[key].dtype.kind in "ib":
            assert np.array_equal(got[key], ref[key]), key
        else:
            assert_repeat_close(got[key], ref[key], 1.0, key, rtol=CPU_RTOL if cpu else GPU_REPEAT_RTOL)


def test_pair_threads_default_by_device(device):
    sim, _ = _scene(device, SolverOptions())
    assert sim.solver.pair_threads == default_pair_threads(device) == ("owner" if device == "cpu" else "slot")


@pytest.mark.parametrize("bad", ["slots", "", 1])
def test_pair_threads_outside_the_allowed_set_is_refused(bad):
    with pytest.raises(ValueError, match=r"pair_threads = .* is not allowed; use one of \['owner', 'slot', 'gather'\]"):
        SolverOptions(pair_threads=bad)


def test_pair_threads_from_the_environment(device, monkeypatch):
    """SEGCAL_DEM_PAIR_THREADS replaces the device's default; a value outside the set is refused."""
    monkeypatch.setenv("SEGCAL_DEM_PAIR_THREADS", "gather")
    sim, _ = _scene(device, SolverOptions())
    assert sim.solver.pair_threads == "gather" and sim.solver.pairs.by_partner is not None
    monkeypatch.setenv("SEGCAL_DEM_PAIR_THREADS", "Slot")
    with pytest.raises(ValueError, match=r"SEGCAL_DEM_PAIR_THREADS = 'Slot' is not allowed; use one of"):
        default_pair_threads(device)


def test_each_sphere_lists_its_slots_as_a_partner_in_slot_order(device):
    """The partner lists built with the neighbour list (pair_threads="gather"): sphere s's
    entries are exactly the slots whose partner is s, ascending, after a run that rebuilt the
    list several times (with bodies taken out and a world frozen)."""
    sim, ids = _scene(device, SolverOptions(pair_threads="gather"))
    _script(sim, ids)
    p = sim.solver.pairs
    n = p.total
    nbr = p.nbr.numpy()[:n]
    start = p.partner_start.numpy()
    slots = p.by_partner.numpy()
    assert p.builds >= 3 and n > 30 and start[0] == 0 and start[-1] == n
    for s in range(sim.model.n_spheres):
        assert slots[start[s]:start[s + 1]].tolist() == np.flatnonzero(nbr == s).tolist(), s


def test_loads_cleared_in_the_first_kernel_give_the_same_trajectory(device, monkeypatch):
    """The script's 400 steps with the loads and the walls' forces cleared by the step's first
    kernel (begin_step_clearing, CUDA's policy) and by memsets (the CPU's): the same positions,
    velocities, loads, histories and wall forces to the bit (clearing is no arithmetic; each
    policy is forced on the device at hand, so both run everywhere)."""
    runs = {}
    for clearing in (False, True):
        monkeypatch.setattr(dem.solver, "clears_in_begin_step", lambda _device, c=clearing: c)
        sim, ids = _scene(device, SolverOptions(pair_threads="owner"))
        _script(sim, ids)
        runs[clearing] = (_snapshot(sim), sim.model.wall_force())
    (ref, ref_walls), (got, got_walls) = runs[False], runs[True]
    assert np.count_nonzero(np.linalg.norm(ref["f"], axis=1)) > 15
    assert np.count_nonzero(np.linalg.norm(ref_walls, axis=1)) >= 1  # a wall took loads in the last step
    for key in ref:
        if device == "cpu" or ref[key].dtype.kind in "ib":
            assert np.array_equal(got[key], ref[key]), key
        elif got[key].shape == ref[key].shape:  # a GPU: the j-side atomics in another order
            assert_repeat_close(got[key], ref[key], 1.0, key)
    if device == "cpu":
        assert np.array_equal(got_walls, ref_walls)
    else:
        assert_repeat_close(got_walls, ref_walls, 1e-3, "wall_force")


def test_gathered_pair_loads_repeat_to_the_bit_on_a_gpu(device):
    """pair_threads="gather" sums each sphere's contacts in slot order, with one addition per
    sphere to its body: two runs of a pile of single spheres thrown into a box (1500 steps,
    list rebuilt every few steps) end at the same positions, velocities and pair history to
    the bit on a GPU, whose threads come in any order (atomic additions per contact do not
    repeat there)."""
    if device == "cpu":
        pytest.skip("the CPU's threads run in order: every pair_threads policy repeats there")
    from test_list_capacity import _pile

    runs = []
    for _ in range(2):
        sim = _pile(device, pair_threads="gather")
        sim.advance(1500)
        runs.append(_snapshot(sim))
    assert sim.solver.pairs.builds > 10 and np.count_nonzero(np.linalg.norm(runs[0]["xi"], axis=1)) > 100
    for key in runs[0]:
        assert np.array_equal(runs[0][key], runs[1][key]), key
