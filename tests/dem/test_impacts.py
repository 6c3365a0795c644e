"""Chung & Ooi (2011) particle-impact benchmarks, cases 1-8 of design/verification.md.

Every impact starts a couple of time steps before first contact, without gravity,
with dt = t_c / 200 (t_c the Hertz contact duration; verification.md asks for at
most t_c / 50). A dt above 0.4 T_R is forced where needed: the Rayleigh criterion
concerns wave propagation through packings, while a binary impact is resolved by
the number of steps per contact. Sweeps run as independent worlds of one model,
one impact per world, so one simulation covers the whole sweep (this exercises the
multi-world feature: per-world interactions, worlds never seeing each other).

Notation: plane z = 0 with normal +z; a sphere of radius R, mass m, moment of
inertia I = 0.4 m R^2. Spin about the y axis, omega_y > 0 is the forward roll of a
sphere moving towards +x on the plane (the contact point at -R e_z moves with
v_x - R omega_y). Chung & Ooi draw the same impacts in 2-D with the opposite sign
of the angular velocity (clockwise negative), so their omega' = -omega_y here.

Rigid-body impact theory in gross sliding (used by cases 4-8, derived in full in
each test's docstring): the normal impulse is J_n = m* (1 + e) v_n (v_n the
approach speed), the friction impulse is mu J_n directed against the initial
sliding velocity of the contact point, and sliding persists for the whole impact
as long as the sliding velocity does not reach zero, which the test asserts for
every chosen set-up.

Normal restitution with attraction (default) and clipping: with the attractive
tail allowed, friction acts with mu |F_n| also while F_n < 0, so the friction
impulse is mu * integral |F_n| dt > mu J_n (by 6.7 % for e = 0.5, 0.008 % for
e = 0.98, 0 for e = 1). Rigid-body theory assumes F_n >= 0; the cases with e = 0.5
(6, 7, 8) therefore run with clip_attractive=True, where F_n >= 0 holds and the
rebound ratio is the clipped one (0.550 for e = 0.5, contact-model.md), and a
separate test checks the default mode against the integral of |F_n|.

Coulomb cap: the engine's default (contact-model.md, LIGGGHTS) tests the tangential
spring force alone against mu |F_n|, so the tangential damping acts in full below the
cap and the total friction force exceeds mu |F_n| early in a contact: rigid-body
gross-sliding theory (|F_t| = mu |F_n| throughout) does not hold for it (7-9 % more
friction impulse for e = 0.5, a test shows it). The gross-sliding closed forms of
cases 6-8 therefore run with coulomb_spring_only=False (the cap on spring + damping),
where the theory holds; the default is checked against an independent integration of
the contact model's equations at small oblique impact angles, where the two variants
differ by 5-25 %.
"""

import logging
import math

import numpy as np
from scipy.integrate import solve_ivp

from dem.builder import ModelBuilder
from dem.diagnostics import contact_counts
from dem.materials import Interaction, Material
from dem.simulation import Simulation
from dem.solver import SolverOptions

_log = logging.getLogger(__name__)


def _report(*parts):
    """Measured values for the log (shown with pytest --log-level=INFO)."""
    _log.info(" ".join(str(p) for p in parts))


TOL_HERTZ = 0.01  # peak force, peak overlap, contact duration
TOL_COR = 0.02  # restitution coefficients, velocities, angles
STEPS_PER_CONTACT = 200

# E [Pa], nu, rho [kg/m3] of Chung & Ooi's materials
GLASS = (4.8e10, 0.20, 2800.0)
AL_ALLOY = (7.0e10, 0.30, 2699.0)
AL_OXIDE = (3.8e11, 0.23, 4000.0)
STEEL = (2.08e11, 0.30, 7850.0)


def make_material(name, props, rigid=False):
    """Material from (E, nu, rho); the engine takes the shear modulus G = E / (2 (1 + nu))."""
    E, nu, rho = props
    return Material(name, rho, E / (2.0 * (1.0 + nu)), nu, rigid=rigid)


def e_star(a, b=None):
    """1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b; b=None: rigid partner."""
    c = (1 - a[1] ** 2) / a[0] + (0.0 if b is None else (1 - b[1] ** 2) / b[0])
    return 1.0 / c


def sphere_mass(props, r):
    return props[2] * 4.0 / 3.0 * math.pi * r**3


def hertz(m_star, r_star, es, v):
    """Elastic Hertz impact at approach speed v: (t_c, delta_max, F_max), contact-model.md."""
    tc = 2.868 * (m_star**2 / (r_star * es**2 * v)) ** 0.2
    dmax = (15.0 * m_star * v**2 / (16.0 * math.sqrt(r_star) * es)) ** 0.4
    fmax = 4.0 / 3.0 * es * math.sqrt(r_star) * dmax**1.5
    return tc, dmax, fmax


def rel(measured, expected):
    return abs(measured - expected) / abs(expected)


def advance_through_contact(sim, max_steps, chunk=10):
    """Advance until a contact has been seen and no contact remains (no gravity: free flight after)."""
    seen = False
    done = 0
    while done < max_steps:
        sim.advance(chunk)
        done += chunk
        pc, wc = contact_counts(sim)
        if pc + wc:
            seen = True
        elif seen:
            return done
    raise AssertionError(f"contacts still open after {max_steps} steps")


