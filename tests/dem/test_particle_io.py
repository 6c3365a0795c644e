"""Feature tests of dem.particle_io (LIGGGHTS dump custom, EDEM CSV), dem.regions
(delete_atoms region) and State.active_positions."""

import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.materials import Interaction, Material
from dem.particle_io import (ParticleFileError, add_to_builder, read_edem_csv, read_liggghts_dump, table_from_state,
                             write_edem_csv, write_liggghts_dump)
from dem.regions import remove_in_region
from dem.simulation import Simulation

DUMP = """ITEM: TIMESTEP
0
ITEM: NUMBER OF ATOMS
1
ITEM: BOX BOUNDS ff ff ff
-0.1 0.1
-0.1 0.1
0 0.2
ITEM: ATOMS id type x y z radius
1 1 0 0 0.1 0.005
ITEM: TIMESTEP
5000
ITEM: NUMBER OF ATOMS
3
ITEM: BOX BOUNDS ff ff ff
-0.1 0.1
-0.1 0.1
0 0.2
ITEM: ATOMS id type x y z vx vy vz fx fy fz omegax omegay omegaz radius
17 1 0.01 0.0 0.0050 0.1 0.0 -0.5 0 0 0 0 2.0 0 0.005
4 2 -0.02 0.01 0.0045 0.0 0.2 0.0 0 0 0 0 0 1.5 0.0045
9 1 0.0 -0.03 0.0060 0.0 0.0 0.0 0 0 0 0 0 0 0.006
"""

EDEM = """TIME:,0.25
ID,Position X [m],Position Y [m],Position Z [m],Velocity X [m/s],Velocity Y [m/s],Velocity Z [m/s],Diameter [m]
101,0.01,0.0,0.005,0.1,0.0,-0.5,0.010
7,-0.02,0.01,0.0045,0.0,0.2,0.0,0.009
"""


def _builder():
    b = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    p = b.add_material(Material("pellet", 3985.0, 1e8, 0.25))
    b.set_interaction(p, p, Interaction(0.5, 0.3, 0.42))
    return b, p


def test_liggghts_dump_last_frame_into_a_builder_and_back_with_ids_kept(device, tmp_path):
    """The last frame (step 5000) of a two-frame dump: ids 17, 4, 9 become bodies 0, 1, 2
    with the file's positions, radii, velocities and spins; written back from the state
    and read again it gives the same ids and values (full precision)."""
    path = tmp_path / "in.dump"
    path.write_text(DUMP)
    t = read_liggghts_dump(path)
    assert t.step == 5000 and t.ids.tolist() == [17, 4, 9] and t.types.tolist() == [1, 2, 1]
    b, p = _builder()
    ids = add_to_builder(b, b.add_world(), t, p)
    model, state = b.finalize(device)
    assert ids.tolist() == [0, 1, 2]
    assert np.array_equal(state.positions(), t.positions) and np.array_equal(model.host["sphere_radius"], t.radii)
    assert np.array_equal(state.velocities(), t.velocities)
    assert np.allclose(state.angular_velocities(), [[0, 2.0, 0], [0, 0, 1.5], [0, 0, 0]], rtol=0, atol=1e-15)
    back = write_liggghts_dump(tmp_path / "out.dump", table_from_state(model, state, ids, t.ids), step=5000)
    again = read_liggghts_dump(back)
    assert again.ids.tolist() == [17, 4, 9] and again.step == 5000
    assert np.array_equal(again.positions, t.positions) and np.array_equal(again.radii, t.radii)
    assert np.array_equal(again.velocities, t.velocities)
    assert read_liggghts_dump(path, step=0).ids.tolist() == [1]


