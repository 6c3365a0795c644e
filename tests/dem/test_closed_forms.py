"""Closed-form checks of design/verification.md ("Further closed-form checks").

Free fall and projectile, the Rayleigh time step, slide/stick on an incline (sphere
and clump), rolling-friction deceleration, the torque-free clump, and energy
non-increase of a dissipative system. (Clump mass properties against independent
integration are in test_clump.py.) Sweeps run as worlds of one model.
"""

import logging
import math

import numpy as np
import pytest

from dem.builder import ModelBuilder, quat_to_matrix
from dem.diagnostics import kinetic_energy, potential_energy
from dem.materials import Interaction, Material
from dem.simulation import Simulation
from dem.solver import SolverOptions
from dem.timestep import rayleigh_time

_log = logging.getLogger(__name__)


def _report(*parts):
    """Measured values for the log (shown with pytest --log-level=INFO)."""
    _log.info(" ".join(str(p) for p in parts))


G = 9.81
# the paper's pellet: R 5 mm, rho 3985 kg/m3, G 1e8 Pa, nu 0.25
PELLET = dict(density=3985.0, shear_modulus=1e8, poisson=0.25)
R_PELLET = 5e-3


def pellet(name="pellet", rigid=False):
    return Material(name, rigid=rigid, **PELLET)


def quat_about_y(angle):
    """Unit quaternion (x, y, z, w) of a rotation by ``angle`` about +y."""
    return np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])


# ---------------------------------------------------------------------------- free flight
@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_free_fall_and_projectile_match_integrator_order(device, integrator):
    """Free flight under gravity g from x0 with velocity v0, n steps of dt (t = n dt).

    Exact: x(t) = x0 + v0 t + g t^2 / 2, v(t) = v0 + g t.
    Symplectic Euler (v_{k+1} = v_k + g dt, x_{k+1} = x_k + v_{k+1} dt) sums to
    x_n = x0 + v0 t + g dt^2 n (n + 1) / 2 = exact + g t dt / 2: first order, with this
    exact error; velocity exact. Velocity Verlet is exact for a constant force (error
    round-off only). Worlds: a free fall (v0 = 0) and two projectiles.
    """
    g = np.array([0.0, 0.0, -G])
    v0s = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 4.0], [-1.0, 2.0, 10.0]])
    b = ModelBuilder(gravity=tuple(g))
    m = b.add_material(pellet())
    b.set_interaction(m, m, Interaction(0.5, 0.0, 0.5))
    x0 = np.array([0.0, 0.0, 1.0])
    for v0 in v0s:
        w = b.add_world()
        b.add_sphere(w, tuple(x0), R_PELLET, m, velocity=tuple(v0))
    dt, n = 1e-3, 500
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True, integrator=integrator))
    sim.advance(n)
    t = n * dt
    exact_x = x0 + v0s * t + 0.5 * g * t * t
    exact_v = v0s + g * t
    x, v = sim.state.positions(), sim.state.velocities()
    assert np.allclose(v, exact_v, rtol=0, atol=1e-12)
    if integrator == "euler":
        assert np.allclose(x - exact_x, 0.5 * g * t * dt, rtol=0, atol=1e-12), x - exact_x
    else:
        assert np.allclose(x, exact_x, rtol=0, atol=1e-12), x - exact_x


# ---------------------------------------------------------------------------- Rayleigh
def test_rayleigh_time_step_of_the_paper_pellet(device):
    """T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766): for the pellet (R 5 mm, rho 3985,
    G 1e8, nu 0.25) pi 5e-3 sqrt(3.985e-5) / 0.917375 = 108.09 us. The model uses the
    smallest sphere present, clump members included (a clump of two spheres of radius
    3 mm: T_R scales with R, 0.6 T_R(5 mm)); the default dt is 0.2 T_R; a dt above
    0.4 T_R is refused unless forced."""
    expected = math.pi * 5e-3 * math.sqrt(3985.0 / 1e8) / (0.1631 * 0.25 + 0.8766)
    assert abs(expected - 108.09e-6) < 0.01e-6
    assert rayleigh_time(5e-3, 3985.0, 1e8, 0.25) == pytest.approx(expected, rel=1e-12)

    b = ModelBuilder()
    m = b.add_material(pellet())
    b.set_interaction(m, m, Interaction(0.5, 0.0, 0.5))
    w = b.add_world()
    b.add_sphere(w, (0.0, 0.0, 0.0), R_PELLET, m)
    model, state = b.finalize(device)
    assert model.rayleigh_time() == pytest.approx(expected, rel=1e-12)
    assert Simulation(model, state).dt == pytest.approx(0.2 * expected, rel=1e-12)
    with pytest.raises(ValueError, match="0.4 T_R"):
        Simulation(model, state, SolverOptions(dt=0.41 * expected))
    assert Simulation(model, state, SolverOptions(dt=0.41 * expected, force_dt=True)).dt == 0.41 * expected

    b2 = ModelBuilder()
    m = b2.add_material(pellet())
    b2.set_interaction(m, m, Interaction(0.5, 0.0, 0.5))
    w = b2.add_world()
    b2.add_sphere(w, (0.0, 0.0, 0.0), R_PELLET, m)
    tpl = b2.add_template("pair", [(-0.5, 0.0, 0.0), (0.5, 0.0, 0.0)], [1.0, 1.0])
    b2.add_clumps(w, tpl, [(0.1, 0.0, 0.0)], 3e-3, m)
    model2, _ = b2.finalize(device)
    assert model2.rayleigh_time() == pytest.approx(0.6 * expected, rel=1e-12)


# ---------------------------------------------------------------------------- incline
MU_INCLINE = 0.3
T1_INCLINE, T2_INCLINE = 0.04, 0.08


def _incline_run(device, angles, add_body):
    """One world per incline angle: a rigid plane through the origin with normal
    n = (sin a, 0, cos a), gravity -z. ``add_body(b, world, material, n, angle)`` puts
    the body at rest touching the plane. Returns the down-slope velocity of the body
    at T1 and T2 (per world) and the dt."""
    b = ModelBuilder(gravity=(0.0, 0.0, -G))
    m = b.add_material(pellet())
    rigid = b.add_material(pellet("rigid", rigid=True))
    inter = Interaction(MU_INCLINE, 1.0, 0.5)  # rolling friction 1.0 > tan(angle): a sphere cannot roll
    b.set_interaction(m, m, inter)
    b.set_interaction(m, rigid, inter)
    slopes = []
    for a in angles:
        w = b.add_world()
        n = np.array([math.sin(a), 0.0, math.cos(a)])
        b.add_plane(w, (0.0, 0.0, 0.0), tuple(n), rigid)
        add_body(b, w, m, n, a)
        slopes.append(np.array([math.cos(a), 0.0, -math.sin(a)]))
    sim = Simulation(*b.finalize(device))
    slopes = np.array(slopes)
    sim.advance(int(round(T1_INCLINE / sim.dt)))
    t1 = sim.time
    v1 = np.einsum("ij,ij->i", sim.state.velocities(), slopes)
    sim.advance(int(round((T2_INCLINE - T1_INCLINE) / sim.dt)))
    t2 = sim.time
    v2 = np.einsum("ij,ij->i", sim.state.velocities(), slopes)
    return v1, v2, t2 - t1


def _check_incline(v1, v2, dt_span, angles):
    """Slide iff tan a > mu_s: sliding accelerates at g (sin a - mu_s cos a); sticking stays at rest."""
    stick, slide = angles
    a_expected = G * (math.sin(slide) - MU_INCLINE * math.cos(slide))
    a_measured = (v2[1] - v1[1]) / dt_span
    _report("incline: stick velocities", v1[0], v2[0], "slide acceleration", a_measured, "expected", a_expected)
    assert abs(a_measured / a_expected - 1) < 0.02, (a_measured, a_expected)
    assert abs(v2[0]) < 1e-4 and abs(v1[0]) < 1e-4, (v1[0], v2[0])


def test_sphere_on_incline_slides_iff_tan_exceeds_mu(device):
    """A pellet at rest on an incline, mu_s = 0.3 (atan = 16.70 deg), at 14.70 and 18.70 deg.

    Rolling friction mu_r = 1 > tan a keeps it from rolling (the friction force f at the
    contact needs a torque f R <= mu_r R N to be balanced). Static friction can hold
    f = m g sin a iff m g sin a <= mu_s m g cos a, i.e. tan a <= mu_s: then the sphere
    stays at rest; otherwise it slides with a = g (sin a - mu_s cos a) (measured from the
    down-slope velocity between 0.04 s and 0.08 s, 2 %).
    """
    crit = math.atan(MU_INCLINE)
    angles = (crit - math.radians(2.0), crit + math.radians(2.0))

    def sphere(b, w, m, n, a):
        b.add_sphere(w, tuple(R_PELLET * n), R_PELLET, m)

    _check_incline(*_incline_run(device, angles, sphere), angles)


def test_clump_on_incline_slides_iff_tan_exceeds_mu(device):
    """A flat three-sphere clump (members of radius R touching in an equilateral triangle,
    all three resting on the incline) at rest, mu_s = 0.3, at atan(mu_s) -+ 2 deg.

    The clump cannot roll; it would tip only beyond atan(inradius / R) = atan(1/sqrt 3)
    = 30 deg. Contact normal forces sum to m g cos a, friction can reach mu_s m g cos a:
    at rest iff tan a <= mu_s, else sliding with a = g (sin a - mu_s cos a).
    """
    crit = math.atan(MU_INCLINE)
    angles = (crit - math.radians(2.0), crit + math.radians(2.0))
    d = 2.0  # member spacing at unit scale (radius 1)
    offsets = [(d / math.sqrt(3) * math.cos(p), d / math.sqrt(3) * math.sin(p), 0.0)
               for p in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]

    def clump(b, w, m, n, a):
        tpl = b.add_template(f"triangle{w}", offsets, [1.0, 1.0, 1.0])
        b.add_clumps(w, tpl, [tuple(R_PELLET * n)], R_PELLET, m, orientations=[quat_about_y(a)])

    _check_incline(*_incline_run(device, angles, clump), angles)


# ---------------------------------------------------------------------------- rolling friction
@pytest.mark.parametrize("cap_total", [False, True])
def test_rolling_friction_decelerates_at_five_sevenths_g_mu_r_and_stops(device, cap_total):
    """A pellet rolling without slip on a horizontal rigid plane (v0, omega0 = v0 / R)
    with rolling friction type C, fully mobilised: the resisting torque is
    mu_r R* N = mu_r R m g (R* = R), against the rotation. With the static friction force
    f at the contact (on the sphere, along x):
      m dv/dt = f,  I domega/dt = -R f - mu_r R m g,  dv/dt = R domega/dt (no slip)
    so f (1/m + R^2/I) = -mu_r R^2 g m / I, f = -(5/7) mu_r m g (I = 0.4 m R^2):
      a = -(5/7) g mu_r,
    it stops at t_s = v0 / |a|. Worlds: mu_r = 0.05, 0.1, 0.2 with v0 chosen so that
    t_s = 0.1 s. The deceleration is fitted on [0.2, 0.8] t_s (3 %). The velocity first
    reaches zero slightly before t_s (within [0.9, 1.01] t_s): while the rolling spring
    builds up (the first ~0.4 ms) type C adds the viscous torque -C_r omega, which
    exceeds mu_r R N then and takes up to 4 % of v0. At 1.3 t_s the sphere is at rest
    (|v|, |omega R| < 1 % v0; the elastic rolling spring rocks it back and forth before).
    With ``rolling_cap_total`` the total torque never exceeds mu_r R N, so the sphere
    first stops within [0.99, 1.01] t_s.
    """
    mus = np.array([0.05, 0.1, 0.2])
    t_stop = 0.1
    a = 5.0 / 7.0 * G * mus
    v0 = a * t_stop
    b = ModelBuilder(gravity=(0.0, 0.0, -G))
    m = b.add_material(pellet())
    rigid = b.add_material(pellet("rigid", rigid=True))
    b.set_interaction(m, m, Interaction(0.5, 0.0, 0.5))
    # equilibrium overlap under m g (Hertz): start settled, so the normal force is m g from the start
    mass = PELLET["density"] * 4 / 3 * math.pi * R_PELLET**3
    E = 2 * PELLET["shear_modulus"] * (1 + PELLET["poisson"])
    e_star = E / (1 - PELLET["poisson"] ** 2)
    d_eq = (3 * mass * G / (4 * e_star * math.sqrt(R_PELLET))) ** (2 / 3)
    for mu, v in zip(mus, v0):
        w = b.add_world()
        b.set_interaction(m, rigid, Interaction(0.5, float(mu), 0.5), world=w)
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), rigid)
        b.add_sphere(w, (0.0, 0.0, R_PELLET - d_eq), R_PELLET, m, velocity=(v, 0.0, 0.0),
                     omega=(0.0, v / R_PELLET, 0.0))
    sim = Simulation(*b.finalize(device), SolverOptions(rolling_cap_total=cap_total))
    ts, vs = [], []

    def record(s):
        ts.append(s.time)
        vs.append(s.velocities()[:, 0])

    sim.advance(int(round(1.3 * t_stop / sim.dt)), record)
    ts, vs = np.array(ts), np.array(vs)
    sel = (ts > 0.2 * t_stop) & (ts < 0.8 * t_stop)
    decel = np.array([-np.polyfit(ts[sel], vs[sel, k], 1)[0] for k in range(len(mus))])
    _report("rolling friction: deceleration", decel, "expected", a, "rel", decel / a - 1)
    assert np.all(np.abs(decel / a - 1) < 0.03), (decel, a)
    t_zero = np.array([ts[np.argmax(vs[:, k] <= 0)] for k in range(len(mus))])
    _report("rolling friction: first stop at", t_zero / t_stop, "t_s")
    lo = 0.99 if cap_total else 0.9
    assert np.all(np.any(vs <= 0, axis=0)) and np.all((t_zero > lo * t_stop) & (t_zero < 1.01 * t_stop)), t_zero
    v_end = sim.state.velocities()
    w_end = sim.state.angular_velocities()
    assert np.all(np.abs(v_end[:, 0]) < 0.01 * v0), v_end
    assert np.all(np.abs(w_end[:, 1]) * R_PELLET < 0.01 * v0), w_end


