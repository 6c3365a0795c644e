"""ModelBuilder: the one way to describe a simulation.

A builder collects materials, interactions, clump templates, worlds, particles and
walls (host side, validated as they come in), then :meth:`ModelBuilder.finalize`
packs them into a :class:`~dem.model.Model` on a device plus its initial
:class:`~dem.state.State`.

Examples
--------
>>> from dem.builder import ModelBuilder
>>> from dem.materials import Material, Interaction
>>> b = ModelBuilder()
>>> steel = b.add_material(Material("steel", 7800.0, 8e10, 0.3))
>>> b.set_interaction(steel, steel, Interaction(sliding=0.3, rolling=0.0, restitution=0.5))
>>> w = b.add_world()
>>> b.add_sphere(w, (0.0, 0.0, 0.1), 0.01, steel)
0
>>> b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), steel)
0
"""

import math
from dataclasses import dataclass

import numpy as np

from .clump import clump_mass_properties
from .materials import Interaction, Material
from .motion import STATIC, Motion
from .validation import check_bool, check_positive, check_vector
from .walls import FACE_NAMES, Wall, frame_from_axes, frame_from_normal

INFINITE_DOMAIN = 1e30


@dataclass(frozen=True)
class Template:
    """A clump template at unit scale, in its principal frame (density 1)."""

    name: str
    offsets: np.ndarray  # (n, 3) member centres relative to the centre of mass, principal frame
    radii: np.ndarray  # (n,)
    volume: float
    inertia_unit: np.ndarray  # (3,) principal moments for density 1, scale 1
    rotation: np.ndarray  # (3, 3) principal axes in the template's input frame (columns)
    com_input: np.ndarray  # (3,) centre of mass in the input frame


def _as_quat(q) -> np.ndarray:
    v = np.asarray(check_vector("orientation", q, 4), dtype=float)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ValueError(f"orientation = {list(q)!r} has zero length; a unit quaternion (x, y, z, w) is required")
    return v / n


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions stored (x, y, z, w), row-wise for (n, 4) arrays."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a proper rotation matrix."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) stored (x, y, z, w)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


