"""Rigid multi-sphere clump templates: mass properties of overlapping-sphere unions.

A clump is a rigid body made of ``n`` spheres (centres ``offsets``, radii ``radii``) that
may overlap. Its mass properties are those of the *union* of the spheres, so overlapping
material is counted once. The union has no closed form for general ``n``; it is integrated
on a deterministic Cartesian grid (cell-centre sampling of the indicator "inside any
sphere"), with the exact analytic values used for a single sphere.

All quantities are SI: lengths in m, density in kg m^-3, mass in kg, inertia in kg m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .validation import check_positive

__all__ = [
    "ClumpMassProperties",
    "clump_mass_properties",
    "scaled_clump",
    "sinter_template",
    "union_volume",
]

#: Default number of grid cells along the largest extent of the clump's bounding box.
DEFAULT_RESOLUTION = 256

# Upper bound on the number of cells in one slab; keeps temporaries at roughly
# 8 bytes * _SLAB_CELLS (float64 squared distances) plus a boolean mask, i.e. ~40 MB.
_SLAB_CELLS = 4_000_000

_ALLOWED_METHODS = ("grid",)


@dataclass(frozen=True)
class ClumpMassProperties:
    """Mass properties of a multi-sphere clump (union of its spheres).

    Attributes
    ----------
    volume : float
        Volume of the union of the member spheres, m^3.
    mass : float
        ``density * volume``, kg.
    com : numpy.ndarray
        Centre of mass, shape (3,), in the input frame, m.
    inertia_principal : numpy.ndarray
        Principal moments of inertia about the centre of mass, shape (3,), ascending,
        kg m^2.
    rotation : numpy.ndarray
        Shape (3, 3); column ``k`` is the principal axis of ``inertia_principal[k]``
        expressed in the input frame. A proper rotation (``det == +1``), so that
        ``x_input = com + rotation @ x_principal``.
    offsets_principal : numpy.ndarray
        Member sphere centres in the principal frame relative to the centre of mass,
        shape (n, 3), m: ``(offsets - com) @ rotation``.
    radii : numpy.ndarray
        Member sphere radii, shape (n,), m.
    """

    volume: float
    mass: float
    com: np.ndarray
    inertia_principal: np.ndarray
    rotation: np.ndarray
    offsets_principal: np.ndarray
    radii: np.ndarray


def _validate_spheres(offsets, radii) -> tuple[np.ndarray, np.ndarray]:
    """Return ``offsets`` as (n, 3) float64 and ``radii`` as (n,) float64, validated."""
    off = np.asarray(offsets, dtype=np.float64)
    if off.ndim == 1 and off.shape == (3,):
        off = off[None, :]
    if off.ndim != 2 or off.shape[1] != 3 or off.shape[0] < 1:
        raise ValueError(
            f"offsets must have shape (n, 3) with n >= 1; got shape {np.shape(offsets)}"
        )
    rad = np.atleast_1d(np.asarray(radii, dtype=np.float64))
    if rad.ndim != 1 or rad.shape[0] != off.shape[0]:
        raise ValueError(
            f"radii must have shape (n,) matching offsets (n={off.shape[0]}); "
            f"got shape {np.shape(radii)}"
        )
    if not np.all(np.isfinite(off)):
        raise ValueError("offsets must be finite; got NaN or inf")
    if not np.all(np.isfinite(rad)) or not np.all(rad > 0.0):
        raise ValueError(f"radii must be finite and > 0; got {rad.tolist()}")
    return off, rad


def _grid_moments(off: np.ndarray, rad: np.ndarray, resolution: int):
    """Volume, first moments and second moments of the sphere union on a grid.

    Returns ``(volume, first, second)`` where ``first`` is (3,) = integral of x and
    ``second`` is (3, 3) = integral of x x^T over the union, all relative to the centre
    of the bounding box ``centre`` (also returned) for numerical conditioning.
    """
    lo = np.min(off - rad[:, None], axis=0)
    hi = np.max(off + rad[:, None], axis=0)
    centre = 0.5 * (lo + hi)
    extent = hi - lo
    h = float(np.max(extent)) / resolution
    ncell = np.maximum(np.ceil(extent / h - 1e-9).astype(np.int64), 1)
    # Cell-centre coordinates (relative to the bounding-box centre), grid centred on it.
    axes = [(np.arange(ncell[a]) + 0.5 - 0.5 * ncell[a]) * h for a in range(3)]
    c = off - centre
    r2 = rad * rad
    nx, ny, nz = (int(v) for v in ncell)
    kz = max(1, _SLAB_CELLS // (nx * ny))

    a_xy = np.zeros((nx, ny))
    a_xz = np.zeros((nx, nz))
    a_yz = np.zeros((ny, nz))
    # Per-sphere index ranges of cells whose centres can lie inside the sphere.
    bounds = []
    for k in range(len(rad)):
        rng_k = []
        for a in range(3):
            i0 = int(np.searchsorted(axes[a], c[k, a] - rad[k], side="left"))
            i1 = int(np.searchsorted(axes[a], c[k, a] + rad[k], side="right"))
            rng_k.append((i0, i1))
        bounds.append(rng_k)
    for z0 in range(0, nz, kz):
        z1 = min(nz, z0 + kz)
        inside = np.zeros((nx, ny, z1 - z0), dtype=bool)
        for k in range(len(rad)):
            (x0, x1), (y0, y1), (zz0, zz1) = bounds[k]
            s0, s1 = max(z0, zz0), min(z1, zz1)
            if s0 >= s1 or x0 >= x1 or y0 >= y1:
                continue
            dx2 = (axes[0][x0:x1] - c[k, 0]) ** 2
            dy2 = (axes[1][y0:y1] - c[k, 1]) ** 2
            dz2 = (axes[2][s0:s1] - c[k, 2]) ** 2
            dxy2 = dx2[:, None] + dy2[None, :]
            inside[x0:x1, y0:y1, s0 - z0 : s1 - z0] |= (
                dxy2[:, :, None] + dz2[None, None, :]
            ) <= r2[k]
        a_xy += inside.sum(axis=2)
        a_xz[:, z0:z1] += inside.sum(axis=1)
        a_yz[:, z0:z1] += inside.sum(axis=0)

    x, y, z = axes
    dv = h**3
    count = a_xy.sum()
    mx = a_xy.sum(axis=1)
    my = a_xy.sum(axis=0)
    mz = a_xz.sum(axis=0)
    first = np.array([x @ mx, y @ my, z @ mz]) * dv
    second = np.empty((3, 3))
    second[0, 0] = (x * x) @ mx
    second[1, 1] = (y * y) @ my
    second[2, 2] = (z * z) @ mz
    second[0, 1] = second[1, 0] = x @ a_xy @ y
    second[0, 2] = second[2, 0] = x @ a_xz @ z
    second[1, 2] = second[2, 1] = y @ a_yz @ z
    second *= dv
    return count * dv, first, second, centre


def _proper_principal(tensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ascending eigenvalues and a proper, sign-normalised eigenvector matrix."""
    sym = 0.5 * (tensor + tensor.T)
    vals, vecs = np.linalg.eigh(sym)
    order = np.argsort(vals, kind="stable")
    vals, vecs = vals[order], vecs[:, order]
    # Deterministic signs: the largest-magnitude component of each axis is positive.
    for j in range(3):
        i = int(np.argmax(np.abs(vecs[:, j])))
        if vecs[i, j] < 0.0:
            vecs[:, j] = -vecs[:, j]
    if np.linalg.det(vecs) < 0.0:
        vecs[:, 2] = -vecs[:, 2]
    return vals, vecs


