"""Broad phase: a hashed uniform grid and a Verlet neighbour list with a skin.

Every pair of spheres is stored once, by its *owner*: the larger sphere, or the
lower index when radii are equal. The owner searches the grid within
``2 r_i + skin`` of its centre, which covers every smaller partner, so small
spheres search a small neighbourhood and large ones a large one: the cost stays
reasonable over a wide range of sizes with one grid. The cell key hashes the
world id with the cell coordinates, so worlds never see each other. Members of
one clump are never paired.

The list is rebuilt when a sphere has moved more than ``skin / 2`` since the last
build (or a body was removed; the integration checks each sphere it places against its
position at the build, :func:`moved_beyond`, with no pass of its own); contact history is carried over to the new list
by matching partners. Each owner's partners are kept in index order, so that a
rebuild at another moment (one asked for by another world of the batch, say)
leaves every force sum, and so the trajectory, unchanged to the last bit.

The list has a fixed capacity and a device-side status (length and overflow flag): a
rebuild that fits allocates nothing and reads nothing back, so that it can run inside a
captured CUDA graph; only an overflow needs the host (see :class:`PairList`).
"""

import logging

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code


from .layout import Bodies, Kinematics, SlotLoads, Spheres
from .launch import LaunchCache
from .precision import PRECISION, real, vec3

log = logging.getLogger(__name__)

TOTAL = wp.constant(0)  # status[TOTAL]: pairs in the list (also when they did not fit)
OVERFLOW = wp.constant(1)  # status[OVERFLOW]: 1 once a build did not fit, until the host has grown the list
COUNT = wp.constant(0)  # modes of the search kernel: count the partners,
FILL = wp.constant(1)  # list them at scanned offsets,
APPEND = wp.constant(2)  # or both in one pass (serial threads only)
GROWTH = 1.5  # capacity after an overflow: GROWTH * needed + GROWTH_PAD
GROWTH_PAD = 256


_MARGIN = 1e-10 if PRECISION == "float64" else 1e-5  # as dem.contacts.ROUND_MARGIN
_STILL = wp.constant(real(1.0 - _MARGIN))  # d2 below cut^2 times this: d < cut for certain
_FAR = wp.constant(real(1.0 + _MARGIN))  # d2 above cut^2 times this: d > cut for certain


@wp.func
def cell_of(x: vec3, inv_h: real):
    return (
        wp.int32(wp.floor(x[0] * inv_h)),
        wp.int32(wp.floor(x[1] * inv_h)),
        wp.int32(wp.floor(x[2] * inv_h)),
    )


@wp.func
def cell_hash(w: wp.int32, cx: wp.int32, cy: wp.int32, cz: wp.int32, mask: wp.int32):
    """Table slot of a cell: a row of cells along x (fixed cy, cz, world) is hashed to a
    start and its cells follow at consecutive slots, so that the three cells of a row that a
    search visits share cache lines of the cell tables (a third faster than hashing every
    cell apart). Which hash it is changes no list: candidates are checked against their own
    cell, and within a cell the stable sort keeps the spheres in index order."""
    h = (wp.uint32(cy) * wp.uint32(19349663)) ^ (wp.uint32(cz) * wp.uint32(83492791))
    h = h ^ (wp.uint32(w) * wp.uint32(1013904223))
    return wp.int32((h + wp.uint32(cx)) & wp.uint32(mask))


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
def _slot_starts(keys: wp.array(dtype=wp.int32), n: wp.int32, table: wp.int32, first: wp.array(dtype=wp.int32)):
    """first[s] = the first sorted position whose key is s or more, for every table slot s in
    0 .. table (the spheres of slots a .. b are then positions first[a] .. first[b + 1] - 1, one
    range for consecutive slots): thread k writes the slots from the previous key (exclusive)
    to its own, the last one also those after it. Every slot is written once each build."""
    k = wp.tid()
    key = keys[k]
    prev = wp.int32(-1)
    if k > 0:
        prev = keys[k - 1]
    for s in range(prev + 1, key + 1):
        first[s] = k
    if k == n - 1:
        for s in range(key + 1, table + 1):
            first[s] = n


@wp.kernel
def _search(
    kin: Kinematics,
    sp: Spheres,
    inv_h: real,
    skin: real,
    mask: wp.int32,
    cell_start: wp.array(dtype=wp.int32),
    sorted_idx: wp.array(dtype=wp.int32),
    sorted_x: wp.array(dtype=vec3),
    sorted_r: wp.array(dtype=real),
    sorted_w: wp.array(dtype=wp.int32),
    sorted_b: wp.array(dtype=wp.int32),
    fill: wp.int32,
    by_cell: wp.int32,
    status: wp.array(dtype=wp.int32),
    cursor: wp.array(dtype=wp.int32),
    counts: wp.array(dtype=wp.int32),
    offsets: wp.array(dtype=wp.int32),
    nbr: wp.array(dtype=wp.int32),
    owner: wp.array(dtype=wp.int32),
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
    """Partners of owner spheres tid*chunk ...: count them (fill = COUNT), list them at the
    scanned offsets (fill = FILL), or count and list them in one pass at a running cursor
    (fill = APPEND: only where the threads run one after the other in order, as on the CPU;
    then the offsets equal the exclusive scan of the counts). Listing carries each pair's
    history over from the old list; FILL is skipped when the list would not fit
    (status[TOTAL] > capacity of ``nbr``), APPEND writes only the slots that fit.

    With ``by_cell`` (COUNT and FILL) the threads take the owners in the sort's cell order
    (owner ``sorted_idx[k]`` for thread position k) rather than in index order: neighbouring
    threads then search the same cells (shared cache lines, loops of like length) and the
    owners out of the run, sorted last, leave whole blocks idle. What each owner lists and
    where (its scanned offset) does not depend on which thread lists it."""
    if fill == FILL and status[TOTAL] > nbr.shape[0]:
        return
    first = wp.tid() * chunk
    for q in range(first, wp.min(first + chunk, n_spheres)):
        i = q
        if by_cell != 0:
            i = sorted_idx[q]
        bi = sp.body[i]
        if kin.body_active[bi] == 0:
            if fill != FILL:
                counts[i] = 0
            if fill == APPEND:
                offsets[i] = cursor[0]
            continue
        xi = kin.sphere_x[i]
        ri = sp.radius[i]
        wi = sp.world[i]
        reach = real(2.0) * ri + skin
        r3 = vec3(reach, reach, reach)
        lx, ly, lz = cell_of(xi - r3, inv_h)
        hx, hy, hz = cell_of(xi + r3, inv_h)
        base = wp.int32(0)
        if fill == FILL:
            base = offsets[i]
        elif fill == APPEND:
            base = cursor[0]
        n = wp.int32(0)
        for cz in range(lz, hz + 1):
            for cy in range(ly, hy + 1):
                # the row's cells lx .. hx take consecutive table slots (cell_hash), and the sort
                # keeps the spheres of consecutive slots contiguous: one candidate range for
                # the whole row (cell_start: the first position of each slot, _slot_starts),
                # unless the row's slots wrap around the table: then one range per cell
                k_lo = cell_hash(wi, lx, cy, cz, mask)
                k_hi = cell_hash(wi, hx, cy, cz, mask)
                whole = k_hi - k_lo == hx - lx
                n_seg = hx - lx + 1
                if whole:
                    n_seg = 1
                for seg in range(n_seg):
                    k_s = cell_start[k_lo]
                    k_e = cell_start[k_hi + 1]
                    x_lo = lx  # the cells whose spheres this range takes
                    x_hi = hx
                    if not whole:  # one cell (a row longer than the table visits a slot twice)
                        x_lo = lx + seg
                        x_hi = x_lo
                        key = cell_hash(wi, x_lo, cy, cz, mask)
                        k_s = cell_start[key]
                        k_e = cell_start[key + 1]
                    for k in range(k_s, k_e):
                        j = sorted_idx[k]
                        rj = sorted_r[k]
                        if rj > ri or (rj == ri and j <= i) or sorted_w[k] != wi or sorted_b[k] == bi:
                            continue
                        xj = sorted_x[k]
                        # the distance first: by the squared distance where that is certain (the
                        # margin dwarfs the round-off; the exact test decides the rest), so that
                        # most candidates need no square root; then the own-row test (a sphere
                        # is taken in the visit of its own row, within the searched cells: the
                        # same candidates as a visit of each cell with an own-cell test)
                        dx = xi - xj
                        d2 = wp.dot(dx, dx)
                        cut = ri + rj + skin
                        cut2 = cut * cut
                        if d2 > cut2 * _FAR:
                            continue
                        if d2 >= cut2 * _STILL:
                            if wp.length(dx) >= cut:
                                continue
                        jx, jy, jz = cell_of(xj, inv_h)
                        if jy != cy or jz != cz or jx < x_lo or jx > x_hi:
                            continue  # a sphere of another cell that shares the slot
                        slot = base + n
                        if fill != COUNT and slot < nbr.shape[0]:
                            nbr[slot] = j
                            owner[slot] = i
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
        if fill != FILL:
            counts[i] = n
        if fill == APPEND:
            offsets[i] = base
            cursor[0] = base + n

        if fill != COUNT:
            # partners in index order (insertion sort of a short list), whatever the cells
            # were when the list was built: the forces on a body are then summed in the same
            # order however often (and for whichever world's sake) the list is rebuilt
            end = wp.min(base + n, nbr.shape[0])
            for a in range(base + 1, end):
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
def _partner_keys(nbr: wp.array(dtype=wp.int32), status: wp.array(dtype=wp.int32), n_spheres: wp.int32,
                  keys: wp.array(dtype=wp.int32), values: wp.array(dtype=wp.int32)):
    """Sort keys of the list's slots by partner (slots past the list's length: ``n_spheres``,
    after every sphere), the slot as the value: sorted (stably), the values are each sphere's
    slots as a partner, in slot order."""
    k = wp.tid()
    values[k] = k
    if k < wp.min(status[TOTAL], nbr.shape[0]):
        keys[k] = nbr[k]
    else:
        keys[k] = n_spheres


@wp.kernel
def _pair_constants(sp: Spheres, bo: Bodies, owner: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32),
                    status: wp.array(dtype=wp.int32), r_star: wp.array(dtype=real), m_star: wp.array(dtype=real),
                    i_star: wp.array(dtype=real), n_slots: int, chunk: int):
    """What a contact of each listed pair needs of its two spheres, computed once per build:
    the effective radius, mass (of the two bodies) and rolling inertia, r_i r_j / (r_i + r_j)
    and so on (the same operations as at the contact, so the same values to the last bit)."""
    first = wp.tid() * chunk
    for k in range(first, wp.min(wp.min(first + chunk, n_slots), status[TOTAL])):
        i = owner[k]
        j = nbr[k]
        r_i = sp.radius[i]
        r_j = sp.radius[j]
        m_i = bo.mass[sp.body[i]]
        m_j = bo.mass[sp.body[j]]
        ir_i = sp.i_roll[i]
        ir_j = sp.i_roll[j]
        r_star[k] = r_i * r_j / (r_i + r_j)
        m_star[k] = m_i * m_j / (m_i + m_j)
        i_star[k] = ir_i * ir_j / (ir_i + ir_j)