def rigid_sliding_impact(m1, i1, a1, v1, w1, n, e, mu, m2=math.inf, i2=math.inf, a2=None, v2=None, w2=None):
    """Post-impact velocities of rigid body 1 (and 2) in gross sliding.

    n is the unit normal from body 2 (or the wall) to body 1, a1 / a2 the vectors
    from the centres to the contact point. Relative contact-point velocity
    u = v1 + w1 x a1 - v2 - w2 x a2, approach speed v_n = -u.n, sliding direction
    s = u_t / |u_t|. Impulse on 1: P = J_n n - mu J_n s with J_n = m* (1 + e) v_n,
    1/m* = 1/m1 + 1/m2. Then v1' = v1 + P/m1, w1' = w1 + a1 x P / I1, and body 2
    gets -P. Returns (v1', w1', v2', w2', u_t', s): u_t' . s > 0 means sliding never
    stopped, i.e. the gross-sliding assumption holds.
    """
    zero = np.zeros(3)
    a2 = zero if a2 is None else np.asarray(a2, float)
    v2 = zero if v2 is None else np.asarray(v2, float)
    w2 = zero if w2 is None else np.asarray(w2, float)
    v1, w1, a1, n = (np.asarray(x, float) for x in (v1, w1, a1, n))
    u = v1 + np.cross(w1, a1) - v2 - np.cross(w2, a2)
    vn = -u @ n
    ut = u + vn * n
    s = ut / np.linalg.norm(ut)
    m_star = 1.0 / (1.0 / m1 + 1.0 / m2)
    jn = m_star * (1.0 + e) * vn
    P = jn * n - mu * jn * s
    v1n, w1n = v1 + P / m1, w1 + np.cross(a1, P) / i1
    v2n, w2n = v2 - P / m2, w2 - np.cross(a2, P) / i2
    un = v1n + np.cross(w1n, a1) - v2n - np.cross(w2n, a2)
    return v1n, w1n, v2n, w2n, un - (un @ n) * n, s


def damped_hertz_impulses(e, clip):
    """Dimensionless damped-Hertz impact (E* = R* = m* = v = 1): (rebound ratio,
    integral F_n dt, integral |F_n| dt) until the overlap returns to zero. The ratios
    do not depend on the scales (the equation is scale-free in these units)."""
    beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)

    def force(d, ddot):
        d = max(d, 0.0)
        f = 4.0 / 3.0 * d**1.5 - 2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(2.0 * math.sqrt(d)) * ddot
        return max(f, 0.0) if clip else f

    def rhs(t, y):
        f = force(y[0], y[1])
        return [y[1], -f, f, abs(f)]

    def ended(t, y):
        return y[0] if t > 1e-6 else 1.0

    ended.terminal, ended.direction = True, -1
    sol = solve_ivp(rhs, [0.0, 50.0], [0.0, 1.0, 0.0, 0.0], events=ended, rtol=1e-10, atol=1e-12, max_step=0.01)
    y = sol.y_events[0][0]
    return -y[1], y[2], y[3]


# ---------------------------------------------------------------------------- case 1
def test_case1_two_glass_spheres_elastic_normal_impact(device):
    """Case 1: two glass spheres (R = 10 mm) at +-10 m/s, e = 1.

    Hertz: with v = 20 m/s relative, E* = E / (2 (1 - nu^2)), R* = R/2, m* = m/2,
    t_c = 2.868 (m*^2/(R* E*^2 v))^(1/5), delta_max = (15 m* v^2/(16 sqrt(R*) E*))^(2/5),
    F_max = (4/3) E* sqrt(R*) delta_max^(3/2); Chung & Ooi: 274.1 um, 10.70 kN, 40.34 us.
    The force is measured independently of the force law as m dv/dt (symplectic Euler:
    v_{n+1} - v_n = F_n dt / m exactly); with e = 1 both spheres rebound at 10 m/s.
    """
    R, v0 = 0.01, 10.0
    m = sphere_mass(GLASS, R)
    tc, dmax, fmax = hertz(m / 2, R / 2, e_star(GLASS, GLASS), 2 * v0)
    for got, table in ((dmax, 274.1e-6), (fmax, 10.70e3), (tc, 40.34e-6)):
        assert rel(got, table) < 2e-3  # the closed form reproduces the paper's numbers
    dt = tc / STEPS_PER_CONTACT
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    g = b.add_material(make_material("glass", GLASS))
    b.set_interaction(g, g, Interaction(sliding=0.0, rolling=0.0, restitution=1.0))
    w = b.add_world()
    gap = 2.5 * v0 * dt
    b.add_sphere(w, (-R - gap, 0.0, 0.0), R, g, velocity=(v0, 0.0, 0.0))
    b.add_sphere(w, (R + gap, 0.0, 0.0), R, g, velocity=(-v0, 0.0, 0.0))
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True))
    t, overlap, vel = [0.0], [2 * R - 2 * (R + gap)], [v0]

    def record(s):
        x = s.positions()
        t.append(s.time)
        overlap.append(2 * R - (x[1, 0] - x[0, 0]))
        vel.append(s.velocities()[0, 0])

    sim.advance(int(1.3 * STEPS_PER_CONTACT), record)
    t, overlap, vel = map(np.asarray, (t, overlap, vel))
    force = np.abs(np.diff(vel)) * m / dt
    # contact duration from the linearly interpolated zero crossings of the overlap
    k0 = np.argmax(overlap > 0)
    k1 = k0 + np.argmax(overlap[k0:] <= 0)
    t_in = t[k0 - 1] + (t[k0] - t[k0 - 1]) * (-overlap[k0 - 1]) / (overlap[k0] - overlap[k0 - 1])
    t_out = t[k1 - 1] + (t[k1] - t[k1 - 1]) * overlap[k1 - 1] / (overlap[k1 - 1] - overlap[k1])
    assert rel(overlap.max(), dmax) < TOL_HERTZ, (overlap.max(), dmax)
    assert rel(force.max(), fmax) < TOL_HERTZ, (force.max(), fmax)
    assert rel(t_out - t_in, tc) < TOL_HERTZ, (t_out - t_in, tc)
    v = sim.state.velocities()
    assert rel(-v[0, 0], v0) < TOL_COR and rel(v[1, 0], v0) < TOL_COR, v


