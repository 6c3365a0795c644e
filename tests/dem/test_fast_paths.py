"""The single-sphere fast path of the integration (dem.integrate.advance_bodies) against
closed forms and against the general (clump) path.

A free sphere under gravity with a constant spin: symplectic Euler's closed-form
trajectory, the exact rotation by n |w| dt about w, and the sphere at its body's
centre. Clumps interleaved with spheres (so that both paths share the kernel's
blocks of bodies) move exactly as the same clumps alone in their own model.
"""

import math

import numpy as np

from dem.builder import ModelBuilder
from dem.clump import sinter_template
from dem.materials import Interaction, Material
from dem.simulation import Simulation
from dem.solver import SolverOptions

G = np.array([0.0, 0.0, -9.81])
R = 5e-3
DT, STEPS = 1e-4, 400
SPACING = 0.1  # bodies far apart: no contacts


def _quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + bw * ax + ay * bz - by * az, aw * by + bw * ay + az * bx - bz * ax,
                     aw * bz + bw * az + ax * by - bx * ay, aw * bw - ax * bx - ay * by - az * bz])


def _builder():
    b = ModelBuilder(gravity=tuple(G))
    m = b.add_material(Material("m", 3985.0, 1e8, 0.25))
    b.set_interaction(m, m, Interaction(0.5, 0.3, 0.5))
    return b, m


def _clump_motion(i):
    """Position, orientation, velocity and spin of the i-th clump of the mixed model."""
    a = 0.3 * i
    q = np.array([math.sin(a / 2) / math.sqrt(2), 0.0, math.sin(a / 2) / math.sqrt(2), math.cos(a / 2)])
    return (np.array([SPACING * i, 1.0, 0.0]), q, np.array([0.1 * i, -0.2, 0.5]),
            np.array([3.0 - i, 20.0 + i, -7.0]))


def _add_clump(b, world, tpl, m, i):
    x, q, v, w = _clump_motion(i)
    return b.add_clumps(world, tpl, [tuple(x)], [R], m, orientations=[q], velocities=[tuple(v)],
                        omegas=[tuple(w)])[0]


def test_single_spheres_follow_the_closed_form_and_clumps_the_general_path(device):
    """Spheres and clumps alternate (more bodies than one block). Spheres: x_n = x0 + v0 t +
    g dt^2 n (n + 1) / 2, v_n = v0 + g t, w constant, q_n the rotation by n |w| dt about w of
    q0, sphere centre = body centre bit for bit. Clumps: the same trajectory, bit for bit, as
    each clump alone in a model of its own."""
    off, rad = sinter_template()
    b, m = _builder()
    world = b.add_world()
    tpl = b.add_template("sinter", off, rad)
    spheres, clumps = [], []
    rng = np.random.default_rng(3)
    n_pairs = 40
    sphere_v = rng.uniform(-1.0, 1.0, (n_pairs, 3))
    sphere_w = rng.uniform(-60.0, 60.0, (n_pairs, 3))
    for i in range(n_pairs):
        x0 = (SPACING * i, 0.0, 0.0)
        spheres.append(b.add_spheres(world, [x0], R, m, velocities=sphere_v[i:i + 1], omegas=sphere_w[i:i + 1])[0])
        clumps.append(_add_clump(b, world, tpl, m, i))
    model, state = b.finalize(device)
    q0 = state.orientations()[spheres]
    sim = Simulation(model, state, SolverOptions(dt=DT, force_dt=True))
    sim.advance(STEPS)
    s = sim.state
    t = STEPS * DT
    x0s = np.column_stack([SPACING * np.arange(n_pairs), np.zeros(n_pairs), np.zeros(n_pairs)])
    x = s.positions()[spheres]
    assert np.allclose(x - (x0s + sphere_v * t + 0.5 * G * t * t), 0.5 * G * t * DT, rtol=0, atol=1e-12)
    assert np.allclose(s.velocities()[spheres], sphere_v + G * t, rtol=0, atol=1e-12)
    assert np.allclose(s.angular_velocities()[spheres], sphere_w, rtol=1e-14, atol=0)  # L / I, no torque
    starts = model.bodies.sphere_start.numpy()
    assert np.array_equal(s.sphere_positions()[starts[spheres]], x)
    for k in range(n_pairs):
        w = sphere_w[k]
        angle = np.linalg.norm(w) * t
        r = np.concatenate([w / np.linalg.norm(w) * math.sin(angle / 2), [math.cos(angle / 2)]])
        assert np.allclose(s.orientations()[spheres[k]], _quat_mul(r, q0[k]), rtol=0, atol=1e-12)

    for i in (0, 1, 31, 32, n_pairs - 1):
        ba, ma = _builder()
        wa = ba.add_world()
        ta = ba.add_template("sinter", off, rad)
        alone = _add_clump(ba, wa, ta, ma, i)
        sa = Simulation(*ba.finalize(device), SolverOptions(dt=DT, force_dt=True))
        sa.advance(STEPS)
        c = clumps[i]
        for got, ref in ((s.positions(), sa.state.positions()), (s.orientations(), sa.state.orientations()),
                         (s.velocities(), sa.state.velocities()),
                         (s.angular_velocities(), sa.state.angular_velocities())):
            assert np.array_equal(got[c], ref[alone])
        ms = starts[c]
        assert np.array_equal(s.sphere_positions()[ms:ms + 3], sa.state.sphere_positions()[:3])


