"""Triangle meshes from files: STL (ASCII and binary) and Wavefront OBJ.

:func:`load_mesh` returns an indexed mesh ``(vertices, triangles)``: vertices (V, 3)
float64 in metres (after ``scale``), triangles (T, 3) int32, 0-based, with the winding
of the file kept. :func:`save_stl` writes a binary STL.
"""

from __future__ import annotations

import logging
import math
import os
import struct
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = ["load_mesh", "save_stl"]

logger = logging.getLogger(__name__)

#: Vertices of an STL closer than this fraction of the bounding-box diagonal are merged.
MERGE_TOLERANCE = 1e-9

# A triangle whose area is <= this fraction of diag**2 is treated as degenerate.
_DEGENERATE_AREA = 1e-14

# One binary STL record: normal, three corners, attribute byte count (50 bytes, packed).
_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _coordinates(name: str, lineno: int, raw: str, tokens) -> list[float]:
    """Three finite coordinates from a vertex line's tokens, or a ValueError naming the line."""
    try:
        xyz = [float(t) for t in tokens]
    except ValueError:
        raise ValueError(
            f"{name}: line {lineno}: malformed vertex line {raw.strip()!r} (coordinates must be numbers)"
        ) from None
    if not all(math.isfinite(c) for c in xyz):
        raise ValueError(f"{name}: line {lineno}: non-finite vertex coordinates")
    return xyz


def _stl_is_binary(data: bytes) -> bool:
    """Binary if the size matches ``84 + 50 * T`` for the count stored at byte 80."""
    if len(data) < 84:
        return False
    (count,) = struct.unpack_from("<I", data, 80)
    return len(data) == 84 + 50 * count


def _read_stl_binary(data: bytes, name: str) -> np.ndarray:
    (count,) = struct.unpack_from("<I", data, 80)
    rec = np.frombuffer(data, dtype=_STL_DTYPE, count=count, offset=84)
    corners = rec["v"].astype(np.float64)
    if not np.all(np.isfinite(corners)):
        raise ValueError(f"{name}: binary STL contains non-finite vertex coordinates")
    return corners


def _read_stl_ascii(text: str, name: str) -> np.ndarray:
    corners: list[list[float]] = []
    in_loop = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        tok = raw.split()
        if not tok:
            continue
        key = tok[0].lower()
        if key == "vertex":
            if len(tok) != 4:
                raise ValueError(
                    f"{name}: line {lineno}: malformed vertex line {raw.strip()!r} "
                    "(expected 'vertex x y z')"
                )
            corners.append(_coordinates(name, lineno, raw, tok[1:]))
            in_loop += 1
        elif key == "outer":
            in_loop = 0
        elif key == "endloop":
            if in_loop != 3:
                raise ValueError(
                    f"{name}: line {lineno}: facet loop has {in_loop} vertices, expected 3"
                )
            in_loop = 0
        elif key in ("solid", "facet", "endfacet", "endsolid"):
            continue
        else:
            raise ValueError(
                f"{name}: line {lineno}: malformed line {raw.strip()!r} "
                "(expected an ASCII STL keyword: solid, facet, outer loop, vertex, "
                "endloop, endfacet, endsolid)"
            )
    if len(corners) % 3:
        raise ValueError(f"{name}: number of vertices ({len(corners)}) is not a multiple of 3")
    return np.asarray(corners, dtype=np.float64).reshape(-1, 3, 3)


