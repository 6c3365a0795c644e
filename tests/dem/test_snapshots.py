"""Feature tests of dem.snapshots and dem.vtk_export: HDF5 layout, exact restart, VTK series.

The restart scene is a few hundred polydisperse spheres (or sinter clumps) with
sliding and rolling friction settling in an open box, so that the snapshot holds
many contacts with tangential and rolling history, wall contacts and a neighbour
list several builds old. Restarting from it must continue the very same
trajectory: bitwise on the CPU (sequential, deterministic accumulation), to
round-off on CUDA (atomic accumulation order differs from run to run).
"""

import math
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.clump import sinter_template
from dem.diagnostics import contact_counts
from dem.materials import Interaction, Material
from dem.placement import random_in_box
from dem.simulation import Simulation
from dem.snapshots import SnapshotWriter, list_snapshots, read_snapshot, restore
from dem.solver import SolverOptions
from dem.vtk_export import export_file
from repeat_tolerance import assert_repeat_close

HALF = 0.025  # box half width, m
CLUMP_EXTENT = 1.0 + 1.0 / math.sqrt(3.0)  # bounding radius of the unit sinter template


def settle_box(device, clumps=False, n=250, seed=3, drop=0):
    """n polydisperse spheres (radii 2-4 mm) or sinter clumps (bounding radii 2-4 mm)
    with small random velocities, dropped into an open steel box; friction 0.5,
    rolling friction 0.2. ``drop`` bodies fewer (a different scene)."""
    rng = np.random.default_rng(seed)
    b = ModelBuilder()
    g = b.add_material(Material("grain", 2500.0, 1e7, 0.25))
    s = b.add_material(Material("steel", 7800.0, 1e7, 0.25))
    b.set_interaction(g, g, Interaction(0.5, 0.2, 0.5))
    b.set_interaction(g, s, Interaction(0.4, 0.1, 0.5))
    w = b.add_world(domain_lo=(-0.1, -0.1, -0.05), domain_hi=(0.1, 0.1, 0.3))
    b.add_box(w, (0.0, 0.0, 0.05), (HALF, HALF, 0.05), s, open_faces=("+z",))
    r = rng.uniform(2e-3, 4e-3, n)
    pos = random_in_box(r, (-HALF, -HALF, 0.0), (HALF, HALF, 0.04), rng=rng)
    vel = rng.normal(0.0, 0.05, (n, 3))
    keep = slice(0, n - drop)
    if clumps:
        t = b.add_template("sinter", *sinter_template())
        q = rng.normal(size=(n, 4))
        b.add_clumps(w, t, pos[keep], r[keep] / CLUMP_EXTENT, g, orientations=q[keep], velocities=vel[keep])
    else:
        b.add_spheres(w, pos[keep], r[keep], g, velocities=vel[keep])
    return b.finalize(device)


def small_scene(device):
    """Three spheres, one of them waiting (inactive), two clumps, a floor; enough for the layout."""
    b = ModelBuilder()
    g = b.add_material(Material("grain", 2500.0, 1e7, 0.25))
    s = b.add_material(Material("steel", 7800.0, 1e7, 0.25))
    b.set_interaction(g, g, Interaction(0.5, 0.2, 0.5))
    b.set_interaction(g, s, Interaction(0.4, 0.1, 0.5))
    w0 = b.add_world()
    w1 = b.add_world()
    b.add_spheres(w0, [[0.0, 0.0, 0.0035], [0.01, 0.0, 0.0025]], [0.003, 0.0025], g)
    b.add_spheres(w0, [[0.05, 0.0, 0.05]], 0.002, g, active=False)
    t = b.add_template("sinter", *sinter_template())
    b.add_clumps(w1, t, [[0.0, 0.0, 0.01], [0.02, 0.0, 0.01]], [0.002, 0.0025], g)
    b.add_plane(w0, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s)
    b.add_plane(w1, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s)
    return b.finalize(device)


def _kinematics(sim):
    st = sim.state
    return dict(x=st.positions(), q=st.orientations(), v=st.velocities(), w=st.angular_velocities(),
                xs=st.sphere_positions())


def _assert_same_trajectory(device, got, ref):
    scale = {"x": 0.1, "q": 1.0, "v": 1.0, "w": 100.0, "xs": 0.1}
    for key in ref:
        if device == "cpu":
            assert np.max(np.abs(got[key] - ref[key])) == 0.0, key
        else:
            assert_repeat_close(got[key], ref[key], scale[key], key)


@pytest.mark.parametrize("integrator,clumps,k", [("euler", False, 3000), ("verlet", False, 3000),
                                                 ("euler", True, 5000), ("verlet", True, 5000)],
                         ids=["euler-spheres", "verlet-spheres", "euler-clumps", "verlet-clumps"])
