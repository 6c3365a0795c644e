"""Pieces every rig shares: sampling the particle pools, the simulation, mass balance,
output files (HDF5 + ``/rig`` metadata, screenshot PNG, ``result.json``)."""

import json
import logging
import math
from pathlib import Path

import h5py
import numpy as np

from ..builder import ModelBuilder
from ..simulation import Simulation
from ..solver import SolverOptions
from .pouring import add_materials, add_pool

log = logging.getLogger(__name__)

GRAVITY = 9.81
IMAGE_MARGIN = 0.02  # m of background around the rig in the screenshots


def new_builder(cfg, domain_lo, domain_hi):
    """A builder with the rig's materials and one world of the given domain; returns
    ``(builder, world, material ids)``."""
    b = ModelBuilder(gravity=(0.0, 0.0, -GRAVITY))
    ids = add_materials(b, cfg.materials)
    w = b.add_world(domain_lo=domain_lo, domain_hi=domain_hi)
    return b, w, ids


def poured_mass(cfg, material: str, bulk_volume: float, packing_fraction: float) -> float:
    """Mass (kg) of ``bulk_volume`` (m^3) of ``material`` at ``packing_fraction``."""
    return bulk_volume * packing_fraction * cfg.materials.materials[material].density


def sample_pool(b, world, cfg, ids, material: str, mass: float, rng, park):
    """Sieve-sampled (coarse-grained) particles of ``material`` totalling ``mass`` kg."""
    spec = cfg.materials.materials[material]
    d = spec.sieve.scaled(cfg.coarse).sample_mass(mass, spec.density, rng)
    return add_pool(b, world, spec, ids[material], d, park=park)


def make_simulation(b, cfg, device) -> Simulation:
    model, state = b.finalize(device)
    sim = Simulation(model, state, SolverOptions(dt=cfg.dt))
    log.info("%s: %d bodies (%d spheres), dt = %.3g s", cfg.kind, model.n_bodies, model.n_spheres, sim.dt)
    return sim


def mass_balance(sim, pourers, struck_ids=()) -> dict:
    """Inserted = inside + removed (left the domain) + struck (taken out by the rig), in
    counts (the engine's removal counter) and in masses (kg)."""
    m = sim.model
    mass = m.host["body_mass"]
    inserted = np.concatenate([np.concatenate(p.inserted_ids) for p in pourers if p.inserted_ids] or [np.zeros(0, int)])
    struck = np.asarray(sorted(set(int(i) for i in struck_ids)), dtype=np.int64)
    active = sim.state.active()
    inside = np.flatnonzero(active)
    gone = np.setdiff1d(inserted[~active[inserted]], struck)
    n_removed = int(sim.state.removed_counts()[0])
    out = dict(
        inserted=int(len(inserted)), inside=int(len(inside)), removed=n_removed, struck=int(len(struck)),
        inserted_mass=float(mass[inserted].sum()), inside_mass=float(mass[inside].sum()),
        removed_mass=float(mass[gone].sum()), struck_mass=float(mass[struck].sum()),
        waiting=int(sum(len(p.pool.ids) - p.next for p in pourers)),
    )
    out["balanced"] = bool(out["inserted"] == out["inside"] + out["removed"] + out["struck"] and len(gone) == n_removed
                           and np.all(np.isin(inside, inserted)))
    return out


def write_rig_metadata(h5_path, result: dict):
    """Store the run's result (JSON, with the camera) as attributes of ``/rig`` in the HDF5
    file, so that ``dem render`` / ``dem measure`` work on the file alone."""
    with h5py.File(h5_path, "a") as f:
        g = f.require_group("rig")
        g.attrs["result"] = json.dumps(result)


def read_rig_metadata(h5_path) -> dict:
    with h5py.File(h5_path, "r") as f:
        if "rig" not in f:
            raise ValueError(f"{h5_path} has no /rig group: not written by a rig run")
        return json.loads(f["rig"].attrs["result"])


def default_mm_per_px(cfg, base: float) -> float:
    return cfg.mm_per_px if cfg.mm_per_px is not None else base * max(1.0, cfg.coarse)


def tidy(obj):
    """JSON-safe copy (NaN -> None, numpy scalars -> Python)."""
    if isinstance(obj, dict):
        return {k: tidy(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [tidy(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj
