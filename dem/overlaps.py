"""Deep overlaps at insertion: find them (an error that names them) or move the bodies apart.

A sphere overlaps a partner *deeply* when the overlap exceeds ``fraction`` (default
0.05) of the smaller radius; LIGGGHTS-style runs that start like this blow up or launch
particles, so a run starts only without them. Pairs are found on the host (a k-d tree
per world, members of one clump never pair); walls by a small kernel that asks the
engine's own wall geometry for contacts closer than ``(1 - fraction) r``.
"""

from dataclasses import dataclass

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .contacts import _contacts_with_wall
from .layout import Bodies, Kinematics, Loads, PairParams, Spheres, WallHistory, Walls
from .contact_laws import ContactOptions
from .precision import real, vec3

DEFAULT_FRACTION = 0.05


class DeepOverlapError(ValueError):
    """Bodies were inserted deep into each other or into walls."""


@dataclass
class Overlaps:
    """Deep overlaps of a state.

    Attributes
    ----------
    pairs : (P, 2) int
        Body ids of overlapping pairs.
    pair_depth : (P,) float
        Overlap over the smaller radius.
    wall_spheres : (Q,) int
        Sphere ids deep in a wall.
    wall_ids : (Q,) int
        The wall (builder id) of each.
    """

    pairs: np.ndarray
    pair_depth: np.ndarray
    wall_spheres: np.ndarray
    wall_ids: np.ndarray

    def __bool__(self) -> bool:
        return bool(len(self.pairs) or len(self.wall_spheres))

    @property
    def worst(self) -> float:
        """The largest pair overlap over the smaller radius (0 if none)."""
        return float(self.pair_depth.max()) if len(self.pair_depth) else 0.0

    def message(self, model, fraction: float, limit: int = 5) -> str:
        """What is wrong, naming the first ``limit`` pairs and wall contacts."""
        parts = []
        if len(self.pairs):
            order = np.argsort(-self.pair_depth)[:limit]
            bw = model.host["body_world"]
            names = ", ".join(f"bodies {a} and {b} (world {bw[a]}, {100 * d:.0f} % of a radius)"
                              for (a, b), d in zip(self.pairs[order], self.pair_depth[order]))
            parts.append(f"{len(self.pairs)} pair(s) overlap by more than {100 * fraction:g} % of the smaller "
                         f"radius: {names}{', ...' if len(self.pairs) > limit else ''}")
        if len(self.wall_spheres):
            sb = model.host["sphere_body"]
            names = ", ".join(f"body {sb[s]} in wall {w}" for s, w in
                              zip(self.wall_spheres[:limit], self.wall_ids[:limit]))
            parts.append(f"{len(self.wall_spheres)} sphere(s) lie deeper than {100 * fraction:g} % of their radius in "
                         f"a wall: {names}{', ...' if len(self.wall_spheres) > limit else ''}")
        return "; ".join(parts)


@wp.kernel
def _deep_in_walls(kin: Kinematics, sp: Spheres, bo: Bodies, pp: PairParams, wa: Walls, hist: WallHistory,
                   dt: real, opt: ContactOptions, loads: Loads, fraction: real, out: wp.array(dtype=wp.int32)):
    s = wp.tid()
    out[s] = -1
    if kin.body_active[sp.body[s]] == 0:
        return
    world = sp.world[s]
    reach = (real(1.0) - fraction) * sp.radius[s]
    k0 = wa.world_start[world]
    for k in range(k0, k0 + wa.world_count[world]):
        if out[s] < 0:
            if _contacts_with_wall(s, sp.radius[s], k, reach, 0, 0, 0, 0, 0, real(0.0), real(0.0), kin, sp, bo, pp,
                                   wa, hist, hist, dt, opt, loads) > 0:
                out[s] = k


def overlapping_sphere_pairs(model, x_s, active_s):
    """Overlapping sphere pairs of different bodies in one world (a k-d tree per world).

    Parameters
    ----------
    model : dem.model.Model
    x_s : (S, 3) float
        Sphere centres, m.
    active_s : (S,) bool
        Spheres of active bodies.

    Returns
    -------
    i, j : (P,) int
        Sphere ids.
    overlap : (P,) float
        r_i + r_j - |x_i - x_j| > 0, m.
    """
    from scipy.spatial import cKDTree

    r = model.host["sphere_radius"]
    sb = model.host["sphere_body"]
    sw = model.host["sphere_world"]
    found = [np.zeros((0, 2), int)]
    for w in range(model.n_worlds):
        idx = np.nonzero((sw == w) & active_s)[0]
        if len(idx) > 1:
            found.append(idx[cKDTree(x_s[idx]).query_pairs(2.0 * float(r[idx].max()), output_type="ndarray")])
    ij = np.concatenate(found).astype(int)
    i, j = ij[:, 0], ij[:, 1]
    overlap = r[i] + r[j] - np.linalg.norm(x_s[i] - x_s[j], axis=1)
    keep = (overlap > 0) & (sb[i] != sb[j])
    return i[keep], j[keep], overlap[keep]


