"""Particle states from and to the files LIGGGHTS and EDEM users have.

- LIGGGHTS ``dump custom``: text frames of ``ITEM: TIMESTEP``, ``ITEM: NUMBER OF ATOMS``,
  ``ITEM: BOX BOUNDS ...`` and ``ITEM: ATOMS <columns>``; the columns ``id``, ``x``,
  ``y``, ``z`` and ``radius`` (or ``diameter``) are required, ``vx vy vz`` and
  ``omegax omegay omegaz`` are read where present, any others ignored. SI units are
  assumed (LIGGGHTS ``units si``).
- EDEM CSV export: a header row naming the columns (``ID``, ``Position X``, ...,
  ``Velocity X``, ..., ``Angular Velocity X``, ..., ``Radius`` or ``Diameter``; a unit
  in brackets, as ``Position X [m]``, is allowed and must be SI), one particle a row;
  lines before the header (EDEM's time and metadata lines) are skipped.

:func:`read_liggghts_dump` and :func:`read_edem_csv` give a :class:`ParticleTable`,
:func:`add_to_builder` puts it into a :class:`~dem.builder.ModelBuilder` (the body ids
it returns are in table order, so ``table.ids[k]`` is the file id of body
``ids_returned[k]``), and :func:`table_from_state` with :func:`write_liggghts_dump` /
:func:`write_edem_csv` write a state back with the file's ids kept.

Examples
--------
>>> import io
>>> text = '''ITEM: TIMESTEP
... 100
... ITEM: NUMBER OF ATOMS
... 2
... ITEM: BOX BOUNDS ff ff ff
... -0.1 0.1
... -0.1 0.1
... 0 0.2
... ITEM: ATOMS id type x y z radius
... 7 1 0.0 0.0 0.01 0.005
... 3 1 0.02 0.0 0.01 0.004
... '''
>>> t = parse_liggghts_dump(io.StringIO(text))
>>> t.ids.tolist(), t.radii.tolist(), t.step
([7, 3], [0.005, 0.004], 100)
"""

import csv
import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


class ParticleFileError(ValueError):
    """A particle file is malformed or lacks a required column."""


@dataclass
class ParticleTable:
    """Spheres read from or written to a particle file (SI units).

    Attributes
    ----------
    ids : (n,) int
        The file's particle ids.
    positions : (n, 3) float, m
    radii : (n,) float, m
    velocities : (n, 3) float or None, m/s
    omegas : (n, 3) float or None, rad/s
    step : int or None
        LIGGGHTS time step of the frame.
    time : float or None
        Simulated time (s), where the file gives it.
    box : (lo (3,), hi (3,)) or None
    types : (n,) int or None
        LIGGGHTS atom types.
    """

    ids: np.ndarray
    positions: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray | None = None
    omegas: np.ndarray | None = None
    step: int | None = None
    time: float | None = None
    box: tuple | None = None
    types: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ids)


def _check(table: ParticleTable, where: str) -> ParticleTable:
    values, counts = np.unique(table.ids, return_counts=True)
    if np.any(counts > 1):
        dup = values[np.argmax(counts > 1)]
        raise ParticleFileError(f"{where}: particle id {int(dup)} appears more than once; ids must be unique")
    for name in ("positions", "radii", "velocities", "omegas"):
        a = getattr(table, name)
        if a is not None and not np.all(np.isfinite(a)):
            raise ParticleFileError(f"{where}: {name} holds a non-finite value")
    if len(table.radii) and table.radii.min() <= 0:
        k = int(np.argmin(table.radii))
        raise ParticleFileError(f"{where}: particle id {int(table.ids[k])} has radius {table.radii[k]:g}; radii must be > 0")
    return table


