"""Tests for dem.meshfile: STL (ASCII/binary) and OBJ loading, binary STL writing."""

import doctest
import logging

import numpy as np
import pytest

import dem.meshfile
from dem.meshfile import load_mesh, save_stl

CUBE_VERTICES = np.array(
    [
        [0, 0, 0],
        [1, 0, 0],
        [1, 1, 0],
        [0, 1, 0],
        [0, 0, 1],
        [1, 0, 1],
        [1, 1, 1],
        [0, 1, 1],
    ],
    dtype=float,
)
# Outward (counter-clockwise seen from outside) quads, 0-based.
CUBE_QUADS = np.array(
    [
        [0, 3, 2, 1],  # z = 0
        [4, 5, 6, 7],  # z = 1
        [0, 1, 5, 4],  # y = 0
        [3, 7, 6, 2],  # y = 1
        [0, 4, 7, 3],  # x = 0
        [1, 2, 6, 5],  # x = 1
    ]
)
CUBE_TRIANGLES = np.concatenate([CUBE_QUADS[:, [0, 1, 2]], CUBE_QUADS[:, [0, 2, 3]]])


def _write_ascii_stl(path, vertices, triangles, jitter=0.0, rng=None):
    lines = ["solid cube"]
    for tri in triangles:
        lines.append("  facet normal 0 0 0")
        lines.append("    outer loop")
        for i in tri:
            p = vertices[i] + (rng.uniform(-jitter, jitter, 3) if jitter else 0.0)
            lines.append("      vertex {:.17g} {:.17g} {:.17g}".format(*p))
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append("endsolid cube")
    path.write_text("\n".join(lines) + "\n")


def _write_obj(path, extra_faces=""):
    body = ["# unit cube with quads", "mtllib cube.mtl", "o cube"]
    body += ["v {} {} {}".format(*v) for v in CUBE_VERTICES]
    body += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vn 0 0 1", "s off"]
    forms = [
        lambda q: " ".join(str(i + 1) for i in q),
        lambda q: " ".join(f"{i + 1}/{k + 1}" for k, i in enumerate(q)),
        lambda q: " ".join(f"{i + 1}//1" for i in q),
        lambda q: " ".join(f"{i + 1}/{k + 1}/1" for k, i in enumerate(q)),
        lambda q: " ".join(str(i - 8) for i in q),  # negative (relative) indices
        lambda q: " ".join(f"{i - 8}/{k - 4}/-1" for k, i in enumerate(q)),
    ]
    for form, quad in zip(forms, CUBE_QUADS):
        body.append("f " + form(quad) + "  # face")
    path.write_text("\n".join(body) + "\n" + extra_faces)


def _area(v, t):
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()


def _signed_volume(v, t):
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0


def _consistently_oriented_closed(t):
    """Every directed edge appears exactly once and its reverse exactly once."""
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    directed = {tuple(e) for e in edges.tolist()}
    return len(directed) == len(edges) and all((b, a) in directed for a, b in directed)


def _check_cube(v, t, scale=1.0):
    assert v.dtype == np.float64 and v.shape == (8, 3)
    assert t.dtype == np.int32 and t.shape == (12, 3)
    assert t.min() == 0 and t.max() == 7
    assert _area(v, t) == pytest.approx(6.0 * scale**2, rel=1e-12)
    assert _signed_volume(v, t) == pytest.approx(1.0 * scale**3, rel=1e-12)
    assert _consistently_oriented_closed(t)
    assert np.allclose(np.sort(v, axis=0)[[0, -1]], [[0, 0, 0], [scale, scale, scale]])


@pytest.fixture
def cube_files(tmp_path):
    ascii_path = tmp_path / "cube_ascii.stl"
    _write_ascii_stl(ascii_path, CUBE_VERTICES, CUBE_TRIANGLES)
    binary_path = tmp_path / "cube_binary.STL"
    save_stl(binary_path, CUBE_VERTICES, CUBE_TRIANGLES)
    obj_path = tmp_path / "cube.obj"
    _write_obj(obj_path)
    return {"ascii": ascii_path, "binary": binary_path, "obj": obj_path}


@pytest.mark.parametrize("kind", ["ascii", "binary", "obj"])
def test_unit_cube(cube_files, kind):
    v, t = load_mesh(cube_files[kind])
    _check_cube(v, t)


@pytest.mark.parametrize("kind", ["ascii", "binary", "obj"])
def test_scale_applied(cube_files, kind):
    v, t = load_mesh(cube_files[kind], scale=1e-3)
    _check_cube(v, t, scale=1e-3)


def test_binary_detected_by_content_even_with_solid_header(tmp_path):
    path = tmp_path / "tricky.stl"
    save_stl(path, CUBE_VERTICES, CUBE_TRIANGLES)
    data = bytearray(path.read_bytes())
    data[:80] = b"solid but actually binary, facet".ljust(80, b" ")
    path.write_bytes(bytes(data))
    assert path.stat().st_size == 84 + 50 * 12
    _check_cube(*load_mesh(path))


def test_ascii_near_duplicates_merged(tmp_path):
    path = tmp_path / "jitter.stl"
    _write_ascii_stl(path, CUBE_VERTICES, CUBE_TRIANGLES, jitter=1e-11, rng=np.random.default_rng(0))
    v, t = load_mesh(path)
    assert v.shape == (8, 3) and t.shape == (12, 3)
    assert _consistently_oriented_closed(t)
    assert _signed_volume(v, t) == pytest.approx(1.0, rel=1e-9)


