"""Time integration of rigid bodies: symplectic Euler (default) and velocity Verlet.

Translation: v += (F/m + g) dt, x += v dt. Rotation: the angular momentum L (world
frame) takes the torque, then the orientation is advanced by the symmetric
splitting of Dullweber, Reich and Leimkuhler (1997) over the principal axes, which
is exact for a sphere and keeps |L| and the energy of a free body bounded without
drift. Each step also places the body's spheres, removes bodies that leave their
world's domain, records the first non-finite body and asks for a neighbour-list rebuild once
a sphere has moved more than half the skin since the last one.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .collision import moved_beyond
from .layout import Bodies, Kinematics, Loads, Spheres
from .precision import COMPENSATED_DRIFT, quat, real, vec3

FLAG_REBUILD = 0
FLAG_BAD_BODY = 1  # lowest index of a body with a non-finite state, or BIG
FLAG_REMOVED = 2
NO_BAD_BODY = 2**31 - 1


@wp.func
def _rotate_about(q: quat, L_b: vec3, axis: int, angle: real):
    e = vec3(real(0.0), real(0.0), real(0.0))
    e[axis] = real(1.0)
    r = wp.quat_from_axis_angle(e, angle)
    return q * r, wp.quat_rotate_inv(r, L_b)


@wp.func(inline=True)
def _spin(w: vec3, dt: real):
    """The rotation by w dt as a quaternion (series for sin and cos of small angles)."""
    h = real(0.5) * dt
    a2 = wp.dot(w, w) * h * h  # (half angle)^2
    c = real(1.0) - a2 * (real(0.5) - a2 * real(0.041666666666666664))
    s = h * (real(1.0) - a2 * (real(0.16666666666666666) - a2 * real(0.008333333333333333)))
    if a2 > real(1e-4):
        a = wp.sqrt(a2)
        c = wp.cos(a)
        s = wp.sin(a) * h / a
    return quat(w[0] * s, w[1] * s, w[2] * s, c)


@wp.func(inline=True)
def isotropic_orientation(q: quat, w: vec3, dt: real):
    """Orientation after dt of an isotropic body turning at w: the exact rotation by w dt."""
    return wp.normalize(_spin(w, dt) * q)


@wp.func(inline=True)
def sphere_orientation(q: quat, w: vec3, dt: real):
    """Orientation after dt of a single sphere turning at w (the integration's fast path): the
    rotation of :func:`isotropic_orientation`, renormalised by one Newton step for
    1 / sqrt(|p|^2) instead of ``normalize``. |p| is 1 to round-off, so (3 - |p|^2) / 2 is 1 / |p|
    to second order in that round-off: no square root and no division on the body's longest
    dependency chain. A single sphere's orientation enters no force (its sphere sits at the
    body's centre, w = L / I), so only the orientation itself differs from ``normalize``, by
    round-off."""
    p = _spin(w, dt) * q
    return p * (real(1.5) - real(0.5) * wp.dot(p, p))


@wp.func
def advance_orientation(q: quat, L: vec3, inv_i: vec3, dt: real):
    """Orientation after dt of a free body with angular momentum L (world frame);
    returns (q_new, omega_new in the world frame)."""
    if inv_i[0] == inv_i[1] and inv_i[1] == inv_i[2]:
        w = L * inv_i[0]
        return isotropic_orientation(q, w, dt), w
    L_b = wp.quat_rotate_inv(q, L)
    h = real(0.5) * dt
    q, L_b = _rotate_about(q, L_b, 0, L_b[0] * inv_i[0] * h)
    q, L_b = _rotate_about(q, L_b, 1, L_b[1] * inv_i[1] * h)
    q, L_b = _rotate_about(q, L_b, 2, L_b[2] * inv_i[2] * dt)
    q, L_b = _rotate_about(q, L_b, 1, L_b[1] * inv_i[1] * h)
    q, L_b = _rotate_about(q, L_b, 0, L_b[0] * inv_i[0] * h)
    q = wp.normalize(q)
    w_b = vec3(L_b[0] * inv_i[0], L_b[1] * inv_i[1], L_b[2] * inv_i[2])
    return q, wp.quat_rotate(q, w_b)


@wp.func
def compensated_add(a: vec3, d: vec3, carry: vec3):
    """a + d by Kahan's summation: d less ``carry`` (what the last rounding took) added to a;
    returns the sum and what this rounding took from it, the next step's carry (exact in the
    engine's arithmetic)."""
    y = d - carry
    s = a + y
    return s, (s - a) - y


@wp.func
def compensated_add(a: quat, d: quat, carry: quat):
    """:func:`compensated_add` of orientations (a clump's turn, :func:`orientation_increment`)."""
    y = d - carry
    s = a + y
    return s, (s - a) - y


@wp.func
def _turn_less_one(axis: int, angle: real):
    """The rotation by ``angle`` about principal axis ``axis`` less the identity, (e sin(a/2),
    cos(a/2) - 1), its scalar part from the half angle's series (no 1 - 1 cancellation)."""
    h = real(0.5) * angle
    h2 = h * h
    v = vec3(real(0.0), real(0.0), real(0.0))
    v[axis] = wp.sin(h)
    m = -h2 * (real(0.5) - h2 * real(0.041666666666666664))
    if h2 > real(1e-4):
        s = wp.sin(real(0.5) * h)
        m = real(-2.0) * s * s
    return v, m


@wp.func
def _compose_less_one(v1: vec3, m1: real, v2: vec3, m2: real):
    """(r1 r2) - 1 from r1 - 1 = (v1, m1) and r2 - 1 = (v2, m2), in small terms only."""
    v = v1 + v2 + v1 * m2 + v2 * m1 + wp.cross(v1, v2)
    m = m1 + m2 + m1 * m2 - wp.dot(v1, v2)
    return v, m


@wp.func
def orientation_increment(q: quat, L: vec3, inv_i: vec3, dt: real):
    """:func:`advance_orientation` as an increment: (dq, omega_new) with q_new = q + dq to
    first order in the round-off, dq formed from the step's small rotation alone (its
    rotation less the identity, never a difference of two unit quaternions), so that a sum
    that carries its rounding error (:func:`compensated_add`) follows a slow turn in float32.
    A unit-length correction q (1 - |q|^2) / 2 is part of dq (no normalisation of its own)."""
    r_v = vec3(real(0.0), real(0.0), real(0.0))
    r_m = real(0.0)
    w = L * inv_i[0]
    if inv_i[0] == inv_i[1] and inv_i[1] == inv_i[2]:
        # the exact rotation by w dt on the left: (spin - 1) q
        w_len = wp.length(w)
        if w_len > real(0.0):
            r_v, r_m = _turn_less_one(0, w_len * dt)
            r_v = w * (r_v[0] / w_len)
        dq = quat(r_v[0], r_v[1], r_v[2], r_m) * q
    else:
        # the splitting of advance_orientation, its five turns composed as one: q r1 r2 r3 r4 r5
        L_b = wp.quat_rotate_inv(q, L)
        h = real(0.5) * dt
        for k in range(5):
            axis = 0
            f = h
            if k == 1 or k == 3:
                axis = 1
            if k == 2:
                axis = 2
                f = dt
            v_k, m_k = _turn_less_one(axis, L_b[axis] * inv_i[axis] * f)
            r_v, r_m = _compose_less_one(r_v, r_m, v_k, m_k)
            L_b = wp.quat_rotate_inv(quat(v_k[0], v_k[1], v_k[2], real(1.0) + m_k), L_b)
        dq = q * quat(r_v[0], r_v[1], r_v[2], r_m)
        w_b = vec3(L_b[0] * inv_i[0], L_b[1] * inv_i[1], L_b[2] * inv_i[2])
        w = wp.quat_rotate(q + dq, w_b)
    return dq + q * (real(0.5) * (real(1.0) - wp.dot(q, q))), w


@wp.func
def _outside(x: vec3, lo: vec3, hi: vec3):
    return x[0] < lo[0] or x[1] < lo[1] or x[2] < lo[2] or x[0] > hi[0] or x[1] > hi[1] or x[2] > hi[2]


@wp.func(inline=True)
def _nonfinite3(x: vec3, v: vec3, w: vec3):
    """Whether a component of x, v or w is NaN or infinite, without a branch per component: a
    finite a gives a * 0 = +-0, an infinite or NaN one NaN, and a sum of signed zeros is zero."""
    z = x * real(0.0) + v * real(0.0) + w * real(0.0)
    return z[0] + z[1] + z[2] != real(0.0)


@wp.func(inline=True)
def _single_sphere(n_s: int, inv_i: vec3):
    """A body of one sphere with isotropic inertia: the builder puts the sphere at the centre
    of mass (offset 0), so the sphere is at the body's position and w = L / I."""
    return n_s == 1 and inv_i[0] == inv_i[1] and inv_i[1] == inv_i[2]


@wp.kernel
def advance_bodies(
    bo: Bodies, sp: Spheres, kin: Kinematics, loads: Loads, gravity: vec3, dt: real, kick: real, out: Kinematics,
    lo: wp.array(dtype=vec3), hi: wp.array(dtype=vec3), removed: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32),
    frozen: wp.array(dtype=wp.int32), x_ref: wp.array(dtype=vec3), half_skin: real, orient_spheres: int,
    run: wp.array(dtype=wp.int32), n_bodies: int, chunk: int,
):
    """Kick by ``kick`` (dt for symplectic Euler, dt/2 for the first half of velocity Verlet),
    drift by dt, place the spheres, remove bodies outside their world's domain (no new
    lists for that: the contact kernels skip bodies out of the run, as after
    :meth:`dem.solver.Solver.refresh_loads`) and record the lowest non-finite body.
    Bodies tid*chunk ... (chunks amortise the CPU's per-thread cost). Bodies out of the
    run and bodies of frozen worlds are copied; after a run's first step (``run[COPY_PARKED]``)
    only those whose output buffer marks their activity otherwise (a body removed in the step
    before). Every sphere placed (or copied) is checked against ``x_ref``, its position at the
    last neighbour-list build: one that moved more than ``half_skin`` sets
    ``flags[FLAG_REBUILD]`` (:func:`dem.collision.moved_beyond`; no pass over the spheres of its
    own).

    Single spheres (:func:`_single_sphere`) take a fast path: the sphere is placed at the
    body's position (no rotation of an offset), w = L / I, and the orientation is advanced
    by :func:`sphere_orientation` (renormalised without a square root or a division, so
    that it no longer needs a pass of its own to overlap across bodies), or with
    ``orient_spheres`` 0 (``Model.sphere_orientation`` False) copied: it enters no force."""
    first = wp.tid() * chunk
    for b in range(first, wp.min(first + chunk, n_bodies)):
        s0 = bo.sphere_start[b]
        n_s = bo.sphere_count[b]
        world = bo.world[b]
        if kin.body_active[b] == 0 or frozen[world] != 0:
            if run[COPY_PARKED] == 0 and out.body_active[b] == kin.body_active[b]:
                continue  # both buffers hold it already (a removal reaches the other buffer the step after)
            out.body_x[b] = kin.body_x[b]
            out.body_x_carry[b] = kin.body_x_carry[b]
            out.body_q_carry[b] = kin.body_q_carry[b]
            out.body_q[b] = kin.body_q[b]
            out.body_v[b] = kin.body_v[b]
            out.body_L[b] = kin.body_L[b]
            out.body_w[b] = kin.body_w[b]
            out.body_active[b] = kin.body_active[b]
            for s in range(s0, s0 + n_s):
                xs = kin.sphere_x[s]
                out.sphere_x[s] = xs
                if moved_beyond(xs, x_ref[s], half_skin):
                    flags[FLAG_REBUILD] = 1
            continue
        v = kin.body_v[b] + (loads.f[b] * bo.inv_mass[b] + gravity) * kick
        if wp.static(COMPENSATED_DRIFT):  # the drift with its rounding error carried (float32)
            x, x_carry = compensated_add(kin.body_x[b], v * dt, kin.body_x_carry[b])
            out.body_x_carry[b] = x_carry
        else:
            x = kin.body_x[b] + v * dt
        L = kin.body_L[b] + loads.t[b] * kick
        inv_i = bo.inv_inertia[b]
        w = L
        if _single_sphere(n_s, inv_i):
            w = L * inv_i[0]
            out.sphere_x[s0] = x
            if orient_spheres != 0:
                out.body_q[b] = sphere_orientation(kin.body_q[b], w, dt)
            else:
                out.body_q[b] = kin.body_q[b]
            if moved_beyond(x, x_ref[s0], half_skin):
                flags[FLAG_REBUILD] = 1
        else:
            if wp.static(COMPENSATED_DRIFT):  # the turn as an increment, its rounding carried as the drift's
                dq, w_c = orientation_increment(kin.body_q[b], L, inv_i, dt)
                q, q_carry = compensated_add(kin.body_q[b], dq, kin.body_q_carry[b])
                out.body_q_carry[b] = q_carry
            else:
                q, w_c = advance_orientation(kin.body_q[b], L, inv_i, dt)
            w = w_c
            out.body_q[b] = q
            for s in range(s0, s0 + n_s):
                xs = x + wp.quat_rotate(q, sp.offset[s])
                out.sphere_x[s] = xs
                if moved_beyond(xs, x_ref[s], half_skin):
                    flags[FLAG_REBUILD] = 1
        out.body_x[b] = x
        out.body_v[b] = v
        out.body_L[b] = L
        out.body_w[b] = w
        active = int(1)
        if _nonfinite3(x, v, w):
            wp.atomic_min(flags, FLAG_BAD_BODY, b)
        if _outside(x, lo[world], hi[world]):
            active = 0
            wp.atomic_add(removed, world, 1)
            flags[FLAG_REMOVED] = 1
        out.body_active[b] = active


@wp.kernel
def verlet_kick(bo: Bodies, loads: Loads, gravity: vec3, dt: real, kin: Kinematics, frozen: wp.array(dtype=wp.int32),
                n_bodies: int, chunk: int):
    """Second half of velocity Verlet: half kick with the new loads (in place)."""
    h = real(0.5) * dt
    first = wp.tid() * chunk
    for b in range(first, wp.min(first + chunk, n_bodies)):
        if kin.body_active[b] == 0 or frozen[bo.world[b]] != 0:
            continue
        kin.body_v[b] = kin.body_v[b] + (loads.f[b] * bo.inv_mass[b] + gravity) * h
        L = kin.body_L[b] + loads.t[b] * h
        kin.body_L[b] = L
        inv_i = bo.inv_inertia[b]
        q = kin.body_q[b]
        L_b = wp.quat_rotate_inv(q, L)
        kin.body_w[b] = wp.quat_rotate(q, vec3(L_b[0] * inv_i[0], L_b[1] * inv_i[1], L_b[2] * inv_i[2]))


@wp.func
def _begin(i: int, flags: wp.array(dtype=wp.int32), removed_in: wp.array(dtype=wp.int32),
           removed_out: wp.array(dtype=wp.int32)):
    if i == FLAG_BAD_BODY:
        flags[i] = NO_BAD_BODY
    elif i < flags.shape[0]:
        flags[i] = 0
    if i < removed_in.shape[0]:
        removed_out[i] = removed_in[i]


@wp.kernel
def begin_step(flags: wp.array(dtype=wp.int32), removed_in: wp.array(dtype=wp.int32),
               removed_out: wp.array(dtype=wp.int32)):
    """Reset the step's flags and carry the per-world removal counts into the output state
    (one launch instead of two copies)."""
    _begin(wp.tid(), flags, removed_in, removed_out)


@wp.kernel
def begin_step_clearing(flags: wp.array(dtype=wp.int32), removed_in: wp.array(dtype=wp.int32),
                        removed_out: wp.array(dtype=wp.int32), f: wp.array(dtype=vec3), t: wp.array(dtype=vec3),
                        wall_force: wp.array(dtype=vec3)):
    """:func:`begin_step`, and the loads that the step's contacts add to cleared (the bodies'
    forces and torques, the walls' forces): one launch instead of four, a GPU's policy
    (:func:`dem.launch.clears_in_begin_step`), where each is a node of the step's graph."""
    i = wp.tid()
    _begin(i, flags, removed_in, removed_out)
    zero = vec3(real(0.0), real(0.0), real(0.0))
    if i < f.shape[0]:
        f[i] = zero
        t[i] = zero
    if i < wall_force.shape[0]:
        wall_force[i] = zero


# ---------------------------------------------------------------- a run of steps on the device
# The record of a run of steps (:meth:`dem.solver.Solver.run`), an int32 array the host
# writes once before the run and reads once after it: the steps go on while RUN is 1 (the
# condition of the captured loop and of every captured step); CLOCK is the step number of the
# current state (the wall kernels read it there), TARGET the step at which the run ends; a
# step that makes a body non-finite, or a neighbour-list rebuild that overflows, stops the
# run on the device, with the reason in STOP and the body and step in BAD_BODY and BAD_STEP.
RUN = 0
CLOCK = 1
TARGET = 2
STOP = 3
BAD_BODY = 4
BAD_STEP = 5
REMOVED_ANY = 6  # 1 if a body left its domain during the run
BAD_WORLD = 7  # the world of BAD_BODY
# 1 until the run's first step is committed: in that step the bodies out of the run and those of
# frozen worlds are copied into the output state (between runs the host may have written either
# buffer: a pour, a restored snapshot); after it both buffers hold them alike, and the copy is
# skipped for a body whose output buffer already has its activity. Within a run only this kernel
# changes a body's activity (a removal); frozen worlds and wall motions change between runs
COPY_PARKED = 8
RUN_SLOTS = 9
STOP_NONE = 0
STOP_DONE = 1  # TARGET reached
STOP_BAD = 2  # a body became non-finite: the step was not taken (its output buffer is void)
STOP_OVERFLOW = 3  # the neighbour list did not fit: the host grows it and goes on
STOP_HOST = 4  # a device check asked for the host after a step (dem.settling): the run ends there
_OVERFLOW = wp.constant(1)  # dem.collision.OVERFLOW


