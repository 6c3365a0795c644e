"""Contact stage: forces and torques of particle-particle and particle-wall contacts.

Kernels gather the data of each contact and call the force law of
:mod:`dem.contact_laws`; forces and torques are accumulated on bodies (torque
about the body's centre of mass), so that clump members act on their clump.

The wall helpers that take the engine's structs (``_contacts_with_wall``, ``_contact_at``,
``_wall_contact``) are forced inline: Warp passes struct arguments by value, and on the CPU
a call that is not inlined copies the Walls, Kinematics, history and other structs (a few
kB) every time, which made the wall-force kernel 4-5 times slower. Inlining changes no
result (bitwise equal trajectories on the CPU).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .contact_laws import ContactOptions, hertz_mindlin
from .launch import max_registers
from .layout import Bodies, Kinematics, Loads, PairParams, Prescribed, SlotLoads, Spheres, WallHistory, Walls
from .precision import PRECISION, real, vec3
from .state import MAX_WALL_CONTACTS
from .wall_geometry import (BOX, CYLINDER, EDGE_OR_VERTEX, FACE, MESH, PLANE, RECT, box_face, closest_on_disk,
                            closest_on_rect, closest_on_triangle, closest_on_tube)

MAXWC = wp.constant(MAX_WALL_CONTACTS)
MAX_WALL_CANDIDATES = 8  # walls near one sphere kept in the wall list
MAXCAND = wp.constant(MAX_WALL_CANDIDATES)
# relative margin that dwarfs the round-off of a squared distance and a squared radius in
# ``real``: a pair beyond it is apart for certain (dem.collision uses the same)
ROUND_MARGIN = 1e-10 if PRECISION == "float64" else 1e-5
_APART = wp.constant(real(1.0 + ROUND_MARGIN))


@wp.struct
class NearRecords:
    """The spheres of the near-wall list, in list order (entry m): body, world, radius, number
    of candidate walls (-1: every wall of the world) and the candidates (MAXCAND per entry),
    and what a contact needs of the sphere and its body: material, body mass, rolling inertia."""

    body: wp.array(dtype=wp.int32)
    world: wp.array(dtype=wp.int32)
    radius: wp.array(dtype=real)
    material: wp.array(dtype=wp.int32)
    mass: wp.array(dtype=real)  # the body's
    i_roll: wp.array(dtype=real)  # the sphere's rolling inertia (Spheres.i_roll)
    ncand: wp.array(dtype=wp.int32)
    cand: wp.array(dtype=wp.int32)


@wp.func(inline=True)  # see the module docstring: the engine's structs are not copied per call
def _pair_overlap(kin: Kinematics, sp: Spheres, i: int, j: int, x_i: vec3, r_i: real, x_j: vec3, r_j: real):
    """Whether listed spheres i and j (centres x, radii r, read once by the caller) touch (1; 0
    when apart or a body is out of the run: it exerts nothing and keeps no history), their
    centres' difference, distance and overlap."""
    d = x_i - x_j
    # most listed pairs are apart: tell them by the squared distance, without the square
    # root, where that is certain (ROUND_MARGIN dwarfs the round-off of both sides; the
    # exact test below decides the rest, so no decision changes)
    d2 = wp.dot(d, d)
    r_ij = r_i + r_j
    touch = int(0)
    dist = real(0.0)
    delta = real(0.0)
    # (the tests are written as "not apart", so that a non-finite position makes a contact, as
    # it always did: its loads spread the non-finite values that stop the run)
    if not (d2 > r_ij * r_ij * _APART):
        dist = wp.sqrt(d2)
        delta = r_ij - dist
        # an inactive body is tested after the distance: most pairs are apart
        if not (delta <= real(0.0) or dist <= real(0.0)):
            if kin.body_active[sp.body[i]] != 0 and kin.body_active[sp.body[j]] != 0:
                touch = 1
    return touch, d, dist, delta


