"""The rig protocol: what every rig declares, and the pieces the rigs share.

A rig is one module with one :class:`Rig` subclass. It declares its name, its free
parameters (``Params``: :class:`~calibrate.rigs.params.SingleParams` or
:class:`~calibrate.rigs.params.MixtureParams`), its KPIs, the domain of one world, how it
builds one world into a given builder (:meth:`Rig.build_world`), its stages
(:meth:`Rig.stages`, descriptions from :mod:`calibrate.rigs.stages`, with instant actions
as ``act_<name>`` methods), and how it measures its KPIs from one world's screenshot and
positions (:meth:`Rig.measure`). :mod:`calibrate.rigs.batch` builds K worlds of one rig
into one model and runs them together.
"""

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from dem.materials import Interaction

from .pouring import add_pool

log = logging.getLogger(__name__)

GRAVITY = 9.81
IMAGE_MARGIN = 0.02  # m of background around the rig in the screenshots


@dataclass
class WorldSetup:
    """One built world of a rig, ready to run.

    Attributes
    ----------
    world : int
    pourers : list of calibrate.rigs.pouring.Pourer
        In pouring order (one per layer for the layered bucket).
    camera : dem.render.Camera
        The screenshot's view (through the transparent wall).
    s_range : (float, float)
        The measuring window along the camera's right axis (m from its centre): ROI of
        the image and range of the position fit.
    rng : numpy.random.Generator
        The world's insertion generator (sizes at build time, positions while pouring).
    walls : dict
        Builder ids of the walls by name ("door", "bucket", ...).
    struck : list of int
        Bodies the rig took out (strike-off, spill before the tilt).
    info : dict
        Rig-specific numbers for the result (volumes, masses, ...).
    """

    world: int
    pourers: list
    camera: object
    s_range: tuple
    rng: object
    walls: dict = field(default_factory=dict)
    struck: list = field(default_factory=list)
    info: dict = field(default_factory=dict)


class Rig:
    """Base class of the rigs; subclasses set the class attributes and the methods."""

    name: str = ""
    config_kind: str = ""  # the kind of calibrate.rigs.config.RigConfig (scene [rig] type)
    Params = None
    kpi_names: tuple = ()
    aor_kind: str | None = None  # "ledge", "heap" or None (no angle of repose)
    image_mm_per_px: float = 1.0  # screenshot scale at paper scale (times the coarse factor)

    def domain(self, cfg) -> tuple:
        """``(lo, hi)`` corners of one world's domain (m): bodies leaving it are removed."""
        raise NotImplementedError

    def build_world(self, b, world: int, cfg, ids: dict, rng) -> WorldSetup:
        """Add the rig's walls and particle pools to world ``world`` of builder ``b``
        (materials ``ids`` by name; ``cfg.materials`` holds this world's values)."""
        raise NotImplementedError

    def stages(self, cfg, setup: WorldSetup) -> list:
        raise NotImplementedError

    def measure(self, image, spheres, setup: WorldSetup, cfg) -> dict:
        """KPIs of one world: ``{name: value}`` for every name of ``kpi_names``, plus
        details under other keys (the image measurement's ROI, residual, ...)."""
        raise NotImplementedError

    def default_params(self, material: str = "pellet", seed: int = 1):
        raise NotImplementedError


# ------------------------------------------------------------------ shared pieces
def set_world_interactions(b, world: int, materials, ids: dict):
    """Every pair interaction of ``materials`` as the values of world ``world``."""
    for (a, c), it in materials.interactions.items():
        b.set_interaction(ids[a], ids[c], Interaction(it.sliding, it.rolling, it.restitution), world=world)


def poured_mass(cfg, material: str, bulk_volume: float, packing_fraction: float) -> float:
    """Mass (kg) of ``bulk_volume`` (m^3) of ``material`` at ``packing_fraction``."""
    return bulk_volume * packing_fraction * cfg.materials.materials[material].density


