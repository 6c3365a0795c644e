"""Feature tests of the wall primitives (plane, rect, box, cylinder, triangle mesh, STL
mesh) and of moving walls, each against a closed form.

Resting sphere: a sphere of mass m and radius R released touching a wall under gravity
g settles (restitution 0.5 damps the oscillation) with the Hertz overlap
    delta = (m g / ((4/3) E* sqrt(R)))^(2/3)
(the engine treats every wall as locally flat, R* = R), exactly one contact, and the
wall carries the weight: model.wall_force()[wall] == m g (force of the particle on
the wall, along gravity).
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from dem.builder import ModelBuilder
from dem.materials import Interaction, Material, effective_youngs
from dem.meshfile import save_stl
from dem.motion import Motion, rotation_matrix
from dem.simulation import Simulation
from dem.solver import SolverOptions

G = 9.81
R = 0.005
PELLET = Material("pellet", 3985.0, 1e8, 0.25)
STEEL = Material("steel", 7800.0, 1e8, 0.25)
SETTLE_STEPS = 2500  # the overlap error is < 1e-10 after ~1500 steps of 0.2 T_R


def hertz_overlap(mass, e_star, radius, weight=None):
    w = mass * G if weight is None else weight
    return (w / (4.0 / 3.0 * e_star * math.sqrt(radius))) ** (2.0 / 3.0)


def builder(gravity, mu=0.5, mu_r=0.0, e=0.5):
    b = ModelBuilder(gravity=tuple(gravity))
    p = b.add_material(PELLET)
    s = b.add_material(STEEL)
    b.set_interaction(p, p, Interaction(mu, mu_r, e))
    b.set_interaction(p, s, Interaction(mu, mu_r, e))
    return b, p, s


ROT = rotation_matrix(np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0), 0.7)  # a generic rotation
BOX_C = np.array([0.01, -0.02, 0.03])
BOX_H = np.array([0.03, 0.04, 0.05])
SQUARE_V = np.array([[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0]])
SQUARE_T = np.array([[0, 1, 2], [0, 2, 3]])  # shared edge: the diagonal x = y
FAN_V = np.vstack([SQUARE_V, [[0.0, 0.0, 0.0]]])  # four triangles sharing the centre vertex
FAN_T = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])


def _case(name):
    """(add_wall(b, w, steel) -> wall id, sphere start position, unit gravity direction)."""
    z = np.array([0.0, 0.0, 1.0])
    if name == "plane":
        return lambda b, w, s: b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s), R * z, -z
    if name == "plane-tilted":
        n = ROT[:, 2]
        return lambda b, w, s: b.add_plane(w, tuple(BOX_C), tuple(n), s), BOX_C + R * n, -n
    if name == "rect":
        return (lambda b, w, s: b.add_rect(w, (0.01, 0.02, 0.0), (1, 0, 0), (0, 1, 0), 0.04, 0.03, s),
                np.array([0.01, 0.02, R]), -z)
    if name == "rect-underside":  # two-sided
        return (lambda b, w, s: b.add_rect(w, (0.01, 0.02, 0.0), (1, 0, 0), (0, 1, 0), 0.04, 0.03, s),
                np.array([0.01, 0.02, -R]), z)
    if name.startswith("box"):
        _, face, frame = name.split(":")
        axes = np.eye(3) if frame == "aligned" else ROT
        k = ["-x", "+x", "-y", "+y", "-z", "+z"].index(face)
        sign = 1.0 if k % 2 else -1.0
        out = sign * axes[:, k // 2]  # outward normal of the face
        kw = {} if frame == "aligned" else {"axes": (tuple(axes[:, 0]), tuple(axes[:, 1]))}
        return (lambda b, w, s: b.add_box(w, tuple(BOX_C), tuple(BOX_H), s, **kw),
                BOX_C + (BOX_H[k // 2] - R) * out, out)
    if name == "cylinder-lateral":
        return (lambda b, w, s: b.add_cylinder(w, (0.0, 0.0, 0.0), 0.03, 0.1, s),
                np.array([0.03 - R, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    if name == "cylinder-lateral-tilted":
        ax, er = ROT[:, 2], ROT[:, 0]
        return (lambda b, w, s: b.add_cylinder(w, tuple(BOX_C), 0.03, 0.1, s, axis=tuple(ax)),
                BOX_C + 0.02 * ax + (0.03 - R) * er, er)
    if name == "cylinder-bottom":
        return (lambda b, w, s: b.add_cylinder(w, (0.0, 0.0, 0.0), 0.03, 0.1, s, bottom=True),
                np.array([0.004, -0.003, -0.05 + R]), -z)
    if name == "cylinder-top":
        return (lambda b, w, s: b.add_cylinder(w, (0.0, 0.0, 0.0), 0.03, 0.1, s, top=True),
                np.array([0.004, -0.003, 0.05 - R]), z)
    if name == "mesh-edge":  # centre above the shared edge
        return lambda b, w, s: b.add_mesh(w, SQUARE_V, SQUARE_T, s), np.array([0.01, 0.01, R]), -z
    if name == "mesh-near-edge":  # above triangle 0's interior, within R of the shared edge
        return lambda b, w, s: b.add_mesh(w, SQUARE_V, SQUARE_T, s), np.array([0.012, 0.01, R]), -z
    if name == "mesh-vertex":  # above a vertex shared by four triangles
        return lambda b, w, s: b.add_mesh(w, FAN_V, FAN_T, s), np.array([0.0, 0.0, R]), -z
    raise KeyError(name)


CASES = (["plane", "plane-tilted", "rect", "rect-underside"]
         + [f"box:{f}:{fr}" for fr in ("aligned", "rotated") for f in ("-x", "+x", "-y", "+y", "-z", "+z")]
         + ["cylinder-lateral", "cylinder-lateral-tilted", "cylinder-bottom", "cylinder-top",
            "mesh-edge", "mesh-near-edge", "mesh-vertex"])


def _rest(device, add_wall, x0, gdir, steps=SETTLE_STEPS):
    b, p, s = builder(G * np.asarray(gdir))
    w = b.add_world()
    b.add_sphere(w, tuple(x0), R, p)
    wid = add_wall(b, w, s)
    model, state = b.finalize(device)
    sim = Simulation(model, state)
    sim.advance(steps)
    return sim, wid


@pytest.mark.parametrize("case", CASES)
def test_sphere_resting_on_a_wall(device, case):
    """Overlap along gravity (sphere centre vs. its start, which touches the surface)
    equals the Hertz overlap; one contact; the wall carries m g."""
    add_wall, x0, gdir = _case(case)
    sim, wid = _rest(device, add_wall, x0, gdir)
    m = sim.model
    mass = m.host["body_mass"][0]
    delta = hertz_overlap(mass, effective_youngs(PELLET, STEEL), R)
    x = sim.state.positions()[0]
    assert np.dot(x - x0, gdir) == pytest.approx(delta, rel=1e-4)
    assert np.linalg.norm(np.cross(x - x0, gdir)) < 1e-6 * delta  # no drift sideways
    assert int(sim.state.wall_hist.count.numpy()[0]) == 1
    np.testing.assert_allclose(m.wall_force()[wid], mass * G * np.asarray(gdir), rtol=0, atol=1e-6 * mass * G)


@pytest.mark.parametrize("case", ["mesh-edge", "mesh-vertex"])
def test_mesh_from_stl_matches_the_mesh(device, tmp_path, case):
    """The same mesh written with save_stl and loaded by add_mesh_file gives the same rest state."""
    verts, tris = (SQUARE_V, SQUARE_T) if case == "mesh-edge" else (FAN_V, FAN_T)
    path = tmp_path / "floor.stl"
    save_stl(path, verts, tris)
    _, x0, gdir = _case(case)
    direct, wid = _rest(device, lambda b, w, s: b.add_mesh(w, verts, tris, s), x0, gdir)
    loaded, wid2 = _rest(device, lambda b, w, s: b.add_mesh_file(w, path, s), x0, gdir)
    spec = loaded.model.wall_specs[0]
    assert spec.kind == "mesh" and len(spec.triangles) == len(tris)
    np.testing.assert_allclose(np.sort(spec.vertices, axis=0), np.sort(verts, axis=0), atol=1e-8)
    np.testing.assert_allclose(loaded.state.positions(), direct.state.positions(), rtol=0, atol=1e-12)
    assert int(loaded.state.wall_hist.count.numpy()[0]) == 1
    mass = loaded.model.host["body_mass"][0]
    np.testing.assert_allclose(loaded.model.wall_force()[wid2], [0, 0, -mass * G], rtol=0, atol=1e-6 * mass * G)


def test_a_triangle_given_twice_counts_once(device):
    """An STL that holds a triangle twice (common in exported files): a sphere resting on it
    rests as on the mesh without the copy, one contact of one Hertz overlap, not two. (The
    same rule keeps a point on a shared edge once when both triangles class it as interior,
    which rounding decides: FMA on a GPU did, 2^(2/3) too little overlap.)"""
    x0 = np.array([0.01, -0.02, R])
    once, _ = _rest(device, lambda b, w, s: b.add_mesh(w, SQUARE_V, SQUARE_T, s), x0, (0, 0, -1))
    twice, wid = _rest(device, lambda b, w, s: b.add_mesh(w, SQUARE_V, np.vstack([SQUARE_T, SQUARE_T[:1]]), s),
                       x0, (0, 0, -1))
    assert int(twice.state.wall_hist.count.numpy()[0]) == 1
    mass = twice.model.host["body_mass"][0]
    delta = hertz_overlap(mass, effective_youngs(PELLET, STEEL), R)
    assert R - twice.state.positions()[0, 2] == pytest.approx(delta, rel=1e-3)
    np.testing.assert_allclose(twice.state.positions(), once.state.positions(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(twice.model.wall_force()[wid], [0, 0, -mass * G], rtol=0, atol=1e-6 * mass * G)


# ---------------------------------------------------------------------------- moving walls
def test_rising_plane_carries_a_resting_sphere(device):
    """A floor moving up at v from t = 0: after the start-up transient the sphere moves
    with v and keeps the Hertz overlap on the moving floor."""
    v = 0.02
    b, p, s = builder((0.0, 0.0, -G))
    w = b.add_world()
    b.add_sphere(w, (0.0, 0.0, R), R, p)
    b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s, motion=Motion(translation=[(0.0, (0.0, 0.0, v))]))
    sim = Simulation(*b.finalize(device))
    sim.advance(3000)
    mass = sim.model.host["body_mass"][0]
    delta = hertz_overlap(mass, effective_youngs(PELLET, STEEL), R)
    vel = sim.state.velocities()[0]
    assert vel[2] == pytest.approx(v, rel=1e-6) and abs(vel[0]) + abs(vel[1]) < 1e-12
    # sphere and floor both move v dt per step: the overlap with the floor at v t
    z = sim.state.positions()[0, 2]
    assert R - (z - v * sim.state.time) == pytest.approx(delta, rel=1e-4)


def test_door_schedule_starts_at_t0(device):
    """A vertical door (rect, normal +x) at x = 0 slides along +x at v from t0. Spheres
    at gaps g_i in front of it (no gravity) stay exactly at rest until the door reaches
    them: the first step whose wall pose v (t_n - t0) exceeds g_i pushes sphere i, so
    it first moves at step n_i + 1, n_i = min{n : v (n dt - t0) > g_i}. The engine's
    pose of the door equals Motion.pose at every step."""
    v, t0 = 0.1, 0.01
    gaps = np.array([1e-6, 0.002, 0.0045])
    b, p, s = builder((0.0, 0.0, 0.0))
    w = b.add_world()
    ys = np.array([-0.03, 0.0, 0.03])
    b.add_spheres(w, [[R + g, y, 0.0] for g, y in zip(gaps, ys)], R, p)
    door = Motion(translation=[(t0, (v, 0.0, 0.0))])
    b.add_rect(w, (0.0, 0.0, 0.0), (0, 1, 0), (0, 0, 1), 0.05, 0.02, s, motion=door)
    sim = Simulation(*b.finalize(device))
    dt = sim.dt
    n_steps = int((t0 + gaps.max() / v) / dt) + 20
    first_move = np.full(3, -1)
    disp_err = []

    def record(state):
        moving = np.linalg.norm(state.velocities(), axis=1) > 0
        first_move[(first_move < 0) & moving] = state.step
        d_engine = sim.model.walls.disp.numpy()[0]
        disp_err.append(np.max(np.abs(d_engine - door.pose(state.time - dt)[0])))

    sim.advance(n_steps, record)
    n_pred = np.array([math.floor((t0 + g / v) / dt) + 1 for g in gaps])  # first n with v (n dt - t0) > g
    assert np.all(np.abs(first_move - (n_pred + 1)) <= 1), (first_move, n_pred + 1)
    assert first_move[0] > t0 / dt  # nothing moves before t0
    assert max(disp_err) < 1e-12
    np.testing.assert_allclose(door.transform([[0.0, 0.0, 0.0]], 0.05), [[v * (0.05 - t0), 0.0, 0.0]], atol=1e-15)


def test_swinging_rect_reaches_spheres_outside_the_skin(device):
    """A rectangle hinged at one edge swings at omega towards three resting spheres that
    start farther than radius + skin from it (so they are no wall candidates at first).
    Sphere i at distance rho_i from the hinge line and x_i in front of the rest plane is
    touched once x_i cos(theta) - rho_i sin(theta) < R, theta = omega (t - t0); the
    candidate lists must be renewed as the wall travels, so that each sphere first moves
    one step after that pose, as for a sliding door."""
    omega, t0 = 2.0, 0.002
    b, p, s = builder((0.0, 0.0, 0.0))
    w = b.add_world()
    rho = np.array([0.03, 0.06, 0.09])
    x = np.array([R + 0.004, R + 0.006, R + 0.009])
    hinge_y = -0.05
    b.add_spheres(w, [[xi, hinge_y + ri, 0.0] for xi, ri in zip(x, rho)], R, p)
    swing = Motion(rotation=[(t0, -omega)], pivot=(0.0, hinge_y, 0.0), axis=(0.0, 0.0, 1.0))
    b.add_rect(w, (0.0, 0.0, 0.0), (0, 1, 0), (0, 0, 1), 0.05, 0.02, s, motion=swing)
    sim = Simulation(*b.finalize(device))
    dt = sim.dt
    assert np.all(x - R > sim.solver.pairs.skin)
    theta = np.array([brentq(lambda th, xi=xi, ri=ri: xi * math.cos(th) - ri * math.sin(th) - R, 0.0, 1.0)
                      for xi, ri in zip(x, rho)])
    n_pred = np.floor((t0 + theta / omega) / dt).astype(int) + 1  # first pose past the touching angle
    first_move = np.full(3, -1)

    def record(state):
        moving = np.linalg.norm(state.velocities(), axis=1) > 0
        first_move[(first_move < 0) & moving] = state.step

    sim.advance(int(n_pred.max()) + 20, record)
    assert np.all(np.abs(first_move - (n_pred + 1)) <= 1), (first_move, n_pred + 1)


def test_turntable_rolls_the_sphere_at_two_sevenths(device):
    """A horizontal floor rotating at Omega about the vertical axis through the origin
    drags a sphere resting off the axis (sliding friction 1, no rolling friction). Once it
    rolls without slipping, v + w x (-R e_z) = Omega e_z x r (the surface velocity enters the
    tangential force), and m dv/dt = F, I dw/dt = -R e_z x F give dv/dt = (2/7) Omega e_z x v:
    the centre's velocity keeps its magnitude and turns at 2 Omega / 7."""
    omega, rho, r = 2.0, 0.05, 0.01
    b, p, s = builder((0.0, 0.0, -G), mu=1.0, mu_r=0.0, e=0.5)
    w = b.add_world()
    b.add_sphere(w, (rho, 0.0, r), r, p)
    table = Motion(rotation=[(0.0, omega)], pivot=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0))
    b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s, motion=table)
    sim = Simulation(*b.finalize(device))
    sim.advance(int(0.05 / sim.dt))  # slip phase (~ 1 ms) and contact settling
    t, ang, speed, slip = [], [], [], []

    def record(state):
        x, vel, wb = state.positions()[0], state.velocities()[0], state.angular_velocities()[0]
        contact = vel + np.cross(wb, [0.0, 0.0, -r])
        surface = np.cross([0.0, 0.0, omega], [x[0], x[1], 0.0])
        t.append(state.time)
        ang.append(math.atan2(vel[1], vel[0]))
        speed.append(np.linalg.norm(vel[:2]))
        slip.append(np.linalg.norm((contact - surface)[:2]))

    steps = int(1.0 / sim.dt)
    sim.advance(steps, lambda st: record(st) if st.step % 50 == 0 else None)
    ang = np.unwrap(ang)
    rate = np.polyfit(t, ang, 1)[0]
    assert rate == pytest.approx(2.0 * omega / 7.0, rel=1e-2)
    assert np.ptp(speed) < 1e-2 * np.mean(speed) and np.mean(speed) > 0.01
    assert max(slip) < 1e-3 * omega * rho


