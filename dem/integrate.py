"""Time integration of rigid bodies: symplectic Euler (default) and velocity Verlet.

Translation: v += (F/m + g) dt, x += v dt. Rotation: the angular momentum L (world
frame) takes the torque, then the orientation is advanced by the symmetric
splitting of Dullweber, Reich and Leimkuhler (1997) over the principal axes, which
is exact for a sphere and keeps |L| and the energy of a free body bounded without
drift. Each step also places the body's spheres, removes bodies that leave their
world's domain and records the first non-finite body.
"""

import warp as wp

from .layout import Bodies, Kinematics, Loads, Spheres
from .precision import quat, real, vec3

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


@wp.func
def advance_orientation(q: quat, L: vec3, inv_i: vec3, dt: real):
    """Orientation after dt of a free body with angular momentum L (world frame);
    returns (q_new, omega_new in the world frame)."""
    L_b = wp.quat_rotate_inv(q, L)
    if inv_i[0] == inv_i[1] and inv_i[1] == inv_i[2]:
        w = L * inv_i[0]
        wl = wp.length(w)
        if wl > real(0.0):
            q = wp.quat_from_axis_angle(w / wl, wl * dt) * q
        return wp.normalize(q), w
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
def _finite3(a: vec3):
    return wp.isfinite(a[0]) and wp.isfinite(a[1]) and wp.isfinite(a[2])


@wp.func
def _place_and_check(
    b: int, x: vec3, q: quat, v: vec3, L: vec3, w: vec3, bo: Bodies, sp: Spheres, out: Kinematics,
    lo: wp.array(dtype=vec3), hi: wp.array(dtype=vec3), removed: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32),
):
    out.body_x[b] = x
    out.body_q[b] = q
    out.body_v[b] = v
    out.body_L[b] = L
    out.body_w[b] = w
    active = int(1)
    if not (_finite3(x) and _finite3(v) and _finite3(w)):
        wp.atomic_min(flags, FLAG_BAD_BODY, b)
    world = bo.world[b]
    dlo = lo[world]
    dhi = hi[world]
    if x[0] < dlo[0] or x[1] < dlo[1] or x[2] < dlo[2] or x[0] > dhi[0] or x[1] > dhi[1] or x[2] > dhi[2]:
        active = 0
        wp.atomic_add(removed, world, 1)
        flags[FLAG_REMOVED] = 1
        flags[FLAG_REBUILD] = 1
    out.body_active[b] = active
    s0 = bo.sphere_start[b]
    for s in range(s0, s0 + bo.sphere_count[b]):
        out.sphere_x[s] = x + wp.quat_rotate(q, sp.offset[s])


@wp.func
def _copy_inactive(b: int, bo: Bodies, kin: Kinematics, out: Kinematics):
    out.body_x[b] = kin.body_x[b]
    out.body_q[b] = kin.body_q[b]
    out.body_v[b] = kin.body_v[b]
    out.body_L[b] = kin.body_L[b]
    out.body_w[b] = kin.body_w[b]
    out.body_active[b] = 0
    s0 = bo.sphere_start[b]
    for s in range(s0, s0 + bo.sphere_count[b]):
        out.sphere_x[s] = kin.sphere_x[s]


@wp.kernel
def euler_step(
    bo: Bodies, sp: Spheres, kin: Kinematics, loads: Loads, gravity: vec3, dt: real, out: Kinematics,
    lo: wp.array(dtype=vec3), hi: wp.array(dtype=vec3), removed: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32),
):
    b = wp.tid()
    if kin.body_active[b] == 0:
        _copy_inactive(b, bo, kin, out)
        return
    v = kin.body_v[b] + (loads.f[b] * bo.inv_mass[b] + gravity) * dt
    x = kin.body_x[b] + v * dt
    L = kin.body_L[b] + loads.t[b] * dt
    q, w = advance_orientation(kin.body_q[b], L, bo.inv_inertia[b], dt)
    _place_and_check(b, x, q, v, L, w, bo, sp, out, lo, hi, removed, flags)


@wp.kernel
def verlet_drift(
    bo: Bodies, sp: Spheres, kin: Kinematics, loads: Loads, gravity: vec3, dt: real, out: Kinematics,
    lo: wp.array(dtype=vec3), hi: wp.array(dtype=vec3), removed: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32),
):
    """First half of velocity Verlet: half kick with the old loads, then drift."""
    b = wp.tid()
    if kin.body_active[b] == 0:
        _copy_inactive(b, bo, kin, out)
        return
    h = real(0.5) * dt
    v = kin.body_v[b] + (loads.f[b] * bo.inv_mass[b] + gravity) * h
    x = kin.body_x[b] + v * dt
    L = kin.body_L[b] + loads.t[b] * h
    q, w = advance_orientation(kin.body_q[b], L, bo.inv_inertia[b], dt)
    _place_and_check(b, x, q, v, L, w, bo, sp, out, lo, hi, removed, flags)


@wp.kernel
def verlet_kick(bo: Bodies, loads: Loads, gravity: vec3, dt: real, kin: Kinematics):
    """Second half of velocity Verlet: half kick with the new loads (in place)."""
    b = wp.tid()
    if kin.body_active[b] == 0:
        return
    h = real(0.5) * dt
    kin.body_v[b] = kin.body_v[b] + (loads.f[b] * bo.inv_mass[b] + gravity) * h
    L = kin.body_L[b] + loads.t[b] * h
    kin.body_L[b] = L
    inv_i = bo.inv_inertia[b]
    L_b = wp.quat_rotate_inv(kin.body_q[b], L)
    kin.body_w[b] = wp.quat_rotate(kin.body_q[b], vec3(L_b[0] * inv_i[0], L_b[1] * inv_i[1], L_b[2] * inv_i[2]))