def test_single_sphere_bodies_sit_at_their_centre_of_mass(device):
    """The fast path places a one-sphere body's sphere at the body's position: the builder
    must give every such body (free spheres and clumps of a one-sphere template) a zero
    offset and isotropic inertia, so that the general path would place it there too."""
    b, m = _builder()
    w = b.add_world()
    b.add_spheres(w, [(0.0, 0.0, 0.0), (0.1, 0.0, 0.0)], [R, 2 * R], m)
    one = b.add_template("one", [(0.3, -0.2, 0.7)], [1.0])
    b.add_clumps(w, one, [(0.2, 0.0, 0.0)], [R], m, orientations=[(0.0, 0.6, 0.0, 0.8)])
    model, _ = b.finalize(device)
    count = model.bodies.sphere_count.numpy()
    assert np.all(count == 1)
    assert np.all(model.spheres.offset.numpy() == 0.0)
    inv_i = model.bodies.inv_inertia.numpy()
    assert np.all(inv_i == inv_i[:, :1])


def _pile(device, aliased: bool):
    """64 spheres of two radii dropped with spins into a box of planes (pair and wall contacts,
    friction and rolling); ``aliased`` False gives the model's states a sphere-position array of
    their own, as a model with clumps has."""
    from dem.state import State

    b, m = _builder()
    w = b.add_world(domain_lo=(-1.0, -1.0, -1.0), domain_hi=(1.0, 1.0, 1.0))
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(3)
    pos = (g + 0.5) * 2.1 * R + rng.uniform(-0.1, 0.1, (64, 3)) * R
    radii = np.where(np.arange(64) % 3 == 0, 0.8 * R, R)
    b.add_spheres(w, pos, radii, m, velocities=rng.uniform(-0.2, 0.2, (64, 3)), omegas=rng.uniform(-50, 50, (64, 3)))
    side = 4 * 2.1 * R
    for axis in range(3):
        for s in (0, 1):
            p = np.zeros(3)
            p[axis] = s * side
            nrm = np.zeros(3)
            nrm[axis] = 1.0 - 2.0 * s
            b.add_plane(w, p, nrm, m)
    model, state = b.finalize(device)
    if not aliased:
        model.spheres_are_bodies = False
        state = State.from_host(model, model.host)
    return model, state