@wp.func(inline=True)
def _pair_load(kin: Kinematics, sp: Spheres, pp: PairParams, k: int, j: int, x_i: vec3, r_i: real, x_j: vec3,
               r_j: real, d: vec3, dist: real, delta: real, X_i: vec3, v_bi: vec3, w_bi: vec3, mat_i: int, row: int, r_star: wp.array(dtype=real),
               m_star: wp.array(dtype=real), i_star: wp.array(dtype=real), xi_in: wp.array(dtype=vec3),
               mr_in: wp.array(dtype=vec3), dt: real, opt: ContactOptions):
    """The force and rolling torque of touching slot k (owner at x_i, whose body is at X_i with
    velocity v_bi and spin w_bi; partner j at x_j), the new tangential and rolling history, and
    both contact arms from the bodies' centres."""
    M = pp.n_materials
    n = d / dist
    c_i = r_i - real(0.5) * delta
    c_j = r_j - real(0.5) * delta
    arm_i = (x_i - c_i * n) - X_i
    bj = sp.body[j]
    arm_j = (x_j + c_j * n) - kin.body_x[bj]
    w_bj = kin.body_w[bj]
    v_rel = (v_bi + wp.cross(w_bi, arm_i)) - (kin.body_v[bj] + wp.cross(w_bj, arm_j))
    mat_j = sp.material[j]
    f, mroll, xi_new, mr_new = hertz_mindlin(
        n, delta, v_rel, w_bi - w_bj, xi_in[k], mr_in[k],
        pp.e_star[mat_i * M + mat_j], pp.g_star[mat_i * M + mat_j], r_star[k], m_star[k], i_star[k],
        pp.beta[row + mat_j], pp.mu_s[row + mat_j], pp.mu_r[row + mat_j], dt, opt,
    )
    return f, mroll, xi_new, mr_new, arm_i, arm_j


@wp.kernel(cuda_max_registers=max_registers("pair_forces"))
def pair_forces(
    kin: Kinematics,
    sp: Spheres,
    pp: PairParams,
    offsets: wp.array(dtype=wp.int32),
    counts: wp.array(dtype=wp.int32),
    nbr: wp.array(dtype=wp.int32),
    owner: wp.array(dtype=wp.int32),
    r_star: wp.array(dtype=real),
    m_star: wp.array(dtype=real),
    i_star: wp.array(dtype=real),
    xi_in: wp.array(dtype=vec3),
    mr_in: wp.array(dtype=vec3),
    xi_out: wp.array(dtype=vec3),
    mr_out: wp.array(dtype=vec3),
    dt: real,
    opt: ContactOptions,
    loads: Loads,
    frozen: wp.array(dtype=wp.int32),
    any_frozen: wp.array(dtype=wp.int32),
    n_spheres: int,
    chunk: int,
):
    """Pair contacts of owner spheres tid*chunk ... (chunks amortise the CPU's per-thread
    cost); spheres of frozen worlds keep their history and exert nothing (each slot's world
    is looked up only while some world is frozen, ``any_frozen[0]``).

    The owners' list slots are contiguous (CSR), so the kernel runs over them as one loop,
    the owner of each slot read from ``owner``: no loop per owner, whose trip counts (0, 1,
    2 ... at random) the CPU mispredicts. An owner's forces and torques are summed over its
    contacts and added to its body once, when the next owner with a contact comes or at the
    end: the loads take the same additions in the same order as a loop per owner (the slots
    in between are apart and add nothing), so the result is the same to the last bit. The
    pair's effective radius, mass and rolling inertia come from the list (computed at its
    build, :class:`dem.collision.PairList`): no division for them at every step."""
    zero = vec3(real(0.0), real(0.0), real(0.0))
    M = pp.n_materials
    first = wp.tid() * chunk
    last = wp.min(first + chunk, n_spheres) - 1
    # a build that did not fit lists slots past the capacity (the step is then void and taken again)
    k_end = wp.min(offsets[last] + counts[last], nbr.shape[0])
    # the owner whose sums are open (-1: none) and its body data, read at its first contact
    cur = int(-1)
    b_cur = int(0)
    X_i = zero
    v_bi = zero
    w_bi = zero
    mat_i = int(0)
    row = int(0)
    f_sum = zero
    t_sum = zero
    some_frozen = any_frozen[0] != 0
    for k in range(offsets[first], k_end):
        i = owner[k]
        if some_frozen:
            if frozen[sp.world[i]] != 0:
                xi_out[k] = xi_in[k]
                mr_out[k] = mr_in[k]
                continue
        j = nbr[k]
        x_i = kin.sphere_x[i]
        r_i = sp.radius[i]
        x_j = kin.sphere_x[j]
        r_j = sp.radius[j]
        touch, d, dist, delta = _pair_overlap(kin, sp, i, j, x_i, r_i, x_j, r_j)
        if touch == 0:
            xi_out[k] = zero
            mr_out[k] = zero
            continue
        if i != cur:
            if cur >= 0:
                wp.atomic_add(loads.f, b_cur, f_sum)
                wp.atomic_add(loads.t, b_cur, t_sum)
            cur = i
            b_cur = sp.body[i]
            f_sum = zero
            t_sum = zero
            X_i = kin.body_x[b_cur]
            v_bi = kin.body_v[b_cur]
            w_bi = kin.body_w[b_cur]
            mat_i = sp.material[i]
            row = (sp.world[i] * M + mat_i) * M
        f, mroll, xi_new, mr_new, arm_i, arm_j = _pair_load(kin, sp, pp, k, j, x_i, r_i, x_j, r_j, d, dist, delta,
                                                            X_i, v_bi, w_bi, mat_i, row, r_star, m_star, i_star,
                                                            xi_in, mr_in, dt, opt)
        xi_out[k] = xi_new
        mr_out[k] = mr_new
        f_sum += f
        t_sum += wp.cross(arm_i, f) + mroll
        bj = sp.body[j]
        wp.atomic_add(loads.f, bj, -f)
        wp.atomic_add(loads.t, bj, wp.cross(arm_j, -f) - mroll)
    if cur >= 0:
        wp.atomic_add(loads.f, b_cur, f_sum)
        wp.atomic_add(loads.t, b_cur, t_sum)


