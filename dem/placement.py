"""Initial particle positions for scenes: regular lattices and random non-overlapping fills.

Random fills use random sequential addition (RSA): spheres are placed one at a time,
largest first, each at a uniformly random position where it lies fully inside the region
(at least ``wall_gap`` from every wall) and overlaps no sphere placed before. Overlap
checks use a uniform cell grid on sphere centres (cell size >= the largest diameter),
so each check touches only the 27 neighbouring cells; candidates are tested in
vectorised batches. Lengths in m.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .validation import check_nonnegative, check_positive, check_vector

__all__ = [
    "lattice_positions",
    "lattice_in_box",
    "random_in_box",
    "random_in_cylinder",
]

# Upper bound on the number of cells of the RSA neighbour grid (memory ~ 4 B * cap * cells).
_MAX_GRID_CELLS = 1_000_000
_FIRST_BATCH = 8
_MAX_BATCH = 256


# --------------------------------------------------------------------------- validation


def _radii(value) -> np.ndarray:
    r = np.asarray(value, dtype=np.float64)
    if r.ndim != 1:
        raise ValueError(f"radii must be a 1-D array of sphere radii; got shape {r.shape}")
    if not np.all(np.isfinite(r)) or not np.all(r > 0.0):
        raise ValueError("radii must all be finite and > 0")
    return r


def _generator(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be a numpy.random.Generator or an integer seed; got {rng!r}")


def _attempts(value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"max_attempts_per_particle must be an integer >= 1; got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- lattices


def lattice_positions(n_per_axis, spacing, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Centres of a simple cubic (or rectangular) lattice.

    Centre ``(i, j, k)`` is ``origin + ((i, j, k) + 0.5) * spacing``. Rows are ordered
    with x fastest, then y, then z: row ``i + nx * (j + ny * k)``.

    Parameters
    ----------
    n_per_axis : int or sequence of 3 int
        Number of sites along x, y, z (each >= 1).
    spacing : float or sequence of 3 float
        Lattice spacing per axis, m (> 0).
    origin : sequence of 3 float, optional
        Lower corner of the lattice block, m.

    Returns
    -------
    numpy.ndarray, shape (nx * ny * nz, 3)
        Site positions, m.

    Examples
    --------
    >>> p = lattice_positions((2, 1, 1), 0.01)
    >>> p.tolist()
    [[0.005, 0.005, 0.005], [0.015, 0.005, 0.005]]
    """
    n = np.asarray(n_per_axis)
    if n.ndim == 0:
        n = np.full(3, n)
    if n.shape != (3,) or n.dtype.kind not in "iu" or np.any(n < 1):
        raise ValueError(
            f"n_per_axis must be an integer >= 1 or 3 integers >= 1; got {n_per_axis!r}"
        )
    s = np.asarray(spacing, dtype=np.float64)
    s = np.broadcast_to(s, (3,)) if s.ndim == 0 else s
    if s.shape != (3,) or not np.all(np.isfinite(s)) or not np.all(s > 0.0):
        raise ValueError(f"spacing must be a number > 0 or 3 numbers > 0; got {spacing!r}")
    o = np.asarray(check_vector("origin", origin))
    nx, ny, nz = (int(v) for v in n)
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    idx = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1).astype(np.float64)
    return o + (idx + 0.5) * s