def test_held_turntable_rests_until_started(device):
    """A sphere resting on a held turntable (the turntable above) stays at rest: a held
    motion rests at its t = 0 pose with no surface velocity (before the fix its first rate
    was reported while held, and friction spun a sphere on a held bin bucket's wall as on a
    drum); once started, the table drags it at the table's surface speed."""
    omega, rho, r = 2.0, 0.05, 0.01
    b, p, s = builder((0.0, 0.0, -G), mu=1.0, mu_r=0.0, e=0.5)
    w = b.add_world()
    b.add_sphere(w, (rho, 0.0, r), r, p)
    table = Motion(rotation=[(0.0, omega)], pivot=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), held=True)
    plane = b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s, motion=table)
    sim = Simulation(*b.finalize(device))
    sim.advance(int(0.2 / sim.dt))
    assert np.all(sim.model.walls.vel.numpy() == 0.0) and np.all(sim.model.walls.omega.numpy() == 0.0)
    v = sim.state.velocities()[0]
    assert np.linalg.norm(v[:2]) < 1e-9  # at rest on the held table (it settled vertically only)
    sim.start_motion(plane)
    sim.advance(int(0.05 / sim.dt))
    assert np.linalg.norm(sim.state.velocities()[0][:2]) > 0.5 * (2.0 / 7.0) * omega * rho  # dragged once started