@wp.func(inline=True)
def _slot_contact(kin: Kinematics, sp: Spheres, pp: PairParams, k: int, owner: wp.array(dtype=wp.int32),
                  nbr: wp.array(dtype=wp.int32), r_star: wp.array(dtype=real), m_star: wp.array(dtype=real),
                  i_star: wp.array(dtype=real), xi_in: wp.array(dtype=vec3), mr_in: wp.array(dtype=vec3),
                  xi_out: wp.array(dtype=vec3), mr_out: wp.array(dtype=vec3), dt: real, opt: ContactOptions,
                  frozen: wp.array(dtype=wp.int32), any_frozen: wp.array(dtype=wp.int32)):
    """The contact of list slot k, its history written: whether it touches (0 also for a frozen
    world's slot, whose history is kept), the owner's and the partner's bodies, the force on the
    owner and the torques on both bodies about their centres."""
    zero = vec3(real(0.0), real(0.0), real(0.0))
    i = owner[k]
    bi = int(0)
    bj = int(0)
    touch = int(0)
    f = zero
    t_i = zero
    t_j = zero
    if any_frozen[0] != 0 and frozen[sp.world[i]] != 0:
        xi_out[k] = xi_in[k]
        mr_out[k] = mr_in[k]
    else:
        j = nbr[k]
        x_i = kin.sphere_x[i]
        r_i = sp.radius[i]
        x_j = kin.sphere_x[j]
        r_j = sp.radius[j]
        touch, d, dist, delta = _pair_overlap(kin, sp, i, j, x_i, r_i, x_j, r_j)
        if touch == 0:
            xi_out[k] = zero
            mr_out[k] = zero
        else:
            M = pp.n_materials
            bi = sp.body[i]
            bj = sp.body[j]
            mat_i = sp.material[i]
            f, mroll, xi_new, mr_new, arm_i, arm_j = _pair_load(kin, sp, pp, k, j, x_i, r_i, x_j, r_j, d, dist, delta,
                                                                kin.body_x[bi], kin.body_v[bi], kin.body_w[bi], mat_i,
                                                                (sp.world[i] * M + mat_i) * M, r_star, m_star, i_star,
                                                                xi_in, mr_in, dt, opt)
            xi_out[k] = xi_new
            mr_out[k] = mr_new
            t_i = wp.cross(arm_i, f) + mroll
            t_j = wp.cross(arm_j, -f) - mroll
    return touch, bi, bj, f, t_i, t_j


@wp.kernel(cuda_max_registers=max_registers("pair_forces_slot"))
def pair_forces_slot(
    kin: Kinematics,
    sp: Spheres,
    pp: PairParams,
    offsets: wp.array(dtype=wp.int32),
    counts: wp.array(dtype=wp.int32),
    nbr: wp.array(dtype=wp.int32),
    owner: wp.array(dtype=wp.int32),
    r_star: wp.array(dtype=real),
    m_star: wp.array(dtype=real),
    i_star: wp.array(dtype=real),
    xi_in: wp.array(dtype=vec3),
    mr_in: wp.array(dtype=vec3),
    xi_out: wp.array(dtype=vec3),
    mr_out: wp.array(dtype=vec3),
    dt: real,
    opt: ContactOptions,
    loads: Loads,
    frozen: wp.array(dtype=wp.int32),
    any_frozen: wp.array(dtype=wp.int32),
    n_spheres: int,
):
    """:func:`pair_forces` with one thread per list slot (a GPU's, launched over the list's
    capacity; threads past the device's length exit): neighbouring threads read neighbouring
    slots, no thread loops over an owner's partners while the rest of its warp waits, and
    no sums stay open across slots (fewer registers). Both bodies' loads are added per slot,
    in whatever order the threads come: the same loads to round-off."""
    k = wp.tid()
    if k >= wp.min(offsets[n_spheres - 1] + counts[n_spheres - 1], nbr.shape[0]):
        return
    touch, bi, bj, f, t_i, t_j = _slot_contact(kin, sp, pp, k, owner, nbr, r_star, m_star, i_star, xi_in, mr_in,
                                               xi_out, mr_out, dt, opt, frozen, any_frozen)
    if touch != 0:
        wp.atomic_add(loads.f, bi, f)
        wp.atomic_add(loads.t, bi, t_i)
        wp.atomic_add(loads.f, bj, -f)
        wp.atomic_add(loads.t, bj, t_j)


