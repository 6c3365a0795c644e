"""Device array bundles (Warp structs) that kernels take as arguments.

Static data (the Model) and per-step data (the State) are kept apart: a kernel
reads a :class:`Bodies` and :class:`Spheres` (static), a :class:`Kinematics`
(positions and velocities of one state), and writes forces or a new state.
Indices: bodies ``b``, spheres ``s``, walls ``k``, worlds ``w``, materials ``m``.
"""

import warp as wp

from .precision import PRECISION, quat, real, vec3


@wp.struct
class Bodies:
    """Rigid bodies (a free sphere is a body with one sphere)."""

    mass: wp.array(dtype=real)
    inv_mass: wp.array(dtype=real)
    inertia: wp.array(dtype=vec3)  # principal moments, kg m^2
    inv_inertia: wp.array(dtype=vec3)
    world: wp.array(dtype=wp.int32)
    sphere_start: wp.array(dtype=wp.int32)
    sphere_count: wp.array(dtype=wp.int32)


@wp.struct
class Spheres:
    """Spheres: free spheres and clump members."""

    body: wp.array(dtype=wp.int32)
    offset: wp.array(dtype=vec3)  # centre in the body's principal frame, m
    radius: wp.array(dtype=real)
    material: wp.array(dtype=wp.int32)
    world: wp.array(dtype=wp.int32)
    i_roll: wp.array(dtype=real)  # I + m r^2 of the owning body about the contact, kg m^2


@wp.struct
class PairParams:
    """Interaction table: index ((w * M) + a) * M + b for worlds w, materials a, b."""

    n_materials: wp.int32
    mu_s: wp.array(dtype=real)
    mu_r: wp.array(dtype=real)
    beta: wp.array(dtype=real)
    e_star: wp.array(dtype=real)  # index a * M + b
    g_star: wp.array(dtype=real)


@wp.struct
class Kinematics:
    """Positions and velocities of one state."""

    body_x: wp.array(dtype=vec3)  # centre of mass
    body_q: wp.array(dtype=quat)  # body principal frame -> world
    body_v: wp.array(dtype=vec3)
    body_w: wp.array(dtype=vec3)  # angular velocity, world frame
    body_L: wp.array(dtype=vec3)  # angular momentum about the centre of mass, world frame
    body_active: wp.array(dtype=wp.int32)
    sphere_x: wp.array(dtype=vec3)
    # what the rounding of the last drift took from body_x, given back in the next one
    # (compensated summation; float32 only, dem.precision.COMPENSATED_DRIFT: zeros in float64)
    body_x_carry: wp.array(dtype=vec3)
    # the same for a clump's orientation (dem.integrate.orientation_increment; a single sphere's
    # orientation enters no force and carries none)
    body_q_carry: wp.array(dtype=quat)


@wp.struct
class Loads:
    """Force and torque accumulators on bodies (torque about the centre of mass)."""

    f: wp.array(dtype=vec3)
    t: wp.array(dtype=vec3)


@wp.struct
class SlotLoads:
    """Each neighbour-list slot's contact of a step, written per slot and summed per sphere
    afterwards (``SolverOptions(pair_threads="gather")``): whether the pair touches, the force
    on the owner (the partner takes its opposite) and the torques on the owner's and the
    partner's bodies about their centres. Scratch of one step: no history, never saved."""

    touch: wp.array(dtype=wp.int32)
    f: wp.array(dtype=vec3)
    t_owner: wp.array(dtype=vec3)
    t_partner: wp.array(dtype=vec3)


@wp.struct
class Walls:
    """Wall primitives in their frame at t = 0, their motion schedules and current pose."""

    kind: wp.array(dtype=wp.int32)
    moving: wp.array(dtype=wp.int32)  # 1 if the wall has a motion schedule
    material: wp.array(dtype=wp.int32)
    flags: wp.array(dtype=wp.int32)
    center: wp.array(dtype=vec3)
    ex: wp.array(dtype=vec3)
    ey: wp.array(dtype=vec3)
    ez: wp.array(dtype=vec3)
    size: wp.array(dtype=vec3)
    mesh: wp.array(dtype=wp.uint64)
    vertex_start: wp.array(dtype=wp.int32)
    vertices: wp.array(dtype=vec3)
    triangles: wp.array(dtype=wp.int32)  # 3 per triangle, indices local to the wall's mesh
    triangle_start: wp.array(dtype=wp.int32)
    pivot: wp.array(dtype=vec3)
    axis: wp.array(dtype=vec3)
    extent: wp.array(dtype=real)  # bound of |p - pivot| over the wall's points; -1 if unbounded (plane)
    tr_start: wp.array(dtype=wp.int32)
    tr_count: wp.array(dtype=wp.int32)
    tr_t: wp.array(dtype=real)
    tr_v: wp.array(dtype=vec3)
    rot_start: wp.array(dtype=wp.int32)
    rot_count: wp.array(dtype=wp.int32)
    rot_t: wp.array(dtype=real)
    rot_w: wp.array(dtype=real)
    # pose at the current time
    disp: wp.array(dtype=vec3)
    rot: wp.array(dtype=quat)
    vel: wp.array(dtype=vec3)
    omega: wp.array(dtype=vec3)
    # bound of the distance any point of the wall has travelled since t = 0 (path length of
    # the schedules: monotonic in t), now and when the wall-candidate lists were built
    path: wp.array(dtype=real)
    path_ref: wp.array(dtype=real)
    # per-world ranges (walls are sorted by world)
    world_start: wp.array(dtype=wp.int32)
    world_count: wp.array(dtype=wp.int32)
    # total contact force exerted by particles on each wall (diagnostic)
    force: wp.array(dtype=vec3)


@wp.struct
class WallSlot:
    """One wall-contact history slot: the (wall, sub-element) key and the stored springs in one
    record (56 bytes in float64, 32 in float32: one cache line, where four arrays took four)."""

    wall: wp.int32
    sub: wp.int32
    xi: vec3
    mr: vec3
    if PRECISION == "float64":
        pad: wp.float64  # 64 bytes: a record never straddles two cache lines


@wp.struct
class WallHistory:
    """Per-sphere slots of wall contacts (:class:`WallSlot` records). Slot m of sphere s is
    entry m * n_spheres + s (slot-major: the first slots of neighbouring spheres, the ones a
    wall's contacts use, share cache lines); :meth:`dem.state.State.wall_history` gives them
    sphere by sphere, as separate fields."""

    count: wp.array(dtype=wp.int32)  # slots in use per sphere
    slot: wp.array(dtype=WallSlot)


@wp.struct
class Prescribed:
    """The device side of :class:`dem.control.Control`: when each wall's motion started,
    which walls are still in the run and which worlds are frozen."""

    wall_start: wp.array(dtype=wp.int32)  # step at which the wall's schedules have time 0
    wall_held: wp.array(dtype=wp.int32)  # 1 while a held motion waits for its start
    world_frozen: wp.array(dtype=wp.int32)  # 1 if the world is frozen (not advanced)
    any_frozen: wp.array(dtype=wp.int32)  # [0]: 1 if any world is frozen (else kernels skip the per-world test)
    wall_enabled: wp.array(dtype=wp.int32)  # 0 once a wall is taken out of the run