# ---------------------------------------------------------------------------- case 2
def test_case2_sphere_on_rigid_plane_elastic_normal_impact(device):
    """Case 2: Al-alloy sphere (R = 0.1 m) at 0.2 m/s on a rigid plane, frictionless, e = 1.

    Against a rigid plane E* = E / (1 - nu^2), R* = R, m* = m; the Hertz closed form
    (case 1) gives Chung & Ooi's delta_max 49.72 um, F_max 11.37 kN, t_c 731.7 us. The
    force is read from the wall's reaction (model.wall_force()), the overlap from the
    sphere's height, R - z.
    """
    R, v0 = 0.1, 0.2
    m = sphere_mass(AL_ALLOY, R)
    tc, dmax, fmax = hertz(m, R, e_star(AL_ALLOY), v0)
    for got, table in ((dmax, 49.72e-6), (fmax, 11.37e3), (tc, 731.7e-6)):
        assert rel(got, table) < 2e-3
    dt = tc / STEPS_PER_CONTACT
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    al = b.add_material(make_material("al", AL_ALLOY))
    wall = b.add_material(make_material("rigid", AL_ALLOY, rigid=True))
    b.set_interaction(al, al, Interaction(0.0, 0.0, 1.0))
    b.set_interaction(al, wall, Interaction(0.0, 0.0, 1.0))
    w = b.add_world()
    gap = 2.5 * v0 * dt
    b.add_sphere(w, (0.0, 0.0, R + gap), R, al, velocity=(0.0, 0.0, -v0))
    plane = b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), wall)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True))
    t, overlap, force = [0.0], [-gap], [0.0]

    def record(s):
        t.append(s.time)
        overlap.append(R - s.positions()[0, 2])
        force.append(-sim.model.wall_force()[plane][2])  # the plane is pushed down

    sim.advance(int(1.3 * STEPS_PER_CONTACT), record)
    t, overlap, force = map(np.asarray, (t, overlap, force))
    k0 = np.argmax(overlap > 0)
    k1 = k0 + np.argmax(overlap[k0:] <= 0)
    t_in = t[k0 - 1] + (t[k0] - t[k0 - 1]) * (-overlap[k0 - 1]) / (overlap[k0] - overlap[k0 - 1])
    t_out = t[k1 - 1] + (t[k1] - t[k1 - 1]) * overlap[k1 - 1] / (overlap[k1 - 1] - overlap[k1])
    assert rel(overlap.max(), dmax) < TOL_HERTZ, (overlap.max(), dmax)
    assert rel(force.max(), fmax) < TOL_HERTZ, (force.max(), fmax)
    assert rel(t_out - t_in, tc) < TOL_HERTZ, (t_out - t_in, tc)
    assert rel(sim.state.velocities()[0, 2], v0) < TOL_COR


# ---------------------------------------------------------------------------- case 3
def _case3_model(device, restitutions, clip):
    """One world per restitution: an alumina sphere (R = 2.5 mm) at 3.9 m/s onto an alumina plane."""
    R, v0 = 2.5e-3, 3.9
    m = sphere_mass(AL_OXIDE, R)
    tc, _, _ = hertz(m, R, e_star(AL_OXIDE, AL_OXIDE), v0)
    dt = tc / STEPS_PER_CONTACT
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    al = b.add_material(make_material("alumina", AL_OXIDE))
    gap = 2.5 * v0 * dt
    for e in restitutions:
        w = b.add_world()
        b.set_interaction(al, al, Interaction(0.0, 0.0, float(e)), world=w)
        b.add_sphere(w, (0.0, 0.0, R + gap), R, al, velocity=(0.0, 0.0, -v0))
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), al)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True, clip_attractive=clip))
    advance_through_contact(sim, 20 * STEPS_PER_CONTACT)
    return sim.state.velocities()[:, 2] / v0


def test_case3_restitution_sweep_with_attraction(device):
    """Case 3: normal rebound ratio = e for e in 0.1 ... 0.99 (attraction allowed, the default).

    Hertz + Tsuji damping F = (4/3) E* sqrt(R*) d^1.5 - 2 sqrt(5/6) beta sqrt(S_n m*) d',
    beta = ln e / sqrt(ln^2 e + pi^2): in the units E* = R* = m* = v = 1 the impact
    equation is scale free, and its solution gives the rebound ratio e exactly when the
    force may turn attractive (checked here too by integrating it with scipy). All ten
    restitutions run as ten worlds of one model with per-world interactions.
    """
    es = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.99])
    for e in (0.1, 0.5, 0.99):
        assert abs(damped_hertz_impulses(e, clip=False)[0] - e) < 1e-6
    ratio = _case3_model(device, es, clip=False)
    err = np.abs(ratio - es) / es
    assert np.all(err < TOL_COR), dict(zip(es, ratio))


def test_case3_restitution_with_clipping(device):
    """Case 3 with clip_attractive=True: F_n >= 0 ends the force early, the sphere
    keeps more energy: contact-model.md gives e_out 0.550 for e = 0.5 and 0.325 for
    e = 0.2; the scale-free damped-Hertz equation integrated with scipy gives the same
    (0.5503, 0.3249) and, for the others, e_out(0.1) = 0.2527, e_out(0.9) = 0.9020."""
    es = np.array([0.1, 0.2, 0.5, 0.9])
    expected = np.array([damped_hertz_impulses(e, clip=True)[0] for e in es])
    assert abs(expected[1] - 0.325) < 1e-3 and abs(expected[2] - 0.550) < 1e-3
    ratio = _case3_model(device, es, clip=True)
    err = np.abs(ratio - expected) / expected
    assert np.all(err < TOL_COR), dict(zip(es, ratio))


# ---------------------------------------------------------------------------- case 4
CASE4_E, CASE4_MU, CASE4_R, CASE4_V = 0.98, 0.092, 2.5e-3, 3.9


def _case4_sweep(device, angles_deg):
    """One world per incidence angle (from the normal): alumina sphere at 3.9 m/s onto an
    alumina plane; returns (v', omega') per world."""
    R, V = CASE4_R, CASE4_V
    m = sphere_mass(AL_OXIDE, R)
    tc, _, _ = hertz(m, R, e_star(AL_OXIDE, AL_OXIDE), V)
    dt = tc / STEPS_PER_CONTACT
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    al = b.add_material(make_material("alumina", AL_OXIDE))
    for th in np.radians(angles_deg):
        w = b.add_world()
        b.set_interaction(al, al, Interaction(CASE4_MU, 0.0, CASE4_E), world=w)
        vn = V * math.cos(th)
        b.add_sphere(w, (0.0, 0.0, R + 2.5 * vn * dt), R, al, velocity=(V * math.sin(th), 0.0, -vn))
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), al)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True))
    advance_through_contact(sim, 20 * STEPS_PER_CONTACT)
    return sim.state.velocities(), sim.state.angular_velocities()