# ---------------------------------------------------------------------------- torque-free clump
@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_torque_free_clump_conserves_energy_and_angular_momentum(device, integrator):
    """A clump of three unequal spheres (three distinct principal moments) spinning
    freely (no gravity, no contacts) for 1e4 steps: the angular momentum L (world frame)
    and the kinetic energy (1/2) omega . L must stay within 1e-4 (relative) of their
    initial values. Worlds: spin about a generic axis, and close to the intermediate
    principal axis (the unstable, tumbling motion, the hardest case). omega dt = 0.01.
    """
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    m = b.add_material(pellet())
    b.set_interaction(m, m, Interaction(0.5, 0.0, 0.5))
    tpl = b.add_template("scalene", [(0.0, 0.0, 0.0), (1.3, 0.0, 0.0), (0.2, 0.9, 0.3)], [1.0, 0.7, 0.5])
    inertia = b.templates[tpl].inertia_unit
    assert np.min(np.diff(np.sort(inertia))) > 0.05 * inertia.max()  # distinct moments
    omega = 10.0
    # principal axes in the world frame = columns of the template's rotation (identity user orientation)
    axes = b.templates[tpl].rotation
    spins = [omega * np.array([0.48, -0.6, 0.64]), omega * (axes[:, 1] * 0.999 + axes[:, 0] * 0.0447)]
    for s in spins:
        w = b.add_world()
        b.add_clumps(w, tpl, [(0.0, 0.0, 0.0)], R_PELLET, m, omegas=[tuple(s)])
    sim = Simulation(*b.finalize(device), SolverOptions(dt=0.01 / omega, force_dt=True, integrator=integrator))
    e0 = kinetic_energy(sim.model, sim.state, per_world=True)
    l0 = sim.state.kin.body_L.numpy().astype(float)
    e_dev = np.zeros(len(spins))
    l_dev = np.zeros(len(spins))
    def body_omega(s):  # angular velocity in the principal (body) frame
        return np.einsum("nji,nj->ni", quat_to_matrix(s.orientations()), s.angular_velocities())

    w_first = body_omega(sim.state)
    min_cos = np.ones(len(spins))

    def record(s):
        w_now = body_omega(s)
        c = np.einsum("ij,ij->i", w_first, w_now) / np.linalg.norm(w_first, axis=1) / np.linalg.norm(w_now, axis=1)
        min_cos[:] = np.minimum(min_cos, c)
        e = kinetic_energy(sim.model, s, per_world=True)
        e_dev[:] = np.maximum(e_dev, np.abs(e / e0 - 1))
        L = s.kin.body_L.numpy().astype(float)
        l_dev[:] = np.maximum(l_dev, np.linalg.norm(L - l0, axis=1) / np.linalg.norm(l0, axis=1))

    for _ in range(100):
        sim.advance(99)
        sim.advance(1, record)
    assert sim.state.step == 10_000
    _report("torque-free clump: max energy deviation", e_dev, "max angular momentum deviation", l_dev)
    assert np.all(e_dev < 1e-4), e_dev
    assert np.all(l_dev < 1e-4), l_dev
    # the motion is not trivial: in the body frame omega moves along its polhode, and near
    # the intermediate axis it flips over (Dzhanibekov): cos(omega_b(t), omega_b(0)) < 0
    _report("torque-free clump: min cos(omega_b(t), omega_b(0))", min_cos)
    assert min_cos[0] < 0.9 and min_cos[1] < -0.9, min_cos