def _pairs(model, x_s, active_s, fraction):
    """Body pairs whose spheres overlap by more than ``fraction`` of the smaller radius, and
    that overlap over the smaller radius."""
    r = model.host["sphere_radius"]
    sb = model.host["sphere_body"]
    i, j, overlap = overlapping_sphere_pairs(model, x_s, active_s)
    rel = overlap / np.minimum(r[i], r[j])
    deep = rel > fraction
    return np.column_stack([sb[i][deep], sb[j][deep]]), rel[deep]


def find_deep_overlaps(sim, fraction: float = DEFAULT_FRACTION) -> Overlaps:
    """Deep overlaps of the simulation's current state (active bodies only)."""
    m = sim.model
    st = sim.state
    x_s = st.sphere_positions()
    active_s = st.active()[m.host["sphere_body"]] if m.n_spheres else np.zeros(0, bool)
    pairs, depth = _pairs(m, x_s, active_s, fraction)
    ws = np.zeros(0, int)
    wi = np.zeros(0, int)
    if m.n_walls and m.n_spheres:
        sv = sim.solver
        out = wp.zeros(m.n_spheres, dtype=wp.int32, device=m.device)
        sv.update_walls(sim.control, st.step)
        wp.launch(_deep_in_walls, m.n_spheres, inputs=[st.kin, m.spheres, m.bodies, m.pairs, m.walls, st.wall_hist,
                                                        sim.dt, sv.contact_options, st.loads, fraction, out],
                  device=m.device)
        hit = out.numpy()
        ws = np.nonzero(hit >= 0)[0]
        wi = m.wall_order[hit[ws]] if len(ws) else np.zeros(0, int)
    return Overlaps(pairs, depth, ws, wi)


def separate_overlaps(sim, fraction: float = DEFAULT_FRACTION, max_rounds: int = 500) -> int:
    """Move deeply overlapping bodies apart (pairs only) until no pair overlaps by more
    than ``fraction`` of the smaller radius; returns the number of bodies moved.

    Each round pushes the two bodies of every overlapping sphere pair apart along their
    centre line by half the overlap each (clumps move as a whole, orientations kept). Overlaps with walls
    are not moved: :func:`find_deep_overlaps` still reports them.

    Raises
    ------
    DeepOverlapError
        The pairs are still deep after ``max_rounds`` rounds (the region is too full).
    """
    from .builder import quat_to_matrix

    m = sim.model
    st = sim.state
    sb = m.host["sphere_body"]
    r = m.host["sphere_radius"]
    x = st.positions()
    q = st.orientations()
    R = quat_to_matrix(q)
    off = np.einsum("nij,nj->ni", R[sb], m.host["sphere_offset"]) if m.n_spheres else np.zeros((0, 3))
    active_s = st.active()[sb]
    moved = set()
    target = 0.5 * fraction
    for _ in range(max_rounds):
        xs = x[sb] + off
        i, j, overlap = overlapping_sphere_pairs(m, xs, active_s)
        if not np.any(overlap > target * np.minimum(r[i], r[j])):
            break
        # push every overlapping sphere pair apart to touching, half each way (the next
        # round's test then has room to pass)
        d = xs[i] - xs[j]
        dist = np.linalg.norm(d, axis=1)
        n = np.where(dist[:, None] > 0, d / np.maximum(dist, 1e-300)[:, None], np.array([1.0, 0.0, 0.0]))
        shift = np.zeros_like(x)
        np.add.at(shift, sb[i], 0.5 * overlap[:, None] * n)
        np.add.at(shift, sb[j], -0.5 * overlap[:, None] * n)
        moved.update(sb[i].tolist())
        moved.update(sb[j].tolist())
        x = x + shift
    else:
        raise DeepOverlapError(f"bodies still overlap by more than {100 * fraction:g} % of a radius after {max_rounds} "
                               f"rounds of moving them apart; the region is too full for the particles")
    dev = m.device
    st.kin.body_x.assign(wp.array(x, dtype=vec3, device=dev))
    st.kin.body_x_carry.zero_()  # placed exactly: nothing owed
    if m.n_spheres:
        st.kin.sphere_x.assign(wp.array(x[sb] + off, dtype=vec3, device=dev))
    sim.solver.invalidate()
    return len(moved)