def test_case4_oblique_impact_gross_sliding(device):
    """Case 4: oblique impact at 3.9 m/s, e = 0.98, mu = 0.092, angles 35 ... 85 deg.

    Rigid-body theory: v = (V sin th, 0, -V cos th), v_n = V cos th. The normal impulse is
    J_n = m (1 + e) v_n; while the contact point slides (towards +x, speed
    u = v_x - R omega_y) the friction impulse is -mu J_n e_x, acting at -R e_z:
      v_x' = v_x - mu (1 + e) v_n                      -> e_t = v_x'/v_x = 1 - mu (1 + e) / tan th
      I omega_y' = (-R e_z) x (-mu J_n e_x) . e_y = R mu J_n
                                                       -> omega_y' = (5/2) mu (1 + e) V cos th / R
    (Chung & Ooi's omega' = -omega_y). The sliding speed drops by
    mu (1 + e) v_n (1 + m R^2 / I) = 3.5 mu (1 + e) v_n, so sliding lasts through the
    impact iff tan th > 3.5 mu (1 + e), th > 32.5 deg. Chung & Ooi at 50 deg: e_t 0.847,
    omega' -457 rad/s. The normal rebound ratio stays e.
    """
    e, mu, R, V = CASE4_E, CASE4_MU, CASE4_R, CASE4_V
    angles = np.array([35.0, 40.0, 45.0, 50.0, 60.0, 70.0, 80.0, 85.0])
    th = np.radians(angles)
    assert np.all(np.tan(th) > 3.5 * mu * (1 + e))  # gross sliding throughout
    v, w = _case4_sweep(device, angles)
    et = v[:, 0] / (V * np.sin(th))
    et_theory = 1 - mu * (1 + e) / np.tan(th)
    w_theory = 2.5 * mu * (1 + e) * V * np.cos(th) / R
    k50 = list(angles).index(50.0)
    assert abs(et_theory[k50] - 0.847) < 5e-4 and abs(w_theory[k50] - 457) < 0.5
    _report("case 4: angle, e_t, e_t theory, omega', omega' theory:",
          np.column_stack([angles, et, et_theory, w[:, 1], w_theory]).round(5).tolist())
    assert np.all(np.abs(et / et_theory - 1) < TOL_COR), et
    assert np.all(np.abs(w[:, 1] / w_theory - 1) < TOL_COR), w[:, 1]
    assert np.all(np.abs(v[:, 2] / (V * np.cos(th)) / e - 1) < TOL_COR)
    assert np.all(np.abs(v[:, 1]) + np.abs(w[:, 0]) + np.abs(w[:, 2]) < 1e-9 * V)  # stays in the x-z plane


def test_case4_oblique_impact_all_angles_within_coulomb_bounds(device):
    """Case 4 at 5 ... 30 deg (sticking / micro-slip, no closed form for an elastic
    sphere) and above: whatever the regime, the normal rebound ratio is e, the friction
    impulse cannot exceed mu J_n, so 1 - mu (1 + e)/tan th <= e_t and
    0 <= omega_y' <= (5/2) mu (1 + e) V cos th / R, and it cannot reverse the tangential
    velocity beyond the elastic limit e_t >= -1 (energy)."""
    e, mu, R, V = CASE4_E, CASE4_MU, CASE4_R, CASE4_V
    angles = np.array([5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 50.0, 85.0])
    th = np.radians(angles)
    v, w = _case4_sweep(device, angles)
    et = v[:, 0] / (V * np.sin(th))
    slack = 1e-3
    assert np.all(np.abs(v[:, 2] / (V * np.cos(th)) / e - 1) < TOL_COR)
    assert np.all(et >= 1 - mu * (1 + e) / np.tan(th) - slack) and np.all(et >= -1 - slack), et
    assert np.all(et <= 1 + slack), et
    w_max = 2.5 * mu * (1 + e) * V * np.cos(th) / R
    assert np.all(w[:, 1] >= -slack * w_max) and np.all(w[:, 1] <= w_max * (1 + slack)), w[:, 1]


# ---------------------------------------------------------------------------- case 5
def _case5_sweep(device, psi1):
    """Steel sphere, R = 10 um, v_n = 5 m/s, tangential speeds v_t = psi1 mu (1 + e) v_n / 2."""
    R, vn, e, mu = 1e-5, 5.0, 1.0, 0.3
    m = sphere_mass(STEEL, R)
    tc, _, _ = hertz(m, R, e_star(STEEL, STEEL), vn)
    dt = tc / STEPS_PER_CONTACT
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    st = b.add_material(make_material("steel", STEEL))
    for p in psi1:
        w = b.add_world()
        b.set_interaction(st, st, Interaction(mu, 0.0, e), world=w)
        b.add_sphere(w, (0.0, 0.0, R + 2.5 * vn * dt), R, st, velocity=(p * mu * (1 + e) * vn / 2, 0.0, -vn))
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), st)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True))
    advance_through_contact(sim, 20 * STEPS_PER_CONTACT)
    v, w = sim.state.velocities(), sim.state.angular_velocities()
    psi2 = 2 * (v[:, 0] - R * w[:, 1]) / (mu * (1 + e) * vn)
    return psi2, v[:, 2] / vn


def test_case5_normalised_recoil_angle_sliding_regime(device):
    """Case 5: steel sphere, v_n = 5 m/s, e = 1, mu = 0.3, tangential speed varied.

    Normalised incident and recoil angles (Maw, Barber & Fawcett; Thornton):
    psi1 = 2 u / (mu (1 + e) v_n), psi2 = 2 u' / (mu (1 + e) v_n), with u the tangential
    velocity of the contact point (u = v_x initially: no spin; u' = v_x' - R omega_y').
    Gross sliding: v_x' = v_x - mu (1 + e) v_n and omega_y' = (5/2) mu (1 + e) v_n / R, so
    u' = u - (7/2) mu (1 + e) v_n, i.e. psi2 = psi1 - 7, valid for psi1 > 7.
    """
    psi1 = np.array([9.0, 10.0, 14.0, 20.0, 30.0])
    psi2, en = _case5_sweep(device, psi1)
    _report("case 5: psi1, psi2, psi1 - 7:", np.column_stack([psi1, psi2, psi1 - 7]).round(5).tolist())
    assert np.all(np.abs(psi2 / (psi1 - 7) - 1) < TOL_COR), psi2
    assert np.all(np.abs(en - 1) < TOL_COR)