# ---------------------------------------------------------------------------- LIGGGHTS
def parse_liggghts_dump(stream, step: int | None = None, where: str = "dump") -> ParticleTable:
    """Read one frame (``step``, default the last) of a LIGGGHTS ``dump custom`` text stream."""
    frames = {}
    order = []
    lines = iter(stream)
    cur = None
    for raw in lines:
        line = raw.strip()
        if not line.startswith("ITEM:"):
            continue
        item = line[5:].strip()
        if item.startswith("TIMESTEP"):
            cur = {"step": int(next(lines).split()[0])}
            order.append(cur)
        elif cur is None:
            raise ParticleFileError(f"{where}: '{line}' before any ITEM: TIMESTEP; not a LIGGGHTS dump file")
        elif item.startswith("NUMBER OF ATOMS"):
            cur["n"] = int(next(lines).split()[0])
        elif item.startswith("BOX BOUNDS"):
            b = np.array([[float(v) for v in next(lines).split()[:2]] for _ in range(3)])
            cur["box"] = (b[:, 0], b[:, 1])
        elif item.startswith("ATOMS"):
            cur["columns"] = item.split()[1:]
            n = cur.get("n")
            if n is None:
                raise ParticleFileError(f"{where}: ITEM: ATOMS without ITEM: NUMBER OF ATOMS at step {cur['step']}")
            rows = [next(lines).split() for _ in range(n)]
            cur["data"] = np.array(rows, dtype=float).reshape(n, len(cur["columns"]))
            frames[cur["step"]] = cur
    if not frames:
        raise ParticleFileError(f"{where}: no complete frame (ITEM: TIMESTEP ... ITEM: ATOMS); not a LIGGGHTS dump file")
    if step is None:
        step = order[-1]["step"]
    if step not in frames:
        raise ParticleFileError(f"{where}: no frame at step {step}; steps present: {sorted(frames)[:10]}")
    f = frames[step]
    cols = {c: k for k, c in enumerate(f["columns"])}
    missing = [c for c in ("id", "x", "y", "z") if c not in cols]
    if missing or ("radius" not in cols and "diameter" not in cols):
        need = missing + ([] if "radius" in cols or "diameter" in cols else ["radius (or diameter)"])
        raise ParticleFileError(f"{where}: the ATOMS columns {f['columns']} lack {need}; dump custom must write "
                                f"id x y z radius (vx vy vz, omegax omegay omegaz optional)")
    d = f["data"]

    def vec(names):
        return d[:, [cols[c] for c in names]] if all(c in cols for c in names) else None

    radii = d[:, cols["radius"]] if "radius" in cols else 0.5 * d[:, cols["diameter"]]
    table = ParticleTable(ids=d[:, cols["id"]].astype(np.int64), positions=vec(("x", "y", "z")), radii=radii,
                          velocities=vec(("vx", "vy", "vz")), omegas=vec(("omegax", "omegay", "omegaz")),
                          step=int(step), box=f.get("box"),
                          types=d[:, cols["type"]].astype(np.int64) if "type" in cols else None)
    return _check(table, where)


def read_liggghts_dump(path, step: int | None = None) -> ParticleTable:
    """Read a frame (default the last) of a LIGGGHTS ``dump custom`` file."""
    path = Path(path)
    try:
        with open(path) as f:
            return parse_liggghts_dump(f, step, where=str(path))
    except FileNotFoundError:
        raise ParticleFileError(f"{path} does not exist") from None
    except (StopIteration, ValueError) as e:
        if isinstance(e, ParticleFileError):
            raise
        raise ParticleFileError(f"{path}: truncated or malformed frame ({e or 'unexpected end of file'})") from None


def write_liggghts_dump(path, table: ParticleTable, step: int | None = None) -> Path:
    """Write ``table`` as one ``dump custom`` frame: ``id type x y z vx vy vz omegax
    omegay omegaz radius`` (velocities zero where the table has none), full precision."""
    path = Path(path)
    n = len(table)
    v = table.velocities if table.velocities is not None else np.zeros((n, 3))
    w = table.omegas if table.omegas is not None else np.zeros((n, 3))
    types = table.types if table.types is not None else np.ones(n, np.int64)
    if table.box is not None:
        lo, hi = (np.asarray(b, float) for b in table.box)
    else:
        ext = table.positions if n else np.zeros((1, 3))
        rmax = table.radii.max() if n else 0.0
        lo, hi = ext.min(0) - rmax, ext.max(0) + rmax
    lines = ["ITEM: TIMESTEP", str(int(step if step is not None else table.step or 0)), "ITEM: NUMBER OF ATOMS", str(n),
             "ITEM: BOX BOUNDS ff ff ff"] + [f"{float(lo[k])!r} {float(hi[k])!r}" for k in range(3)]
    lines.append("ITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz radius")
    for k in range(n):
        vals = [*table.positions[k], *v[k], *w[k], table.radii[k]]
        lines.append(f"{int(table.ids[k])} {int(types[k])} " + " ".join(repr(float(x)) for x in vals))
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------- EDEM
_EDEM = {"id": "id", "position x": "x", "position y": "y", "position z": "z", "velocity x": "vx",
         "velocity y": "vy", "velocity z": "vz", "angular velocity x": "wx", "angular velocity y": "wy",
         "angular velocity z": "wz", "radius": "radius", "diameter": "diameter"}
_EDEM_UNITS = {"x": "m", "y": "m", "z": "m", "vx": "m/s", "vy": "m/s", "vz": "m/s", "wx": "rad/s", "wy": "rad/s",
               "wz": "rad/s", "radius": "m", "diameter": "m"}


