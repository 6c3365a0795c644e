"""Filling by pouring: particles wait outside the run and are rained in from an inlet.

A :class:`Pool` is a set of bodies built with ``active=False`` (sizes sampled from the
sieve data, sinter as scaled 3-sphere clumps). A :class:`Pourer` inserts them, in order,
from an :class:`Inlet` (a horizontal slab above the container) so that the inserted
mass follows ``rate * t``: every ``interval`` seconds the particles due are placed at
random non-overlapping positions in the slab, moving down at the inlet speed, with
random orientations. The interval is the time a particle needs to fall through the
slab and a half diameter, so that consecutive batches never overlap.
"""

import logging
import math
from dataclasses import dataclass

import numpy as np

from dem.clump import sinter_template
from dem.materials import Interaction, Material
from dem.placement import random_in_box, random_in_cylinder
from .psd import particle_mass

log = logging.getLogger(__name__)

SINTER_TEMPLATE = "sinter3"


def add_materials(builder, matset) -> dict:
    """Add every material of a :class:`~calibrate.rigs.config.MaterialSet` and all its pair
    interactions to ``builder``; returns ``{name: material id}``. Adds the sinter clump
    template (``"sinter3"``) if a material has that shape."""
    ids = {}
    for name, m in matset.materials.items():
        ids[name] = builder.add_material(Material(name, m.density, m.shear_modulus, m.poisson))
    for (a, b), it in matset.interactions.items():
        builder.set_interaction(ids[a], ids[b], Interaction(it.sliding, it.rolling, it.restitution))
    if any(m.shape == "sinter3" for m in matset.materials.values()):
        off, rad = sinter_template()
        builder.add_template(SINTER_TEMPLATE, off, rad)
    return ids


@dataclass
class Pool:
    """Waiting bodies, in pouring order."""

    ids: np.ndarray
    mass: np.ndarray
    bound_radius: np.ndarray  # radius of the bounding sphere about the centre of mass, m
    material: str
    clump: bool

    @property
    def total_mass(self) -> float:
        return float(self.mass.sum())


def add_pool(builder, world: int, material, material_id: int, diameters, park=(0.0, 0.0, 0.0)) -> Pool:
    """Add waiting particles of volume-equivalent ``diameters`` (m) of ``material`` (a
    :class:`~calibrate.rigs.config.MaterialSpec`, whose density they take) to ``builder``; sinter becomes the 3-sphere
    clump scaled so that its volume is that of a sphere of the diameter."""
    d = np.asarray(diameters, float)
    if d.ndim != 1 or len(d) == 0 or np.any(~np.isfinite(d)) or np.any(d <= 0):
        raise ValueError(f"diameters must be a non-empty list of positive sizes (m); got {d.size} values")
    pos = np.tile(np.asarray(park, float), (len(d), 1))
    if material.shape == "sphere":
        ids = builder.add_spheres(world, pos, 0.5 * d, material_id, active=False, density=material.density)
        bound = 0.5 * d
    elif material.shape == "sinter3":
        tid = [t.name for t in builder.templates].index(SINTER_TEMPLATE)
        tpl = builder.templates[tid]
        s = (math.pi * d**3 / 6.0 / tpl.volume) ** (1.0 / 3.0)
        ids = builder.add_clumps(world, tid, pos, s, material_id, active=False, density=material.density)
        bound = s * float(np.max(np.linalg.norm(tpl.offsets, axis=1) + tpl.radii))
    else:
        raise ValueError(f"material '{material.name}' has shape {material.shape!r}; only sphere and sinter3 can be poured")
    mass = particle_mass(d, material.density)
    return Pool(np.asarray(ids, np.int64), mass, bound, material.name, material.shape == "sinter3")


