"""Diagnostics of a state: energies and contact counts."""

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .layout import Kinematics, Spheres


@wp.kernel
def _count_pair_contacts(kin: Kinematics, sp: Spheres, offsets: wp.array(dtype=wp.int32),
                         counts: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32),
                         out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if kin.body_active[sp.body[i]] == 0:
        return
    o0 = offsets[i]
    n = int(0)
    for k in range(o0, o0 + counts[i]):
        j = nbr[k]
        if kin.body_active[sp.body[j]] != 0 and wp.length(kin.sphere_x[i] - kin.sphere_x[j]) < sp.radius[i] + sp.radius[j]:
            n += 1
    wp.atomic_add(out, 0, n)


def contact_counts(sim) -> tuple[int, int]:
    """(particle-particle contacts, particle-wall contacts) in the current state."""
    m = sim.model
    p = sim.solver.pairs
    out = wp.zeros(1, dtype=wp.int32, device=m.device)
    if m.n_spheres and p.valid:
        wp.launch(_count_pair_contacts, m.n_spheres,
                  inputs=[sim.state.kin, m.spheres, p.offsets, p.counts, p.nbr, out], device=m.device)
    walls = int(sim.state.wall_hist.count.numpy().sum())
    return int(out.numpy()[0]), walls


def kinetic_energy(model, state, per_world: bool = False):
    """Translational + rotational kinetic energy (J), total or per world."""
    v = state.velocities()
    w = state.angular_velocities()
    L = state.kin.body_L.numpy().astype(float)
    active = state.active()
    e = 0.5 * model.host["body_mass"] * np.einsum("ij,ij->i", v, v) + 0.5 * np.einsum("ij,ij->i", w, L)
    e = np.where(active, e, 0.0)
    if per_world:
        return np.bincount(model.host["body_world"], weights=e, minlength=model.n_worlds)
    return float(e.sum())


def potential_energy(model, state, per_world: bool = False):
    """Gravitational potential energy -m g . x (J) relative to the origin."""
    g = np.asarray(model.gravity)
    e = -model.host["body_mass"] * (state.positions() @ g)
    e = np.where(state.active(), e, 0.0)
    if per_world:
        return np.bincount(model.host["body_world"], weights=e, minlength=model.n_worlds)
    return float(e.sum())