def _edem_column(name: str, where: str):
    m = re.fullmatch(r"\s*(.*?)\s*(?:\[(.*)\])?\s*", name)
    key = _EDEM.get(m.group(1).lower())
    unit = (m.group(2) or "").strip()
    if key and unit and unit != _EDEM_UNITS.get(key, unit):
        raise ParticleFileError(f"{where}: column '{name}' is in {unit}; export SI units ({_EDEM_UNITS[key]})")
    return key


def read_edem_csv(path) -> ParticleTable:
    """Read an EDEM CSV export (see the module docstring for the columns)."""
    path = Path(path)
    if not path.exists():
        raise ParticleFileError(f"{path} does not exist")
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    time = None
    for k, row in enumerate(rows):
        keys = [_edem_column(c, str(path)) for c in row]
        if "id" in keys:
            break
        if row and row[0].strip().lower().rstrip(":") == "time" and len(row) > 1:
            time = float(row[1])
    else:
        raise ParticleFileError(f"{path}: no header row with an 'ID' column; export ID, Position X/Y/Z and Radius")
    cols = {key: j for j, key in enumerate(keys) if key}
    missing = [c for c in ("id", "x", "y", "z") if c not in cols]
    if missing or ("radius" not in cols and "diameter" not in cols):
        raise ParticleFileError(f"{path}: the header {row} lacks {missing or ['Radius (or Diameter)']}")
    body = [r for r in rows[k + 1:] if r and any(c.strip() for c in r)]
    try:
        d = np.array([[float(r[j]) for j in cols.values()] for r in body], dtype=float).reshape(len(body), len(cols))
    except (ValueError, IndexError) as e:
        raise ParticleFileError(f"{path}: a data row is not numeric or too short ({e})") from None
    c = {key: d[:, n] for n, key in enumerate(cols)}

    def vec(names):
        return np.column_stack([c[n] for n in names]) if all(n in c for n in names) else None

    table = ParticleTable(ids=c["id"].astype(np.int64), positions=vec(("x", "y", "z")),
                          radii=c["radius"] if "radius" in c else 0.5 * c["diameter"], velocities=vec(("vx", "vy", "vz")),
                          omegas=vec(("wx", "wy", "wz")), time=time)
    return _check(table, str(path))


def write_edem_csv(path, table: ParticleTable) -> Path:
    """Write ``table`` as an EDEM-style CSV: ``ID, Position X [m], ..., Velocity X [m/s],
    ..., Angular Velocity X [rad/s], ..., Radius [m]``."""
    path = Path(path)
    n = len(table)
    v = table.velocities if table.velocities is not None else np.zeros((n, 3))
    w = table.omegas if table.omegas is not None else np.zeros((n, 3))
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        if table.time is not None:
            out.writerow(["TIME:", repr(float(table.time))])
        out.writerow(["ID"] + [f"Position {a} [m]" for a in "XYZ"] + [f"Velocity {a} [m/s]" for a in "XYZ"]
                     + [f"Angular Velocity {a} [rad/s]" for a in "XYZ"] + ["Radius [m]"])
        for k in range(n):
            out.writerow([int(table.ids[k])] + [repr(float(x)) for x in (*table.positions[k], *v[k], *w[k],
                                                                          table.radii[k])])
    return path


# ---------------------------------------------------------------------------- engine side
def add_to_builder(builder, world: int, table: ParticleTable, material: int) -> np.ndarray:
    """Add the table's spheres to ``builder`` in ``world``; returns their body ids (table order)."""
    return builder.add_spheres(world, table.positions, table.radii, material, velocities=table.velocities,
                               omegas=table.omegas)


def table_from_state(model, state, body_ids=None, file_ids=None) -> ParticleTable:
    """The active free spheres among ``body_ids`` (default all bodies) as a table.

    ``file_ids`` (same length as ``body_ids``) are the ids to write, e.g. the ``ids`` of
    the table the bodies were read from; default body id + 1 (LIGGGHTS counts from 1).
    Clumps are left out (a clump is not one sphere); a log line says how many.
    """
    body_ids = np.arange(model.n_bodies) if body_ids is None else np.asarray(body_ids, np.int64)
    file_ids = body_ids + 1 if file_ids is None else np.asarray(file_ids, np.int64)
    if len(file_ids) != len(body_ids):
        raise ValueError(f"file_ids has {len(file_ids)} entries for {len(body_ids)} body_ids; give one per body")
    free = model.host["body_template"][body_ids] < 0
    active = state.active()[body_ids]
    if np.any(~free & active):
        log.info("%d clumps left out of the particle table (only free spheres are written)", int(np.sum(~free & active)))
    keep = free & active
    b = body_ids[keep]
    first = model.host["body_sphere_start"][b]
    return ParticleTable(ids=file_ids[keep], positions=state.positions()[b], radii=model.host["sphere_radius"][first],
                         velocities=state.velocities()[b], omegas=state.angular_velocities()[b], step=state.step,
                         time=state.time)
