"""Removing the bodies inside a region during a run, as LIGGGHTS' ``delete_atoms region``.

:func:`remove_in_region` takes out of the simulation every active body whose centre of
mass lies in a box or a vertical cylinder (the region forms of scene files), in one world
or all. One kernel launch flags them inactive; no neighbour or wall list is rebuilt (the
contact kernels skip inactive bodies), so it can be called every few steps. Removed
bodies keep their last position in :meth:`dem.state.State.positions`; use
:meth:`dem.state.State.active_positions` for the live ones. The count is returned, not
added to the per-world "left the domain" counts.

Examples
--------
>>> from dem.builder import ModelBuilder
>>> from dem.materials import Material, Interaction
>>> from dem.simulation import Simulation
>>> b = ModelBuilder()
>>> m = b.add_material(Material("glass", 2500.0, 2e10, 0.25))
>>> b.set_interaction(m, m, Interaction(0.3, 0.0, 0.9))
>>> _ = b.add_spheres(b.add_world(), [[0, 0, 0.01], [0, 0, 0.05]], 0.005, m)
>>> sim = Simulation(*b.finalize("cpu"))
>>> remove_in_region(sim, {"type": "box", "lo": [-1, -1, 0.03], "hi": [1, 1, 1]}).tolist()
[1]
>>> sim.state.active_positions()[0].tolist()
[0]
"""

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .layout import Bodies, Kinematics
from .precision import real, vec3
from .validation import check_positive, check_vector

BOX, CYLINDER = 0, 1


@wp.kernel
def _remove_inside(kin: Kinematics, bo: Bodies, kind: int, a: vec3, b: vec3, radius: real, world: int,
                   removed: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if kin.body_active[i] == 0:
        return
    w = bo.world[i]
    if world >= 0 and w != world:
        return
    x = kin.body_x[i]
    inside = int(0)
    if kind == BOX:
        if x[0] >= a[0] and x[1] >= a[1] and x[2] >= a[2] and x[0] <= b[0] and x[1] <= b[1] and x[2] <= b[2]:
            inside = 1
    else:
        dx = x[0] - a[0]
        dy = x[1] - a[1]
        if dx * dx + dy * dy <= radius * radius and x[2] >= b[0] and x[2] <= b[1]:
            inside = 1
    if inside != 0:
        kin.body_active[i] = 0
        wp.atomic_add(removed, w, 1)


def remove_in_region(sim, region: dict, world: int | None = None) -> np.ndarray:
    """Deactivate the active bodies whose centre lies in ``region``; returns the count per world.

    Parameters
    ----------
    sim : dem.simulation.Simulation
    region : dict
        ``{"type": "box", "lo": (3,), "hi": (3,)}`` or
        ``{"type": "cylinder", "center": (x, y), "radius": r, "z_lo": z0, "z_hi": z1}`` (m).
    world : int, optional
        Only this world (default: all).
    """
    m = sim.model
    kind = region.get("type") if isinstance(region, dict) else None
    if kind == "box":
        lo = check_vector("region.lo", region.get("lo"))
        hi = check_vector("region.hi", region.get("hi"))
        if any(h < l for l, h in zip(lo, hi)):
            raise ValueError(f"region.hi = {list(hi)} must not be below region.lo = {list(lo)} in any component")
        args = (BOX, vec3(*lo), vec3(*hi), 0.0)
    elif kind == "cylinder":
        c = check_vector("region.center", region.get("center"), 2)
        r = check_positive("region.radius", region.get("radius"))
        z = (float(region.get("z_lo")), float(region.get("z_hi")))
        args = (CYLINDER, vec3(c[0], c[1], 0.0), vec3(z[0], z[1], 0.0), r)
    else:
        raise ValueError(f"region = {region!r} is not allowed; give a dict with type 'box' (lo, hi) or 'cylinder' "
                         "(center, radius, z_lo, z_hi)")
    if world is not None and not (isinstance(world, (int, np.integer)) and 0 <= world < m.n_worlds):
        raise ValueError(f"world = {world!r} is not a world id; allowed ids are 0..{m.n_worlds - 1}")
    out = wp.zeros(m.n_worlds, dtype=wp.int32, device=m.device)
    if m.n_bodies:
        wp.launch(_remove_inside, m.n_bodies, inputs=[sim.state.kin, m.bodies, *args, -1 if world is None else int(world),
                                                       out], device=m.device)
    counts = out.numpy().astype(int)
    if counts.any():
        sim.solver.refresh_loads()
    return counts