def test_case5_recoil_angle_within_coulomb_bounds(device):
    """Case 5 for psi1 <= 7 (sticking and micro-slip; the result depends on the tangential
    compliance): the friction impulse is at most mu J_n, so psi1 - 7 <= psi2, and the
    elastic tangential rebound cannot exceed the incident slip, psi2 >= -psi1 and psi2 <= psi1."""
    psi1 = np.array([1.0, 2.0, 4.0, 6.0, 7.0])
    psi2, en = _case5_sweep(device, psi1)
    _report("case 5 (micro-slip): psi1, psi2:", np.column_stack([psi1, psi2]).round(5).tolist())
    slack = 2e-2
    assert np.all(psi2 >= psi1 - 7 - slack) and np.all(psi2 >= -psi1 - slack) and np.all(psi2 <= psi1 + slack), psi2
    assert np.all(np.abs(en - 1) < TOL_COR)


# ---------------------------------------------------------------------------- cases 7 and 8 (no closed-form friction needed)
CASE678_MU, CASE678_E, CASE678_V = 0.4, 0.5, 0.2


def _two_sphere_sweep(device, r1, r2, v1, v2, spins1, spins2, clip):
    """Al-alloy spheres 1 (radius r1, centre at x = -r1 - gap) and 2 (r2, centre at
    x = r2 + gap) with x velocities v1, v2 and spins (3-vectors) per world; the first
    contact is at the origin. Returns final (v, omega) as (W, 2, 3) arrays and the masses."""
    m1, m2 = sphere_mass(AL_ALLOY, r1), sphere_mass(AL_ALLOY, r2)
    m_star = m1 * m2 / (m1 + m2)
    r_star = r1 * r2 / (r1 + r2)
    tc, _, _ = hertz(m_star, r_star, e_star(AL_ALLOY, AL_ALLOY), abs(v1 - v2))
    dt = tc / STEPS_PER_CONTACT
    gap1, gap2 = 2.5 * abs(v1) * dt, 2.5 * abs(v2) * dt
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    al = b.add_material(make_material("al", AL_ALLOY))
    for s1, s2 in zip(spins1, spins2):
        w = b.add_world()
        b.set_interaction(al, al, Interaction(CASE678_MU, 0.0, CASE678_E), world=w)
        b.add_sphere(w, (-r1 - gap1, 0.0, 0.0), r1, al, velocity=(v1, 0.0, 0.0), omega=tuple(s1))
        b.add_sphere(w, (r2 + gap2, 0.0, 0.0), r2, al, velocity=(v2, 0.0, 0.0), omega=tuple(s2))
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True, clip_attractive=clip,
                                                        coulomb_spring_only=False))  # rigid-body theory: |F_t| <= mu |F_n|
    x0, v0, w0 = sim.state.positions(), sim.state.velocities(), sim.state.angular_velocities()
    advance_through_contact(sim, 20 * STEPS_PER_CONTACT)
    n = len(spins1)
    shape = (n, 2, 3)
    return dict(x0=x0.reshape(shape), v0=v0.reshape(shape), w0=w0.reshape(shape),
                x=sim.state.positions().reshape(shape), v=sim.state.velocities().reshape(shape),
                w=sim.state.angular_velocities().reshape(shape), m=np.array([m1, m2]),
                inertia=0.4 * np.array([m1, m2]) * np.array([r1, r2]) ** 2)


def test_case7_mirror_symmetric_spins_leave_no_tangential_velocity(device):
    """Case 7: identical spheres (R = 0.1 m) at +-0.2 m/s along x with spins +omega_0 e_z
    and -omega_0 e_z (e = 0.5, mu = 0.4).

    The set-up is mirror symmetric about the contact plane x = 0 (a mirror maps the
    pseudovector omega_0 e_z of one sphere onto -omega_0 e_z of the other), so the
    tangential velocities after impact are equal, v_1y' = v_2y'; momentum conservation
    makes their sum zero: both are 0. Equivalently the contact points move together
    (omega_0 e_z x R e_x = -omega_0 e_z x (-R e_x)), no slip, no friction: the spins stay
    omega_0 and the normal velocities reverse with ratio e.
    """
    omegas = np.array([1.0, 5.0, 10.0, 20.0, 40.0])
    s1 = [(0.0, 0.0, o) for o in omegas]
    s2 = [(0.0, 0.0, -o) for o in omegas]
    r = _two_sphere_sweep(device, 0.1, 0.1, CASE678_V, -CASE678_V, s1, s2, clip=False)
    v, w = r["v"], r["w"]
    assert np.all(np.abs(v[:, :, 1:]) < 1e-9 * CASE678_V), v
    assert np.allclose(w[:, 0, 2], omegas, rtol=1e-9) and np.allclose(w[:, 1, 2], -omegas, rtol=1e-9)
    assert np.all(np.abs(-v[:, 0, 0] / CASE678_V / CASE678_E - 1) < TOL_COR)
    assert np.all(np.abs(v[:, 1, 0] / CASE678_V / CASE678_E - 1) < TOL_COR)


