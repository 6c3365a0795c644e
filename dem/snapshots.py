"""HDF5 snapshots: output for analysis and rendering, and exact restarts.

Layout of a file written by :class:`SnapshotWriter` (SI units, float in the
engine's precision, quaternions (x, y, z, w) rotating a body's principal frame
into the world)::

    /                       attrs: format="segcal-dem", version, precision, n_worlds,
                                   n_bodies, n_spheres, gravity, dt, material_names,
                                   sphere_orientation (Model.sphere_orientation; a restore
                                   into a model built otherwise is refused)
    /model/                 static, written once
        body_mass (B,)  body_inertia (B,3)  body_world (B,)  body_template (B,) (-1: free sphere)
        body_sphere_start (B,)  body_sphere_count (B,)
        sphere_radius (S,)  sphere_material (S,)  sphere_body (S,) (the clump id)  sphere_world (S,)
        sphere_offset (S,3)  (centre in the body frame)
    /snapshots/NNNNNNNN/    one group per snapshot, NNNNNNNN = step; attrs: time, step
        body_x (B,3)  body_q (B,4)  body_v (B,3)  body_omega (B,3)  body_L (B,3)  body_active (B,)
        sphere_x (S,3)  removed (W,)
        restart/            everything else a restart needs to continue the same trajectory:
            loads_f  loads_t  wall_count  wall_id  wall_sub  wall_xi  wall_mr
            body_x_carry (B,3)  body_q_carry (B,4)  (what the rounding of the last drift and turn
            owes each body's position and orientation: float32; version 3 on)
            pair_offsets  pair_counts  pair_nbr  pair_xi  pair_mr  pair_x_ref
            wall_cand  wall_ncand  near  (attrs: pairs_valid, rebuild_pending, forces_valid, n_pairs, n_near)
            (pair_nbr, pair_xi, pair_mr: the n_pairs listed pairs, not the list's spare capacity)
            control/        the run's :class:`dem.control.Control` (version 2 on):
                wall_start (walls,) step of each wall's motion start; wall_held (walls,)
                1 while a held motion waits; world_frozen (W,) 1 if the world is frozen;
                wall_enabled (walls,) 0 once a wall was taken out of the run

Examples
--------
>>> import tempfile, os
>>> from dem.builder import ModelBuilder
>>> from dem.materials import Material, Interaction
>>> from dem.simulation import Simulation
>>> b = ModelBuilder()
>>> m = b.add_material(Material("glass", 2500.0, 2e10, 0.25))
>>> b.set_interaction(m, m, Interaction(0.3, 0.0, 0.9))
>>> _ = b.add_sphere(b.add_world(), (0.0, 0.0, 1.0), 0.01, m)
>>> sim = Simulation(*b.finalize("cpu"))
>>> path = os.path.join(tempfile.mkdtemp(), "out.h5")
>>> with SnapshotWriter(path, sim) as out:
...     sim.advance(5)
...     _ = out.write()
>>> list_snapshots(path)
[5]
"""

import logging

import h5py
import numpy as np
import warp as wp

from .precision import PRECISION

log = logging.getLogger(__name__)

FORMAT = "segcal-dem"
VERSION = 3  # 2: restart/control; 3: restart/body_x_carry, body_q_carry
_STATIC = ("body_mass", "body_inertia", "body_world", "body_template", "body_sphere_start", "body_sphere_count",
           "sphere_radius", "sphere_material", "sphere_body", "sphere_world", "sphere_offset")