def test_edem_csv_into_a_builder_and_back_with_ids_kept(device, tmp_path):
    path = tmp_path / "export.csv"
    path.write_text(EDEM)
    t = read_edem_csv(path)
    assert t.ids.tolist() == [101, 7] and t.time == 0.25 and t.radii.tolist() == [0.005, 0.0045]
    b, p = _builder()
    ids = add_to_builder(b, b.add_world(), t, p)
    model, state = b.finalize(device)
    sim = Simulation(model, state)
    sim.advance(10)
    out = read_edem_csv(write_edem_csv(tmp_path / "back.csv", table_from_state(model, sim.state, ids, t.ids)))
    assert out.ids.tolist() == [101, 7] and out.time == pytest.approx(10 * sim.dt)
    assert np.array_equal(out.positions, sim.state.positions())


def test_particle_file_errors_name_the_problem(tmp_path):
    bad = tmp_path / "bad.dump"
    bad.write_text(DUMP.replace("omegaz radius", "omegaz mass"))
    with pytest.raises(ParticleFileError, match=r"lack \['radius \(or diameter\)'\]"):
        read_liggghts_dump(bad)
    dup = tmp_path / "dup.dump"
    dup.write_text(DUMP.replace("\n9 1 0.0", "\n4 1 0.0"))
    with pytest.raises(ParticleFileError, match="particle id 4 appears more than once"):
        read_liggghts_dump(dup)
    mm = tmp_path / "mm.csv"
    mm.write_text(EDEM.replace("Position X [m]", "Position X [mm]"))
    with pytest.raises(ParticleFileError, match=r"column 'Position X \[mm\]' is in mm; export SI units \(m\)"):
        read_edem_csv(mm)
    ok = tmp_path / "ok.dump"
    ok.write_text(DUMP)
    with pytest.raises(ParticleFileError, match=r"no frame at step 7; steps present: \[0, 5000\]"):
        read_liggghts_dump(ok, step=7)


def test_remove_in_region_takes_out_the_bodies_inside_without_a_list_rebuild(device):
    """Four columns of four pellets resting on a floor; removing the box z > 0.02 m takes
    out the upper two layers (8 bodies) at once, without a neighbour-list rebuild by the
    call. The removed bodies are no longer integrated (positions frozen exactly); the
    lower layers, relieved of their load (Hertz overlaps of ~2 um), move by less than
    10 um."""
    b, p = _builder()
    w = b.add_world()
    xs = [(0.012 * i, 0.0, 0.005 + 0.0101 * k) for i in range(4) for k in range(4)]
    b.add_spheres(w, xs, 0.005, p)
    b.add_plane(w, (0, 0, 0), (0, 0, 1), p)
    sim = Simulation(*b.finalize(device))
    sim.advance(3000)
    builds = sim.solver.pairs.builds
    removed = remove_in_region(sim, {"type": "box", "lo": [-1, -1, 0.02], "hi": [1, 1, 1]})
    assert removed.tolist() == [8]
    ids, x = sim.state.active_positions()
    assert len(ids) == 8 and np.all(x[:, 2] < 0.02)
    assert sim.state.positions().shape == (16, 3)  # all bodies, by body id
    assert sim.solver.pairs.builds == builds
    gone = np.setdiff1d(np.arange(16), ids)
    x_gone = sim.state.positions()[gone]
    sim.advance(200)
    assert sim.state.active().sum() == 8
    assert np.array_equal(sim.state.positions()[gone], x_gone)
    assert np.max(np.abs(sim.state.positions()[ids] - x)) < 1e-5
    assert sim.state.removed_counts().tolist() == [0]  # not counted as "left the domain"
    assert remove_in_region(sim, {"type": "cylinder", "center": [0.0, 0.0], "radius": 0.001, "z_lo": 0.0,
                                  "z_hi": 0.02}).tolist() == [2]


def test_remove_in_region_rejects_a_bad_region(device):
    b, p = _builder()
    b.add_sphere(b.add_world(), (0, 0, 0.1), 0.005, p)
    sim = Simulation(*b.finalize(device))
    with pytest.raises(ValueError, match="region = .* is not allowed"):
        remove_in_region(sim, {"type": "sphere"})
    with pytest.raises(ValueError, match="world = 3 is not a world id"):
        remove_in_region(sim, {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]}, world=3)