@wp.kernel
def _list_total(offsets: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32), n: wp.int32,
                nbr: wp.array(dtype=wp.int32), status: wp.array(dtype=wp.int32), builds: wp.array(dtype=wp.int32)):
    """The list's length after the scan of the counts; raise the (sticky) overflow flag if
    it exceeds the capacity (the length of ``nbr``); count the build (on the device, since a
    captured run decides its rebuilds there)."""
    builds[0] = builds[0] + 1
    total = offsets[n - 1] + counts[n - 1]
    status[TOTAL] = total
    if total > nbr.shape[0]:
        status[OVERFLOW] = 1


@wp.func
def moved_beyond(x: vec3, x_ref: vec3, half_skin: real):
    """Whether a sphere now at ``x`` has moved more than ``half_skin`` from ``x_ref``, its position
    at the last build (the list is then no longer valid; the integration asks for a rebuild). The
    squared distance settles the spheres that certainly moved less (the margin dwarfs the
    round-off); the exact test decides the rest."""
    d = x - x_ref
    d2 = wp.dot(d, d)
    if d2 >= half_skin * half_skin * _STILL:
        return wp.sqrt(d2) > half_skin
    return False


CPU_CELL_FACTOR = 2.0  # default cell on the CPU, in (median diameter + skin); 1 on a GPU


def default_cell_size(model, skin: float) -> float:
    """The grid's default cell edge: the median sphere diameter plus the skin, times
    :data:`CPU_CELL_FACTOR` on the CPU. The cell changes no list (see :func:`cell_hash`), only the
    search's cost: on the CPU a search spends more on its rows of cells (two hashes and a
    look-up per slot) than on the candidates, so that cells twice as large (2 x 2 rows of 2
    cells per search instead of 3 x 3 rows of 3, more candidates in them) rebuild the settle box
    (N = 27000, monodisperse) 15-18 % faster and a polydisperse packing with clumps (radii over
    a factor 2.3) some 15 % faster; the GPU keeps the smaller cells (not measured there)."""
    if not model.n_spheres:
        return 1.0
    cell = 2.0 * float(np.median(model.host["sphere_radius"])) + skin
    return CPU_CELL_FACTOR * cell if model.device.is_cpu else cell