def lattice_in_box(lo, hi, spacing) -> np.ndarray:
    """Simple cubic lattice filling an axis-aligned box.

    Along each axis ``n = floor((hi - lo) / spacing)`` sites are used and the block of
    ``n * spacing`` is centred in the box, so every lattice cell (a cube of side
    ``spacing`` around each centre) lies inside the box. Ordering as in
    :func:`lattice_positions` (x fastest).

    Parameters
    ----------
    lo, hi : sequence of 3 float
        Box corners, m, with ``hi > lo``.
    spacing : float or sequence of 3 float
        Lattice spacing, m (> 0), no larger than the box along any axis.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Site positions, m.

    Examples
    --------
    >>> p = lattice_in_box((0, 0, 0), (0.03, 0.02, 0.01), 0.01)
    >>> p.shape
    (6, 3)
    """
    lo_a, hi_a = np.asarray(check_vector("lo", lo)), np.asarray(check_vector("hi", hi))
    if not np.all(hi_a > lo_a):
        raise ValueError(f"hi must be > lo on every axis; got lo={lo!r}, hi={hi!r}")
    s = np.asarray(spacing, dtype=np.float64)
    s = np.broadcast_to(s, (3,)) if s.ndim == 0 else s
    if s.shape != (3,) or not np.all(np.isfinite(s)) or not np.all(s > 0.0):
        raise ValueError(f"spacing must be a number > 0 or 3 numbers > 0; got {spacing!r}")
    extent = hi_a - lo_a
    n = np.floor(extent / s * (1.0 + 1e-12)).astype(np.int64)
    if np.any(n < 1):
        raise ValueError(
            f"spacing {spacing!r} is larger than the box extent {extent.tolist()} on some axis"
        )
    origin = lo_a + 0.5 * (extent - n * s)
    return lattice_positions(tuple(int(v) for v in n), s, origin)


# --------------------------------------------------------------------------- RSA core