@dataclass(frozen=True)
class Inlet:
    """Horizontal inlet slab: a box (``half_xy`` given) or a disc (``radius`` given)
    centred at ``center_xy``, bottom at height ``z`` (m), particles leaving it downwards
    at ``speed`` (m/s)."""

    center_xy: tuple
    z: float
    half_xy: tuple | None = None
    radius: float | None = None
    speed: float = 1.0

    def __post_init__(self):
        if (self.half_xy is None) == (self.radius is None):
            raise ValueError("inlet: give either half_xy (box) or radius (disc)")
        if self.half_xy is not None and not all(h > 0 for h in self.half_xy):
            raise ValueError(f"inlet half_xy = {self.half_xy} must be positive")
        if self.radius is not None and not self.radius > 0:
            raise ValueError(f"inlet radius = {self.radius} must be positive")
        if not (math.isfinite(self.speed) and self.speed >= 0):
            raise ValueError(f"inlet speed = {self.speed} m/s must be >= 0")

    @property
    def area(self) -> float:
        return 4 * self.half_xy[0] * self.half_xy[1] if self.half_xy is not None else math.pi * self.radius**2


def random_quaternions(n: int, rng) -> np.ndarray:
    """Uniformly distributed unit quaternions (x, y, z, w)."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


class Pourer:
    """Inserts a :class:`Pool` from an :class:`Inlet` at ``rate`` kg/s.

    Parameters
    ----------
    pool : Pool
    inlet : Inlet
    rate : float
        Mass rate, kg/s (> 0).
    rng : numpy.random.Generator
    gravity : float
        |g|, m/s^2, for the batch interval.
    """

    def __init__(self, pool: Pool, inlet: Inlet, rate: float, rng, gravity: float = 9.81):
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"pour rate = {rate!r} kg/s is not allowed; a positive rate is required")
        self.pool, self.inlet, self.rate, self.rng = pool, inlet, float(rate), rng
        r_max = float(pool.bound_radius.max())
        self.thickness = 4.0 * r_max
        fall = self.thickness + r_max
        v, g = inlet.speed, gravity
        self.interval = (-v + math.sqrt(v * v + 2 * g * fall)) / g
        self.next = 0  # index into pool of the next body to insert
        self.t0 = None
        self._cum = np.cumsum(pool.mass)
        self.inserted_ids = []

    @property
    def done(self) -> bool:
        return self.next >= len(self.pool.ids)

    def _place(self, radii):
        inl = self.inlet
        cx, cy = inl.center_xy
        z0, z1 = inl.z, inl.z + self.thickness
        if inl.half_xy is not None:
            hx, hy = inl.half_xy
            return random_in_box(radii, (cx - hx, cy - hy, z0), (cx + hx, cy + hy, z1), rng=self.rng,
                                 max_attempts_per_particle=200)
        return random_in_cylinder(radii, (cx, cy), inl.radius, z0, z1, rng=self.rng, max_attempts_per_particle=200)

    def insert_due(self, sim) -> int:
        """Insert the bodies due at the simulation's time; returns how many."""
        if self.done:
            return 0
        if self.t0 is None:
            self.t0 = sim.time
        due_mass = self.rate * (sim.time - self.t0 + self.interval)
        k_end = max(self.next + 1, int(np.searchsorted(self._cum, due_mass, side="right")))
        k_end = min(k_end, len(self.pool.ids))
        k = k_end - self.next
        while k > 0:
            sel = slice(self.next, self.next + k)
            try:
                pos = self._place(self.pool.bound_radius[sel])
                break
            except ValueError:
                k //= 2
        if k == 0:
            log.warning("inlet full at t = %.3f s: no particle placed (rate %.3g kg/s too high for the inlet)", sim.time,
                        self.rate)
            return 0
        if self.next + k < k_end:
            log.info("inlet holds only %d of %d due particles at t = %.3f s", k, k_end - self.next, sim.time)
        ids = self.pool.ids[sel]
        vel = np.tile([0.0, 0.0, -self.inlet.speed], (k, 1))
        quats = random_quaternions(k, self.rng) if self.pool.clump else None
        sim.activate(ids, pos, vel, quats)
        self.inserted_ids.append(ids)
        self.next += k
        return k