class ModelBuilder:
    """Collects the description of W independent worlds sharing materials and templates.

    Parameters
    ----------
    gravity : (3,) float
        Gravitational acceleration, m/s^2, the same in every world.
    sphere_orientation : bool
        Integrate the orientation of single spheres (default True). A single sphere's
        orientation enters no force (its sphere sits at its centre, w = L / I), so False keeps
        each single sphere's quaternion as built (or as activated) and saves its update; every
        other quantity is the same to the bit with symplectic Euler (velocity Verlet's second
        half kick turns L through the orientation, so there they agree to round-off). Clumps
        always integrate their orientation.
    """

    def __init__(self, gravity=(0.0, 0.0, -9.81), sphere_orientation: bool = True):
        self.gravity = check_vector("gravity", gravity)
        self.sphere_orientation = check_bool("sphere_orientation", sphere_orientation)
        self.materials: list[Material] = []
        self.templates: list[Template] = []
        self._interactions: dict[tuple[int, int, int | None], Interaction] = {}
        self.world_domains: list[tuple[tuple, tuple]] = []
        # bodies
        self._b_world: list[np.ndarray] = []
        self._b_pos: list[np.ndarray] = []
        self._b_quat: list[np.ndarray] = []
        self._b_vel: list[np.ndarray] = []
        self._b_omega: list[np.ndarray] = []
        self._b_mass: list[np.ndarray] = []
        self._b_inertia: list[np.ndarray] = []
        self._b_nsph: list[np.ndarray] = []
        self._b_template: list[np.ndarray] = []
        self._b_active: list[np.ndarray] = []
        # spheres (flattened per body, in body order)
        self._s_offset: list[np.ndarray] = []
        self._s_radius: list[np.ndarray] = []
        self._s_material: list[np.ndarray] = []
        self._s_density: list[np.ndarray] = []  # kg/m^3 of each sphere's body
        self._n_bodies = 0
        self.walls: list[Wall] = []

    # ---------------------------------------------------------------- materials
    def _check_material(self, m) -> int:
        if not isinstance(m, (int, np.integer)) or not 0 <= int(m) < len(self.materials):
            raise ValueError(f"material = {m!r} is not a material id; allowed ids are 0..{len(self.materials) - 1}")
        return int(m)

    def material_id(self, name: str) -> int:
        """Id of the material called ``name``."""
        for k, m in enumerate(self.materials):
            if m.name == name:
                return k
        raise ValueError(f"material '{name}' is not defined; defined materials: {[m.name for m in self.materials]}")

    def add_material(self, material: Material) -> int:
        """Add a material and return its id."""
        if not isinstance(material, Material):
            raise ValueError(f"material = {material!r} is not a dem.materials.Material")
        if any(m.name == material.name for m in self.materials):
            raise ValueError(f"material name '{material.name}' is already used; names must be unique")
        self.materials.append(material)
        return len(self.materials) - 1

    def set_interaction(self, a: int, b: int, interaction: Interaction, world: int | None = None):
        """Set the contact parameters of material pair (a, b), in one world or (``world=None``) all."""
        a = self._check_material(a)
        b = self._check_material(b)
        if not isinstance(interaction, Interaction):
            raise ValueError(f"interaction = {interaction!r} is not a dem.materials.Interaction")
        if world is not None:
            world = self._check_world(world)
        self._interactions[(min(a, b), max(a, b), world)] = interaction

    def interaction(self, a: int, b: int, world: int) -> Interaction:
        """The interaction of pair (a, b) in ``world`` (a per-world entry overrides the global one)."""
        key = (min(a, b), max(a, b))
        got = self._interactions.get(key + (world,), self._interactions.get(key + (None,)))
        if got is None:
            raise ValueError(
                f"no interaction is set for materials '{self.materials[a].name}' and '{self.materials[b].name}'"
                f" (world {world}); call set_interaction for this pair"
            )
        return got

    # ---------------------------------------------------------------- templates
    def add_template(self, name: str, offsets, radii) -> int:
        """Add a clump template (member centres and radii at unit scale); returns its id."""
        if any(t.name == name for t in self.templates):
            raise ValueError(f"template name '{name}' is already used; names must be unique")
        mp = clump_mass_properties(np.asarray(offsets, float), np.asarray(radii, float), 1.0)
        self.templates.append(
            Template(
                name=name,
                offsets=np.asarray(mp.offsets_principal, float),
                radii=np.asarray(mp.radii, float),
                volume=float(mp.volume),
                inertia_unit=np.asarray(mp.inertia_principal, float),
                rotation=np.asarray(mp.rotation, float),
                com_input=np.asarray(mp.com, float),
            )
        )
        return len(self.templates) - 1

    # ---------------------------------------------------------------- worlds
    def add_world(self, domain_lo=None, domain_hi=None) -> int:
        """Add a world; bodies leaving the box [domain_lo, domain_hi] are removed and counted."""
        lo = check_vector("domain_lo", domain_lo) if domain_lo is not None else (-INFINITE_DOMAIN,) * 3
        hi = check_vector("domain_hi", domain_hi) if domain_hi is not None else (INFINITE_DOMAIN,) * 3
        if any(h <= l for l, h in zip(lo, hi)):
            raise ValueError(f"domain_hi = {list(hi)} must exceed domain_lo = {list(lo)} in every component")
        self.world_domains.append((lo, hi))
        return len(self.world_domains) - 1

    @property
    def n_worlds(self) -> int:
        return len(self.world_domains)

    def _check_world(self, w) -> int:
        if not isinstance(w, (int, np.integer)) or not 0 <= int(w) < self.n_worlds:
            raise ValueError(f"world = {w!r} is not a world id; allowed ids are 0..{self.n_worlds - 1} (call add_world first)")
        return int(w)

    @property
    def n_bodies(self) -> int:
        return self._n_bodies

    # ---------------------------------------------------------------- particles
    def _density(self, material: int, density) -> float:
        if density is None:
            return self.materials[material].density
        if isinstance(density, bool) or not isinstance(density, (int, float, np.floating)) or not (
                np.isfinite(density) and density > 0):
            raise ValueError(f"density = {density!r} is not allowed; a positive particle density in kg/m^3 is required")
        return float(density)

    def add_spheres(self, world: int, positions, radii, material: int, velocities=None, omegas=None,
                    active: bool = True, density: float | None = None) -> np.ndarray:
        """Add free spheres; returns their body ids.

        Parameters
        ----------
        positions : (n, 3) float, m
        radii : float or (n,) float, m, > 0
        material : int
        velocities, omegas : (n, 3) float, optional (m/s, rad/s)
        active : bool
            False: the spheres wait, outside the simulation, until
            :meth:`dem.simulation.Simulation.activate` inserts them (pouring).
        density : float, optional
            Particle density (kg/m^3) of these spheres instead of the material's (worlds
            of a batch that calibrate the density share one material).
        """
        world = self._check_world(world)
        material = self._check_material(material)
        pos = np.atleast_2d(np.asarray(positions, dtype=float))
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions has shape {pos.shape}; (n, 3) is required")
        n = pos.shape[0]
        r = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
        self._check_arrays(pos, r, velocities, omegas)
        rho = self._density(material, density)
        mass = rho * 4.0 / 3.0 * np.pi * r**3
        inertia = np.repeat((0.4 * mass * r**2)[:, None], 3, axis=1)
        self._append_bodies(world, pos, np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), velocities, omegas, mass, inertia,
                            np.ones(n, int), np.full(n, -1), active)
        self._s_offset.append(np.zeros((n, 3)))
        self._s_radius.append(r)
        self._s_material.append(np.full(n, material))
        self._s_density.append(np.full(n, rho))
        return np.arange(self._n_bodies - n, self._n_bodies)

    def add_sphere(self, world: int, position, radius: float, material: int, velocity=(0.0, 0.0, 0.0),
                   omega=(0.0, 0.0, 0.0)) -> int:
        """Add one free sphere; returns its body id."""
        check_vector("position", position)
        check_vector("velocity", velocity)
        check_vector("omega", omega)
        return int(self.add_spheres(world, [position], [radius], material, [velocity], [omega])[0])

    def add_clumps(self, world: int, template: int, positions, scales, material: int, orientations=None,
                   velocities=None, omegas=None, active: bool = True, density: float | None = None) -> np.ndarray:
        """Add rigid clumps of ``template`` scaled by ``scales``; returns their body ids.

        ``positions`` are the clumps' centres of mass; ``orientations`` (n, 4) unit
        quaternions (x, y, z, w) rotate the template's input frame into the world;
        ``active=False`` and ``density`` as in :meth:`add_spheres`.
        """
        world = self._check_world(world)
        material = self._check_material(material)
        if not isinstance(template, (int, np.integer)) or not 0 <= int(template) < len(self.templates):
            raise ValueError(f"template = {template!r} is not a template id; allowed ids are 0..{len(self.templates) - 1}")
        tpl = self.templates[int(template)]
        pos = np.atleast_2d(np.asarray(positions, dtype=float))
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions has shape {pos.shape}; (n, 3) is required")
        n = pos.shape[0]
        s = np.broadcast_to(np.asarray(scales, dtype=float), (n,)).copy()
        self._check_arrays(pos, s, velocities, omegas, what="scales")
        if orientations is None:
            q_user = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        else:
            q_user = np.atleast_2d(np.asarray(orientations, dtype=float))
            if q_user.shape != (n, 4) or not np.all(np.isfinite(q_user)):
                raise ValueError(f"orientations has shape {q_user.shape}; (n, 4) finite quaternions (x, y, z, w) are required")
            norms = np.linalg.norm(q_user, axis=1)
            if np.any(norms < 1e-12):
                raise ValueError("orientations contains a zero quaternion; unit quaternions (x, y, z, w) are required")
            q_user = q_user / norms[:, None]
        q_principal = quat_from_matrix(tpl.rotation)
        q_body = _quat_mul(q_user, np.broadcast_to(q_principal, (n, 4)))
        rho = self._density(material, density)
        mass = rho * tpl.volume * s**3
        inertia = rho * tpl.inertia_unit[None, :] * s[:, None] ** 5
        k = len(tpl.radii)
        self._append_bodies(world, pos, q_body, velocities, omegas, mass, inertia, np.full(n, k), np.full(n, int(template)),
                            active)
        self._s_offset.append((tpl.offsets[None, :, :] * s[:, None, None]).reshape(-1, 3))
        self._s_radius.append((tpl.radii[None, :] * s[:, None]).reshape(-1))
        self._s_material.append(np.full(n * k, material))
        self._s_density.append(np.full(n * k, rho))
        return np.arange(self._n_bodies - n, self._n_bodies)

    def _check_arrays(self, pos, r, velocities, omegas, what="radii"):
        n = pos.shape[0]
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions contains a non-finite value; finite coordinates in m are required")
        if not np.all(np.isfinite(r)) or np.any(r <= 0):
            bad = r[~(np.isfinite(r) & (r > 0))][0]
            raise ValueError(f"{what} contains {bad:g}; every value must be finite and > 0")
        for name, arr in (("velocities", velocities), ("omegas", omegas)):
            if arr is not None:
                a = np.asarray(arr, dtype=float)
                if a.shape != (n, 3) or not np.all(np.isfinite(a)):
                    raise ValueError(f"{name} has shape {a.shape} or non-finite values; ({n}, 3) finite values are required")

    def _append_bodies(self, world, pos, quats, vel, omega, mass, inertia, nsph, template, active):
        n = pos.shape[0]
        self._b_active.append(np.full(n, 1 if active else 0))
        self._b_world.append(np.full(n, world))
        self._b_pos.append(pos)
        self._b_quat.append(np.asarray(quats, float))
        self._b_vel.append(np.zeros((n, 3)) if vel is None else np.asarray(vel, float))
        self._b_omega.append(np.zeros((n, 3)) if omega is None else np.asarray(omega, float))
        self._b_mass.append(mass)
        self._b_inertia.append(inertia)
        self._b_nsph.append(nsph)
        self._b_template.append(template)
        self._n_bodies += n

    # ---------------------------------------------------------------- walls
    def _add_wall(self, kind, world, material, center, axes, size, flags, motion, vertices=None, triangles=None, name=""):
        world = self._check_world(world)
        material = self._check_material(material)
        if motion is None:
            motion = STATIC
        if not isinstance(motion, Motion):
            raise ValueError(f"motion = {motion!r} is not a dem.motion.Motion")
        self.walls.append(Wall(kind, world, material, check_vector("wall center", center), axes,
                               tuple(float(v) for v in size), int(flags), motion, vertices, triangles, name))
        return len(self.walls) - 1

    def add_plane(self, world: int, point, normal, material: int, motion: Motion | None = None, name: str = "") -> int:
        """Infinite plane through ``point``; spheres are kept on the side ``normal`` points to."""
        normal = check_vector("plane normal", normal)
        if np.linalg.norm(normal) < 1e-12:
            raise ValueError("plane normal has zero length; a direction is required")
        return self._add_wall("plane", world, material, point, frame_from_normal(normal), (0, 0, 0), 0, motion, name=name)

    def add_rect(self, world: int, center, u, v, half_u: float, half_v: float, material: int,
                 motion: Motion | None = None, name: str = "") -> int:
        """Two-sided rectangle with in-plane axes ``u``, ``v`` and half extents ``half_u``, ``half_v`` (m)."""
        axes = frame_from_axes(check_vector("rect u", u), check_vector("rect v", v))
        size = (check_positive("rect half_u", half_u), check_positive("rect half_v", half_v), 0.0)
        return self._add_wall("rect", world, material, center, axes, size, 0, motion, name=name)

    def add_box(self, world: int, center, half_extents, material: int, open_faces=(), axes=None,
                motion: Motion | None = None, name: str = "") -> int:
        """Box of thin faces; ``open_faces`` lists absent faces among -x, +x, -y, +y, -z, +z."""
        h = check_vector("box half_extents", half_extents)
        for k, v in enumerate(h):
            check_positive(f"box half_extents[{k}]", v)
        flags = 0
        for f in open_faces:
            if f not in FACE_NAMES:
                raise ValueError(f"box open face {f!r} is not allowed; use some of {list(FACE_NAMES)}")
            flags |= 1 << FACE_NAMES.index(f)
        frame = np.eye(3) if axes is None else frame_from_axes(axes[0], axes[1])
        return self._add_wall("box", world, material, center, frame, h, flags, motion, name=name)

    def add_cylinder(self, world: int, center, radius: float, height: float, material: int, axis=(0.0, 0.0, 1.0),
                     bottom: bool = False, top: bool = False, motion: Motion | None = None, name: str = "") -> int:
        """Thin cylinder of ``radius`` and ``height`` (m) centred at ``center``, with optional caps."""
        axis = check_vector("cylinder axis", axis)
        if np.linalg.norm(axis) < 1e-12:
            raise ValueError("cylinder axis has zero length; a direction is required")
        size = (check_positive("cylinder radius", radius), 0.5 * check_positive("cylinder height", height), 0.0)
        flags = (1 if bottom else 0) | (2 if top else 0)
        return self._add_wall("cylinder", world, material, center, frame_from_normal(axis), size, flags, motion, name=name)

    def add_mesh(self, world: int, vertices, triangles, material: int, motion: Motion | None = None, name: str = "") -> int:
        """Two-sided triangle mesh, vertices (V, 3) in m, triangles (T, 3) vertex indices."""
        v = np.asarray(vertices, dtype=float)
        t = np.asarray(triangles)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.all(np.isfinite(v)):
            raise ValueError(f"mesh vertices has shape {v.shape}; (V >= 3, 3) finite coordinates are required")
        if t.ndim != 2 or t.shape[1] != 3 or len(t) < 1:
            raise ValueError(f"mesh triangles has shape {t.shape}; (T >= 1, 3) indices are required")
        if t.min() < 0 or t.max() >= len(v):
            raise ValueError(f"mesh triangles index {int(t.max()) if t.max() >= len(v) else int(t.min())} is out of range 0..{len(v) - 1}")
        return self._add_wall("mesh", world, material, (0.0, 0.0, 0.0), np.eye(3), (0, 0, 0), 0, motion,
                              v, t.astype(np.int32), name=name)

    def add_mesh_file(self, world: int, path, material: int, scale: float = 1.0, motion: Motion | None = None,
                      name: str = "") -> int:
        """Triangle mesh from an STL or OBJ file; ``scale`` converts the file's unit to m."""
        from .meshfile import load_mesh

        v, t = load_mesh(path, scale=scale)
        return self.add_mesh(world, v, t, material, motion, name=name or str(path))

    # ---------------------------------------------------------------- finalize
    def host_arrays(self) -> dict:
        """The particle data as flat numpy arrays (bodies, then spheres in body order)."""
        def cat(parts, shape, dtype=float):
            return np.concatenate(parts).astype(dtype) if parts else np.zeros(shape, dtype)

        nsph = cat(self._b_nsph, (0,), np.int32)
        return dict(
            body_world=cat(self._b_world, (0,), np.int32),
            body_x=cat(self._b_pos, (0, 3)),
            body_q=cat(self._b_quat, (0, 4)),
            body_v=cat(self._b_vel, (0, 3)),
            body_omega=cat(self._b_omega, (0, 3)),
            body_mass=cat(self._b_mass, (0,)),
            body_inertia=cat(self._b_inertia, (0, 3)),
            body_sphere_count=nsph,
            body_sphere_start=(np.cumsum(nsph) - nsph).astype(np.int32),
            body_template=cat(self._b_template, (0,), np.int32),
            body_active=cat(self._b_active, (0,), np.int32),
            sphere_offset=cat(self._s_offset, (0, 3)),
            sphere_radius=cat(self._s_radius, (0,)),
            sphere_material=cat(self._s_material, (0,), np.int32),
            sphere_density=cat(self._s_density, (0,)),
        )

    def finalize(self, device="cpu"):
        """Pack everything onto ``device``; returns ``(model, state)``."""
        from .model import Model

        if self.n_worlds == 0:
            raise ValueError("the model has no world; call add_world first")
        return Model.from_builder(self, device)
