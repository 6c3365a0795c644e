"""Feature tests of dem.builder.ModelBuilder and dem.materials: validation messages name the
parameter and its range, clump mass properties pass through, waiting bodies are
inserted and removed during a run."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from dem.builder import ModelBuilder
from dem.clump import clump_mass_properties, sinter_template
from dem.materials import Interaction, Material
from dem.simulation import Simulation
from dem.solver import SolverOptions

G = 9.81


def _builder():
    b = ModelBuilder()
    a = b.add_material(Material("pellet", 3985.0, 1e8, 0.25))
    c = b.add_material(Material("steel", 7800.0, 1e8, 0.25))
    return b, a, c


# ---------------------------------------------------------------------------- materials, interactions
@pytest.mark.parametrize("kwargs,pattern", [
    (dict(sliding=-0.1, rolling=0.1, restitution=0.5), r"sliding friction = -0\.1 is not allowed; it must be >= 0"),
    (dict(sliding=0.5, rolling=-0.2, restitution=0.5), r"rolling friction = -0\.2 is not allowed; it must be >= 0"),
    (dict(sliding=0.5, rolling=0.1, restitution=0.0), r"restitution = 0 is not allowed; it must lie in \(0, 1\]"),
    (dict(sliding=0.5, rolling=0.1, restitution=1.2), r"restitution = 1\.2 is not allowed; it must lie in \(0, 1\]"),
    (dict(sliding=0.5, rolling=0.1, restitution=float("nan")), r"restitution = nan is not finite"),
], ids=["sliding<0", "rolling<0", "e=0", "e>1", "e=nan"])
def test_interaction_validation(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        Interaction(**kwargs)


def test_interaction_limits_are_accepted():
    assert Interaction(0.0, 0.0, 1.0).beta == 0.0
    assert Interaction(0.5, 0.1, 0.5).beta == pytest.approx(math.log(0.5) / math.sqrt(math.log(0.5) ** 2 + math.pi**2))


@pytest.mark.parametrize("kwargs,pattern", [
    (dict(shear_modulus=0.0), r"material 'm': shear_modulus = 0 is not allowed; it must be > 0"),
    (dict(shear_modulus=-1e8), r"material 'm': shear_modulus = -1e\+08 is not allowed; it must be > 0"),
    (dict(poisson=0.5), r"material 'm': poisson = 0\.5 is not allowed; it must lie in \(-1, 0\.5\)"),
    (dict(poisson=-1.0), r"material 'm': poisson = -1 is not allowed; it must lie in \(-1, 0\.5\)"),
    (dict(poisson=0.7), r"material 'm': poisson = 0\.7 is not allowed; it must lie in \(-1, 0\.5\)"),
    (dict(density=0.0), r"material 'm': density = 0 is not allowed; it must be > 0"),
], ids=["G=0", "G<0", "nu=0.5", "nu=-1", "nu>0.5", "rho=0"])
def test_material_validation(kwargs, pattern):
    args = dict(name="m", density=2500.0, shear_modulus=1e8, poisson=0.25)
    args.update(kwargs)
    with pytest.raises(ValueError, match=pattern):
        Material(**args)


def test_material_limits_are_accepted():
    assert Material("m", 1.0, 1.0, 0.49).youngs_modulus == pytest.approx(2.98)
    assert Material("m", 1.0, 1.0, -0.99).youngs_modulus == pytest.approx(0.02)


def test_duplicate_names_are_rejected():
    b, a, _ = _builder()
    with pytest.raises(ValueError, match="material name 'steel' is already used"):
        b.add_material(Material("steel", 1000.0, 1e9, 0.3))
    off, rad = sinter_template()
    b.add_template("sinter", off, rad)
    with pytest.raises(ValueError, match="template name 'sinter' is already used"):
        b.add_template("sinter", off, rad)
    assert len(b.materials) == 2 and len(b.templates) == 1


# ---------------------------------------------------------------------------- particles
def test_sphere_radius_must_be_positive():
    b, a, _ = _builder()
    w = b.add_world()
    with pytest.raises(ValueError, match=r"radii contains 0; every value must be finite and > 0"):
        b.add_sphere(w, (0.0, 0.0, 0.0), 0.0, a)
    with pytest.raises(ValueError, match=r"radii contains -0\.001; every value must be finite and > 0"):
        b.add_spheres(w, [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], [0.002, -0.001], a)
    with pytest.raises(ValueError, match=r"scales contains 0; every value must be finite and > 0"):
        b.add_clumps(w, b.add_template("t", *sinter_template()), [[0.0, 0.0, 0.0]], 0.0, a)
    assert b.n_bodies == 0


def test_unknown_ids_are_rejected():
    b, a, c = _builder()
    w = b.add_world()
    with pytest.raises(ValueError, match=r"material = 2 is not a material id; allowed ids are 0\.\.1"):
        b.add_sphere(w, (0.0, 0.0, 0.0), 0.01, 2)
    with pytest.raises(ValueError, match=r"material = -1 is not a material id"):
        b.set_interaction(a, -1, Interaction(0.5, 0.1, 0.5))
    with pytest.raises(ValueError, match=r"material = 5 is not a material id"):
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 5)
    with pytest.raises(ValueError, match=r"world = 1 is not a world id; allowed ids are 0\.\.0"):
        b.add_sphere(1, (0.0, 0.0, 0.0), 0.01, a)
    with pytest.raises(ValueError, match=r"template = 0 is not a template id"):
        b.add_clumps(w, 0, [[0.0, 0.0, 0.0]], 1.0, a)
    with pytest.raises(ValueError, match=r"material 'glass' is not defined; defined materials: \['pellet', 'steel'\]"):
        b.material_id("glass")


def test_missing_interaction_names_both_materials(device):
    """World 0 uses pellet-pellet (set); world 1 puts a pellet on a steel plane, and
    pellet-steel is set only for world 0: finalize names the pair and world 1."""
    b, a, c = _builder()
    b.set_interaction(a, a, Interaction(0.5, 0.1, 0.5))
    b.set_interaction(a, c, Interaction(0.5, 0.1, 0.5), world=b.add_world())
    w1 = b.add_world()
    b.add_sphere(0, (0.0, 0.0, 0.0), 0.01, a)
    b.add_sphere(w1, (0.0, 0.0, 0.01), 0.01, a)
    b.add_plane(w1, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), c)
    with pytest.raises(ValueError, match=r"no interaction is set for materials 'pellet' and 'steel' \(world 1\)"):
        b.finalize(device)
    b.set_interaction(a, c, Interaction(0.3, 0.1, 0.5), world=w1)
    model, _ = b.finalize(device)
    mu = model.interaction_host["mu_s"]
    assert mu[1, a, c] == mu[1, c, a] == 0.3 and mu[1, a, a] == mu[0, a, a] == 0.5  # world override, global


def test_model_needs_a_world(device):
    b, _, _ = _builder()
    with pytest.raises(ValueError, match="the model has no world; call add_world first"):
        b.finalize(device)


# ---------------------------------------------------------------------------- clumps
def _two_sphere_reference(r, d):
    """Union of two spheres of radius r with centres at z = +-d/2 (density 1): exact volume
    and principal moments (axial, transverse) about the centre, by quadrature of discs."""
    def a2(z):
        return max(max(r * r - (z - zc) ** 2, 0.0) for zc in (-d / 2, d / 2))

    lo, hi = -d / 2 - r, d / 2 + r
    vol = quad(lambda z: math.pi * a2(z), lo, hi, points=[0.0])[0]
    axial = quad(lambda z: math.pi * a2(z) ** 2 / 2, lo, hi, points=[0.0])[0]
    trans = quad(lambda z: math.pi * (a2(z) ** 2 / 4 + a2(z) * z * z), lo, hi, points=[0.0])[0]
    lens = math.pi * (4 * r + d) * (2 * r - d) ** 2 / 12
    assert vol == pytest.approx(2 * 4 / 3 * math.pi * r**3 - lens, rel=1e-10)
    return vol, np.array([axial, trans, trans])


def test_clump_mass_and_inertia_pass_through(device):
    """Clumps of a two-sphere template (r = 1, d = 1, tilted input frame) at scales s:
    body mass = density * union volume * s^3 and principal inertia = density * I_unit * s^5,
    against the exact union; member radii and offsets scale with s."""
    rho = 3985.0
    b, a, _ = _builder()
    b.set_interaction(a, a, Interaction(0.5, 0.1, 0.5))
    axis = np.array([1.0, 2.0, 2.0]) / 3.0  # the line of centres, not along a coordinate axis
    centre = np.array([0.3, -0.2, 0.1])
    t = b.add_template("pair", [centre - 0.5 * axis, centre + 0.5 * axis], [1.0, 1.0])
    w = b.add_world()
    scales = np.array([0.002, 0.005, 0.011])
    ids = b.add_clumps(w, t, [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]], scales, a)
    model, state = b.finalize(device)
    vol, inertia_unit = _two_sphere_reference(1.0, 1.0)
    mass = model.host["body_mass"][ids]
    inertia = model.host["body_inertia"][ids]
    np.testing.assert_allclose(mass, rho * vol * scales**3, rtol=1e-3)
    np.testing.assert_allclose(np.sort(inertia, axis=1), rho * np.sort(inertia_unit) * scales[:, None] ** 5, rtol=2e-3)
    mp = clump_mass_properties([centre - 0.5 * axis, centre + 0.5 * axis], [1.0, 1.0], rho)
    np.testing.assert_allclose(mass, mp.mass * scales**3, rtol=1e-12)
    np.testing.assert_allclose(inertia, mp.inertia_principal[None, :] * scales[:, None] ** 5, rtol=1e-12)
    r = model.host["sphere_radius"].reshape(3, 2)
    np.testing.assert_allclose(r, np.repeat(scales[:, None], 2, axis=1), rtol=1e-15)
    xs = state.sphere_positions().reshape(3, 2, 3) - state.positions()[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(xs[:, 0] - xs[:, 1], axis=1), scales, rtol=1e-12)
    # identity orientation keeps the template's input frame: the members lie along `axis`
    for k in range(3):
        sep = (xs[k, 1] - xs[k, 0]) / scales[k]
        assert abs(abs(np.dot(sep, axis)) - 1.0) < 1e-12
    assert model.host["body_sphere_count"].tolist() == [2, 2, 2]
    assert model.host["body_template"].tolist() == [t] * 3


# ---------------------------------------------------------------------------- waiting bodies
def test_activate_and_deactivate_waiting_bodies(device):
    """Five spheres built waiting (active=False) next to one active sphere: they neither move
    nor interact while waiting (one overlaps the active sphere); activated at t_a they fall
    freely, z = z_a - g dt^2 n (n + 1) / 2 after n steps (symplectic Euler; g t^2 / 2 to
    first order); deactivated ones stop where they are."""
    b, a, _ = _builder()
    b.set_interaction(a, a, Interaction(0.5, 0.1, 0.5))
    w = b.add_world()
    active = b.add_sphere(w, (0.0, 0.0, 0.0), 0.005, a, velocity=(0.1, 0.0, 0.0))
    waiting = b.add_spheres(w, [[0.004, 0.0, 0.0]] + [[0.05 * k, 0.0, 0.0] for k in range(1, 5)], 0.005, a,
                            active=False)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=2e-5))
    assert sim.state.active().tolist() == [True] + [False] * 5
    sim.advance(100)
    dt = sim.dt
    x = sim.state.positions()
    assert sim.state.active().sum() == 1
    # the active sphere flew freely through the waiting one: x = 0.1 * t, z = -g dt^2 n (n + 1) / 2
    assert x[active, 0] == pytest.approx(0.1 * 100 * dt, rel=1e-12)
    assert x[active, 2] == pytest.approx(-G * dt * dt * 100 * 101 / 2, rel=1e-12)
    np.testing.assert_array_equal(x[waiting], sim.model.host["body_x"][waiting])  # waiting ones stayed put

    start = np.array([[0.05 * k, 0.2, 1.0] for k in range(1, 4)])
    ins = waiting[1:4]
    sim.activate(ins, start, velocities=np.zeros((3, 3)))
    assert sim.state.active().sum() == 4
    n = 500
    sim.advance(n)
    z = sim.state.positions()[ins, 2]
    np.testing.assert_allclose(z, 1.0 - G * dt * dt * n * (n + 1) / 2, rtol=0, atol=1e-12)
    t = n * dt
    np.testing.assert_allclose(z, 1.0 - G * t * t / 2, rtol=0, atol=G * t * dt)
    np.testing.assert_array_equal(sim.state.positions()[ins, :2], start[:, :2])

    sim.deactivate(ins[:2])
    frozen = sim.state.positions()[ins[:2]].copy()
    assert sim.state.active().sum() == 2
    sim.advance(50)
    np.testing.assert_array_equal(sim.state.positions()[ins[:2]], frozen)
    assert sim.state.positions()[ins[2], 2] < z[2]  # the one still active keeps falling
    with pytest.raises(ValueError, match=r"body id 9 is out of range 0\.\.5"):
        sim.activate([9], [[0.0, 0.0, 0.0]])