class SnapshotWriter:
    """Appends snapshots of a :class:`~dem.simulation.Simulation` to an HDF5 file.

    Parameters
    ----------
    path : str or Path
        The file; created (or truncated) on open.
    sim : dem.simulation.Simulation
    restart : bool
        Also store the restart data (contact history, neighbour lists) in every snapshot.
    """

    def __init__(self, path, sim, *, restart: bool = True):
        self.sim = sim
        self.restart = restart
        self.path = str(path)
        m = sim.model
        self._f = h5py.File(self.path, "w")
        a = self._f.attrs
        a["format"] = FORMAT
        a["version"] = VERSION
        a["precision"] = PRECISION
        a["n_worlds"] = m.n_worlds
        a["n_bodies"] = m.n_bodies
        a["n_spheres"] = m.n_spheres
        a["gravity"] = np.asarray(m.gravity)
        a["dt"] = sim.dt
        a["material_names"] = [mat.name for mat in m.materials]
        a["sphere_orientation"] = m.sphere_orientation
        g = self._f.create_group("model")
        for name in _STATIC:
            g.create_dataset(name, data=m.host[name])
        self._f.create_group("snapshots")

    def write(self) -> str:
        """Write the simulation's current state; returns the group name."""
        st = self.sim.state
        name = f"{st.step:08d}"
        snaps = self._f["snapshots"]
        if name in snaps:
            del snaps[name]
        g = snaps.create_group(name)
        g.attrs["time"] = st.time
        g.attrs["step"] = st.step
        k = st.kin
        for key, arr in (("body_x", k.body_x), ("body_q", k.body_q), ("body_v", k.body_v), ("body_omega", k.body_w),
                         ("body_L", k.body_L), ("body_active", k.body_active), ("sphere_x", k.sphere_x),
                         ("removed", st.removed)):
            g.create_dataset(key, data=arr.numpy())
        if self.restart:
            self._write_restart(g.create_group("restart"))
        self._f.flush()
        return name

    def _write_restart(self, r):
        st = self.sim.state
        sv = self.sim.solver
        p = sv.pairs
        n_pairs = p.total
        data = {
            "loads_f": st.loads.f, "loads_t": st.loads.t,
            "pair_offsets": p.offsets, "pair_counts": p.counts, "pair_x_ref": p.x_ref,
            "body_x_carry": st.kin.body_x_carry, "body_q_carry": st.kin.body_q_carry,
            "wall_cand": sv.wall_cand, "wall_ncand": sv.wall_ncand, "near": sv.near,
        }
        data = {key: arr.numpy() for key, arr in data.items()}
        wh = st.wall_history()  # sphere by sphere, as the file keeps them
        data.update(wall_count=wh["count"], wall_id=wh["wall"], wall_sub=wh["sub"], wall_xi=wh["xi"], wall_mr=wh["mr"])
        # the listed pairs only, not the rest of the list's capacity
        data.update(pair_nbr=p.nbr.numpy()[:n_pairs], pair_xi=st.pair_xi.numpy()[:n_pairs],
                    pair_mr=st.pair_mr.numpy()[:n_pairs])
        for key, arr in data.items():
            r.create_dataset(key, data=arr, compression="gzip", compression_opts=1)
        c = r.create_group("control")
        for key, arr in self.sim.control.to_host().items():
            c.create_dataset(key, data=arr)
        r.attrs["pairs_valid"] = p.valid
        r.attrs["rebuild_pending"] = sv._rebuild
        r.attrs["forces_valid"] = sv._forces_valid
        r.attrs["n_pairs"] = n_pairs
        r.attrs["n_near"] = sv.n_near
        r.attrs["pair_builds"] = p.builds

    def set_attrs(self, name: str, attrs: dict):
        """Attach ``attrs`` (str -> str or number) to snapshot ``name`` (what :meth:`write`
        returned): a caller's own restart data, such as the stage progress of a rig."""
        g = self._f["snapshots"][name]
        for k, v in attrs.items():
            g.attrs[k] = v
        self._f.flush()

    def close(self):
        if self._f:
            self._f.close()
            self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _open(path):
    try:
        f = h5py.File(str(path), "r")
    except OSError as e:
        raise ValueError(f"cannot open snapshot file {path}: {e}") from None
    if f.attrs.get("format") != FORMAT:
        f.close()
        raise ValueError(f"{path} is not a segcal DEM snapshot file (attribute format != '{FORMAT}')")
    for group in ("model", "snapshots"):
        if group not in f:
            f.close()
            raise ValueError(f"{path} has no /{group} group: it is not a complete segcal DEM snapshot file (written by "
                             f"another program, or cut short before its first write)")
    return f


def list_snapshots(path) -> list[int]:
    """Steps of the snapshots stored in ``path``, ascending."""
    with _open(path) as f:
        return sorted(int(k) for k in f["snapshots"].keys())


def snapshot_times(path) -> list[tuple[int, float, bool]]:
    """(step, time, has restart data) of every snapshot in ``path``, by step."""
    with _open(path) as f:
        g = f["snapshots"]
        return sorted((int(g[k].attrs["step"]), float(g[k].attrs["time"]), "restart" in g[k]) for k in g)


def _pick(f, path, step):
    steps = sorted(int(k) for k in f["snapshots"].keys())
    if not steps:
        raise ValueError(f"{path} holds no snapshot")
    if step is None or step == -1:
        step = steps[-1]
    if step not in steps:
        raise ValueError(f"{path} has no snapshot at step {step}; available steps: {steps[:5]}{'...' if len(steps) > 5 else ''}")
    return f["snapshots"][f"{step:08d}"]


def read_snapshot(path, step: int | None = None) -> dict:
    """Arrays of one snapshot (default: the last) together with the static model data."""
    with _open(path) as f:
        g = _pick(f, path, step)
        out = {k: f["model"][k][()] for k in f["model"]}
        out.update({k: g[k][()] for k in g if k != "restart"})
        out["time"] = float(g.attrs["time"])
        out["step"] = int(g.attrs["step"])
        out["material_names"] = [str(s) for s in f.attrs["material_names"]]
        return out