@wp.kernel(cuda_max_registers=max_registers("pair_slot_loads"))
def pair_slot_loads(
    kin: Kinematics,
    sp: Spheres,
    pp: PairParams,
    offsets: wp.array(dtype=wp.int32),
    counts: wp.array(dtype=wp.int32),
    nbr: wp.array(dtype=wp.int32),
    owner: wp.array(dtype=wp.int32),
    r_star: wp.array(dtype=real),
    m_star: wp.array(dtype=real),
    i_star: wp.array(dtype=real),
    xi_in: wp.array(dtype=vec3),
    mr_in: wp.array(dtype=vec3),
    xi_out: wp.array(dtype=vec3),
    mr_out: wp.array(dtype=vec3),
    dt: real,
    opt: ContactOptions,
    sl: SlotLoads,
    frozen: wp.array(dtype=wp.int32),
    any_frozen: wp.array(dtype=wp.int32),
    n_spheres: int,
):
    """:func:`pair_forces_slot` without atomics: each slot's contact is written to the slot
    (``sl``: whether it touches, the force on the owner, the torques on both bodies), and
    :func:`gather_pair_loads` sums them per sphere afterwards."""
    k = wp.tid()
    if k >= wp.min(offsets[n_spheres - 1] + counts[n_spheres - 1], nbr.shape[0]):
        return
    touch, bi, bj, f, t_i, t_j = _slot_contact(kin, sp, pp, k, owner, nbr, r_star, m_star, i_star, xi_in, mr_in,
                                               xi_out, mr_out, dt, opt, frozen, any_frozen)
    sl.touch[k] = touch
    if touch != 0:
        sl.f[k] = f
        sl.t_owner[k] = t_i
        sl.t_partner[k] = t_j


@wp.kernel
def gather_pair_loads(sp: Spheres, offsets: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32),
                      nbr: wp.array(dtype=wp.int32), by_partner: wp.array(dtype=wp.int32),
                      partner_start: wp.array(dtype=wp.int32), sl: SlotLoads, loads: Loads, n_spheres: int,
                      chunk: int):
    """The pair loads of spheres tid*chunk ... from the slots :func:`pair_slot_loads` wrote: a
    sphere's own slots (it owns them: contiguous in the list) and the slots that list it as the
    partner (``by_partner[partner_start[s]:partner_start[s + 1]]``, in slot order, built with the
    list: :class:`dem.collision.PairList`), summed in slot order and added to its body once.
    Only spheres of one body add to the same loads, so a model of single spheres gets the same
    loads on every run, whatever order the threads come in."""
    zero = vec3(real(0.0), real(0.0), real(0.0))
    first = wp.tid() * chunk
    for s in range(first, wp.min(first + chunk, n_spheres)):
        f = zero
        t = zero
        n = int(0)
        o = offsets[s]
        for k in range(o, wp.min(o + counts[s], nbr.shape[0])):
            if sl.touch[k] != 0:
                f += sl.f[k]
                t += sl.t_owner[k]
                n += 1
        for q in range(partner_start[s], partner_start[s + 1]):
            k = by_partner[q]
            if sl.touch[k] != 0:
                f -= sl.f[k]
                t += sl.t_partner[k]
                n += 1
        if n > 0:
            b = sp.body[s]
            wp.atomic_add(loads.f, b, f)
            wp.atomic_add(loads.t, b, t)


@wp.func
def _schedule_weights(times: wp.array(dtype=real), s0: int, n: int, s: int, t: real):
    """For entry s of a piecewise-constant schedule (entries s0 .. s0+n-1, sorted by
    start time): the time spent in it up to t, and 1.0 if it is the active entry at t."""
    t0 = times[s]
    t1 = t + real(1.0)
    if s + 1 < s0 + n:
        t1 = times[s + 1]
    span = wp.max(wp.min(t, t1) - t0, real(0.0))
    active = real(0.0)
    if t0 <= t and t < t1:
        active = real(1.0)
    return span, active


