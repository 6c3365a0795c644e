"""Model: the static part of a simulation on one device (materials, interaction
tables, bodies, spheres, walls, worlds). Made by :meth:`ModelBuilder.finalize`."""

import logging

import numpy as np
import warp as wp

from .layout import Bodies, PairParams, Spheres, Walls
from .materials import effective_shear, effective_youngs
from .precision import np_real, quat, real, vec3
from .timestep import rayleigh_time
from .wall_geometry import KIND_NAMES

log = logging.getLogger(__name__)


def _arr(data, dtype, device):
    return wp.array(np.ascontiguousarray(data), dtype=dtype, device=device)


def _wall_extent(w) -> float:
    """Largest distance from the wall's rotation pivot to a point of the wall (m); -1 for
    an unbounded plane."""
    arm = float(np.linalg.norm(np.asarray(w.center, float) - np.asarray(w.motion.pivot, float)))
    size = np.asarray(w.size, float)
    if w.kind == "plane":
        return -1.0
    if w.kind in ("rect", "cylinder"):  # half extents (u, v), or (radius, half height)
        return arm + float(np.hypot(size[0], size[1]))
    if w.kind == "box":
        return arm + float(np.linalg.norm(size))
    return float(np.max(np.linalg.norm(np.asarray(w.vertices, float) - np.asarray(w.motion.pivot, float), axis=1)))


