"""The engine option ``sphere_orientation`` (ModelBuilder, Model, scene files, snapshots).

Off, a single sphere's orientation is copied instead of integrated: it enters no force, so
with symplectic Euler every other quantity (positions, velocities, angular momenta and
velocities, loads, contact history) is the same to the bit as with the option on (on the
CPU; to round-off on CUDA, whose atomic sums change order from run to run), and clumps turn
as before. The scene: polydisperse spheres and sinter clumps with sliding and rolling
friction settling in an open box, so that the spheres spin.
"""

import h5py
import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.clump import sinter_template
from dem.materials import Interaction, Material
from dem.placement import random_in_box
from dem.simulation import Simulation
from dem.snapshots import SnapshotWriter, restore
from dem.solver import SolverOptions
from repeat_tolerance import GPU_REPEAT_RTOL, assert_repeat_close

HALF = 0.02
N_SPHERES, N_CLUMPS = 250, 30
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _scene(device, sphere_orientation):
    rng = np.random.default_rng(5)
    b = ModelBuilder(sphere_orientation=sphere_orientation)
    g = b.add_material(Material("grain", 2500.0, 1e7, 0.25))
    s = b.add_material(Material("steel", 7800.0, 1e7, 0.25))
    b.set_interaction(g, g, Interaction(0.5, 0.2, 0.5))
    b.set_interaction(g, s, Interaction(0.4, 0.1, 0.5))
    w = b.add_world(domain_lo=(-0.1, -0.1, -0.05), domain_hi=(0.1, 0.1, 0.3))
    b.add_box(w, (0.0, 0.0, 0.04), (HALF, HALF, 0.04), s, open_faces=("+z",))
    r = rng.uniform(1.5e-3, 3e-3, N_SPHERES)
    spheres = b.add_spheres(w, random_in_box(r, (-HALF, -HALF, 0.0), (HALF, HALF, 0.025), rng=rng), r, g,
                            velocities=rng.normal(0.0, 0.3, (N_SPHERES, 3)),
                            omegas=rng.normal(0.0, 30.0, (N_SPHERES, 3)))
    t = b.add_template("sinter", *sinter_template())
    clumps = b.add_clumps(w, t, rng.uniform((-0.015, -0.015, 0.03), (0.015, 0.015, 0.04), (N_CLUMPS, 3)), 1.5e-3, g,
                          orientations=rng.normal(size=(N_CLUMPS, 4)))
    model, state = b.finalize(device)
    return model, state, spheres, clumps


def _arrays(sim) -> dict:
    st = sim.state
    k = st.kin
    p = sim.solver.pairs
    return {"x": k.body_x.numpy(), "q": k.body_q.numpy(), "v": k.body_v.numpy(), "L": k.body_L.numpy(),
            "w": k.body_w.numpy(), "sphere_x": k.sphere_x.numpy(), "f": st.loads.f.numpy(), "t": st.loads.t.numpy(),
            "pairs": p.pairs(), "pair_xi": st.pair_xi.numpy()[: p.total], "pair_mr": st.pair_mr.numpy()[: p.total],
            "wall_xi": st.wall_history()["xi"]}


def _assert_same(device, a, b, keys):
    for key in keys:
        if device == "cpu":
            assert a[key].shape == b[key].shape and np.array_equal(a[key], b[key]), key
        elif a[key].dtype.kind in "iub":
            assert np.array_equal(a[key], b[key]), key
        else:  # atomic sums in another order from run to run (see repeat_tolerance)
            assert_repeat_close(a[key], b[key], 1.0, key)


def _run(device, sphere_orientation, steps, opts=None):
    model, state, spheres, clumps = _scene(device, sphere_orientation)
    q0 = state.kin.body_q.numpy().copy()
    sim = Simulation(model, state, opts or SolverOptions(dt=1e-5))
    sim.advance(steps)
    return sim, q0, spheres, clumps