@wp.func
def _wall_motion(wa: Walls, k: int, t: real):
    """Displacement, velocity, rotation angle and rate of wall k at time t, and the bound
    of the distance its points have travelled since t = 0 (translation path plus
    rotation path times the wall's extent)."""
    d = vec3(real(0.0), real(0.0), real(0.0))
    v = vec3(real(0.0), real(0.0), real(0.0))
    path = real(0.0)
    s0 = wa.tr_start[k]
    n = wa.tr_count[k]
    for s in range(s0, s0 + n):
        span, active = _schedule_weights(wa.tr_t, s0, n, s, t)
        d += wa.tr_v[s] * span
        v += wa.tr_v[s] * active
        path += wp.length(wa.tr_v[s]) * span
    angle = real(0.0)
    om = real(0.0)
    turned = real(0.0)
    s0 = wa.rot_start[k]
    n = wa.rot_count[k]
    for s in range(s0, s0 + n):
        span, active = _schedule_weights(wa.rot_t, s0, n, s, t)
        angle += wa.rot_w[s] * span
        om += wa.rot_w[s] * active
        turned += wp.abs(wa.rot_w[s]) * span
    path += turned * wp.max(wa.extent[k], real(0.0))
    return d, v, angle, om, path


@wp.func
def _local_time(ctl: Prescribed, k: int, step: int, dt: real):
    """Time of wall k's schedules at ``step``: 0 while a held motion waits, else the steps
    since its start times dt (exact integers until the one multiplication)."""
    if ctl.wall_held[k] != 0:
        return real(0.0)
    return real(step - ctl.wall_start[k]) * dt


@wp.kernel
def wall_poses(wa: Walls, ctl: Prescribed, clock: wp.array(dtype=wp.int32), offset: int, dt: real,
               drift_offset: int, half_skin: real, flags: wp.array(dtype=wp.int32)):
    """Displacement, rotation, velocity and angular velocity of every wall at step
    ``clock[0] + offset`` (the step number lives on the device: a captured run of steps
    reads it there, and no launch argument changes from step to step). With ``drift_offset``
    >= 0, also ask for new wall-candidate lists (flags[0] = 1) once a moving wall may have
    travelled more than half the skin at step ``clock[0] + drift_offset`` since the lists
    were built (with the spheres' own half-skin test no contact can be missed): a step's
    last wall update carries the check, so that it costs no launch of its own."""
    k = wp.tid()
    step = clock[0] + offset
    d, v, angle, om, path = _wall_motion(wa, k, _local_time(ctl, k, step, dt))
    if ctl.wall_held[k] != 0:
        # a held motion rests at its pose of time 0: no surface velocity (the schedules' rates
        # at time 0 are those it will start with, which would drag what touches the wall)
        v = vec3(real(0.0), real(0.0), real(0.0))
        om = real(0.0)
    ax = wa.axis[k]
    wa.disp[k] = d
    wa.rot[k] = wp.quat_from_axis_angle(ax, angle)
    wa.vel[k] = v
    wa.omega[k] = ax * om
    wa.path[k] = path
    if drift_offset >= 0 and wa.moving[k] != 0:
        d, v, angle, om, path = _wall_motion(wa, k, _local_time(ctl, k, clock[0] + drift_offset, dt))
        if path - wa.path_ref[k] > half_skin:
            flags[0] = 1


@wp.func(inline=True)  # see the module docstring: wall structs are not copied per call
def _wall_contact(
    s: int, k: int, sub: int, n_l: vec3, delta: real, nslot: int, b: int, r: real, world: int, mat_i: int,
    mass: real, i_roll: real,
    kin: Kinematics, sp: Spheres, bo: Bodies, pp: PairParams, wa: Walls,
    hist_in: WallHistory, hist_out: WallHistory, dt: real, opt: ContactOptions, loads: Loads,
):
    """Apply one wall contact of sphere s (normal n_l in the wall's t = 0 frame, overlap
    delta), storing its history in slot nslot if there is room. b, r, world, mat_i, mass and
    i_roll are the sphere's body, radius, world, material, body mass and rolling inertia."""
    n = n_l
    if wa.moving[k] != 0:
        n = wp.quat_rotate(wa.rot[k], n_l)
    x = kin.sphere_x[s]
    c = r - real(0.5) * delta
    p = x - c * n
    X = kin.body_x[b]
    arm = p - X
    w_b = kin.body_w[b]
    om = wa.omega[k]
    v_wall = wa.vel[k] + wp.cross(om, p - (wa.pivot[k] + wa.disp[k]))
    v_rel = kin.body_v[b] + wp.cross(w_b, arm) - v_wall
    zero = vec3(real(0.0), real(0.0), real(0.0))
    xi_old = zero
    mr_old = zero
    ns = hist_in.count.shape[0]  # slot m of sphere s at m * ns + s (dem.layout.WallHistory)
    for m in range(hist_in.count[s]):
        q = m * ns + s  # one record: key and springs on one line (fields read in place, not copied)
        if hist_in.slot[q].wall == k and hist_in.slot[q].sub == sub:
            xi_old = hist_in.slot[q].xi
            mr_old = hist_in.slot[q].mr
    M = pp.n_materials
    mat_w = wa.material[k]
    idx = (world * M + mat_i) * M + mat_w
    f, mroll, xi_new, mr_new = hertz_mindlin(
        n, delta, v_rel, w_b - om, xi_old, mr_old, pp.e_star[mat_i * M + mat_w], pp.g_star[mat_i * M + mat_w],
        r, mass, i_roll, pp.beta[idx], pp.mu_s[idx], pp.mu_r[idx], dt, opt,
    )
    wp.atomic_add(loads.f, b, f)
    wp.atomic_add(loads.t, b, wp.cross(arm, f) + mroll)
    wp.atomic_add(wa.force, k, -f)
    if nslot < MAXWC:
        q = nslot * ns + s
        hist_out.slot[q].wall = k
        hist_out.slot[q].sub = sub
        hist_out.slot[q].xi = xi_new
        hist_out.slot[q].mr = mr_new


