"""Broad phase: a hashed uniform grid and a Verlet neighbour list with a skin.

Every pair of spheres is stored once, by its *owner*: the larger sphere, or the
lower index when radii are equal. The owner searches the grid within
``2 r_i + skin`` of its centre, which covers every smaller partner, so small
spheres search a small neighbourhood and large ones a large one: the cost stays
reasonable over a wide range of sizes with one grid. The cell key hashes the
world id with the cell coordinates, so worlds never see each other. Members of
one clump are never paired.

The list is rebuilt when a sphere has moved more than ``skin / 2`` since the last
build (or a body was removed); contact history is carried over to the new list
by matching partners. Each owner's partners are kept in index order, so that a
rebuild at another moment (one asked for by another world of the batch, say)
leaves every force sum, and so the trajectory, unchanged to the last bit.
"""

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code


from .layout import Kinematics, Spheres
from .launch import launch_chunked
from .precision import real, vec3


@wp.func
def cell_of(x: vec3, inv_h: real):
    return (
        wp.int32(wp.floor(x[0] * inv_h)),
        wp.int32(wp.floor(x[1] * inv_h)),
        wp.int32(wp.floor(x[2] * inv_h)),
    )


@wp.func
def cell_hash(w: wp.int32, cx: wp.int32, cy: wp.int32, cz: wp.int32, mask: wp.int32):
    h = (wp.uint32(cx) * wp.uint32(73856093)) ^ (wp.uint32(cy) * wp.uint32(19349663))
    h = h ^ (wp.uint32(cz) * wp.uint32(83492791)) ^ (wp.uint32(w) * wp.uint32(1013904223))
    return wp.int32(h & wp.uint32(mask))


@wp.kernel
def _hash_spheres(kin: Kinematics, sp: Spheres, inv_h: real, mask: wp.int32, keys: wp.array(dtype=wp.int32),
                  values: wp.array(dtype=wp.int32), x_ref: wp.array(dtype=vec3)):
    i = wp.tid()
    x = kin.sphere_x[i]
    x_ref[i] = x
    values[i] = i
    if kin.body_active[sp.body[i]] == 0:
        keys[i] = mask + 1
        return
    cx, cy, cz = cell_of(x, inv_h)
    keys[i] = cell_hash(sp.world[i], cx, cy, cz, mask)


@wp.kernel
def _gather_sorted(kin: Kinematics, sp: Spheres, sorted_idx: wp.array(dtype=wp.int32), sorted_x: wp.array(dtype=vec3),
                   sorted_r: wp.array(dtype=real), sorted_w: wp.array(dtype=wp.int32), sorted_b: wp.array(dtype=wp.int32)):
    """Copies of the data the search reads for candidates, in cell order (contiguous reads)."""
    k = wp.tid()
    i = sorted_idx[k]
    sorted_x[k] = kin.sphere_x[i]
    sorted_r[k] = sp.radius[i]
    sorted_w[k] = sp.world[i]
    sorted_b[k] = sp.body[i]


@wp.kernel
def _cell_ranges(keys: wp.array(dtype=wp.int32), n: wp.int32, cell_start: wp.array(dtype=wp.int32),
                 cell_end: wp.array(dtype=wp.int32)):
    k = wp.tid()
    key = keys[k]
    if k == 0 or keys[k - 1] != key:
        cell_start[key] = k
    if k == n - 1 or keys[k + 1] != key:
        cell_end[key] = k + 1


