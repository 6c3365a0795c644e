"""Feature tests of dem.contact_network and its VTK lines (dem.vtk_export.export_contacts)."""

import math

import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.contact_network import contact_network
from dem.materials import Interaction, Material
from dem.simulation import Simulation


def test_normal_force_of_a_static_pair_is_hertz_and_lines_hold_it(device, tmp_path):
    """Two pellets (R = 5 mm, G = 1e8 Pa, nu = 0.25) at rest overlapping by 50 um, and a
    third one apart: one contact, overlap 50 um, F_n = (4/3) E* sqrt(R*) delta^1.5 with
    1/E* = 2 (1 - nu^2) / E, E = 2 G (1 + nu), R* = R/2 (no damping at rest); as VTK, one
    line between the two centres carrying normal_force and overlap."""
    G, nu, R, delta = 1e8, 0.25, 0.005, 5e-5
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    p = b.add_material(Material("pellet", 3985.0, G, nu))
    b.set_interaction(p, p, Interaction(0.5, 0.3, 0.42))
    w = b.add_world()
    b.add_spheres(w, [[0, 0, 0], [2 * R - delta, 0, 0], [0.1, 0, 0]], R, p)
    sim = Simulation(*b.finalize(device))
    net = contact_network(sim)
    E = 2 * G * (1 + nu)
    e_star = E / (2 * (1 - nu**2))
    assert net["overlap"] == pytest.approx([delta], rel=1e-9)
    assert net["normal_force"] == pytest.approx([4 / 3 * e_star * math.sqrt(R / 2) * delta**1.5], rel=1e-9)
    assert sorted([int(net["i"][0]), int(net["j"][0])]) == [0, 1]
    pv = pytest.importorskip("pyvista")
    from dem.vtk_export import export_contacts

    path = export_contacts(net, tmp_path, 0)
    lines = pv.read(path)
    assert lines.n_cells == 1 and lines.n_points == 2
    assert lines.cell_data["normal_force"][0] == pytest.approx(net["normal_force"][0])
    assert np.allclose(sorted(lines.points[:, 0]), [0.0, 2 * R - delta])