def test_case7_point_symmetric_spins_give_symmetric_rebound(device):
    """Case 7 with equal spins omega_0 e_z on both spheres: the contact surfaces slide
    against each other at 2 R omega_0. A rotation by 180 deg about the z axis through the
    contact point maps the set-up onto itself, so v_2' = -v_1' and omega_2' = omega_1'
    (the final tangential velocity of the pair's centre of mass is 0), and the spins
    decrease (friction opposes them: omega' < omega_0) by the same amount."""
    omegas = np.array([1.0, 5.0, 10.0, 20.0, 40.0])
    s = [(0.0, 0.0, o) for o in omegas]
    r = _two_sphere_sweep(device, 0.1, 0.1, CASE678_V, -CASE678_V, s, s, clip=False)
    v, w = r["v"], r["w"]
    scale = CASE678_V + 0.1 * omegas.max()
    assert np.all(np.abs(v[:, 0] + v[:, 1]) < 1e-9 * scale), v
    assert np.all(np.abs(w[:, 0] - w[:, 1]) * 0.1 < 1e-9 * scale), w
    assert np.all(w[:, 0, 2] < omegas) and np.all(w[:, 0, 2] > -omegas)
    assert np.all(v[:, 0, 1] < 0)  # sphere 1's contact point slides towards +y: friction pushes it to -y


def test_case8_unequal_spheres_conserve_momentum_and_angular_momentum(device):
    """Case 8: Al-alloy spheres R1 = 0.1 m (at 0.2 m/s, spin omega_0 e_z varied) and
    R2 = 0.5 m (at rest), e = 0.5, mu = 0.4, first contact at the origin P.

    Contact forces are equal and opposite and act at the contact point, where the line
    of centres meets both surfaces: the total momentum sum m v and the total angular
    momentum about any fixed point, sum (I omega + (x - P) x m v), are conserved exactly
    (to round-off; the engine's lever arms c_i = R_i - delta/2 meet at one point). For
    each sphere separately, the contact force has no moment about the contact point, so
    I omega_i + (x_i - P) x m_i v_i is conserved too, up to the slip of the contact point
    during the impact (O(delta / R) of the exchanged spin angular momentum; 5e-4 measured, 2e-3 allowed).
    This holds in every regime (sticking or sliding).
    """
    omegas = np.array([0.5, 2.0, 5.0, 10.0, 20.0, 40.0])
    s = [(0.0, 0.0, o) for o in omegas]
    z = [(0.0, 0.0, 0.0)] * len(omegas)
    r = _two_sphere_sweep(device, 0.1, 0.5, CASE678_V, 0.0, s, z, clip=False)
    m, inertia = r["m"], r["inertia"]
    p0 = np.einsum("k,wkj->wj", m, r["v0"])
    p1 = np.einsum("k,wkj->wj", m, r["v"])
    p_scale = m[0] * CASE678_V
    assert np.all(np.abs(p1 - p0) < 1e-10 * p_scale)

    def ang_mom(x, v, w):  # about the first contact point, the origin; per sphere (W, 2, 3)
        return inertia[None, :, None] * w + np.cross(x, m[None, :, None] * v)

    l0 = ang_mom(r["x0"], r["v0"], r["w0"])
    l1 = ang_mom(r["x"], r["v"], r["w"])
    l_scale = inertia[0] * omegas[:, None] + m[0] * 0.1 * CASE678_V
    assert np.all(np.abs(l1.sum(1) - l0.sum(1)) < 1e-10 * l_scale), (l1.sum(1) - l0.sum(1))
    transferred = inertia[0] * np.abs(r["w"][:, 0, 2] - omegas)  # spin angular momentum exchanged
    assert np.all(transferred > 0)
    drift = np.abs(l1[:, :, 2] - l0[:, :, 2])
    _report("case 8: per-sphere angular momentum drift about P / transferred:", (drift[:, 0] / transferred).round(6).tolist())
    assert np.all(drift < 2e-3 * transferred[:, None]), (drift, transferred)


# ---------------------------------------------------------------------------- cases 6-8 (gross sliding, e = 0.5)
def _case6(device, omegas, clip, record=None, spring_only=False):
    """Al-alloy sphere R = 0.1 m onto a rigid plane, v_n = 0.2 m/s, no tangential
    velocity, spin omega_0 e_y per world; mu = 0.4, e = 0.5."""
    R, vn = 0.1, CASE678_V
    m = sphere_mass(AL_ALLOY, R)
    tc, _, _ = hertz(m, R, e_star(AL_ALLOY), vn)
    dt = tc / STEPS_PER_CONTACT
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    al = b.add_material(make_material("al", AL_ALLOY))
    rigid = b.add_material(make_material("rigid", AL_ALLOY, rigid=True))
    b.set_interaction(al, al, Interaction(CASE678_MU, 0.0, CASE678_E))
    for o in omegas:
        w = b.add_world()
        b.set_interaction(al, rigid, Interaction(CASE678_MU, 0.0, CASE678_E), world=w)
        b.add_sphere(w, (0.0, 0.0, R + 2.5 * vn * dt), R, al, velocity=(0.0, 0.0, -vn), omega=(0.0, float(o), 0.0))
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), rigid)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True, clip_attractive=clip,
                                                        coulomb_spring_only=spring_only))
    if record is not None:
        sim.advance(int(1.3 * STEPS_PER_CONTACT), record)
    else:
        advance_through_contact(sim, 20 * STEPS_PER_CONTACT)
    return sim, m, R


def test_case6_spinning_sphere_on_plane_gross_sliding(device):
    """Case 6 (clip_attractive=True, so F_n >= 0 and rigid-body theory applies exactly):
    v = (0, 0, -v_n), omega = omega_0 e_y. The contact point at -R e_z slides with
    u = -R omega_0 e_x; J_n = m (1 + e') v_n with e' the (clipped) normal rebound ratio;
    friction impulse mu J_n sign(omega_0) e_x:
      v_x' = sign(omega_0) mu (1 + e') v_n,
      omega_y' = omega_0 - sign(omega_0) (5/2) mu (1 + e') v_n / R,
    valid while R |omega_0| > 3.5 mu (1 + e') v_n (|omega_0| > 4.3 rad/s).
    """
    omegas = np.array([-40.0, -20.0, -10.0, -5.0, 5.0, 10.0, 20.0, 40.0])
    sim, m, R = _case6(device, omegas, clip=True)
    v, w = sim.state.velocities(), sim.state.angular_velocities()
    en = v[:, 2] / CASE678_V
    assert np.all(np.abs(en / 0.550 - 1) < TOL_COR), en
    for k, o in enumerate(omegas):
        v1, w1, _, _, ut, s = rigid_sliding_impact(m, 0.4 * m * R * R, (0, 0, -R), (0, 0, -CASE678_V), (0, o, 0),
                                                   (0, 0, 1), en[k], CASE678_MU)
        assert ut @ s > 0  # sliding throughout
        assert abs(v[k, 0] / v1[0] - 1) < TOL_COR, (o, v[k, 0], v1[0])
        assert abs((w[k, 1] - o) / (w1[1] - o) - 1) < TOL_COR, (o, w[k, 1], w1[1])


