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


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_slot_threads_give_the_owner_threads_trajectory(device, integrator):
    """The two-world scene's 400 steps (spheres and clumps, pair and wall history, doors
    started, bodies taken out and inserted, a world frozen) with one thread per list slot
    and with a chunk of owners per thread: the same lists, and positions, orientations,
    velocities, loads and histories within round-off (the owner's loads summed per slot
    instead of per owner)."""
    runs = {}
    for threads in ("owner", "slot"):
        sim, ids = _scene(device, SolverOptions(integrator=integrator, pair_threads=threads))
        assert sim.solver.pair_threads == threads
        _script(sim, ids)
        runs[threads] = sim
    owner, slot = runs["owner"], runs["slot"]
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
    with pytest.raises(ValueError, match=r"pair_threads = .* is not allowed; use one of \['owner', 'slot'\]"):
        SolverOptions(pair_threads=bad)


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
