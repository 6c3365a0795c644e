"""Poured monodisperse spheres settle to a random packing (design/verification.md):
solid fraction between 0.55 and 0.64 away from walls, with mu_s = 0.5.

About 1600 spheres of the paper's pellet size (R = 5 mm, rho = 3985 kg/m3) are
released from a loose jittered lattice (gaps of 0.1 D) into a box of five rigid
planes (12.1 D square, open top) and fall onto each other until the kinetic energy
per sphere is below 1e-4 m g R. The shear modulus is lowered to G = 1e7 Pa to
coarsen the default time step (0.2 T_R = 68 us): under the weight of ten layers the
largest contact overlap is 2 % of R (1 % at the floor), so the geometry is that of a stiff
material. The solid fraction is measured in an interior box 3 D from the side
walls, 2 D above the floor and 2 D below the bed surface, by sampling a regular grid
of points (spacing D/20.3, incommensurate with any lattice, 2 million points): a point is solid iff its nearest
sphere centre is closer than R (monodisperse spheres; overlap volumes count once).
"""

import logging
import math

import numpy as np
from scipy.spatial import cKDTree

from dem.builder import ModelBuilder
from dem.diagnostics import kinetic_energy
from dem.materials import Interaction, Material
from dem.simulation import Simulation

_log = logging.getLogger(__name__)


def _report(*parts):
    """Measured values for the log (shown with pytest --log-level=INFO)."""
    _log.info(" ".join(str(p) for p in parts))


G = 9.81
R = 5e-3
D = 2 * R
RHO = 3985.0
N_SIDE, N_LAYERS = 11, 13
SPACING = 1.1 * D
L = N_SIDE * SPACING
H_SAMPLE = D / 20.3  # sampling grid spacing


def _pour(device, seed=3):
    b = ModelBuilder(gravity=(0.0, 0.0, -G))
    m = b.add_material(Material("pellet_soft", RHO, 1e7, 0.25))
    wall = b.add_material(Material("wall", RHO, 1e7, 0.25, rigid=True))
    inter = Interaction(sliding=0.5, rolling=0.0, restitution=0.3)
    b.set_interaction(m, m, inter)
    b.set_interaction(m, wall, inter)
    w = b.add_world()
    rng = np.random.default_rng(seed)
    i, j, k = np.meshgrid(np.arange(N_SIDE), np.arange(N_SIDE), np.arange(N_LAYERS), indexing="ij")
    pos = np.column_stack([(i.ravel() + 0.5) * SPACING, (j.ravel() + 0.5) * SPACING, 1.1 * R + k.ravel() * SPACING])
    pos += rng.uniform(-0.04 * R, 0.04 * R, pos.shape)
    n = len(pos)
    b.add_spheres(w, pos, R, m, velocities=rng.normal(0.0, 0.05, (n, 3)))
    b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), wall)
    b.add_plane(w, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), wall)
    b.add_plane(w, (L, 0.0, 0.0), (-1.0, 0.0, 0.0), wall)
    b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), wall)
    b.add_plane(w, (0.0, L, 0.0), (0.0, -1.0, 0.0), wall)
    sim = Simulation(*b.finalize(device))
    mass = RHO * 4.0 / 3.0 * math.pi * R**3
    ke = math.inf
    while sim.state.step < 30_000:
        sim.advance(200)
        ke = kinetic_energy(sim.model, sim.state) / (n * mass * G * R)
        if sim.state.step >= 2000 and ke < 1e-4:
            break
    return sim, ke


def solid_fraction(centres, lo, hi, h):
    """Fraction of a regular grid of points (spacing h, cell centres) in the box [lo, hi]
    that lies inside at least one sphere of radius R."""
    axes = [np.arange(a + h / 2, b, h) for a, b in zip(lo, hi)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    dist, _ = cKDTree(centres).query(pts, distance_upper_bound=2 * R)
    return float(np.mean(dist < R)), len(pts)


def test_solid_fraction_sampler_on_a_simple_cubic_lattice():
    """The sampler against a closed form: a simple cubic lattice of touching spheres
    has solid fraction pi / 6 = 0.5236 in any box made of whole unit cells (3e-3)."""
    g = np.arange(-1, 7) * D
    centres = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    for off in (0.0, 0.37 * D):
        phi, _ = solid_fraction(centres, (off,) * 3, (off + 3 * D,) * 3, H_SAMPLE)
        assert abs(phi - math.pi / 6) < 3e-3, (off, phi)


def test_poured_spheres_settle_to_random_packing_fraction(device):
    """Poured monodisperse spheres (mu_s = 0.5, no rolling friction) reach a static
    random packing with solid fraction in [0.55, 0.64] away from the walls (random loose
    packing with friction ~0.55-0.60 up to random close packing 0.64)."""
    sim, ke = _pour(device)
    assert ke < 1e-4, f"not settled after {sim.state.step} steps: KE = {ke:g} m g R per sphere"
    x = sim.state.positions()
    assert np.all(sim.state.active())
    assert np.all((x[:, :2] > R * 0.9) & (x[:, :2] < L - 0.9 * R)) and np.all(x[:, 2] > 0.9 * R)
    z_top = float(np.percentile(x[:, 2], 99))
    lo = (3 * D, 3 * D, 2 * D)
    hi = (L - 3 * D, L - 3 * D, z_top - 2 * D)
    assert hi[2] - lo[2] > 4 * D  # a deep enough bed
    phi, n_pts = solid_fraction(x, lo, hi, H_SAMPLE)
    _report(f"packing: {len(x)} spheres settled after {sim.state.step} steps (KE {ke:.2e} m g R), "
          f"bed top {z_top / D:.2f} D, interior box {np.subtract(hi, lo) / D} D, {n_pts} points: phi = {phi:.4f}")
    assert 0.55 <= phi <= 0.64, phi