def test_open_box_faces_let_spheres_out(device):
    """World k: a box with face k open. Without gravity one sphere moves towards the
    open face and one towards the opposite, closed face. The first never touches a wall
    (free flight exactly); the second bounces back."""
    faces = ["-x", "+x", "-y", "+y", "-z", "+z"]
    c, h, v0 = np.array([0.0, 0.0, 0.0]), 0.05, 0.5
    b, p, s = builder((0.0, 0.0, 0.0), e=0.5)
    starts, vels = [], []
    for k, face in enumerate(faces):
        w = b.add_world()
        b.add_box(w, tuple(c), (h, h, h), s, open_faces=(face,))
        out = np.zeros(3)
        out[k // 2] = 1.0 if k % 2 else -1.0
        side = np.zeros(3)
        side[(k // 2 + 1) % 3] = 0.02
        # sphere 0 heads out through the open face, sphere 1 towards the closed opposite face
        for pos, vel in ((c + side, v0 * out), (c - side, -v0 * out)):
            b.add_sphere(w, tuple(pos), R, p, velocity=tuple(vel))
            starts.append(pos)
            vels.append(vel)
    sim = Simulation(*b.finalize(device))
    sim.advance(int(0.2 / sim.dt))  # 0.1 m of flight: through a wall 0.05 m away and back
    x, v = sim.state.positions(), sim.state.velocities()
    starts, vels = np.array(starts), np.array(vels)
    t = sim.state.time
    escaped, bounced = slice(0, None, 2), slice(1, None, 2)
    np.testing.assert_allclose(x[escaped], starts[escaped] + vels[escaped] * t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(v[escaped], vels[escaped])
    assert np.all(np.max(np.abs(x[escaped]), axis=1) > h + R)  # outside the box
    cos = np.einsum("ij,ij->i", v[bounced], vels[bounced]) / v0**2
    assert np.all(cos < -0.3)  # reversed, with restitution ~ 0.5
    assert np.all(np.max(np.abs(x[bounced]), axis=1) < h)  # still inside


def test_held_motion_starts_at_the_step_of_start_motion(device):
    """A held motion rests at its t = 0 pose until Simulation.start_motion; from then the
    pose the engine computes at step n equals Motion.pose((n - start) dt)."""
    b = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m = b.add_material(Material("m", 2500.0, 1e8, 0.25))
    b.set_interaction(m, m, Interaction(0.3, 0.0, 0.5))
    w = b.add_world()
    b.add_sphere(w, (0.0, 0.0, 0.5), 0.01, m)
    motion = Motion(translation=[(0.0, (0.0, 0.0, 0.2)), (1.0, (0.0, 0.0, 0.0))], rotation=[(0.2, 1.5), (0.6, 0.0)],
                    pivot=(0.1, 0.0, 0.0), axis=(0.0, 1.0, 0.0), held=True)
    door = b.add_rect(w, (0.0, 0.0, 0.0), (1, 0, 0), (0, 0, 1), 0.1, 0.1, m, motion=motion)
    dt = 1e-5
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt))
    sim.solver.update_walls(sim.control, 70000)
    assert np.allclose(sim.model.walls.disp.numpy()[0], 0.0)
    sim.advance(5)
    sim.start_motion(door)
    for n in (30005, 75005, 120005, 200005):
        sim.solver.update_walls(sim.control, n)
        d_engine = sim.model.walls.disp.numpy()[0]
        d_ref, R_ref, _, _ = motion.pose((n - 5) * dt)
        assert np.allclose(d_engine, d_ref, atol=1e-12 if d_engine.dtype == np.float64 else 1e-6)
        q = sim.model.walls.rot.numpy()[0]
        assert abs(abs(q[3]) - np.sqrt((1.0 + np.trace(R_ref)) / 4.0)) < 1e-6
    with pytest.raises(ValueError, match="wall_id"):
        sim.start_motion(7)


def test_a_disabled_wall_lets_the_sphere_fall_freely_and_the_state_restarts(device, tmp_path):
    """A sphere resting on a plane; the plane is taken out of the run (LIGGGHTS's unfix) at
    step 2000: from then the sphere falls freely, v_z(n) = v_z(2000) - g n dt exactly as
    symplectic Euler gives it; a snapshot taken after the removal restores it."""
    from dem.snapshots import SnapshotWriter, restore

    b = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m = b.add_material(Material("m", 2500.0, 1e8, 0.25))
    b.set_interaction(m, m, Interaction(0.3, 0.0, 0.5))
    w = b.add_world()
    b.add_sphere(w, (0.0, 0.0, 0.0101), 0.01, m)
    floor = b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), m)
    dt = 1e-5
    sim = Simulation(*b.finalize(device), SolverOptions(dt=dt))
    sim.advance(2000)
    assert abs(sim.state.velocities()[0, 2]) < 0.05 and sim.state.positions()[0, 2] > 0.0095  # resting
    sim.disable_wall(floor)
    v0 = sim.state.velocities()[0, 2]
    sim.advance(300)
    assert not sim.control.wall_enabled(floor)
    assert sim.state.velocities()[0, 2] == pytest.approx(v0 - 9.81 * 300 * dt, abs=1e-9)
    h5 = tmp_path / "s.h5"
    with SnapshotWriter(h5, sim) as out:
        out.write()
    sim.advance(200)
    b2 = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m2 = b2.add_material(Material("m", 2500.0, 1e8, 0.25))
    b2.set_interaction(m2, m2, Interaction(0.3, 0.0, 0.5))
    w2 = b2.add_world()
    b2.add_sphere(w2, (0.0, 0.0, 0.0101), 0.01, m2)
    b2.add_plane(w2, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), m2)
    again = Simulation(*b2.finalize(device), SolverOptions(dt=dt))
    restore(again, h5)
    assert not again.control.wall_enabled(floor)
    again.advance(200)
    assert np.array_equal(again.state.positions(), sim.state.positions())