def test_restart_continues_the_same_trajectory(device, tmp_path, integrator, clumps, k):
    """Run k steps; snapshot at k; go on. A second simulation built identically, restored from
    the snapshot and advanced as far must reach the same state as the uninterrupted run: on
    the CPU k more steps, bitwise; on a GPU 300 (atomic sums in another order: the pile's
    collisions amplify that round-off to 3e-4 of the box in 5000 steps, a lost history would
    show within 300)."""
    opts = SolverOptions(integrator=integrator)
    path = tmp_path / "run.h5"
    sim = Simulation(*settle_box(device, clumps), opts)
    sim.advance(k)
    n_pair, n_wall = contact_counts(sim)
    with SnapshotWriter(path, sim) as out:
        out.write()
    builds_at_k = sim.solver.pairs.builds
    more = k if device == "cpu" else 300
    sim.advance(more)
    ref = _kinematics(sim)
    # the CPU's continuation rebuilt the list (history remapped)
    assert sim.solver.pairs.builds > builds_at_k or device != "cpu"

    snap = h5py.File(path, "r")[f"snapshots/{k:08d}/restart"]
    xi = snap["pair_xi"][()][: int(snap.attrs["n_pairs"])]
    mr = snap["pair_mr"][()][: int(snap.attrs["n_pairs"])]
    # many contacts with tangential and rolling history at the snapshot
    assert n_pair >= 30 and n_wall >= 15, (n_pair, n_wall)
    assert np.count_nonzero(np.linalg.norm(xi, axis=1)) >= 30
    assert np.count_nonzero(np.linalg.norm(mr, axis=1)) >= 30

    sim2 = Simulation(*settle_box(device, clumps), opts)
    restore(sim2, path, k)
    assert sim2.state.step == k and sim2.state.time == pytest.approx(k * sim.dt, rel=1e-12)
    p2 = sim2.solver.pairs  # the restored list's slot owners (the contact kernel reads them)
    assert np.array_equal(p2.owner.numpy()[: p2.total], p2.pairs()[:, 0])
    sim2.advance(more)
    assert sim2.state.step == k + more
    _assert_same_trajectory(device, _kinematics(sim2), ref)


def test_hdf5_layout_is_as_documented(device, tmp_path):
    """Root attributes, /model datasets (shapes from the model), one group per snapshot
    named by its 8-digit step with attrs time and step, its datasets and restart/ group."""
    model, state = small_scene(device)
    sim = Simulation(model, state)
    path = tmp_path / "out.h5"
    with SnapshotWriter(path, sim) as out:
        out.write()
        sim.advance(7)
        out.write()
    B, S, W = model.n_bodies, model.n_spheres, model.n_worlds
    assert (B, S, W) == (5, 3 + 6, 2)
    with h5py.File(path, "r") as f:
        a = f.attrs
        assert a["format"] == "segcal-dem"
        assert (int(a["n_worlds"]), int(a["n_bodies"]), int(a["n_spheres"])) == (W, B, S)
        assert float(a["dt"]) == sim.dt
        assert np.array_equal(a["gravity"], [0.0, 0.0, -9.81])
        assert [str(n) for n in a["material_names"]] == ["grain", "steel"]
        shapes = dict(body_mass=(B,), body_inertia=(B, 3), body_world=(B,), body_template=(B,),
                      body_sphere_start=(B,), body_sphere_count=(B,), sphere_radius=(S,), sphere_material=(S,),
                      sphere_body=(S,), sphere_world=(S,), sphere_offset=(S, 3))
        assert set(f["model"].keys()) == set(shapes)
        for name, shape in shapes.items():
            assert f["model"][name].shape == shape, name
        assert list(f["model/body_template"][()]) == [-1, -1, -1, 0, 0]
        assert list(f["model/body_sphere_count"][()]) == [1, 1, 1, 3, 3]
        assert list(f["model/sphere_body"][()]) == [0, 1, 2, 3, 3, 3, 4, 4, 4]
        assert sorted(f["snapshots"].keys()) == ["00000000", "00000007"]
        g = f["snapshots/00000007"]
        assert int(g.attrs["step"]) == 7 and float(g.attrs["time"]) == pytest.approx(7 * sim.dt, rel=1e-12)
        snap_shapes = dict(body_x=(B, 3), body_q=(B, 4), body_v=(B, 3), body_omega=(B, 3), body_L=(B, 3),
                           body_active=(B,), sphere_x=(S, 3), removed=(W,))
        assert set(g.keys()) == set(snap_shapes) | {"restart"}
        for name, shape in snap_shapes.items():
            assert g[name].shape == shape, name
        r = g["restart"]
        assert set(r.keys()) == {"loads_f", "loads_t", "wall_count", "wall_id", "wall_sub", "wall_xi", "wall_mr",
                                 "pair_offsets", "pair_counts", "pair_nbr", "pair_xi", "pair_mr", "pair_x_ref",
                                 "wall_cand", "wall_ncand", "near", "control", "body_x_carry", "body_q_carry"}
        assert r["body_x_carry"].shape == (B, 3)
        assert set(r["control"].keys()) == {"wall_start", "wall_held", "world_frozen", "wall_enabled"}
        assert r["control/world_frozen"].shape == (W,)
        for key in ("pairs_valid", "rebuild_pending", "forces_valid", "n_pairs", "n_near"):
            assert key in r.attrs, key
        assert r["loads_f"].shape == (B, 3) and r["pair_x_ref"].shape == (S, 3)
    assert list_snapshots(path) == [0, 7]