def test_case6_default_mode_friction_impulse_is_mu_times_integral_of_abs_fn(device):
    """Case 6 in the default mode (attraction allowed, e' = e = 0.5): the Coulomb cap is
    mu |F_n| (contact-model.md) also during the attractive tail, so in gross sliding the
    friction impulse is mu * integral |F_n| dt = mu J_n * r with r = 1.0670 for e = 0.5
    from the scale-free damped-Hertz equation (integrated with scipy):
    v_x' = sign(omega_0) r mu (1 + e) v_n."""
    _, j, j_abs = damped_hertz_impulses(CASE678_E, clip=False)
    ratio = j_abs / j
    omegas = np.array([-40.0, -10.0, 10.0, 40.0])
    sim, m, R = _case6(device, omegas, clip=False)
    v = sim.state.velocities()
    expected = np.sign(omegas) * ratio * CASE678_MU * (1 + CASE678_E) * CASE678_V
    assert np.all(np.abs(v[:, 0] / expected - 1) < TOL_COR), (v[:, 0], expected)


def test_tangential_force_never_exceeds_coulomb_limit(device):
    """Coulomb's law: at every step of a contact |F_t| <= mu |F_n|, damping included, with
    coulomb_spring_only=False (the cap tests the total tangential force). Forces are read as
    m dv/dt (symplectic Euler), tangential from v_x, normal from v_z; case 6 at
    omega_0 = 40 rad/s, where the tangential damping alone would reach ~18 |F_n| early
    in the contact."""
    omegas = [40.0]
    hist = []
    sim, m, R = _case6(device, omegas, clip=True, record=lambda s: hist.append(s.velocities()[0].copy()))
    dv = np.diff(np.array(hist), axis=0) * m / sim.dt
    fn, ft = dv[:, 2], np.hypot(dv[:, 0], dv[:, 1])
    on = fn > 0
    worst = np.max(ft[on] / (CASE678_MU * fn[on]))
    assert worst < 1 + 1e-6, worst


def test_case7_point_symmetric_spins_gross_sliding_values(device):
    """Case 7, equal spins omega_0 e_z, clip_attractive=True. Relative contact-point
    velocity u = (omega_0 e_z x R e_x) - (omega_0 e_z x (-R e_x)) = 2 R omega_0 e_y,
    J_n = (m/2)(1 + e') 2 v_0, friction on sphere 1: -mu J_n e_y at R e_x:
      v_1y' = -mu J_n / m = -mu (1 + e') v_0,   v_2y' = +mu (1 + e') v_0,
      omega_1z' = omega_2z' = omega_0 - (5/2) mu (1 + e') v_0 / R,
    while 2 R omega_0 > 7 mu (1 + e') v_0 (omega_0 > 4.3 rad/s)."""
    omegas = np.array([10.0, 20.0, 40.0])
    s = [(0.0, 0.0, o) for o in omegas]
    r = _two_sphere_sweep(device, 0.1, 0.1, CASE678_V, -CASE678_V, s, s, clip=True)
    v, w = r["v"], r["w"]
    en = -v[:, 0, 0] / CASE678_V
    assert np.all(np.abs(en / 0.550 - 1) < TOL_COR), en
    dv = CASE678_MU * (1 + en) * CASE678_V
    assert np.all(2 * 0.1 * omegas > 7 * dv)
    assert np.all(np.abs(-v[:, 0, 1] / dv - 1) < TOL_COR), (v[:, 0, 1], dv)
    assert np.all(np.abs((omegas - w[:, 0, 2]) / (2.5 * dv / 0.1) - 1) < TOL_COR), (w[:, 0, 2], omegas - 2.5 * dv / 0.1)


def test_case8_unequal_spheres_gross_sliding_values(device):
    """Case 8 (R1 = 0.1 m at 0.2 m/s with spin omega_0 e_z, R2 = 0.5 m at rest),
    clip_attractive=True: rigid-body gross sliding with 1/m* = 1/m1 + 1/m2,
    J_n = m* (1 + e') v_0, friction impulse mu J_n against the slip R1 omega_0 e_y:
      v_1y' = -mu J_n / m1, v_2y' = mu J_n / m2,
      omega_1z' = omega_0 - mu J_n R1 / I1, omega_2z' = -mu J_n R2 / I2,
    (I = 0.4 m R^2), valid while R1 omega_0 > mu J_n (1/m1 + R1^2/I1 + 1/m2 + R2^2/I2)."""
    omegas = np.array([10.0, 20.0, 40.0])
    s = [(0.0, 0.0, o) for o in omegas]
    z = [(0.0, 0.0, 0.0)] * len(omegas)
    r = _two_sphere_sweep(device, 0.1, 0.5, CASE678_V, 0.0, s, z, clip=True)
    m, inertia = r["m"], r["inertia"]
    for k, o in enumerate(omegas):
        en = (r["v"][k, 1, 0] - r["v"][k, 0, 0]) / CASE678_V
        v1, w1, v2, w2, ut, sdir = rigid_sliding_impact(
            m[0], inertia[0], (0.1, 0, 0), (CASE678_V, 0, 0), (0, 0, o), (-1, 0, 0), en, CASE678_MU,
            m2=m[1], i2=inertia[1], a2=(-0.5, 0, 0))
        assert ut @ sdir > 0
        assert abs(r["v"][k, 0, 1] / v1[1] - 1) < TOL_COR, (o, r["v"][k, 0, 1], v1[1])
        assert abs(r["v"][k, 1, 1] / v2[1] - 1) < TOL_COR, (o, r["v"][k, 1, 1], v2[1])
        assert abs((r["w"][k, 0, 2] - o) / (w1[2] - o) - 1) < TOL_COR, (o, r["w"][k, 0, 2], w1[2])
        assert abs(r["w"][k, 1, 2] / w2[2] - 1) < TOL_COR, (o, r["w"][k, 1, 2], w2[2])