@wp.func(inline=True)  # see the module docstring: wall structs are not copied per call
def _contact_at(
    s: int, k: int, sub: int, xl: vec3, cp: vec3, fallback: vec3, reach: real, apply: int, nslot: int, b: int,
    r: real, world: int, mat_i: int, mass: real, i_roll: real,
    kin: Kinematics, sp: Spheres, bo: Bodies, pp: PairParams, wa: Walls,
    hist_in: WallHistory, hist_out: WallHistory, dt: real, opt: ContactOptions, loads: Loads,
):
    """Count (and with ``apply`` exert) the contact of sphere s, at xl in the wall's t = 0
    frame, with the point cp of surface ``sub`` of wall k, if closer than ``reach``; the normal
    is ``fallback`` where the centre lies on the surface. Returns the new slot count."""
    dv = xl - cp
    dist = wp.length(dv)
    if dist < reach:
        if apply != 0:
            nl = fallback
            if dist > real(0.0):
                nl = dv / dist
            _wall_contact(s, k, sub, nl, r - dist, nslot, b, r, world, mat_i, mass, i_roll, kin, sp, bo, pp, wa,
                          hist_in, hist_out, dt, opt, loads)
        nslot += 1
    return nslot


@wp.func
def _mesh_triangle(wa: Walls, k: int, f: int):
    t0 = wa.triangle_start[k] + 3 * f
    v0 = wa.vertex_start[k]
    return wa.vertices[v0 + wa.triangles[t0]], wa.vertices[v0 + wa.triangles[t0 + 1]], wa.vertices[v0 + wa.triangles[t0 + 2]]


@wp.func(inline=True)  # see the module docstring: wall structs are not copied per call
def _contacts_with_wall(
    s: int, r: real, k: int, reach: real, apply: int, nslot: int, b: int, world: int, mat_i: int, mass: real,
    i_roll: real, kin: Kinematics, sp: Spheres, bo: Bodies, pp: PairParams, wa: Walls,
    hist_in: WallHistory, hist_out: WallHistory, dt: real, opt: ContactOptions, loads: Loads,
):
    """Find the contacts of sphere s (radius r) with wall k closer than ``reach`` (centre to
    surface). With ``apply`` the contacts (reach = radius) exert forces and fill history slots;
    returns nslot plus the number found. b, world, mat_i, mass, i_roll: see :func:`_wall_contact`
    (read only with ``apply``)."""
    x = kin.sphere_x[s]
    xl = x
    if wa.moving[k] != 0:
        pivot = wa.pivot[k]
        xl = pivot + wp.quat_rotate_inv(wa.rot[k], x - pivot - wa.disp[k])
    kind = wa.kind[k]
    c = wa.center[k]
    ez = wa.ez[k]
    if kind == PLANE:
        g = wp.dot(xl - c, ez)
        if g < reach and g > -r:
            if apply != 0:
                _wall_contact(s, k, 0, ez, r - g, nslot, b, r, world, mat_i, mass, i_roll, kin, sp, bo, pp, wa,
                              hist_in, hist_out, dt, opt, loads)
            nslot += 1
    elif kind == RECT or kind == BOX:
        nsub = 1
        if kind == BOX:
            nsub = 6
        for sub in range(nsub):
            if (wa.flags[k] >> sub) & 1 == 1:
                continue
            fc = c
            fn = ez
            fu = wa.ex[k]
            fv = wa.ey[k]
            hu = wa.size[k][0]
            hv = wa.size[k][1]
            if kind == BOX:
                fc, fn, fu, fv, hu, hv = box_face(sub, c, wa.ex[k], wa.ey[k], ez, wa.size[k])
            fallback = fn
            if kind == BOX and sub % 2 == 1:
                fallback = -fn  # centre on the face: push into the box (box_face: odd faces are +axis)
            cp = closest_on_rect(xl, fc, fn, fu, fv, hu, hv)
            nslot = _contact_at(s, k, sub, xl, cp, fallback, reach, apply, nslot, b, r, world, mat_i, mass, i_roll,
                                kin, sp, bo, pp, wa, hist_in, hist_out, dt, opt, loads)
    elif kind == CYLINDER:
        radius = wa.size[k][0]
        hz = wa.size[k][1]
        for sub in range(3):
            if sub > 0 and (wa.flags[k] >> (sub - 1)) & 1 == 0:
                continue
            cp = c
            fallback = ez
            if sub == 0:
                cp, er = closest_on_tube(xl, c, ez, radius, hz)
                fallback = -er
            elif sub == 1:
                cp = closest_on_disk(xl, c - hz * ez, ez, radius)
            else:
                cp = closest_on_disk(xl, c + hz * ez, ez, radius)
                fallback = -ez
            nslot = _contact_at(s, k, sub, xl, cp, fallback, reach, apply, nslot, b, r, world, mat_i, mass, i_roll,
                                kin, sp, bo, pp, wa, hist_in, hist_out, dt, opt, loads)
    elif kind == MESH:
        lo = wp.vec3(wp.float32(xl[0] - reach), wp.float32(xl[1] - reach), wp.float32(xl[2] - reach))
        hi = wp.vec3(wp.float32(xl[0] + reach), wp.float32(xl[1] + reach), wp.float32(xl[2] + reach))
        # first pass: is any contact in a face interior?
        any_face = int(0)
        face = int(0)
        query = wp.mesh_query_aabb(wa.mesh[k], lo, hi)
        while wp.mesh_query_aabb_next(query, face):
            a, bb, cc = _mesh_triangle(wa, k, face)
            cp, region = closest_on_triangle(xl, a, bb, cc)
            if region == FACE and wp.length(xl - cp) < reach:
                any_face = 1
        query = wp.mesh_query_aabb(wa.mesh[k], lo, hi)
        while wp.mesh_query_aabb_next(query, face):
            a, bb, cc = _mesh_triangle(wa, k, face)
            cp, region = closest_on_triangle(xl, a, bb, cc)
            dv = xl - cp
            dist = wp.length(dv)
            if dist >= reach:
                continue
            keep = int(1)
            if region == EDGE_OR_VERTEX and apply != 0 and any_face == 1:
                keep = 0
            elif apply != 0:
                # keep a contact point once: from the lowest triangle index that gives the same point
                # in the same region (a shared edge or vertex; also a point on a shared edge that two
                # triangles both class as interior, which rounding decides: FMA on a GPU does)
                tol = real(1e-9) * r
                other = int(0)
                q2 = wp.mesh_query_aabb(wa.mesh[k], lo, hi)
                while wp.mesh_query_aabb_next(q2, other):
                    if other < face:
                        a2, b2, c2 = _mesh_triangle(wa, k, other)
                        cp2, region2 = closest_on_triangle(xl, a2, b2, c2)
                        if region2 == region and wp.length(cp2 - cp) <= tol:
                            keep = 0
            if keep == 1:
                if apply != 0:
                    nl = wp.normalize(wp.cross(bb - a, cc - a))
                    if dist > real(0.0):
                        nl = dv / dist
                    _wall_contact(s, k, face, nl, r - dist, nslot, b, r, world, mat_i, mass, i_roll, kin, sp, bo,
                                  pp, wa, hist_in, hist_out, dt, opt, loads)
                nslot += 1
    return nslot


@wp.kernel
def wall_candidates(
    kin: Kinematics, sp: Spheres, bo: Bodies, pp: PairParams, wa: Walls, hist: WallHistory, skin: real,
    dt: real, opt: ContactOptions, loads: Loads, cand: wp.array(dtype=wp.int32), ncand: wp.array(dtype=wp.int32),
    ctl: Prescribed,
):
    """Walls of its world within radius + skin of each sphere (at their current pose;
    :func:`wall_poses` asks for new lists before a moving wall has gone half the skin);
    ncand = -1 when there are more than MAXCAND (then every wall is checked)."""
    s = wp.tid()
    world = sp.world[s]
    r = sp.radius[s]
    n = int(0)
    k0 = wa.world_start[world]
    if kin.body_active[sp.body[s]] != 0:
        for k in range(k0, k0 + wa.world_count[world]):
            near = int(0)
            if ctl.wall_enabled[k] == 0:
                continue  # taken out of the run
            if wa.moving[k] != 0 and wa.extent[k] < real(0.0) and wa.rot_count[k] > 0:
                near = 1  # a turning unbounded plane: no travel bound, always a candidate
            else:
                near = _contacts_with_wall(s, r, k, r + skin, 0, 0, 0, 0, 0, real(0.0), real(0.0), kin, sp, bo, pp,
                                           wa, hist, hist, dt, opt, loads)
            if near > 0:
                if n < MAXCAND:
                    cand[s * MAXCAND + n] = k
                n += 1
    if n > MAXCAND:
        n = -1
    ncand[s] = n


@wp.kernel(cuda_max_registers=max_registers("wall_forces"))
def wall_forces(
    kin: Kinematics, sp: Spheres, bo: Bodies, pp: PairParams, wa: Walls,
    hist_in: WallHistory, hist_out: WallHistory, dt: real, opt: ContactOptions, loads: Loads,
    near: wp.array(dtype=wp.int32), near_count: wp.array(dtype=wp.int32), nr: NearRecords, ctl: Prescribed,
    capacity: int, chunk: int,
):
    """Wall contacts of the spheres listed in ``near`` (those with nearby walls), with what the
    step needs of each at hand in ``nr`` (:func:`near_wall_records`, in list order: a sphere
    without a contact touches only its position, its body's activity and its history count);
    launched over the list's ``capacity``, the threads past ``near_count[0]`` do nothing. Spheres
    of frozen worlds keep their wall history and exert nothing; walls taken out of the run
    (``ctl.wall_enabled``) are in no candidate list and skipped when every wall is checked."""
    first = wp.tid() * chunk
    for m in range(first, wp.min(first + chunk, wp.min(near_count[0], capacity))):
        s = near[m]
        nc = nr.ncand[m]
        world = nr.world[m]
        nslot = int(0)
        if ctl.world_frozen[world] != 0:
            nslot = hist_in.count[s]
            for m_slot in range(nslot):
                q = m_slot * hist_in.count.shape[0] + s
                hist_out.slot[q] = hist_in.slot[q]
        elif kin.body_active[nr.body[m]] != 0:
            r = nr.radius[m]
            b = nr.body[m]
            mat_i = nr.material[m]
            mass = nr.mass[m]
            i_roll = nr.i_roll[m]
            if nc > 0:
                for c in range(nc):
                    nslot = _contacts_with_wall(s, r, nr.cand[m * MAXCAND + c], r, 1, nslot, b, world, mat_i, mass,
                                                i_roll, kin, sp, bo, pp, wa, hist_in, hist_out, dt, opt, loads)
            else:
                k0 = wa.world_start[world]
                for k in range(k0, k0 + wa.world_count[world]):
                    if ctl.wall_enabled[k] != 0:
                        nslot = _contacts_with_wall(s, r, k, r, 1, nslot, b, world, mat_i, mass, i_roll, kin, sp, bo,
                                                    pp, wa, hist_in, hist_out, dt, opt, loads)
        hist_out.count[s] = wp.min(nslot, MAXWC)


@wp.kernel
def near_wall_records(near: wp.array(dtype=wp.int32), near_count: wp.array(dtype=wp.int32), sp: Spheres, bo: Bodies,
                      cand: wp.array(dtype=wp.int32), ncand: wp.array(dtype=wp.int32), nr: NearRecords):
    """What wall_forces reads of the m-th sphere of the near-wall list, in list order (derived
    from ``near``, ``cand`` and ``ncand``, which are indexed by sphere: one record per list
    entry instead of a gather from five arrays per step)."""
    m = wp.tid()
    if m >= near_count[0]:
        return
    s = near[m]
    nr.body[m] = sp.body[s]
    nr.world[m] = sp.world[s]
    nr.radius[m] = sp.radius[s]
    nr.material[m] = sp.material[s]
    nr.mass[m] = bo.mass[sp.body[s]]
    nr.i_roll[m] = sp.i_roll[s]
    nc = ncand[s]
    nr.ncand[m] = nc
    for c in range(wp.max(nc, 0)):
        nr.cand[m * MAXCAND + c] = cand[s * MAXCAND + c]


@wp.kernel
def near_wall_flags(ncand: wp.array(dtype=wp.int32), flag: wp.array(dtype=wp.int32), hist_a: WallHistory,
                    hist_b: WallHistory):
    """Flag spheres with nearby walls; clear the wall-contact counts of the others in both buffers."""
    s = wp.tid()
    if ncand[s] != 0:
        flag[s] = 1
    else:
        flag[s] = 0
        hist_a.count[s] = 0
        hist_b.count[s] = 0


@wp.kernel
def near_wall_scatter(flag: wp.array(dtype=wp.int32), pos: wp.array(dtype=wp.int32), near: wp.array(dtype=wp.int32),
                      near_count: wp.array(dtype=wp.int32)):
    """List the flagged spheres at their scanned positions; the last thread writes the
    list's length (on the device: no read-back)."""
    s = wp.tid()
    if flag[s] != 0:
        near[pos[s]] = s
    if s == flag.shape[0] - 1:
        near_count[0] = pos[s] + flag[s]