def clump_mass_properties(
    offsets, radii, density, *, resolution=None, method="grid"
) -> ClumpMassProperties:
    """Mass, centre of mass and principal inertia of a union of spheres.

    Overlapping regions are counted once. A single sphere uses the exact analytic values;
    otherwise the union is integrated on a deterministic Cartesian grid over its bounding
    box: cell centres are tested against "inside any sphere" and the volume, first and
    second moments are accumulated in z-slabs (bounded memory, < ~100 MB). The inertia
    tensor about the centre of mass is diagonalised with :func:`numpy.linalg.eigh`.

    Parameters
    ----------
    offsets : array_like, shape (n, 3)
        Sphere centres, m, in any frame (the "input frame").
    radii : array_like, shape (n,)
        Sphere radii, m, each finite and > 0.
    density : float
        Material density, kg m^-3, finite and > 0.
    resolution : int, optional
        Number of grid cells along the largest extent of the bounding box (>= 16).
        Default 256, which gives relative errors of about 1e-4 on volume, centre of mass
        and principal moments for typical 2-3 sphere clumps (run time ~0.1-0.3 s).
        Cost grows as ``resolution**3``.
    method : {"grid"}
        Integration method; only ``"grid"`` is implemented.

    Returns
    -------
    ClumpMassProperties
        Volume, mass, centre of mass, ascending principal moments, principal axes
        (proper rotation, columns in the input frame), member offsets in the principal
        frame and radii.

    Raises
    ------
    ValueError
        If shapes, radii, density, resolution or method are invalid.

    Examples
    --------
    >>> import numpy as np
    >>> p = clump_mass_properties([[0, 0, 0]], [0.5], 1000.0)
    >>> bool(np.isclose(p.mass, 1000.0 * 4 / 3 * np.pi * 0.5**3))
    True
    >>> p2 = clump_mass_properties([[-0.5, 0, 0], [0.5, 0, 0]], [1.0, 1.0], 1.0)
    >>> bool(abs(p2.volume - (8 / 3 * np.pi - 5 * np.pi / 12 * 1.0)) < 1e-3 * p2.volume)
    True
    >>> bool(np.allclose(np.abs(p2.rotation[:, 0]), [1, 0, 0], atol=1e-6))
    True
    """
    off, rad = _validate_spheres(offsets, radii)
    rho = check_positive("density", density)
    if method not in _ALLOWED_METHODS:
        raise ValueError(f"method must be one of {_ALLOWED_METHODS}; got {method!r}")
    if resolution is None:
        res = DEFAULT_RESOLUTION
    else:
        if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
            raise ValueError(f"resolution must be an integer >= 16 or None; got {resolution!r}")
        res = int(resolution)
        if res < 16:
            raise ValueError(f"resolution must be an integer >= 16 or None; got {resolution!r}")

    if len(rad) == 1:
        r = rad[0]
        volume = 4.0 / 3.0 * math.pi * r**3
        mass = rho * volume
        return ClumpMassProperties(
            volume=volume,
            mass=mass,
            com=off[0].copy(),
            inertia_principal=np.full(3, 0.4 * mass * r * r),
            rotation=np.eye(3),
            offsets_principal=np.zeros((1, 3)),
            radii=rad.copy(),
        )

    volume, first, second, centre = _grid_moments(off, rad, res)
    com_rel = first / volume
    central = second - volume * np.outer(com_rel, com_rel)  # integral of (x-c)(x-c)^T
    tensor = rho * (np.trace(central) * np.eye(3) - central)
    vals, rot = _proper_principal(tensor)
    com = centre + com_rel
    return ClumpMassProperties(
        volume=float(volume),
        mass=float(rho * volume),
        com=com,
        inertia_principal=vals,
        rotation=rot,
        offsets_principal=(off - com) @ rot,
        radii=rad.copy(),
    )


def _two_sphere_union_volume(r1: float, r2: float, d: float) -> float:
    """Exact volume of the union of two spheres with radii r1, r2 at distance d."""
    v1 = 4.0 / 3.0 * math.pi * r1**3
    v2 = 4.0 / 3.0 * math.pi * r2**3
    if d >= r1 + r2:
        return v1 + v2
    if d <= abs(r1 - r2):
        return max(v1, v2)
    lens = (
        math.pi
        * (r1 + r2 - d) ** 2
        * (d * d + 2 * d * r2 - 3 * r2 * r2 + 2 * d * r1 + 6 * r2 * r1 - 3 * r1 * r1)
        / (12.0 * d)
    )
    return v1 + v2 - lens


def union_volume(offsets, radii, *, resolution=None) -> float:
    """Volume of the union of spheres, m^3.

    Exact for one or two spheres (sphere / lens formula); grid-integrated as in
    :func:`clump_mass_properties` for three or more.

    Parameters
    ----------
    offsets : array_like, shape (n, 3)
        Sphere centres, m.
    radii : array_like, shape (n,)
        Sphere radii, m, each > 0.
    resolution : int, optional
        Grid resolution for n >= 3, see :func:`clump_mass_properties`.

    Returns
    -------
    float
        Union volume, m^3.

    Examples
    --------
    >>> import numpy as np
    >>> v = union_volume([[0, 0, 0], [1, 0, 0]], [1, 1])
    >>> bool(np.isclose(v, 8 / 3 * np.pi - np.pi * 5 * 1 / 12))
    True
    """
    off, rad = _validate_spheres(offsets, radii)
    if len(rad) == 1:
        return 4.0 / 3.0 * math.pi * rad[0] ** 3
    if len(rad) == 2:
        d = float(np.linalg.norm(off[1] - off[0]))
        return _two_sphere_union_volume(float(rad[0]), float(rad[1]), d)
    return clump_mass_properties(off, rad, 1.0, resolution=resolution).volume