@wp.kernel
def _search(
    kin: Kinematics,
    sp: Spheres,
    inv_h: real,
    skin: real,
    mask: wp.int32,
    cell_start: wp.array(dtype=wp.int32),
    cell_end: wp.array(dtype=wp.int32),
    sorted_idx: wp.array(dtype=wp.int32),
    sorted_x: wp.array(dtype=vec3),
    sorted_r: wp.array(dtype=real),
    sorted_w: wp.array(dtype=wp.int32),
    sorted_b: wp.array(dtype=wp.int32),
    fill: wp.int32,
    counts: wp.array(dtype=wp.int32),
    offsets: wp.array(dtype=wp.int32),
    nbr: wp.array(dtype=wp.int32),
    old_offsets: wp.array(dtype=wp.int32),
    old_counts: wp.array(dtype=wp.int32),
    old_nbr: wp.array(dtype=wp.int32),
    old_xi: wp.array(dtype=vec3),
    old_mr: wp.array(dtype=vec3),
    new_xi: wp.array(dtype=vec3),
    new_mr: wp.array(dtype=vec3),
    n_spheres: int,
    chunk: int,
):
    """Count (fill = 0) or list (fill = 1) the partners of owner spheres tid*chunk ...;
    when listing, carry each pair's history over from the old list."""
    first = wp.tid() * chunk
    for i in range(first, wp.min(first + chunk, n_spheres)):
        bi = sp.body[i]
        if kin.body_active[bi] == 0:
            if fill == 0:
                counts[i] = 0
            continue
        xi = kin.sphere_x[i]
        ri = sp.radius[i]
        wi = sp.world[i]
        reach = real(2.0) * ri + skin
        r3 = vec3(reach, reach, reach)
        lx, ly, lz = cell_of(xi - r3, inv_h)
        hx, hy, hz = cell_of(xi + r3, inv_h)
        base = wp.int32(0)
        if fill != 0:
            base = offsets[i]
        n = wp.int32(0)
        for cz in range(lz, hz + 1):
            for cy in range(ly, hy + 1):
                for cx in range(lx, hx + 1):
                    key = cell_hash(wi, cx, cy, cz, mask)
                    for k in range(cell_start[key], cell_end[key]):
                        j = sorted_idx[k]
                        rj = sorted_r[k]
                        if rj > ri or (rj == ri and j <= i) or sorted_w[k] != wi or sorted_b[k] == bi:
                            continue
                        xj = sorted_x[k]
                        jx, jy, jz = cell_of(xj, inv_h)
                        if jx != cx or jy != cy or jz != cz:
                            continue  # another cell with the same hash
                        if wp.length(xi - xj) >= ri + rj + skin:
                            continue
                        if fill != 0:
                            slot = base + n
                            nbr[slot] = j
                            h_xi = vec3(real(0.0), real(0.0), real(0.0))
                            h_mr = vec3(real(0.0), real(0.0), real(0.0))
                            o0 = old_offsets[i]
                            for m in range(o0, o0 + old_counts[i]):
                                if old_nbr[m] == j:
                                    h_xi = old_xi[m]
                                    h_mr = old_mr[m]
                            new_xi[slot] = h_xi
                            new_mr[slot] = h_mr
                        n += 1
        if fill == 0:
            counts[i] = n
        else:
            # partners in index order (insertion sort of a short list), whatever the cells
            # were when the list was built: the forces on a body are then summed in the same
            # order however often (and for whichever world's sake) the list is rebuilt
            for a in range(base + 1, base + n):
                j = nbr[a]
                h_xi = new_xi[a]
                h_mr = new_mr[a]
                c = a
                while c > base and nbr[c - 1] > j:
                    nbr[c] = nbr[c - 1]
                    new_xi[c] = new_xi[c - 1]
                    new_mr[c] = new_mr[c - 1]
                    c -= 1
                nbr[c] = j
                new_xi[c] = h_xi
                new_mr[c] = h_mr


@wp.kernel
def _max_displacement_flag(kin: Kinematics, x_ref: wp.array(dtype=vec3), half_skin: real, flags: wp.array(dtype=wp.int32),
                           n_spheres: int, chunk: int):
    first = wp.tid() * chunk
    for i in range(first, wp.min(first + chunk, n_spheres)):
        if wp.length(kin.sphere_x[i] - x_ref[i]) > half_skin:
            flags[0] = 1