def sample_pool(b, world, cfg, ids, material: str, mass: float, rng, park):
    """Sieve-sampled (coarse-grained) particles of ``material`` totalling ``mass`` kg, at
    this world's density."""
    spec = cfg.materials.materials[material]
    d = spec.sieve.scaled(cfg.coarse).sample_mass(mass, spec.density, rng)
    return add_pool(b, world, spec, ids[material], d, park=park)


def default_mm_per_px(cfg, base: float) -> float:
    return cfg.mm_per_px if cfg.mm_per_px is not None else base * max(1.0, cfg.coarse)


def mass_balance(sim, setup: WorldSetup) -> dict:
    """Inserted = inside + removed (left the domain) + struck (taken out by the rig), in
    counts (the engine's per-world removal counter) and in masses (kg), for one world."""
    m = sim.model
    w = setup.world
    mass = m.host["body_mass"]
    parts = [np.concatenate(p.inserted_ids) for p in setup.pourers if p.inserted_ids]
    inserted = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    struck = np.asarray(sorted(set(int(i) for i in setup.struck)), dtype=np.int64)
    active = sim.state.active() & (m.host["body_world"] == w)
    inside = np.flatnonzero(active)
    gone = np.setdiff1d(inserted[~active[inserted]], struck)
    n_removed = int(sim.state.removed_counts()[w])
    out = dict(
        inserted=int(len(inserted)), inside=int(len(inside)), removed=n_removed, struck=int(len(struck)),
        inserted_mass=float(mass[inserted].sum()), inside_mass=float(mass[inside].sum()),
        removed_mass=float(mass[gone].sum()), struck_mass=float(mass[struck].sum()),
        waiting=int(sum(len(p.pool.ids) - p.next for p in setup.pourers)),
    )
    out["balanced"] = bool(out["inserted"] == out["inside"] + out["removed"] + out["struck"] and len(gone) == n_removed
                           and np.all(np.isin(inside, inserted)))
    return out


def world_spheres(model, state_or_snap, world: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres and radii of the active spheres of ``world`` (from a state or a snapshot dict)."""
    if isinstance(state_or_snap, dict):
        x = state_or_snap["sphere_x"]
        act = state_or_snap["body_active"][state_or_snap["sphere_body"]] != 0
        r = state_or_snap["sphere_radius"]
        w = state_or_snap["sphere_world"]
    else:
        x = state_or_snap.sphere_positions()
        act = state_or_snap.active()[model.host["sphere_body"]]
        r = model.host["sphere_radius"]
        w = model.host["sphere_world"]
    keep = act & (w == world)
    return np.asarray(x, float)[keep], np.asarray(r, float)[keep]


def rule_dt(cfg, materials_used) -> float:
    """The rig's time step when the scene gives none: ``cfg.rayleigh_fraction`` (default
    0.2, ``[options] rayleigh_fraction`` of a scene) of the Rayleigh time of the smallest
    sphere the sieve data allow (coarse-grained; for sinter the smallest sphere of the
    smallest clump), at the materials file's densities. It depends on neither the seed nor
    the calibrated values, so a world has the same time step alone and in any batch of its
    material."""
    from dem.clump import sinter_template
    from dem.timestep import rayleigh_time

    out = []
    for name in materials_used:
        spec = cfg.materials.materials[name]
        d = spec.sieve.scaled(cfg.coarse).d_min
        r = 0.5 * d
        if spec.shape == "sinter3":
            off, rad = sinter_template()
            vol = _union_volume_estimate(off, rad)
            s = (math.pi * d**3 / 6.0 / vol) ** (1.0 / 3.0)
            r = float(np.min(rad)) * s
        out.append(rayleigh_time(r, spec.density, spec.shear_modulus, spec.poisson))
    return cfg.rayleigh_fraction * min(out)


def _union_volume_estimate(offsets, radii) -> float:
    """Volume of the template as the builder computes it (union of its spheres)."""
    from dem.builder import ModelBuilder

    b = ModelBuilder()
    t = b.add_template("probe", offsets, radii)
    return float(b.templates[t].volume)


def tidy(obj):
    """JSON-safe copy (NaN -> None, numpy scalars -> Python)."""
    from pathlib import Path

    if isinstance(obj, dict):
        return {str(k): tidy(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [tidy(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return tidy(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, (np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj
