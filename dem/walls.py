"""Wall descriptions (host side): planes, rectangles, boxes, cylinders, triangle meshes.

Every wall has a material (an entry of the material list, so that the interaction
table covers particle-geometry pairs), a world, and a :class:`~dem.motion.Motion`.
Geometry is given in world coordinates at t = 0.

Kinds
-----
plane
    Infinite plane through ``center`` with unit normal ``axes[:, 2]``; it bounds the
    half space on the normal's side (a sphere closer than its radius is pushed out).
rect
    Finite rectangle, two-sided: centre, normal ``axes[:, 2]``, in-plane axes
    ``axes[:, 0]``, ``axes[:, 1]`` with half extents ``size[0]``, ``size[1]``.
box
    Six thin rectangular faces of a box with half extents ``size`` along the columns
    of ``axes``; faces listed in ``open_faces`` (-x, +x, -y, +y, -z, +z) are absent.
cylinder
    Thin lateral surface of radius ``size[0]`` and half height ``size[1]`` about the
    axis ``axes[:, 2]`` through ``center``, with optional bottom (-z) and top (+z) caps.
mesh
    Triangle mesh, two-sided, with vertices (V, 3) and triangles (T, 3).
"""

from dataclasses import dataclass

import numpy as np

from .motion import Motion

FACE_NAMES = ("-x", "+x", "-y", "+y", "-z", "+z")


@dataclass(frozen=True)
class Wall:
    """One wall primitive (see the module docstring for the kinds)."""

    kind: str
    world: int
    material: int
    center: tuple
    axes: np.ndarray  # (3, 3), columns ex, ey, ez
    size: tuple
    flags: int
    motion: Motion
    vertices: np.ndarray | None = None
    triangles: np.ndarray | None = None
    name: str = ""


def frame_from_normal(normal) -> np.ndarray:
    """An orthonormal frame (columns ex, ey, ez) with ez along ``normal``."""
    ez = np.asarray(normal, dtype=float)
    ez = ez / np.linalg.norm(ez)
    t = np.array([1.0, 0.0, 0.0]) if abs(ez[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    ex = t - np.dot(t, ez) * ez
    ex /= np.linalg.norm(ex)
    ey = np.cross(ez, ex)
    return np.column_stack([ex, ey, ez])


def frame_from_axes(ex, ey) -> np.ndarray:
    """An orthonormal right-handed frame from two (orthogonalised) axes."""
    ex = np.asarray(ex, dtype=float)
    ex = ex / np.linalg.norm(ex)
    ey = np.asarray(ey, dtype=float)
    ey = ey - np.dot(ey, ex) * ex
    n = np.linalg.norm(ey)
    if n < 1e-12:
        raise ValueError(f"wall axes {list(ex)} and {list(ey)} are parallel; two independent directions are required")
    ey = ey / n
    return np.column_stack([ex, ey, np.cross(ex, ey)])
