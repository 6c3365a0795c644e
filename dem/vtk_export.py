"""VTK export for ParaView (pyvista, imported lazily).

:func:`export_snapshot` writes the spheres of one snapshot as a point cloud
(``spheres_NNNNNNNN.vtp`` with point data radius, velocity, angular velocity,
material, clump and world ids; glyph them with spheres scaled by "radius" in
ParaView) and the walls at that time as surfaces (``walls_NNNNNNNN.vtp``).
:func:`export_file` does every snapshot of an HDF5 file and writes
``spheres.pvd`` / ``walls.pvd`` time series. :func:`export_contacts` writes a contact
network (:func:`dem.contact_network.contact_network`) as lines between the centres of
touching spheres with cell data normal_force and overlap (``contacts_NNNNNNNN.vtp``;
:func:`write_contacts_series` makes ``contacts.pvd``): force chains, as LIGGGHTS users
draw from ``dump local``.
"""

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .snapshots import list_snapshots, read_snapshot


def _pyvista():
    try:
        import pyvista
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise RuntimeError("VTK export needs pyvista: pip install 'segcal[vtk]'") from e
    return pyvista


def sphere_cloud(snap: dict):
    """pyvista.PolyData of the active spheres of a snapshot dict (see :func:`read_snapshot`)."""
    pv = _pyvista()
    sb = snap["sphere_body"]
    active = snap["body_active"][sb].astype(bool)
    cloud = pv.PolyData(np.asarray(snap["sphere_x"], float)[active])
    if not active.any():
        return cloud  # VTK takes no empty arrays: an empty cloud without point data
    cloud.point_data["radius"] = np.asarray(snap["sphere_radius"], float)[active]
    cloud.point_data["velocity"] = np.asarray(snap["body_v"], float)[sb][active]
    cloud.point_data["angular_velocity"] = np.asarray(snap["body_omega"], float)[sb][active]
    cloud.point_data["material"] = snap["sphere_material"][active]
    cloud.point_data["clump"] = sb[active]
    cloud.point_data["world"] = snap["sphere_world"][active]
    return cloud


def wall_surfaces(walls, t: float, extent: float = 1.0):
    """pyvista.PolyData of wall specs (:class:`dem.walls.Wall`) at time ``t``; infinite
    planes are drawn as squares of half size ``extent`` (m)."""
    pv = _pyvista()
    parts = []
    for k, w in enumerate(walls):
        c = np.asarray(w.center, float)
        ex, ey = w.axes[:, 0], w.axes[:, 1]
        if w.kind in ("plane", "rect"):
            hu, hv = (extent, extent) if w.kind == "plane" else w.size[:2]
            pts = np.array([c - hu * ex - hv * ey, c + hu * ex - hv * ey, c + hu * ex + hv * ey, c - hu * ex + hv * ey])
            surf = pv.PolyData(pts, faces=[4, 0, 1, 2, 3])
        elif w.kind == "box":
            h = w.size
            box = pv.Box(bounds=(-h[0], h[0], -h[1], h[1], -h[2], h[2]))
            surf = pv.PolyData(c + box.points @ w.axes.T, box.faces)
        elif w.kind == "cylinder":
            cyl = pv.Cylinder(center=(0, 0, 0), direction=(0, 0, 1), radius=w.size[0], height=2 * w.size[1],
                              capping=False, resolution=48)
            surf = pv.PolyData(c + cyl.points @ w.axes.T, cyl.faces)
        else:
            faces = np.column_stack([np.full(len(w.triangles), 3), w.triangles]).reshape(-1)
            surf = pv.PolyData(np.asarray(w.vertices, float), faces)
        surf.points = w.motion.transform(surf.points, t)
        surf.cell_data["wall"] = np.full(surf.n_cells, k)
        parts.append(surf)
    if not parts:
        return pv.PolyData()
    return parts[0].merge(parts[1:]) if len(parts) > 1 else parts[0]


def _write_pvd(path: Path, entries):
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "  <Collection>"]
    for t, name in entries:
        lines.append(f'    <DataSet timestep="{t:.9g}" part="0" file={quoteattr(name)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    path.write_text("\n".join(lines))


def export_snapshot(snap: dict, out_dir, walls=None) -> list[Path]:
    """Write one snapshot's spheres (and walls, if given) into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"spheres_{snap['step']:08d}.vtp"]
    sphere_cloud(snap).save(str(paths[0]))
    if walls:
        paths.append(out / f"walls_{snap['step']:08d}.vtp")
        wall_surfaces(walls, snap["time"]).save(str(paths[1]))
    return paths


def export_file(h5_path, out_dir, walls=None) -> list[Path]:
    """Export every snapshot of an HDF5 file and write the .pvd time series."""
    out = Path(out_dir)
    spheres, wall_entries, written = [], [], []
    for step in list_snapshots(h5_path):
        snap = read_snapshot(h5_path, step)
        paths = export_snapshot(snap, out, walls)
        written += paths
        spheres.append((snap["time"], paths[0].name))
        if walls:
            wall_entries.append((snap["time"], paths[1].name))
    _write_pvd(out / "spheres.pvd", spheres)
    written.append(out / "spheres.pvd")
    if walls:
        _write_pvd(out / "walls.pvd", wall_entries)
        written.append(out / "walls.pvd")
    return written


def contact_lines(network: dict):
    """pyvista.PolyData of a contact network (:func:`dem.contact_network.contact_network`):
    one line per contact from centre to centre, with cell data normal_force (N), overlap
    (m), sphere ids i, j and world. In ParaView colour or tube the lines by normal_force
    to see the force chains."""
    pv = _pyvista()
    n = len(network["i"])
    if n == 0:
        return pv.PolyData()
    pts = np.concatenate([network["x_i"], network["x_j"]]).astype(float)
    lines = np.column_stack([np.full(n, 2), np.arange(n), np.arange(n, 2 * n)]).reshape(-1)
    poly = pv.PolyData(pts, lines=lines)
    poly.cell_data["normal_force"] = np.asarray(network["normal_force"], float)
    poly.cell_data["overlap"] = np.asarray(network["overlap"], float)
    poly.cell_data["i"] = np.asarray(network["i"])
    poly.cell_data["j"] = np.asarray(network["j"])
    poly.cell_data["world"] = np.asarray(network["world"])
    return poly


def export_contacts(network: dict, out_dir, step: int) -> Path:
    """Write ``contacts_NNNNNNNN.vtp`` (lines, see :func:`contact_lines`) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"contacts_{step:08d}.vtp"
    contact_lines(network).save(str(path))
    return path


def write_contacts_series(out_dir, dt: float) -> Path:
    """``contacts.pvd`` over the ``contacts_*.vtp`` files in ``out_dir`` (time = step * dt)."""
    out = Path(out_dir)
    files = sorted(out.glob("contacts_*.vtp"))
    _write_pvd(out / "contacts.pvd", [(int(f.stem.split("_")[1]) * dt, f.name) for f in files])
    return out / "contacts.pvd"