class PairList:
    """Verlet neighbour list of sphere pairs in CSR form (offsets, counts, partners),
    of fixed capacity, with each slot's owner (``owner``: the contact kernel runs over the
    slots of a range of owners as one loop, see :func:`dem.contacts.pair_forces`) and the
    pair's effective radius, mass and rolling inertia (``r_star``, ``m_star``, ``i_star``,
    computed at each build from the model's radii, masses and rolling inertias, which nothing
    changes in a run).

    All arrays are allocated up front, at a capacity of partner slots; the pair history
    of a state (``state.pair_xi``, ``state.pair_mr``) is sized to the same capacity. A
    rebuild runs entirely on the device: hash and sort the spheres, copy the old list and
    history aside, count each owner's partners, scan the counts, write the length into
    ``status[TOTAL]`` and, if it exceeds the capacity, set ``status[OVERFLOW]``; the fill
    pass is skipped on the device when the list does not fit. The list is then not usable
    until :meth:`recover`, which lists again from the copies of the old list and history.
    Where the launch policy runs threads in order (the CPU,
    :attr:`dem.launch.LaunchCache.serial`), counting and listing are one pass at a running
    cursor, which gives the same offsets as the scan and writes only the slots that fit.

    Overflow handling: :meth:`rebuild` with ``check=True`` (the eager path on every device;
    on the CPU the read is a cheap view) reads the status once after the build and, on an
    overflow, calls :meth:`recover`: grow every list array to ``GROWTH`` times the needed
    length plus ``GROWTH_PAD`` (the old list and history are kept), and run the fill pass
    again. The result is the list that a large enough capacity would have given, slot for
    slot.

    In a captured run of steps (:meth:`dem.solver.Solver.run`, a graph on the CPU or on
    CUDA), the rebuild is captured with ``check=False`` inside a device condition (the
    rebuild flag); the kernel after it stops the run when ``status[OVERFLOW]`` is set, so the
    graph's remaining steps are void. The host reads the run's record once per graph launch;
    on an overflow it calls :meth:`recover` on the state the run stopped at (the input of the
    step that overflowed), the graph is captured again (the arrays were replaced, so their
    pointers changed), and the run goes on with the rest of that step. Without an overflow no
    array is ever replaced. The number of builds is counted on the device (:attr:`builds`).
    (On CUDA the sort and the scan inside the rebuild take temporary storage: capture needs
    Warp's mempool.)

    Parameters
    ----------
    model : dem.model.Model
    skin : float
        Extra search distance (m); the list is valid until a sphere moves skin / 2.
    cell_size : float, optional
        Grid cell edge (m); default :func:`default_cell_size`.
    capacity : int, optional
        Initial number of partner slots; default one per sphere (grown on overflow).
    launcher : dem.launch.LaunchCache, optional
        Launches the kernels (the engine's launch policy); default a cache of its own.
    by_partner : bool
        Also list, at each build, every sphere's slots as a partner (``by_partner``, from
        ``partner_start[s]`` to ``partner_start[s + 1]``, in slot order: a stable sort of the
        slots by partner) and keep a :class:`dem.layout.SlotLoads` at the list's capacity
        (``slot_loads``), for pair loads summed per sphere
        (``SolverOptions(pair_threads="gather")``).
    """

    def __init__(self, model, skin: float, cell_size: float | None = None, capacity: int | None = None,
                 launcher: LaunchCache | None = None, by_partner: bool = False):
        self.model = model
        dev = model.device
        ns = model.n_spheres
        self.skin = float(skin)
        if cell_size is None:
            cell_size = default_cell_size(model, self.skin)
        self.cell_size = float(cell_size)
        self.launcher = launcher if launcher is not None else LaunchCache(dev)
        table = 1
        while table < 2 * max(ns, 1):
            table *= 2
        self.mask = table - 1
        self.table = table
        self.cell_start = wp.zeros(table + 1, dtype=wp.int32, device=dev)  # first sorted position per slot
        self.keys = wp.zeros(2 * max(ns, 1), dtype=wp.int32, device=dev)
        self.values = wp.zeros(2 * max(ns, 1), dtype=wp.int32, device=dev)
        self.x_ref = wp.zeros(ns, dtype=vec3, device=dev)
        self._sorted_x = wp.zeros(ns, dtype=vec3, device=dev)
        self._sorted_r = wp.zeros(ns, dtype=real, device=dev)
        self._sorted_w = wp.zeros(ns, dtype=wp.int32, device=dev)
        self._sorted_b = wp.zeros(ns, dtype=wp.int32, device=dev)
        self.offsets = wp.zeros(ns, dtype=wp.int32, device=dev)
        self.counts = wp.zeros(ns, dtype=wp.int32, device=dev)
        self._old_offsets = wp.zeros(ns, dtype=wp.int32, device=dev)
        self._old_counts = wp.zeros(ns, dtype=wp.int32, device=dev)
        self.status = wp.zeros(2, dtype=wp.int32, device=dev)
        self._cursor = wp.zeros(1, dtype=wp.int32, device=dev)
        self._builds = wp.zeros(1, dtype=wp.int32, device=dev)
        self.partner_start = wp.zeros(ns + 1, dtype=wp.int32, device=dev) if by_partner else None
        self.by_partner = self._partner_sort_keys = self.slot_loads = None
        self.capacity = 0
        self.nbr = self._old_nbr = None
        self.owner = self.r_star = self.m_star = self.i_star = None
        self._old_xi = self._old_mr = None
        self._allocate(max(int(capacity) if capacity is not None else ns, 1))
        self.overflows = 0
        self.valid = False

    def _allocate(self, capacity: int):
        """(Re)allocate the slot arrays at ``capacity``, keeping the saved old list and history."""
        dev = self.model.device
        keep = self.capacity

        def grown(old, dtype):
            new = wp.zeros(capacity, dtype=dtype, device=dev)
            if old is not None and keep:
                wp.copy(new, old, count=min(keep, capacity))
            return new

        self.nbr = wp.zeros(capacity, dtype=wp.int32, device=dev)
        self.owner = wp.zeros(capacity, dtype=wp.int32, device=dev)
        self.r_star, self.m_star, self.i_star = (wp.zeros(capacity, dtype=real, device=dev) for _ in range(3))
        self._old_nbr = grown(self._old_nbr, wp.int32)
        self._old_xi = grown(self._old_xi, vec3)
        self._old_mr = grown(self._old_mr, vec3)
        if self.partner_start is not None:  # the radix sort takes arrays of twice the length it sorts
            self.by_partner = wp.zeros(2 * capacity, dtype=wp.int32, device=dev)
            self._partner_sort_keys = wp.zeros(2 * capacity, dtype=wp.int32, device=dev)
            sl = SlotLoads()
            sl.touch = wp.zeros(capacity, dtype=wp.int32, device=dev)
            sl.f, sl.t_owner, sl.t_partner = (wp.zeros(capacity, dtype=vec3, device=dev) for _ in range(3))
            self.slot_loads = sl
        self.capacity = capacity

    def reserve(self, capacity: int):
        """Grow the capacity to at least ``capacity`` slots now (the list must be rebuilt after)."""
        if capacity > self.capacity:
            self._allocate(int(capacity))
            self.valid = False

    @property
    def builds(self) -> int:
        """Rebuilds so far (counted on the device: a read)."""
        return int(self._builds.numpy()[0])

    @builds.setter
    def builds(self, value: int):
        self._builds.assign(np.array([int(value)], dtype=np.int32))

    @property
    def total(self) -> int:
        """Pairs in the list (a read from the device)."""
        return int(self.status.numpy()[0])

    def rebuild(self, state, check: bool = True) -> bool:
        """Rebuild the list from ``state``'s sphere positions and remap its pair history.

        With ``check`` (default) the overflow flag is read and an overflow handled at once
        (:meth:`recover`); without, the caller must read ``status`` later (a graph).
        Returns whether the list overflowed (always False without ``check``)."""
        m = self.model
        ns = m.n_spheres
        if ns == 0:
            self.valid = True
            return False
        L = self.launcher
        state.ensure_pair_capacity(self.capacity, keep=True)
        inv_h = 1.0 / self.cell_size
        L.launch(_hash_spheres, ns, [state.kin, m.spheres, inv_h, self.mask, self.keys, self.values, self.x_ref])
        wp.utils.radix_sort_pairs(self.keys, self.values, ns)
        L.launch(_slot_starts, ns, [self.keys, ns, self.table, self.cell_start])
        L.launch(_gather_sorted, ns, [state.kin, m.spheres, self.values] + self._sorted())
        # keep the old list and its history for the transfer (fixed arrays: copies, not swaps)
        wp.copy(self._old_offsets, self.offsets)
        wp.copy(self._old_counts, self.counts)
        wp.copy(self._old_nbr, self.nbr)
        wp.copy(self._old_xi, state.pair_xi, count=self.capacity)
        wp.copy(self._old_mr, state.pair_mr, count=self.capacity)
        if not self.valid:
            self._old_counts.zero_()
        if L.serial:  # one pass: count and list at a running cursor (the offsets come out scanned)
            self._cursor.zero_()
            L.chunked(_search, ns, self._search_args(state, APPEND))
            L.launch(_list_total, 1, [self.offsets, self.counts, ns, self.nbr, self.status, self._builds])
        else:  # count, scan, list
            L.chunked(_search, ns, self._search_args(state, COUNT))
            L.scan(self.counts, self.offsets)
            L.launch(_list_total, 1, [self.offsets, self.counts, ns, self.nbr, self.status, self._builds])
            L.chunked(_search, ns, self._search_args(state, FILL))
        self._constants()
        self.valid = True
        return self.recover(state) if check else False

    def _constants(self):
        """The listed pairs' constants (:func:`_pair_constants`), for the slots that fit, and
        with ``by_partner`` each sphere's slots as a partner."""
        m = self.model
        L = self.launcher
        L.chunked(_pair_constants, self.capacity, [m.spheres, m.bodies, self.owner, self.nbr, self.status,
                                                   self.r_star, self.m_star, self.i_star])
        if self.partner_start is not None:
            ns, cap = m.n_spheres, self.capacity
            L.launch(_partner_keys, cap, [self.nbr, self.status, ns, self._partner_sort_keys, self.by_partner])
            wp.utils.radix_sort_pairs(self._partner_sort_keys, self.by_partner, cap)
            L.launch(_slot_starts, cap, [self._partner_sort_keys, cap, ns, self.partner_start])

    def _sorted(self) -> list:
        return [self._sorted_x, self._sorted_r, self._sorted_w, self._sorted_b]

    def _search_args(self, state, fill: int) -> list:
        m = self.model
        return ([state.kin, m.spheres, 1.0 / self.cell_size, self.skin, self.mask, self.cell_start,
                 self.values] + self._sorted()
                + [fill, 0 if fill == APPEND else 1, self.status, self._cursor, self.counts, self.offsets, self.nbr,
                   self.owner, self._old_offsets, self._old_counts,
                   self._old_nbr, self._old_xi, self._old_mr, state.pair_xi, state.pair_mr])

    def recover(self, state) -> bool:
        """After a rebuild of ``state``'s list: if it overflowed (a host read of ``status``),
        grow the list and ``state``'s history with headroom and fill the list again; returns
        whether it did. The launch recordings of the list's arrays are forgotten then."""
        status = self.status.numpy()
        if status[1] == 0:
            return False
        need = int(status[0])
        self._allocate(int(GROWTH * need) + GROWTH_PAD)
        state.ensure_pair_capacity(self.capacity)  # contents not kept: the old history is in the copies
        self.launcher.clear()
        self.launcher.chunked(_search, self.model.n_spheres, self._search_args(state, FILL))
        self.status.assign(np.array([need, 0], dtype=np.int32))
        self._constants()
        self.overflows += 1
        log.debug("pair list overflow (%d pairs): capacity grown to %d", need, self.capacity)
        return True

    def slots_restored(self):
        """Write each listed slot's owner (from the counts) and the pairs' constants, after the
        host set the list's offsets, counts, partners and status (a restored snapshot)."""
        counts = self.counts.numpy()
        owners = np.repeat(np.arange(len(counts), dtype=np.int32), counts)
        if len(owners):
            wp.copy(self.owner, wp.array(owners, dtype=wp.int32, device=self.model.device), count=len(owners))
        if self.model.n_spheres:
            self._constants()

    def pairs(self) -> np.ndarray:
        """All listed pairs (owner, partner) as an (n, 2) int array (host)."""
        counts = self.counts.numpy()
        owners = np.repeat(np.arange(len(counts)), counts)
        return np.column_stack([owners, self.nbr.numpy()[: self.total]])