def snapshot_attrs(path, step: int | None = None) -> dict:
    """The attributes of one snapshot (default: the last): time, step and whatever the
    writer's caller attached with :meth:`SnapshotWriter.set_attrs`."""
    with _open(path) as f:
        g = _pick(f, path, step)
        return {k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()}


def restore(sim, path, step: int | None = None):
    """Load a snapshot (default: the last) into ``sim`` so that it continues the run.

    The simulation must be built from the same description as the one that wrote the
    file (checked on the particle counts and static arrays)."""
    m = sim.model
    with _open(path) as f:
        if f.attrs["precision"] != PRECISION:
            raise ValueError(f"{path} was written with precision {f.attrs['precision']}; this engine runs {PRECISION}")
        for key, have in (("n_bodies", m.n_bodies), ("n_spheres", m.n_spheres), ("n_worlds", m.n_worlds)):
            if int(f.attrs[key]) != have:
                raise ValueError(f"{path} has {key} = {int(f.attrs[key])}, the model has {have}: not the same scene")
        for key in ("sphere_radius", "body_mass"):
            if not np.array_equal(f["model"][key][()], m.host[key]):
                raise ValueError(f"{path}: {key} differs from the model's: not the same scene")
        # a file that predates the option (no attribute) integrated every orientation; a run that
        # continues it without orientations differs from it in the single spheres' q only
        orient = bool(f.attrs.get("sphere_orientation", m.sphere_orientation))
        if orient != m.sphere_orientation:
            raise ValueError(f"{path} was written with sphere_orientation = {orient}, the model has "
                             f"{m.sphere_orientation}: the run would not continue the same way (build the model "
                             f"with ModelBuilder(sphere_orientation={orient}))")
        g = _pick(f, path, step)
        if "restart" not in g:
            raise ValueError(f"{path}: snapshot {g.name} has no restart data (written with restart=False)")
        st = sim.state
        k = st.kin
        dev = m.device

        def put(dst, src):
            dst.assign(wp.array(src[()], dtype=dst.dtype, device=dev))

        for key, arr in (("body_x", k.body_x), ("body_q", k.body_q), ("body_v", k.body_v), ("body_omega", k.body_w),
                         ("body_L", k.body_L), ("body_active", k.body_active), ("sphere_x", k.sphere_x),
                         ("removed", st.removed)):
            put(arr, g[key])
        r = g["restart"]
        for key, arr in (("loads_f", st.loads.f), ("loads_t", st.loads.t)):
            put(arr, r[key])
        st.set_wall_history(*(r[key][()] for key in ("wall_count", "wall_id", "wall_sub", "wall_xi", "wall_mr")))
        if "control" in r:  # files of format versions before the control was saved: defaults
            sim.control.from_host({k: r["control"][k][()] for k in r["control"]})
        sv = sim.solver
        p = sv.pairs
        put(p.offsets, r["pair_offsets"])
        put(p.counts, r["pair_counts"])
        put(p.x_ref, r["pair_x_ref"])
        for key, arr in (("body_x_carry", k.body_x_carry), ("body_q_carry", k.body_q_carry)):
            if key in r:  # files before format version 3: nothing carried (float64 keeps none)
                put(arr, r[key])
            else:
                arr.zero_()
        # into the list's fixed-capacity arrays (grown first if the file's list is longer)
        n_pairs = int(r.attrs["n_pairs"])
        p.reserve(n_pairs)
        st.ensure_pair_capacity(p.capacity)

        def put_head(dst, src):
            src = src[()][:n_pairs]
            if len(src):
                wp.copy(dst, wp.array(src, dtype=dst.dtype, device=dev), count=len(src))

        put_head(p.nbr, r["pair_nbr"])
        put_head(st.pair_xi, r["pair_xi"])
        put_head(st.pair_mr, r["pair_mr"])
        p.status.assign(np.array([n_pairs, 0], dtype=np.int32))
        p.slots_restored()
        p.valid = bool(r.attrs["pairs_valid"])
        p.builds = int(r.attrs["pair_builds"])
        put(sv.wall_cand, r["wall_cand"])
        put(sv.wall_ncand, r["wall_ncand"])
        put(sv.near, r["near"])
        sv.near_count.assign(np.array([int(r.attrs["n_near"])], dtype=np.int32))
        sv.near_wall_records()
        sv._rebuild = bool(r.attrs["rebuild_pending"])
        sv._forces_valid = bool(r.attrs["forces_valid"])
        sv._cache.clear()
        st.time = float(g.attrs["time"])
        st.step = int(g.attrs["step"])
        log.info("restored %s at step %d (t = %g s)", path, st.step, st.time)