@wp.kernel
def stop_on_overflow(run: wp.array(dtype=wp.int32), status: wp.array(dtype=wp.int32)):
    """After a neighbour-list rebuild: stop the run if the list did not fit (the step is then
    taken after the host has grown the list)."""
    if status[_OVERFLOW] != 0:
        run[RUN] = 0
        run[STOP] = STOP_OVERFLOW


@wp.kernel
def set_flag(a: wp.array(dtype=wp.int32), index: int, value: int):
    a[index] = value


@wp.kernel
def end_step(run: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32), need_loads: wp.array(dtype=wp.int32),
             body_world: wp.array(dtype=wp.int32), verlet: int):
    """Close a step: on a non-finite body, record it (body, world, step) and stop the run without
    advancing the clock (the output state is void, the input the last finite one); else
    advance the clock and stop at the target. Nothing once the run has stopped (a rebuild
    that overflowed, :func:`stop_on_overflow`: the step is void and is taken again)."""
    if run[RUN] == 0:
        return
    if verlet != 0:
        need_loads[0] = 0  # the new state's loads are those of its configuration
    bad = flags[FLAG_BAD_BODY]
    if bad != NO_BAD_BODY:
        run[RUN] = 0
        run[STOP] = STOP_BAD
        run[BAD_BODY] = bad
        run[BAD_WORLD] = body_world[bad]
        run[BAD_STEP] = run[CLOCK] + 1
        flags[FLAG_REBUILD] = 0
        return
    if flags[FLAG_REMOVED] != 0:
        run[REMOVED_ANY] = 1
    run[COPY_PARKED] = 0
    c = run[CLOCK] + 1
    run[CLOCK] = c
    if c >= run[TARGET]:
        run[RUN] = 0
        run[STOP] = STOP_DONE
