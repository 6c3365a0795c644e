"""Diagnostics of a state: energies and contact counts."""

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .layout import Bodies, Kinematics, Spheres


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


@wp.kernel
def _body_energy_mass(kin: Kinematics, bo: Bodies, e: wp.array(dtype=wp.float64), m: wp.array(dtype=wp.float64)):
    i = wp.tid()
    if kin.body_active[i] == 0:
        e[i] = wp.float64(0.0)
        m[i] = wp.float64(0.0)
        return
    v = kin.body_v[i]
    mass = wp.float64(bo.mass[i])
    e[i] = wp.float64(0.5) * mass * wp.float64(wp.dot(v, v)) + wp.float64(0.5) * wp.float64(wp.dot(kin.body_w[i], kin.body_L[i]))
    m[i] = mass


def kinetic_energy_per_kg(model, state) -> np.ndarray:
    """Kinetic energy per kg of the active bodies of each world (J/kg; 0 for a world
    without active bodies), shape ``(n_worlds,)``.

    The energies are computed on the model's device; two arrays of one float per body come
    back (not the bodies' state), so a batch's stage checks cost little on a GPU. Equal to
    :func:`kinetic_energy` per world divided by the active mass, to round-off.

    Examples
    --------
    >>> from dem.builder import ModelBuilder
    >>> from dem.materials import Material, Interaction
    >>> b = ModelBuilder()
    >>> g = b.add_material(Material("glass", 2500.0, 2e10, 0.25))
    >>> b.set_interaction(g, g, Interaction(0.3, 0.0, 0.9))
    >>> w0, w1 = b.add_world(), b.add_world()
    >>> _ = b.add_sphere(w0, (0.0, 0.0, 1.0), 0.01, g, velocity=(2.0, 0.0, 0.0))
    >>> _ = b.add_sphere(w1, (0.0, 0.0, 1.0), 0.01, g)
    >>> model, state = b.finalize("cpu")
    >>> kinetic_energy_per_kg(model, state).tolist()     # 0.5 v^2 and at rest
    [2.0, 0.0]
    """
    n = model.n_bodies
    if n == 0:
        return np.zeros(model.n_worlds)
    e = wp.empty(n, dtype=wp.float64, device=model.device)
    m = wp.empty(n, dtype=wp.float64, device=model.device)
    wp.launch(_body_energy_mass, n, inputs=[state.kin, model.bodies, e, m], device=model.device)
    world = model.host["body_world"]
    energy = np.bincount(world, weights=e.numpy(), minlength=model.n_worlds)
    mass = np.bincount(world, weights=m.numpy(), minlength=model.n_worlds)
    return np.divide(energy, mass, out=np.zeros_like(energy), where=mass > 0)


def potential_energy(model, state, per_world: bool = False):
    """Gravitational potential energy -m g . x (J) relative to the origin."""
    g = np.asarray(model.gravity)
    e = -model.host["body_mass"] * (state.positions() @ g)
    e = np.where(state.active(), e, 0.0)
    if per_world:
        return np.bincount(model.host["body_world"], weights=e, minlength=model.n_worlds)
    return float(e.sum())