def test_default_spring_only_cap_lets_damping_exceed_mu_fn(device):
    """The default Coulomb test (the spring force alone, contact-model.md and LIGGGHTS)
    leaves the tangential damping uncapped early in a sliding contact: case 6 (clipped)
    then exceeds the rigid-body friction impulse mu J_n by more than 5 % (measured 7-9 %),
    while coulomb_spring_only=False stays within 2 % (test_case6_spinning_...)."""
    omegas = np.array([10.0, 40.0])
    sim, m, R = _case6(device, omegas, clip=True, spring_only=SolverOptions().coulomb_spring_only)
    assert SolverOptions().coulomb_spring_only
    v = sim.state.velocities()
    en = v[:, 2] / CASE678_V
    rigid = np.sign(omegas) * CASE678_MU * (1 + en) * CASE678_V
    assert np.all(v[:, 0] / rigid - 1 > 0.05), v[:, 0] / rigid


# ---------------------------------------------------------------------------- the default Coulomb test
def spec_oblique_impact(R, V, theta, e, mu, props, spring_only, steps_per_contact=20000):
    """Independent integration of contact-model.md for a sphere (radius R, material
    props = (E, nu, rho)) hitting a plane of the same material at speed V, angle theta
    from the normal, no spin, no gravity, no rolling friction; planar (x, z, omega_y).

    Per step (dt = t_c / steps_per_contact, symplectic Euler): overlap delta = R - z;
    F_n = (4/3) E* sqrt(R delta) delta - 2 sqrt(5/6) |beta| sqrt(S_n m) v_z;
    lever c = R - delta/2, slip v_t = v_x - c omega_y; spring xi += v_t dt;
    F_t = -S_t xi - 2 sqrt(5/6) |beta| sqrt(S_t m) v_t; Coulomb: if |S_t xi| (spring_only)
    or |F_t| (else) exceeds mu |F_n|, F_t = mu |F_n| along the tested force and
    xi = -F_t / S_t; torque -c F_t about y. Returns (v_x', omega_y') after the contact."""
    E, nu, rho = props
    m = sphere_mass(props, R)
    es = e_star(props, props)
    G = E / (2 * (1 + nu))
    gs = G / (2 * (2 - nu))
    tc, _, _ = hertz(m, R, es, V)
    dt = tc / steps_per_contact
    beta = abs(math.log(e)) / math.sqrt(math.log(e) ** 2 + math.pi ** 2)
    damp = 2 * math.sqrt(5 / 6) * beta
    inertia = 0.4 * m * R * R
    z, vz, vx, w, xi = R, -V * math.cos(theta), V * math.sin(theta), 0.0, 0.0
    while True:
        d = R - z
        if d <= 0.0:
            if vz > 0.0:
                return vx, w
            fn = ft = 0.0
            c = R
            xi = 0.0
        else:
            sq = math.sqrt(R * d)
            s_n, s_t = 2 * es * sq, 8 * gs * sq
            fn = 4.0 / 3.0 * es * sq * d - damp * math.sqrt(s_n * m) * vz
            c = R - 0.5 * d
            vt = vx - c * w
            xi += vt * dt
            f_spring = -s_t * xi
            ft = f_spring - damp * math.sqrt(s_t * m) * vt
            tested = f_spring if spring_only else ft
            if abs(tested) > mu * abs(fn):
                ft = math.copysign(mu * abs(fn), tested)
                xi = -ft / s_t
        vz += fn / m * dt
        vx += ft / m * dt
        w += -c * ft / inertia * dt
        z += vz * dt


def test_default_coulomb_cap_matches_an_independent_integration_of_the_spec(device):
    """Al-alloy sphere R = 10 mm at 1 m/s onto an Al-alloy plane at 5 and 10 deg from the
    normal, e = 0.5, mu = 0.3 (sticking and micro-slip): the default (spring-only Coulomb
    test, t_c / 200) agrees with :func:`spec_oblique_impact` at 100 x finer steps within
    TOL_COR in v_x' and omega_y' (measured 0.1-1.2 %), while the spec integrated with the
    other variant (spring + damping tested) differs by more than 2.5 TOL_COR (measured
    5-25 %): the test tells the variants apart."""
    R, V, e, mu = 0.01, 1.0, 0.5, 0.3
    angles = np.radians([5.0, 10.0])
    m = sphere_mass(AL_ALLOY, R)
    tc, _, _ = hertz(m, R, e_star(AL_ALLOY, AL_ALLOY), V)
    dt = tc / STEPS_PER_CONTACT
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    al = b.add_material(make_material("al", AL_ALLOY))
    b.set_interaction(al, al, Interaction(mu, 0.0, e))
    for th in angles:
        w = b.add_world()
        vn = V * math.cos(th)
        b.add_sphere(w, (0.0, 0.0, R + 2.5 * vn * dt), R, al, velocity=(V * math.sin(th), 0.0, -vn))
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), al)
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt, force_dt=True))
    advance_through_contact(sim, 20 * STEPS_PER_CONTACT)
    v, w = sim.state.velocities(), sim.state.angular_velocities()
    for k, th in enumerate(angles):
        vx, wy = spec_oblique_impact(R, V, th, e, mu, AL_ALLOY, spring_only=True)
        vx_other, wy_other = spec_oblique_impact(R, V, th, e, mu, AL_ALLOY, spring_only=False)
        _report("default Coulomb test at", np.degrees(th), "deg: engine", v[k, 0], w[k, 1], "spec", vx, wy,
                "other variant", vx_other, wy_other)
        assert rel(v[k, 0], vx) < TOL_COR and rel(w[k, 1], wy) < TOL_COR, (v[k, 0], vx, w[k, 1], wy)
        assert max(rel(vx_other, vx), rel(wy_other, wy)) > 2.5 * TOL_COR