class _CellGrid:
    """Uniform grid of sphere centres with a fixed-capacity member table per cell.

    The grid is padded by one empty cell on every side so that the 27-cell neighbourhood
    of any interior cell is always valid. Empty slots hold the sentinel ``n`` whose
    position is +inf (never overlaps).
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, min_cell: float, n: int):
        extent = hi - lo
        volume = float(np.prod(np.maximum(extent, min_cell)))
        cell = max(min_cell, (volume / _MAX_GRID_CELLS) ** (1.0 / 3.0))
        self.lo = lo
        self.cell = cell
        self.dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1) + 2
        self.strides = np.array([1, self.dims[0], self.dims[0] * self.dims[1]], dtype=np.int64)
        ncell = int(np.prod(self.dims))
        self.sentinel = n
        self.members = np.full((ncell, 4), n, dtype=np.int32)
        self.counts = np.zeros(ncell, dtype=np.int32)
        off = np.stack(
            np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), axis=-1
        ).reshape(-1, 3)
        self.neighbour_offsets = off @ self.strides
        self.pos = np.full((n + 1, 3), np.inf)
        self.rad = np.zeros(n + 1)

    def cells(self, p: np.ndarray) -> np.ndarray:
        ijk = np.floor((p - self.lo) / self.cell).astype(np.int64) + 1
        ijk = np.clip(ijk, 1, self.dims - 2)
        return ijk @ self.strides

    def free(self, cand: np.ndarray, r: float) -> np.ndarray:
        """Boolean (B,): candidate centres whose sphere of radius r overlaps nothing."""
        nbr = self.cells(cand)[:, None] + self.neighbour_offsets[None, :]
        idx = self.members[nbr]  # (B, 27, cap)
        d = self.pos[idx] - cand[:, None, None, :]
        d2 = np.einsum("bkcx,bkcx->bkc", d, d)
        reach = r + self.rad[idx]
        return ~np.any(d2 < reach * reach, axis=(1, 2))

    def insert(self, i: int, p: np.ndarray, r: float) -> None:
        c = int(self.cells(p[None, :])[0])
        k = int(self.counts[c])
        if k == self.members.shape[1]:
            grow = np.full_like(self.members, self.sentinel)
            self.members = np.concatenate([self.members, grow], axis=1)
        self.members[c, k] = i
        self.counts[c] = k + 1
        self.pos[i] = p
        self.rad[i] = r


def _rsa(
    radii: np.ndarray,
    sampler: Callable[[float, int, np.random.Generator], np.ndarray],
    fits: Callable[[float], bool],
    bbox_lo: np.ndarray,
    bbox_hi: np.ndarray,
    region_volume: float,
    rng: np.random.Generator,
    max_attempts: int,
    what: str,
    taller_hint: str,
) -> np.ndarray:
    n = len(radii)
    out = np.empty((n, 3))
    if n == 0:
        return out
    order = np.argsort(-radii, kind="stable")
    r_max = float(radii[order[0]])
    if not fits(r_max):
        raise ValueError(
            f"{what}: placed 0 of {n} spheres (packing fraction 0.000): the largest sphere "
            f"(radius {r_max:g} m plus wall_gap) does not fit in the region; "
            f"use a larger region ({taller_hint}) or smaller spheres"
        )
    grid = _CellGrid(bbox_lo, bbox_hi, 2.0 * r_max, n)
    placed_volume = 0.0
    for count, i in enumerate(order):
        r = float(radii[i])
        tried, batch, ok_pos = 0, _FIRST_BATCH, None
        while tried < max_attempts:
            b = min(batch, max_attempts - tried)
            cand = sampler(r, b, rng)
            ok = grid.free(cand, r)
            tried += b
            if ok.any():
                ok_pos = cand[int(np.argmax(ok))]
                break
            batch = min(2 * batch, _MAX_BATCH)
        if ok_pos is None:
            phi = placed_volume / region_volume
            raise ValueError(
                f"{what}: placed {count} of {n} spheres (packing fraction {phi:.3f}); "
                f"the next sphere (radius {r:g} m) found no free position in "
                f"{max_attempts} attempts. The region is too small for random sequential "
                f"addition of these spheres (it jams near 0.38 for equal spheres): use a "
                f"taller region ({taller_hint}), fewer or smaller spheres, or more attempts"
            )
        grid.insert(int(i), ok_pos, r)
        out[i] = ok_pos
        placed_volume += 4.0 / 3.0 * math.pi * r**3
    return out


# --------------------------------------------------------------------------- random fills


def random_in_box(
    radii, lo, hi, *, rng, max_attempts_per_particle=1000, wall_gap=0.0
) -> np.ndarray:
    """Random non-overlapping sphere centres inside an axis-aligned box (RSA).

    Spheres are placed largest first; each lies fully inside ``[lo, hi]`` with at least
    ``wall_gap`` clearance from every face, and no two spheres overlap (touching is
    allowed). Deterministic for a given seed; the radii order only affects the
    ordering of the output, which follows the input.

    Parameters
    ----------
    radii : array_like, shape (n,)
        Sphere radii, m (> 0).
    lo, hi : sequence of 3 float
        Box corners, m, ``hi > lo``.
    rng : numpy.random.Generator or int
        Random generator (or seed).
    max_attempts_per_particle : int, optional
        Candidate positions tried for one sphere before giving up.
    wall_gap : float, optional
        Extra clearance between spheres and the box faces, m (>= 0).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Centre of sphere ``k`` in row ``k`` (original order of ``radii``), m.

    Raises
    ------
    ValueError
        Invalid arguments, or a sphere could not be placed: the message gives how many
        of how many were placed and the packing fraction reached.

    Examples
    --------
    >>> import numpy as np
    >>> r = np.full(50, 0.001)
    >>> p = random_in_box(r, (0, 0, 0), (0.02, 0.02, 0.02), rng=np.random.default_rng(0))
    >>> p.shape
    (50, 3)
    >>> bool(np.all((p >= 0.001) & (p <= 0.019)))
    True
    """
    r = _radii(radii)
    lo_a, hi_a = np.asarray(check_vector("lo", lo)), np.asarray(check_vector("hi", hi))
    if not np.all(hi_a > lo_a):
        raise ValueError(f"hi must be > lo on every axis; got lo={lo!r}, hi={hi!r}")
    gen = _generator(rng)
    attempts = _attempts(max_attempts_per_particle)
    gap = check_nonnegative("wall_gap", wall_gap)

    def fits(rad: float) -> bool:
        return bool(np.all(hi_a - lo_a >= 2.0 * (rad + gap)))

    def sampler(rad: float, b: int, g: np.random.Generator) -> np.ndarray:
        a = lo_a + rad + gap
        span = (hi_a - rad - gap) - a
        return a + g.random((b, 3)) * span

    return _rsa(
        r, sampler, fits, lo_a, hi_a, float(np.prod(hi_a - lo_a)), gen, attempts,
        "random_in_box", "larger hi[2]",
    )


def random_in_cylinder(
    radii,
    center_xy,
    radius,
    z_lo,
    z_hi,
    *,
    rng,
    max_attempts_per_particle=1000,
    wall_gap=0.0,
) -> np.ndarray:
    """Random non-overlapping sphere centres inside a vertical cylinder (RSA).

    The cylinder has its axis along z through ``center_xy``, radius ``radius`` and spans
    ``z_lo <= z <= z_hi``. Each sphere lies fully inside it (clearance ``wall_gap`` from
    the mantle and both end caps); candidate centres are uniform over the allowed
    region. Otherwise as :func:`random_in_box`.

    Parameters
    ----------
    radii : array_like, shape (n,)
        Sphere radii, m (> 0).
    center_xy : sequence of 2 float
        Axis position (x, y), m.
    radius : float
        Cylinder radius, m (> 0).
    z_lo, z_hi : float
        Bottom and top of the cylinder, m, ``z_hi > z_lo``.
    rng : numpy.random.Generator or int
        Random generator (or seed).
    max_attempts_per_particle : int, optional
        Candidate positions tried for one sphere before giving up.
    wall_gap : float, optional
        Extra clearance between spheres and the walls, m (>= 0).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Centre of sphere ``k`` in row ``k`` (original order of ``radii``), m.

    Raises
    ------
    ValueError
        Invalid arguments, or a sphere could not be placed (message gives the number
        placed out of ``n`` and the packing fraction reached).

    Examples
    --------
    >>> import numpy as np
    >>> p = random_in_cylinder(np.full(30, 0.002), (0.0, 0.0), 0.02, 0.0, 0.05, rng=1)
    >>> bool(np.all(np.hypot(p[:, 0], p[:, 1]) <= 0.018))
    True
    """
    r = _radii(radii)
    c = np.asarray(center_xy, dtype=np.float64)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center_xy must be 2 finite numbers; got {center_xy!r}")
    big_r = check_positive("radius", radius)
    try:
        z0, z1 = float(z_lo), float(z_hi)
    except (TypeError, ValueError):
        raise ValueError(f"z_lo and z_hi must be finite numbers; got {z_lo!r}, {z_hi!r}") from None
    if not (math.isfinite(z0) and math.isfinite(z1)) or z1 <= z0:
        raise ValueError(f"z_hi must be > z_lo (both finite); got z_lo={z_lo!r}, z_hi={z_hi!r}")
    gen = _generator(rng)
    attempts = _attempts(max_attempts_per_particle)
    gap = check_nonnegative("wall_gap", wall_gap)

    def fits(rad: float) -> bool:
        return big_r >= rad + gap and z1 - z0 >= 2.0 * (rad + gap)

    def sampler(rad: float, b: int, g: np.random.Generator) -> np.ndarray:
        u = g.random((b, 3))
        rr = (big_r - rad - gap) * np.sqrt(u[:, 0])
        th = 2.0 * math.pi * u[:, 1]
        za = z0 + rad + gap
        zb = z1 - rad - gap
        return np.stack(
            [c[0] + rr * np.cos(th), c[1] + rr * np.sin(th), za + u[:, 2] * (zb - za)], axis=1
        )

    bbox_lo = np.array([c[0] - big_r, c[1] - big_r, z0])
    bbox_hi = np.array([c[0] + big_r, c[1] + big_r, z1])
    return _rsa(
        r, sampler, fits, bbox_lo, bbox_hi, math.pi * big_r**2 * (z1 - z0), gen, attempts,
        "random_in_cylinder", "larger z_hi",
    )