def test_sphere_positions_are_the_body_positions_where_every_body_is_a_sphere(device):
    """A model of single spheres only keeps one position array per state (sphere_x is body_x);
    its trajectory (positions, orientations, velocities, loads, pair and wall history) is bit
    for bit that of the same model with a separate sphere-position array. A model with a clump
    keeps two arrays."""
    model, state = _pile(device, True)
    assert model.spheres_are_bodies and state.kin.sphere_x is state.kin.body_x
    ref_model, ref_state = _pile(device, False)
    assert ref_state.kin.sphere_x is not ref_state.kin.body_x
    # owner threads on every device: their loads are summed in one order per owner, so that a GPU
    # too gives the two models' trajectories to the bit (its slot threads add them in any order)
    opt = SolverOptions(dt=DT / 5, pair_threads="owner")
    sims = [Simulation(mo, st, opt) for mo, st in ((model, state), (ref_model, ref_state))]
    for sim in sims:
        sim.advance(2000)
    a, r = (s.state for s in sims)
    assert a.kin.sphere_x is a.kin.body_x and sims[0]._spare.kin.sphere_x is sims[0]._spare.kin.body_x
    assert np.array_equal(r.sphere_positions(), r.positions())
    for name in ("body_x", "body_q", "body_v", "body_w", "body_L", "body_active"):
        assert np.array_equal(getattr(a.kin, name).numpy(), getattr(r.kin, name).numpy()), name
    for got, ref in ((a.loads.f, r.loads.f), (a.loads.t, r.loads.t), (a.pair_xi, r.pair_xi), (a.pair_mr, r.pair_mr),
                     (a.wall_hist.slot, r.wall_hist.slot), (a.wall_hist.count, r.wall_hist.count)):
        assert np.array_equal(got.numpy(), ref.numpy())
    assert np.count_nonzero(np.linalg.norm(a.pair_xi.numpy(), axis=1)) > 5  # sliding contacts were there
    assert np.count_nonzero(a.wall_hist.count.numpy()) > 5

    b, m = _builder()
    w = b.add_world()
    b.add_spheres(w, [(0.0, 0.0, 0.0)], [R], m)
    _add_clump(b, w, b.add_template("sinter", *sinter_template()), m, 1)
    mixed, st = b.finalize(device)
    assert not mixed.spheres_are_bodies and st.kin.sphere_x is not st.kin.body_x


def test_near_wall_records_follow_the_near_wall_list(device):
    """wall_forces reads each near-wall sphere's body, world, radius, material, body mass, rolling
    inertia and candidate walls from the records in list order (dem.contacts.near_wall_records):
    after a run with list rebuilds they are those of the list's spheres."""
    model, state = _pile(device, True)
    sim = Simulation(model, state, SolverOptions(dt=DT / 5))
    sim.advance(1500)
    sv = sim.solver
    n = sv.n_near
    assert n > 10 and sv.pairs.builds > 1
    near = sv.near.numpy()[:n]
    nr = sv.near_records
    assert np.array_equal(nr.body.numpy()[:n], model.spheres.body.numpy()[near])
    assert np.array_equal(nr.world.numpy()[:n], model.spheres.world.numpy()[near])
    assert np.array_equal(nr.radius.numpy()[:n], model.spheres.radius.numpy()[near])
    assert np.array_equal(nr.material.numpy()[:n], model.spheres.material.numpy()[near])
    assert np.array_equal(nr.i_roll.numpy()[:n], model.spheres.i_roll.numpy()[near])
    assert np.array_equal(nr.mass.numpy()[:n], model.bodies.mass.numpy()[model.spheres.body.numpy()[near]])
    nc = sv.wall_ncand.numpy()[near]
    assert np.array_equal(nr.ncand.numpy()[:n], nc)
    slots = np.arange(n * 8).reshape(n, 8) % 8 < np.maximum(nc, 0)[:, None]
    assert np.array_equal(nr.cand.numpy()[:n * 8].reshape(n, 8)[slots],
                          sv.wall_cand.numpy().reshape(-1, 8)[near][slots])


def test_wall_history_is_slot_major_on_the_device_and_sphere_major_on_the_host(device):
    """The device keeps slot m of sphere s at m * n_spheres + s; State.wall_history gives the
    slots sphere by sphere (s * slots + m, as snapshot files keep them) and set_wall_history
    takes them back unchanged."""
    from dem.state import MAX_WALL_CONTACTS as SLOTS

    model, state = _pile(device, True)
    sim = Simulation(model, state, SolverOptions(dt=DT / 5))
    sim.advance(1500)
    st = sim.state
    ns = model.n_spheres
    wh = st.wall_history()
    rec = st.wall_hist.slot.numpy().copy()  # one record per slot (dem.layout.WallSlot)
    assert rec.dtype.itemsize in (32, 64) and st.wall_hist.slot.ptr % 64 == 0  # a record: one cache line
    raw = {name: np.asarray(rec[name]) for name in ("wall", "sub", "xi", "mr")}
    count = wh["count"]
    assert np.count_nonzero(count) > 5 and count.max() >= 2  # a sphere in a corner: two slots
    for s in np.nonzero(count)[0]:
        for m in range(count[s]):
            for name in raw:
                assert np.array_equal(wh[name][s * SLOTS + m], raw[name][m * ns + s])
        assert set(wh["wall"][s * SLOTS:s * SLOTS + count[s]]) <= set(range(model.n_walls))
    st.set_wall_history(wh["count"], wh["wall"], wh["sub"], wh["xi"], wh["mr"])
    assert np.array_equal(st.wall_hist.slot.numpy(), rec)
