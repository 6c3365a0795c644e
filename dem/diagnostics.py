"""Diagnostics of a state: energies and contact counts."""

import weakref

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


class WorldBodies:
    """Every world's bodies in index order, on the model's device (a CSR list): world ``w``'s
    bodies are ``ids[start[w]:start[w + 1]]``. The per-world sums of :func:`world_ke` walk
    them in this order, which is :func:`numpy.bincount`'s, so that a sum over a world is the
    same float whether the host or the device takes it."""

    def __init__(self, model):
        world = np.asarray(model.host["body_world"], np.int64)
        order = np.argsort(world, kind="stable").astype(np.int32)
        start = np.concatenate([[0], np.cumsum(np.bincount(world, minlength=model.n_worlds))]).astype(np.int32)
        self.n_worlds = model.n_worlds
        self.ids = wp.array(order if len(order) else np.zeros(1, np.int32), dtype=wp.int32, device=model.device)
        self.start = wp.array(start, dtype=wp.int32, device=model.device)


_WORLD_BODIES = weakref.WeakKeyDictionary()


def world_bodies(model) -> WorldBodies:
    """The :class:`WorldBodies` of ``model`` (made once per model)."""
    wb = _WORLD_BODIES.get(model)
    if wb is None:
        wb = _WORLD_BODIES[model] = WorldBodies(model)
    return wb


@wp.func
def world_ke(w: int, start: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32), e: wp.array(dtype=wp.float64),
             m: wp.array(dtype=wp.float64)):
    """Kinetic energy per kg of world ``w`` from the bodies' energies ``e`` and masses ``m``
    (:func:`_body_energy_mass`): both summed in body order, then divided (0 without mass)."""
    en = wp.float64(0.0)
    ma = wp.float64(0.0)
    for k in range(start[w], start[w + 1]):
        b = ids[k]
        en = en + e[b]
        ma = ma + m[b]
    ke = wp.float64(0.0)
    if ma > wp.float64(0.0):
        ke = en / ma
    return ke


@wp.kernel
def _world_ke(start: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32), e: wp.array(dtype=wp.float64),
              m: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
    w = wp.tid()
    out[w] = world_ke(w, start, ids, e, m)


def kinetic_energy_per_kg(model, state) -> np.ndarray:
    """Kinetic energy per kg of the active bodies of each world (J/kg; 0 for a world
    without active bodies), shape ``(n_worlds,)``.

    Computed on the model's device, one float per world read back (not the bodies'
    state), so a batch's stage checks cost little on a GPU. Each world's energy and mass
    are summed in body order (:func:`world_ke`, the order of :func:`numpy.bincount`) and
    divided: the same floats as the per-world checks of :mod:`dem.settling`. Equal to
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
    out = wp.empty(model.n_worlds, dtype=wp.float64, device=model.device)
    wp.launch(_body_energy_mass, n, inputs=[state.kin, model.bodies, e, m], device=model.device)
    wb = world_bodies(model)
    wp.launch(_world_ke, model.n_worlds, inputs=[wb.start, wb.ids, e, m, out], device=model.device)
    return out.numpy().astype(float)


def potential_energy(model, state, per_world: bool = False):
    """Gravitational potential energy -m g . x (J) relative to the origin."""
    g = np.asarray(model.gravity)
    e = -model.host["body_mass"] * (state.positions() @ g)
    e = np.where(state.active(), e, 0.0)
    if per_world:
        return np.bincount(model.host["body_world"], weights=e, minlength=model.n_worlds)
    return float(e.sum())