def test_off_keeps_sphere_orientations_and_changes_nothing_else(device):
    """Off: the spheres' q as built (identity), clumps' q as with the option on; every other
    array equal to the bit (CPU). On: the spheres' q did turn (the test can tell)."""
    on, q0, spheres, clumps = _run(device, True, 1500)
    off, _, _, _ = _run(device, False, 1500)
    a, b = _arrays(on), _arrays(off)
    assert on.model.sphere_orientation and not off.model.sphere_orientation
    assert np.array_equal(b["q"][spheres], np.tile(IDENTITY, (N_SPHERES, 1)))
    turned = np.abs(a["q"][spheres] - IDENTITY).max(axis=1)
    assert np.count_nonzero(turned > 1e-3) > N_SPHERES // 2  # spinning spheres turned with the option on
    assert np.linalg.norm(a["w"][spheres], axis=1).max() > 1.0
    _assert_same(device, a, b, ["x", "v", "L", "w", "sphere_x", "f", "t", "pairs", "pair_xi", "pair_mr", "wall_xi"])
    # clumps integrate their orientation either way (and they did turn)
    _assert_same(device, {"q": a["q"][clumps]}, {"q": b["q"][clumps]}, ["q"])
    assert np.abs(b["q"][clumps] - q0[clumps]).max() > 1e-2
    assert len(a["pairs"]) > 200 and np.count_nonzero(np.linalg.norm(a["pair_mr"], axis=1)) > 20


def test_off_with_velocity_verlet_agrees_to_round_off(device):
    """Velocity Verlet's second half kick turns L through the body's orientation: off, the built
    one, on the integrated one; the trajectories agree to round-off (300 steps with contacts:
    within 1000 machine epsilons of each array's largest value on the CPU), q of the spheres
    stays."""
    opts = SolverOptions(dt=1e-5, integrator="verlet")
    on, _, spheres, _ = _run(device, True, 300, opts)
    off, _, _, _ = _run(device, False, 300, opts)
    a, b = _arrays(on), _arrays(off)
    assert np.array_equal(b["q"][spheres], np.tile(IDENTITY, (N_SPHERES, 1)))
    for key in ("x", "v", "L"):
        tol = 1000 * np.finfo(a[key].dtype).eps
        if device != "cpu":  # atomic sums in another order from run to run (see repeat_tolerance)
            tol = max(tol, GPU_REPEAT_RTOL)
        assert np.abs(b[key] - a[key]).max() <= tol * np.abs(a[key]).max(), key


def test_option_survives_a_restart(device, tmp_path):
    """A snapshot of a run with the option off, restored into a model built the same way,
    continues the same trajectory (spheres' q still as built); a model built with the option on
    rejects the file."""
    path = tmp_path / "run.h5"
    sim, _, spheres, _ = _run(device, False, 400)
    with SnapshotWriter(path, sim) as out:
        out.write()
    sim.advance(400)
    ref = _arrays(sim)
    model, state, _, _ = _scene(device, False)
    sim2 = Simulation(model, state, SolverOptions(dt=1e-5))
    restore(sim2, path, 400)
    sim2.advance(400)
    got = _arrays(sim2)
    _assert_same(device, got, ref, list(ref))
    assert np.array_equal(got["q"][spheres], np.tile(IDENTITY, (N_SPHERES, 1)))
    model, state, _, _ = _scene(device, True)
    with pytest.raises(ValueError, match="sphere_orientation = False, the model has True"):
        restore(Simulation(model, state, SolverOptions(dt=1e-5)), path, 400)
    # a file without the attribute (written before the option) restores into either model
    with h5py.File(path, "a") as f:
        assert f.attrs["sphere_orientation"] == False  # noqa: E712 (a numpy bool)
        del f.attrs["sphere_orientation"]
    for orient in (True, False):
        model, state, _, _ = _scene(device, orient)
        sim3 = Simulation(model, state, SolverOptions(dt=1e-5))
        restore(sim3, path, 400)
        assert sim3.state.step == 400


@pytest.mark.parametrize("value", [0, 1, "false", None])
def test_bad_value_is_rejected(value):
    with pytest.raises(ValueError, match=f"sphere_orientation = {value!r} is not allowed; use True or False"):
        ModelBuilder(sphere_orientation=value)