class PairList:
    """Verlet neighbour list of sphere pairs in CSR form (offsets, counts, partners).

    Parameters
    ----------
    model : dem.model.Model
    skin : float
        Extra search distance (m); the list is valid until a sphere moves skin / 2.
    cell_size : float, optional
        Grid cell edge (m); default: the median sphere diameter plus the skin.
    """

    def __init__(self, model, skin: float, cell_size: float | None = None):
        self.model = model
        dev = model.device
        ns = model.n_spheres
        self.skin = float(skin)
        if cell_size is None:
            cell_size = 2.0 * float(np.median(model.host["sphere_radius"])) + self.skin if ns else 1.0
        self.cell_size = float(cell_size)
        table = 1
        while table < 2 * max(ns, 1):
            table *= 2
        self.mask = table - 1
        self.cell_start = wp.zeros(table + 1, dtype=wp.int32, device=dev)
        self.cell_end = wp.zeros(table + 1, dtype=wp.int32, device=dev)
        self.keys = wp.zeros(2 * max(ns, 1), dtype=wp.int32, device=dev)
        self.values = wp.zeros(2 * max(ns, 1), dtype=wp.int32, device=dev)
        self.x_ref = wp.zeros(ns, dtype=vec3, device=dev)
        self._sorted_x = wp.zeros(ns, dtype=vec3, device=dev)
        self._sorted_r = wp.zeros(ns, dtype=real, device=dev)
        self._sorted_w = wp.zeros(ns, dtype=wp.int32, device=dev)
        self._sorted_b = wp.zeros(ns, dtype=wp.int32, device=dev)
        self.offsets = wp.zeros(ns, dtype=wp.int32, device=dev)
        self.counts = wp.zeros(ns, dtype=wp.int32, device=dev)
        self.nbr = wp.zeros(0, dtype=wp.int32, device=dev)
        self._old_offsets = wp.zeros(ns, dtype=wp.int32, device=dev)
        self._old_counts = wp.zeros(ns, dtype=wp.int32, device=dev)
        self.total = 0
        self.builds = 0
        self.valid = False

    def rebuild(self, state):
        """Rebuild the list from ``state``'s sphere positions and remap its pair history."""
        m = self.model
        ns = m.n_spheres
        dev = m.device
        if ns == 0:
            self.valid = True
            return
        inv_h = 1.0 / self.cell_size
        wp.launch(_hash_spheres, ns, inputs=[state.kin, m.spheres, inv_h, self.mask, self.keys, self.values, self.x_ref],
                  device=dev)
        wp.utils.radix_sort_pairs(self.keys, self.values, ns)
        self.cell_start.zero_()
        self.cell_end.zero_()
        wp.launch(_cell_ranges, ns, inputs=[self.keys, ns, self.cell_start, self.cell_end], device=dev)
        sorted_data = [self._sorted_x, self._sorted_r, self._sorted_w, self._sorted_b]
        wp.launch(_gather_sorted, ns, inputs=[state.kin, m.spheres, self.values] + sorted_data, device=dev)
        # keep the old list for the history transfer
        self._old_offsets, self.offsets = self.offsets, self._old_offsets
        self._old_counts, self.counts = self.counts, self._old_counts
        old_nbr = self.nbr
        if not self.valid:
            self._old_counts.zero_()
        args = [state.kin, m.spheres, inv_h, self.skin, self.mask, self.cell_start, self.cell_end, self.values] + sorted_data
        hist = [self._old_offsets, self._old_counts, old_nbr, state.pair_xi, state.pair_mr]
        launch_chunked(_search, ns, args + [0, self.counts, self.offsets, old_nbr] + hist + [state.pair_xi, state.pair_mr], dev)
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
        last = np.concatenate([self.offsets[ns - 1:].numpy(), self.counts[ns - 1:].numpy()])
        total = int(last[0] + last[1])
        self.nbr = wp.zeros(max(total, 1), dtype=wp.int32, device=dev)
        new_xi = wp.zeros(max(total, 1), dtype=vec3, device=dev)
        new_mr = wp.zeros(max(total, 1), dtype=vec3, device=dev)
        launch_chunked(_search, ns, args + [1, self.counts, self.offsets, self.nbr] + hist + [new_xi, new_mr], dev)
        state.pair_xi, state.pair_mr = new_xi, new_mr
        self.total = total
        self.builds += 1
        self.valid = True

    def needs_rebuild(self, state, flags, cache) -> None:
        """Set ``flags[0]`` if a sphere of ``state`` moved more than skin / 2 since the last build
        (launched through ``cache``, a :class:`dem.launch.LaunchCache`)."""
        cache.chunked(_max_displacement_flag, self.model.n_spheres, [state.kin, self.x_ref, 0.5 * self.skin, flags])

    def pairs(self) -> np.ndarray:
        """All listed pairs (owner, partner) as an (n, 2) int array (host)."""
        counts = self.counts.numpy()
        owners = np.repeat(np.arange(len(counts)), counts)
        return np.column_stack([owners, self.nbr.numpy()[: self.total]])