# ---------------------------------------------------------------------------- dissipation
def test_dissipative_system_never_gains_energy(device):
    """Spheres bouncing in a box (five rigid planes) under gravity with e = 0.6,
    mu_s = 0.4: with no external work the mechanical energy KE + PE must not grow.

    During a contact part of the energy is elastic (not in KE + PE), so the check is
    between contact-free states of a world: with symplectic Euler a free-flight step
    changes KE + PE by exactly -(1/2) m g^2 dt^2 <= 0, and a damped, frictional contact
    only dissipates; so the sequence of KE + PE over the contact-free states of each
    world is non-increasing, up to round-off (1e-12 relative). Eight worlds of four
    spheres, random initial velocities and spins.
    """
    rng = np.random.default_rng(7)
    half, n_per = 0.03, 4
    b = ModelBuilder(gravity=(0.0, 0.0, -G))
    m = b.add_material(pellet())
    rigid = b.add_material(pellet("rigid", rigid=True))
    b.set_interaction(m, m, Interaction(0.4, 0.0, 0.6))
    b.set_interaction(m, rigid, Interaction(0.4, 0.0, 0.6))
    planes = [((0, 0, 0), (0, 0, 1)), ((-half, 0, 0), (1, 0, 0)), ((half, 0, 0), (-1, 0, 0)),
              ((0, -half, 0), (0, 1, 0)), ((0, half, 0), (0, -1, 0))]
    n_worlds = 8
    for _ in range(n_worlds):
        w = b.add_world()
        for p, n in planes:
            b.add_plane(w, p, n, rigid)
        pos = np.column_stack([np.linspace(-0.015, 0.015, n_per), rng.uniform(-0.015, 0.015, n_per),
                               rng.uniform(0.01, 0.04, n_per)])
        b.add_spheres(w, pos, R_PELLET, m, velocities=rng.normal(0, 0.5, (n_per, 3)),
                      omegas=rng.normal(0, 50.0, (n_per, 3)))
    sim = Simulation(*b.finalize(device))
    world = sim.model.host["body_world"]
    pl_p = np.array([p for p, _ in planes], float)
    pl_n = np.array([n for _, n in planes], float)

    def contact_free(x):
        gaps = np.einsum("bpj,pj->bp", x[:, None, :] - pl_p[None], pl_n)
        touching_wall = np.any(gaps < R_PELLET, axis=1)
        d = np.linalg.norm(x[:, None] - x[None], axis=2)
        same = world[:, None] == world[None]
        np.fill_diagonal(same, False)
        touching = touching_wall | np.any(same & (d < 2 * R_PELLET), axis=1)
        return ~np.bincount(world, weights=touching, minlength=n_worlds).astype(bool)

    last = np.full(n_worlds, np.inf)
    worst = np.zeros(n_worlds)
    checks = np.zeros(n_worlds, int)
    episodes = np.zeros(n_worlds, int)
    was_free = np.ones(n_worlds, bool)
    e_start = kinetic_energy(sim.model, sim.state, per_world=True) + potential_energy(sim.model, sim.state, per_world=True)

    def record(s):
        free = contact_free(s.positions())
        episodes[:] += was_free & ~free
        was_free[:] = free
        e = kinetic_energy(sim.model, s, per_world=True) + potential_energy(sim.model, s, per_world=True)
        scale = np.abs(e) + 1e-30
        gain = np.where(free & np.isfinite(last), (e - last) / scale, -np.inf)
        worst[:] = np.maximum(worst, gain)
        checks[:] += free & np.isfinite(last)
        last[:] = np.where(free, e, last)

    sim.advance(8000, record)
    _report("dissipation: contact episodes per world", episodes, "contact-free checks", checks,
          "largest relative gain", worst, "E_end / E_start", last / e_start)
    assert np.all(episodes >= 3) and np.all(checks > 1000), (episodes, checks)
    assert np.all(last < 0.99 * e_start)  # energy was actually dissipated
    assert np.all(worst < 1e-12), worst