class Model:
    """Static simulation data on ``device``; see :class:`dem.builder.ModelBuilder`."""

    def __init__(self):
        raise TypeError("use ModelBuilder.finalize() to make a Model")

    @classmethod
    def from_builder(cls, b, device):
        from .state import State

        self = object.__new__(cls)
        self.device = wp.get_device(device)
        h = b.host_arrays()
        self.host = h
        self.materials = list(b.materials)
        self.templates = list(b.templates)
        order = sorted(range(len(b.walls)), key=lambda k: b.walls[k].world)  # stable: by world, then as added
        self.wall_specs = [b.walls[k] for k in order]
        self.wall_order = np.array(order, dtype=np.int64)  # device index -> builder id
        self.n_worlds = b.n_worlds
        self.n_bodies = len(h["body_mass"])
        self.n_spheres = len(h["sphere_radius"])
        self.n_walls = len(self.wall_specs)
        self.gravity = tuple(b.gravity)
        self.sphere_orientation = b.sphere_orientation  # integrate single spheres' q (ModelBuilder)
        M = len(self.materials)
        W = self.n_worlds
        dev = self.device

        sphere_body = np.repeat(np.arange(self.n_bodies, dtype=np.int32), h["body_sphere_count"])
        sphere_world = h["body_world"][sphere_body] if self.n_spheres else np.zeros(0, np.int32)
        self.host["sphere_body"] = sphere_body
        self.host["sphere_world"] = sphere_world.astype(np.int32)

        # interaction table, checked for every pair that can meet in each world
        used = [set() for _ in range(W)]
        for w, m in zip(sphere_world, h["sphere_material"]):
            used[int(w)].add(int(m))
        wall_mats = [set() for _ in range(W)]
        for wall in self.wall_specs:
            wall_mats[wall.world].add(wall.material)
        mu_s = np.zeros((W, M, M))
        mu_r = np.zeros((W, M, M))
        beta = np.zeros((W, M, M))
        e_star = np.zeros((M, M))
        g_star = np.zeros((M, M))
        for w in range(W):
            pairs = {(a, c) for a in used[w] for c in used[w] | wall_mats[w]}
            for a, c in pairs:
                it = b.interaction(a, c, w)
                for i, j in ((a, c), (c, a)):
                    mu_s[w, i, j] = it.sliding
                    mu_r[w, i, j] = it.rolling
                    beta[w, i, j] = it.beta
                    e_star[i, j] = effective_youngs(self.materials[i], self.materials[j])
                    g_star[i, j] = effective_shear(self.materials[i], self.materials[j])
        self.interaction_host = dict(mu_s=mu_s, mu_r=mu_r, beta=beta, e_star=e_star, g_star=g_star)
        pp = PairParams()
        pp.n_materials = M
        pp.mu_s = _arr(mu_s.reshape(-1), real, dev)
        pp.mu_r = _arr(mu_r.reshape(-1), real, dev)
        pp.beta = _arr(beta.reshape(-1), real, dev)
        pp.e_star = _arr(e_star.reshape(-1), real, dev)
        pp.g_star = _arr(g_star.reshape(-1), real, dev)
        self.pairs = pp

        # bodies and spheres
        mass = h["body_mass"]
        inertia = h["body_inertia"]
        bo = Bodies()
        bo.mass = _arr(mass, real, dev)
        bo.inv_mass = _arr(1.0 / mass if len(mass) else mass, real, dev)
        bo.inertia = _arr(inertia, vec3, dev)
        bo.inv_inertia = _arr(1.0 / inertia if len(inertia) else inertia, vec3, dev)
        bo.world = _arr(h["body_world"], wp.int32, dev)
        bo.sphere_start = _arr(h["body_sphere_start"], wp.int32, dev)
        bo.sphere_count = _arr(h["body_sphere_count"], wp.int32, dev)
        self.bodies = bo
        r = h["sphere_radius"]
        m_s = mass[sphere_body] if self.n_spheres else r
        i_mean = inertia[sphere_body].mean(axis=1) if self.n_spheres else r
        i_roll = i_mean + m_s * r**2  # sphere: 0.4 m r^2 + m r^2 = 1.4 m r^2
        sp = Spheres()
        sp.body = _arr(sphere_body, wp.int32, dev)
        sp.offset = _arr(h["sphere_offset"], vec3, dev)
        sp.radius = _arr(r, real, dev)
        sp.material = _arr(h["sphere_material"], wp.int32, dev)
        sp.world = _arr(sphere_world, wp.int32, dev)
        sp.i_roll = _arr(i_roll, real, dev)
        self.spheres = sp
        inv_i = (1.0 / inertia if len(inertia) else inertia).astype(np_real)
        # every body a single sphere of the integration's fast path (dem.integrate._single_sphere:
        # one sphere, isotropic inertia, offset 0), sphere index = body index: a state's sphere
        # positions are then its body positions, one array (State)
        self.spheres_are_bodies = bool(
            self.n_spheres == self.n_bodies and np.all(h["body_sphere_count"] == 1)
            and np.array_equal(h["body_sphere_start"], np.arange(self.n_bodies))
            and not np.any(h["sphere_offset"]) and np.all(inv_i[:, 0] == inv_i[:, 1])
            and np.all(inv_i[:, 1] == inv_i[:, 2]))

        lo = np.array([d[0] for d in b.world_domains], float)
        hi = np.array([d[1] for d in b.world_domains], float)
        self.domain_lo = _arr(lo, vec3, dev)
        self.domain_hi = _arr(hi, vec3, dev)
        self.walls = self._pack_walls(dev)
        self.has_moving_walls = any(not w.motion.is_static for w in self.wall_specs)
        return self, State.from_host(self, h)

    def _pack_walls(self, dev) -> Walls:
        specs = self.wall_specs
        n = len(specs)
        wa = Walls()
        wa.kind = _arr(np.array([KIND_NAMES[w.kind] for w in specs], np.int32), wp.int32, dev)
        wa.moving = _arr(np.array([0 if w.motion.is_static else 1 for w in specs], np.int32), wp.int32, dev)
        wa.material = _arr(np.array([w.material for w in specs], np.int32), wp.int32, dev)
        wa.flags = _arr(np.array([w.flags for w in specs], np.int32), wp.int32, dev)
        wa.center = _arr(np.array([w.center for w in specs], float).reshape(n, 3), vec3, dev)
        wa.ex = _arr(np.array([w.axes[:, 0] for w in specs], float).reshape(n, 3), vec3, dev)
        wa.ey = _arr(np.array([w.axes[:, 1] for w in specs], float).reshape(n, 3), vec3, dev)
        wa.ez = _arr(np.array([w.axes[:, 2] for w in specs], float).reshape(n, 3), vec3, dev)
        wa.size = _arr(np.array([w.size for w in specs], float).reshape(n, 3), vec3, dev)
        # meshes: BVH per mesh (float32, for queries) and exact vertices in engine precision
        self._meshes = []
        mesh_ids = np.zeros(n, np.uint64)
        vstart = np.zeros(n, np.int32)
        tstart = np.zeros(n, np.int32)
        verts, tris = [np.zeros((0, 3))], [np.zeros(0, np.int32)]
        nv = nt = 0
        for k, w in enumerate(specs):
            if w.kind != "mesh":
                continue
            m = wp.Mesh(points=wp.array(w.vertices.astype(np.float32), dtype=wp.vec3, device=dev),
                        indices=wp.array(w.triangles.reshape(-1).astype(np.int32), dtype=wp.int32, device=dev))
            self._meshes.append(m)
            mesh_ids[k] = m.id
            vstart[k] = nv
            tstart[k] = nt
            verts.append(w.vertices)
            tris.append(w.triangles.reshape(-1).astype(np.int32))
            nv += len(w.vertices)
            nt += len(w.triangles) * 3
        wa.mesh = _arr(mesh_ids, wp.uint64, dev)
        wa.vertex_start = _arr(vstart, wp.int32, dev)
        wa.triangle_start = _arr(tstart, wp.int32, dev)
        wa.vertices = _arr(np.concatenate(verts), vec3, dev)
        wa.triangles = _arr(np.concatenate(tris), wp.int32, dev)
        # motions
        wa.pivot = _arr(np.array([w.motion.pivot for w in specs], float).reshape(n, 3), vec3, dev)
        wa.axis = _arr(np.array([w.motion.axis for w in specs], float).reshape(n, 3), vec3, dev)
        wa.extent = _arr(np.array([_wall_extent(w) for w in specs], float), real, dev)
        tr_count = np.array([len(w.motion.translation) for w in specs], np.int32)
        rot_count = np.array([len(w.motion.rotation) for w in specs], np.int32)
        wa.tr_count = _arr(tr_count, wp.int32, dev)
        wa.tr_start = _arr(np.cumsum(tr_count) - tr_count, wp.int32, dev)
        wa.rot_count = _arr(rot_count, wp.int32, dev)
        wa.rot_start = _arr(np.cumsum(rot_count) - rot_count, wp.int32, dev)
        tr = [e for w in specs for e in w.motion.translation]
        rot = [e for w in specs for e in w.motion.rotation]
        wa.tr_t = _arr(np.array([e[0] for e in tr], float), real, dev)
        wa.tr_v = _arr(np.array([e[1] for e in tr], float).reshape(-1, 3), vec3, dev)
        wa.rot_t = _arr(np.array([e[0] for e in rot], float), real, dev)
        wa.rot_w = _arr(np.array([e[1] for e in rot], float), real, dev)
        wa.disp = wp.zeros(n, dtype=vec3, device=dev)
        wa.rot = _arr(np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), quat, dev)
        wa.vel = wp.zeros(n, dtype=vec3, device=dev)
        wa.omega = wp.zeros(n, dtype=vec3, device=dev)
        wa.path = wp.zeros(n, dtype=real, device=dev)
        wa.path_ref = wp.zeros(n, dtype=real, device=dev)
        worlds = np.array([w.world for w in specs], np.int32)
        count = np.bincount(worlds, minlength=self.n_worlds).astype(np.int32)
        wa.world_count = _arr(count, wp.int32, dev)
        wa.world_start = _arr(np.cumsum(count) - count, wp.int32, dev)
        wa.force = wp.zeros(n, dtype=vec3, device=dev)
        return wa

    # ---------------------------------------------------------------- derived quantities
    @property
    def min_radius(self) -> float:
        return float(self.host["sphere_radius"].min()) if self.n_spheres else 0.0

    def rayleigh_time(self) -> float:
        """Rayleigh time step of the smallest sphere present (clump members count; each at
        its own body's density), s."""
        if self.n_spheres == 0:
            raise ValueError("the model has no particles; the Rayleigh time step is undefined")
        r = self.host["sphere_radius"]
        mats = self.host["sphere_material"]
        rho = self.host["sphere_density"]
        out = []
        for m in np.unique(mats):
            sel = mats == m
            k = np.argmin(r[sel] * np.sqrt(rho[sel]))
            out.append(rayleigh_time(float(r[sel][k]), float(rho[sel][k]), self.materials[m].shear_modulus,
                                     self.materials[m].poisson))
        return min(out)

    def default_dt(self) -> float:
        """0.2 T_R of the smallest sphere present."""
        return 0.2 * self.rayleigh_time()

    def wall_force(self) -> np.ndarray:
        """Total force (n_walls, 3) that particles exerted on each wall in the last step, N,
        indexed by the wall ids the builder returned."""
        out = np.zeros((self.n_walls, 3))
        out[self.wall_order] = self.walls.force.numpy()
        return out

    def np_dtype(self):
        return np_real