def test_read_snapshot_returns_what_was_written(device, tmp_path):
    """read_snapshot gives back the state's arrays exactly, plus the model's static arrays."""
    model, state = small_scene(device)
    sim = Simulation(model, state)
    path = tmp_path / "out.h5"
    with SnapshotWriter(path, sim) as out:
        sim.advance(20)
        out.write()
        want = dict(body_x=sim.state.positions(), body_q=sim.state.orientations(), body_v=sim.state.velocities(),
                    body_omega=sim.state.angular_velocities(), sphere_x=sim.state.sphere_positions(),
                    body_active=sim.state.active().astype(int), removed=sim.state.removed_counts())
        sim.advance(5)
        out.write()
    snap = read_snapshot(path, 20)
    assert snap["step"] == 20 and snap["time"] == pytest.approx(20 * sim.dt, rel=1e-12)
    for key, val in want.items():
        assert np.array_equal(snap[key], val), key
    for key in ("sphere_radius", "body_mass", "body_inertia", "sphere_offset", "sphere_world"):
        assert np.array_equal(snap[key], model.host[key]), key
    assert snap["material_names"] == ["grain", "steel"]
    assert list(snap["body_active"]) == [1, 1, 0, 1, 1]
    assert read_snapshot(path)["step"] == 25  # default: the last


def test_restore_rejects_another_scene_and_a_missing_step(device, tmp_path):
    path = tmp_path / "run.h5"
    sim = Simulation(*settle_box(device, n=40))
    with SnapshotWriter(path, sim) as out:
        sim.advance(3)
        out.write()
    other = Simulation(*settle_box(device, n=40, drop=1))  # one sphere fewer
    with pytest.raises(ValueError, match="not the same scene"):
        restore(other, path)
    other = Simulation(*settle_box(device, n=40, seed=4))  # same counts, other radii
    with pytest.raises(ValueError, match="sphere_radius differs"):
        restore(other, path)
    same = Simulation(*settle_box(device, n=40))
    with pytest.raises(ValueError, match="no snapshot at step 4"):
        restore(same, path, 4)
    restore(same, path, 3)
    assert same.state.step == 3


def test_vtk_export_writes_a_vtp_per_snapshot_and_a_pvd(device, tmp_path):
    """One spheres_NNNNNNNN.vtp per snapshot with one point per active sphere and the
    radius array of those spheres; spheres.pvd lists them with their times."""
    pv = pytest.importorskip("pyvista")
    model, state = small_scene(device)
    sim = Simulation(model, state)
    path = tmp_path / "out.h5"
    with SnapshotWriter(path, sim) as out:
        out.write()
        sim.advance(10)
        out.write()
        sim.deactivate([4])  # a clump of 3 spheres leaves
        sim.advance(10)
        out.write()
    vtk_dir = tmp_path / "vtk"
    written = export_file(path, vtk_dir, model.wall_specs)
    steps = [0, 10, 20]
    names = [f"spheres_{s:08d}.vtp" for s in steps]
    assert {p.name for p in written} == set(names) | {f"walls_{s:08d}.vtp" for s in steps} | {"spheres.pvd",
                                                                                           "walls.pvd"}
    entries = ET.parse(vtk_dir / "spheres.pvd").getroot().findall("./Collection/DataSet")
    assert [e.get("file") for e in entries] == names
    assert [float(e.get("timestep")) for e in entries] == pytest.approx([s * sim.dt for s in steps], rel=1e-8)
    r = model.host["sphere_radius"]
    expected_counts = [8, 8, 5]  # 9 spheres, one waiting; then a 3-sphere clump removed
    for step, name, count in zip(steps, names, expected_counts):
        cloud = pv.read(vtk_dir / name)
        snap = read_snapshot(path, step)
        active = snap["body_active"][snap["sphere_body"]].astype(bool)
        assert cloud.n_points == count == int(active.sum())
        assert np.array_equal(np.asarray(cloud.point_data["radius"]), r[active])
        assert np.allclose(np.asarray(cloud.points), snap["sphere_x"][active], rtol=0, atol=1e-6)


def test_vtk_export_of_a_snapshot_without_active_bodies(device, tmp_path):
    pv = pytest.importorskip("pyvista")
    b = ModelBuilder()
    m = b.add_material(Material("p", 3985.0, 1e8, 0.25))
    b.set_interaction(m, m, Interaction(0.5, 0.3, 0.42))
    w = b.add_world()
    b.add_spheres(w, np.zeros((3, 3)), 0.005, m, active=False)
    b.add_plane(w, (0, 0, 0), (0, 0, 1), m)
    sim = Simulation(*b.finalize(device))
    h5 = tmp_path / "s.h5"
    with SnapshotWriter(h5, sim) as out:
        out.write()
    paths = export_file(h5, tmp_path / "vtk", sim.model.wall_specs)
    assert pv.read(str(paths[0])).n_points == 0
    assert pv.read(str(paths[1])).n_cells == 1