def scaled_clump(offsets, radii, *, equivalent_diameter) -> tuple[np.ndarray, np.ndarray]:
    """Scale a clump template to a given volume-equivalent sphere diameter.

    Offsets and radii are multiplied by one factor ``s`` chosen so that the union
    volume equals ``pi * equivalent_diameter**3 / 6``. The union volume of the template
    is exact for one or two spheres and grid-integrated (relative error ~1e-4) otherwise.

    Parameters
    ----------
    offsets : array_like, shape (n, 3)
        Template sphere centres (any length unit).
    radii : array_like, shape (n,)
        Template radii (same unit), each > 0.
    equivalent_diameter : float
        Target volume-equivalent diameter, m, finite and > 0.

    Returns
    -------
    offsets : numpy.ndarray, shape (n, 3)
        Scaled centres, m.
    radii : numpy.ndarray, shape (n,)
        Scaled radii, m.

    Examples
    --------
    >>> import numpy as np
    >>> off, rad = scaled_clump([[0, 0, 0]], [3.0], equivalent_diameter=0.002)
    >>> bool(np.isclose(rad[0], 0.001))
    True
    """
    off, rad = _validate_spheres(offsets, radii)
    d_eq = check_positive("equivalent_diameter", equivalent_diameter)
    v_template = union_volume(off, rad)
    v_target = math.pi * d_eq**3 / 6.0
    s = (v_target / v_template) ** (1.0 / 3.0)
    return off * s, rad * s


def sinter_template() -> tuple[np.ndarray, np.ndarray]:
    """The project's assumed sinter clump: three equal overlapping spheres.

    Three spheres of radius ``r = 1`` whose centres form an equilateral triangle of
    side ``r`` in the xy plane, centred on the origin (each centre at distance
    ``r / sqrt(3)`` from the centroid). Unitless; scale with :func:`scaled_clump`.

    Returns
    -------
    offsets : numpy.ndarray, shape (3, 3)
        Sphere centres.
    radii : numpy.ndarray, shape (3,)
        Sphere radii (all 1).

    Examples
    --------
    >>> import numpy as np
    >>> off, rad = sinter_template()
    >>> bool(np.allclose(np.linalg.norm(off, axis=1), 1 / np.sqrt(3)))
    True
    >>> bool(np.isclose(np.linalg.norm(off[0] - off[1]), 1.0))
    True
    """
    rc = 1.0 / math.sqrt(3.0)
    angles = np.array([90.0, 210.0, 330.0]) * (math.pi / 180.0)
    offsets = np.stack([rc * np.cos(angles), rc * np.sin(angles), np.zeros(3)], axis=1)
    return offsets, np.ones(3)