def _merge_vertices(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index a triangle soup (T, 3, 3): merge exact and near-duplicate vertices."""
    pts = corners.reshape(-1, 3)
    uniq, inverse = np.unique(pts, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    diag = float(np.linalg.norm(uniq.max(axis=0) - uniq.min(axis=0))) if len(uniq) else 0.0
    tol = MERGE_TOLERANCE * diag
    if tol > 0.0 and len(uniq) > 1:
        pairs = cKDTree(uniq).query_pairs(tol, output_type="ndarray")
        if len(pairs):
            n = len(uniq)
            graph = coo_matrix(
                (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n)
            )
            _, label = connected_components(graph, directed=False)
            # Representative of each group: its first (lowest-index) member.
            first = np.full(label.max() + 1, n, dtype=np.int64)
            np.minimum.at(first, label, np.arange(n))
            uniq = uniq[first]
            inverse = label[inverse]
    return uniq, inverse.reshape(-1, 3)


def _read_obj(text: str, name: str) -> tuple[np.ndarray, np.ndarray]:
    verts: list[list[float]] = []
    tris: list[tuple[int, int, int]] = []
    ignored = {"vt", "vn", "vp", "o", "g", "s", "usemtl", "mtllib", "l", "p", "cstype", "deg"}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0]
        tok = line.split()
        if not tok:
            continue
        key = tok[0]
        if key == "v":
            if len(tok) not in (4, 5, 7):
                raise ValueError(
                    f"{name}: line {lineno}: malformed vertex line {raw.strip()!r} "
                    "(expected 'v x y z [w]' or 'v x y z r g b')"
                )
            verts.append(_coordinates(name, lineno, raw, tok[1:4]))
        elif key == "f":
            if len(tok) < 4:
                raise ValueError(
                    f"{name}: line {lineno}: malformed face line {raw.strip()!r} "
                    "(a face needs at least 3 vertices)"
                )
            idx = []
            nv = len(verts)
            for t in tok[1:]:
                head = t.split("/", 1)[0]
                try:
                    i = int(head)
                except ValueError:
                    raise ValueError(
                        f"{name}: line {lineno}: malformed face line {raw.strip()!r} "
                        f"(bad vertex reference {t!r}; expected i, i/t, i//n or i/t/n)"
                    ) from None
                j = i - 1 if i > 0 else nv + i
                if i == 0 or not 0 <= j < nv:
                    raise ValueError(
                        f"{name}: line {lineno}: vertex index {i} out of range "
                        f"(1..{nv} or -{nv}..-1 with {nv} vertices defined so far)"
                    )
                idx.append(j)
            for k in range(1, len(idx) - 1):  # fan triangulation
                tris.append((idx[0], idx[k], idx[k + 1]))
        elif key in ignored:
            continue
        else:
            raise ValueError(
                f"{name}: line {lineno}: malformed line {raw.strip()!r} "
                f"(unknown OBJ statement {key!r})"
            )
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(
        tris, dtype=np.int64
    ).reshape(-1, 3)


def load_mesh(path, *, scale=1.0) -> tuple[np.ndarray, np.ndarray]:
    """Load a triangle mesh from an STL (ASCII or binary) or OBJ file.

    STL flavour is detected from the content: a file whose size equals
    ``84 + 50 * T`` (``T`` the count at byte 80) is binary, otherwise one starting with
    ``solid`` and containing ``facet`` is ASCII. STL vertices are merged when exactly
    equal or closer than ``1e-9`` times the bounding-box diagonal, so the result is
    indexed. OBJ faces with more than three vertices are fan-triangulated; ``i``,
    ``i/t``, ``i//n``, ``i/t/n`` and negative (relative) indices are accepted.
    Degenerate (zero-area) triangles are dropped with a logged warning, and vertices not
    used by any triangle are removed. Triangle winding is kept as in the file.

    Parameters
    ----------
    path : str or os.PathLike
        File with extension ``.stl`` or ``.obj`` (case-insensitive).
    scale : float, optional
        Factor applied to all coordinates, e.g. ``1e-3`` for a file in mm. Finite, > 0.

    Returns
    -------
    vertices : numpy.ndarray, shape (V, 3), float64
        Vertex coordinates times ``scale``.
    triangles : numpy.ndarray, shape (T, 3), int32
        0-based vertex indices of each triangle.

    Raises
    ------
    ValueError
        Missing file, unknown extension, invalid ``scale``, malformed content (with the
        line number), vertex index out of range, or no non-degenerate triangle.

    Examples
    --------
    >>> import numpy as np, os, tempfile
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> t = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> path = os.path.join(tempfile.mkdtemp(), "tet.stl")
    >>> save_stl(path, v, t)
    >>> verts, tris = load_mesh(path, scale=1e-3)
    >>> verts.shape, tris.shape, tris.dtype.name
    ((4, 3), (4, 3), 'int32')
    >>> float(verts.max())
    0.001
    """
    name = os.fspath(path)
    try:
        s = float(scale)
    except (TypeError, ValueError):
        raise ValueError(f"scale must be a finite number > 0; got {scale!r}") from None
    if not math.isfinite(s) or s <= 0.0:
        raise ValueError(f"scale must be a finite number > 0; got {scale!r}")
    p = Path(name)
    ext = p.suffix.lower()
    if ext not in (".stl", ".obj"):
        raise ValueError(f"{name}: unknown mesh file extension {p.suffix!r}; allowed: .stl, .obj")
    if not p.is_file():
        raise ValueError(f"{name}: mesh file not found")
    data = p.read_bytes()
    if not data.strip():
        raise ValueError(f"{name}: empty mesh (the file is empty)")

    if ext == ".stl":
        if _stl_is_binary(data):
            corners = _read_stl_binary(data, name)
        else:
            text = data.decode("utf-8", errors="replace")
            if not text.lstrip().lower().startswith("solid") or "facet" not in text.lower():
                raise ValueError(
                    f"{name}: not a valid STL file (binary size does not match "
                    "84 + 50 * triangle count, and it is not ASCII STL starting with "
                    "'solid' and containing 'facet')"
                )
            corners = _read_stl_ascii(text, name)
        if len(corners) == 0:
            raise ValueError(f"{name}: empty mesh (no triangles)")
        verts, tris = _merge_vertices(corners)
    else:
        verts, tris = _read_obj(data.decode("utf-8", errors="replace"), name)
        if len(tris) == 0:
            raise ValueError(f"{name}: empty mesh (no faces)")

    # Drop degenerate triangles (repeated indices or zero area).
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    used_pts = verts[np.unique(tris)]
    diag = float(np.linalg.norm(used_pts.max(axis=0) - used_pts.min(axis=0)))
    repeated = (
        (tris[:, 0] == tris[:, 1]) | (tris[:, 1] == tris[:, 2]) | (tris[:, 0] == tris[:, 2])
    )
    degenerate = repeated | (area2 <= 2.0 * _DEGENERATE_AREA * diag * diag)
    n_bad = int(degenerate.sum())
    if n_bad:
        logger.warning("%s: dropped %d degenerate (zero-area) triangle(s)", name, n_bad)
        tris = tris[~degenerate]
    if len(tris) == 0:
        raise ValueError(f"{name}: empty mesh (all {n_bad} triangles are degenerate)")

    # Remove unreferenced vertices, keeping the order of the rest.
    used = np.unique(tris)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    vertices = verts[used] * s
    triangles = remap[tris].astype(np.int32)
    return vertices, triangles


def save_stl(path, vertices, triangles) -> None:
    """Write a triangle mesh as a binary STL (float32, little-endian).

    Facet normals are computed from the winding (right-hand rule); zero for
    degenerate triangles.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; overwritten if it exists.
    vertices : array_like, shape (V, 3)
        Finite vertex coordinates.
    triangles : array_like, shape (T, 3)
        0-based integer vertex indices, each in ``[0, V)``; ``T >= 1``.

    Raises
    ------
    ValueError
        If shapes are wrong, coordinates are not finite or an index is out of range.

    Examples
    --------
    >>> import numpy as np, os, tempfile
    >>> path = os.path.join(tempfile.mkdtemp(), "tri.stl")
    >>> save_stl(path, [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> os.path.getsize(path)
    134
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"vertices must have shape (V, 3) with V >= 1; got {np.shape(vertices)}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices must be finite; got NaN or inf")
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0 or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(
            f"triangles must be an integer array of shape (T, 3) with T >= 1; "
            f"got shape {np.shape(triangles)} dtype {t.dtype}"
        )
    if t.min() < 0 or t.max() >= len(v):
        raise ValueError(
            f"triangles index out of range: indices must be in [0, {len(v)}); "
            f"got min {int(t.min())}, max {int(t.max())}"
        )
    corners = v[t]
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    rec = np.zeros(len(t), dtype=_STL_DTYPE)
    rec["normal"] = n
    rec["v"] = corners
    header = b"binary STL written by segcal dem.meshfile".ljust(80, b" ")
    with open(path, "wb") as fh:
        fh.write(header)
        fh.write(struct.pack("<I", len(t)))
        fh.write(rec.tobytes())
