"""Inserting and removing bodies during a run (pouring, striking off).

Bodies added to the builder with ``active=False`` wait outside the simulation;
:func:`activate` places them and sets them moving, :func:`deactivate` takes bodies
out (they no longer interact and are not integrated).
"""

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .layout import Bodies, Kinematics, Spheres
from .precision import quat, real, vec3


@wp.kernel
def _activate(ids: wp.array(dtype=wp.int32), x: wp.array(dtype=vec3), q: wp.array(dtype=quat), v: wp.array(dtype=vec3),
              bo: Bodies, sp: Spheres, kin: Kinematics):
    k = wp.tid()
    b = ids[k]
    kin.body_x[b] = x[k]
    kin.body_x_carry[b] = vec3(real(0.0), real(0.0), real(0.0))  # placed exactly: nothing owed
    kin.body_q[b] = q[k]
    kin.body_q_carry[b] = quat(real(0.0), real(0.0), real(0.0), real(0.0))
    kin.body_v[b] = v[k]
    zero = vec3(real(0.0), real(0.0), real(0.0))
    kin.body_w[b] = zero
    kin.body_L[b] = zero
    kin.body_active[b] = 1
    s0 = bo.sphere_start[b]
    for s in range(s0, s0 + bo.sphere_count[b]):
        kin.sphere_x[s] = x[k] + wp.quat_rotate(q[k], sp.offset[s])


@wp.kernel
def _deactivate(ids: wp.array(dtype=wp.int32), kin: Kinematics):
    kin.body_active[ids[wp.tid()]] = 0


def activate(sim, body_ids, positions, velocities=None, orientations=None):
    """Insert waiting bodies at ``positions`` (n, 3) with ``velocities`` (n, 3) and
    ``orientations`` (n, 4; default: as built). Angular velocities start at zero."""
    m = sim.model
    ids = np.asarray(body_ids, dtype=np.int32).reshape(-1)
    n = len(ids)
    if n == 0:
        return
    if ids.min() < 0 or ids.max() >= m.n_bodies:
        raise ValueError(f"body id {int(ids.max() if ids.max() >= m.n_bodies else ids.min())} is out of range "
                         f"0..{m.n_bodies - 1}")
    pos = np.asarray(positions, dtype=float).reshape(n, 3)
    vel = np.zeros((n, 3)) if velocities is None else np.asarray(velocities, dtype=float).reshape(n, 3)
    q = m.host["body_q"][ids] if orientations is None else np.asarray(orientations, dtype=float).reshape(n, 4)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(q))):
        raise ValueError("activate: positions, velocities and orientations must be finite")
    dev = m.device
    st = sim.state
    wp.launch(_activate, n, inputs=[wp.array(ids, dtype=wp.int32, device=dev), wp.array(pos, dtype=vec3, device=dev),
                                     wp.array(q / np.linalg.norm(q, axis=1)[:, None], dtype=quat, device=dev),
                                     wp.array(vel, dtype=vec3, device=dev), m.bodies, m.spheres, st.kin], device=dev)
    sim.solver.invalidate()


def deactivate(sim, body_ids):
    """Take bodies out of the simulation."""
    ids = np.asarray(body_ids, dtype=np.int32).reshape(-1)
    if len(ids) == 0:
        return
    m = sim.model
    if ids.min() < 0 or ids.max() >= m.n_bodies:
        raise ValueError(f"body id out of range 0..{m.n_bodies - 1}")
    wp.launch(_deactivate, len(ids), inputs=[wp.array(ids, dtype=wp.int32, device=m.device), sim.state.kin],
              device=m.device)
    sim.solver.invalidate()