def test_degenerate_triangles_dropped_with_warning(tmp_path, caplog):
    path = tmp_path / "degenerate.obj"
    # One repeated-index face and one collinear (zero-area) face.
    _write_obj(path, extra_faces="f 1 2 1\nf 1 2 2\nv 2 0 0\nf 1 2 9\n")
    with caplog.at_level(logging.WARNING, logger="dem.meshfile"):
        v, t = load_mesh(path)
    _check_cube(v, t)  # the extra, unused vertex is removed too
    assert "dropped 3 degenerate" in caplog.text


def test_save_stl_roundtrip_and_size(tmp_path):
    rng = np.random.default_rng(1)
    v = rng.normal(size=(20, 3))
    t = rng.choice(20, size=(15, 3), replace=True)
    t = t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])]
    path = tmp_path / "soup.stl"
    save_stl(path, v, t)
    assert path.stat().st_size == 84 + 50 * len(t)
    v2, t2 = load_mesh(path)
    assert np.allclose(v2[t2], v[t].astype(np.float32), atol=0)


def _err(path, fragment, **kw):
    with pytest.raises(ValueError, match=fragment) as info:
        load_mesh(path, **kw)
    assert str(path) in str(info.value) or "scale" in fragment
    return info


def test_error_missing_file(tmp_path):
    _err(tmp_path / "nope.stl", "mesh file not found")


def test_error_unknown_extension(tmp_path):
    path = tmp_path / "cube.ply"
    path.write_text("ply\n")
    _err(path, r"unknown mesh file extension '\.ply'; allowed: \.stl, \.obj")


def test_error_empty(tmp_path):
    p1 = tmp_path / "empty.stl"
    p1.write_bytes(b"")
    _err(p1, "empty mesh")
    p2 = tmp_path / "noface.obj"
    p2.write_text("v 0 0 0\nv 1 0 0\n")
    _err(p2, "empty mesh")
    p3 = tmp_path / "zero.stl"
    p3.write_bytes(b"\0" * 80 + (0).to_bytes(4, "little"))
    _err(p3, "empty mesh")
    p4 = tmp_path / "solid_only.stl"
    p4.write_text("solid x\nfacet normal 0 0 1\nendfacet\nendsolid x\n")
    _err(p4, "empty mesh")
    p5 = tmp_path / "alldegenerate.obj"
    p5.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    _err(p5, "empty mesh")


def test_error_not_stl(tmp_path):
    path = tmp_path / "garbage.stl"
    path.write_bytes(b"hello world, this is not a mesh" * 5)
    _err(path, "not a valid STL file")


def test_error_malformed_lines(tmp_path):
    p1 = tmp_path / "bad.obj"
    p1.write_text("v 0 0 0\nv 1 0 0\nv 1 2\nf 1 2 3\n")
    _err(p1, "line 3: malformed vertex line")
    p2 = tmp_path / "badface.obj"
    p2.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n")
    _err(p2, "line 4: malformed face line")
    p3 = tmp_path / "short.obj"
    p3.write_text("v 0 0 0\nv 1 0 0\nf 1 2\n")
    _err(p3, "line 3: malformed face line")
    p4 = tmp_path / "bad.stl"
    _write_ascii_stl(p4, CUBE_VERTICES, CUBE_TRIANGLES)
    lines = p4.read_text().splitlines()
    lines[4] = "      vertex 1.0 abc 0"
    p4.write_text("\n".join(lines) + "\n")
    _err(p4, "line 5: malformed vertex line")
    p5 = tmp_path / "bad2.stl"
    p5.write_text("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\n")
    _err(p5, "line 6: facet loop has 2 vertices")
    p6 = tmp_path / "bad3.obj"
    p6.write_text("v 0 0 0\nbogus 1 2 3\n")
    _err(p6, "line 2: malformed line")


def test_error_index_out_of_range(tmp_path):
    p1 = tmp_path / "range.obj"
    p1.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    _err(p1, "line 4: vertex index 4 out of range")
    p2 = tmp_path / "range_neg.obj"
    p2.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n")
    _err(p2, "vertex index -4 out of range")
    p3 = tmp_path / "zero.obj"
    p3.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    _err(p3, "vertex index 0 out of range")


def test_error_bad_scale(cube_files):
    for bad in (0.0, -1.0, float("nan"), "mm"):
        with pytest.raises(ValueError, match="scale must be a finite number > 0"):
            load_mesh(cube_files["obj"], scale=bad)


def test_save_stl_errors(tmp_path):
    path = tmp_path / "x.stl"
    with pytest.raises(ValueError, match=r"vertices must have shape \(V, 3\)"):
        save_stl(path, np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="vertices must be finite"):
        save_stl(path, [[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match=r"triangles must be an integer array of shape \(T, 3\)"):
        save_stl(path, np.eye(3), [[0.0, 1.0, 2.0]])
    with pytest.raises(ValueError, match="triangles index out of range"):
        save_stl(path, np.eye(3), [[0, 1, 3]])


def test_docstring_examples():
    result = doctest.testmod(dem.meshfile)
    assert result.attempted > 0 and result.failed == 0
