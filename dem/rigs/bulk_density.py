"""Bulk density (paper, section 3): a cylinder of known volume filled by pouring, left to
settle and struck level; bulk density = kept mass / container volume.

Kept-particle criterion of the strike-off: a body is kept if its centre of mass lies
below the rim (z < H) and inside the cylinder (radial distance < R); every other active
body is taken out. The container volume is exactly ``pi R^2 H``.
"""

import math

import numpy as np

from .common import default_mm_per_px, IMAGE_MARGIN, make_simulation, new_builder, poured_mass, sample_pool
from .pouring import Inlet, Pourer
from .setup import RigSetup


def build_bulk_density(cfg, device="cpu") -> RigSetup:
    """Build the bulk-density cylinder of ``cfg`` (axis z, bottom at z = 0)."""
    from ..render import Camera

    g = cfg.geometry
    R, H = 0.5 * g.inner_diameter, g.height
    rng = np.random.default_rng(cfg.seed)
    z_in = H + g.drop_height
    b, w, ids = new_builder(cfg, (-R - 0.1, -R - 0.1, -0.05), (R + 0.1, R + 0.1, z_in + 0.5))
    cyl = b.add_cylinder(w, (0.0, 0.0, H / 2), R, H, ids["geometry"], bottom=True, name="cylinder")
    volume = math.pi * R * R * H
    mass = poured_mass(cfg, cfg.material, g.overfill * volume, g.packing_fraction)
    pool = sample_pool(b, w, cfg, ids, cfg.material, mass, rng, park=(0.0, 0.0, z_in))
    inlet = Inlet((0.0, 0.0), z_in, radius=R - 0.002, speed=1.0)
    sim = make_simulation(b, cfg, device)
    cam = Camera.fit_box((-R, -R, 0.0), (R, R, H), view=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0),
                         mm_per_px=default_mm_per_px(cfg, 0.5), margin=IMAGE_MARGIN)
    info = dict(container_volume=volume, radius=R, height=H, poured_mass_target=mass, particles=len(pool.ids))
    return RigSetup(sim, [Pourer(pool, inlet, g.pour_rate, rng)], cam, (-R, R), None, walls=dict(cylinder=cyl),
                    info=info)


def strike_off(sim, radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Take out every active body whose centre is not below the rim and inside the
    cylinder; returns ``(kept ids, struck ids)``."""
    x = sim.state.positions()
    act = sim.state.active()
    inside = (x[:, 2] < height) & (np.hypot(x[:, 0], x[:, 1]) < radius)
    kept = np.flatnonzero(act & inside)
    struck = np.flatnonzero(act & ~inside)
    sim.deactivate(struck)
    return kept, struck


def run_bulk_density_stages(setup: RigSetup, runner, cfg):
    """fill (pour) -> settle -> strike off -> bulk density."""
    st = cfg.stages
    runner.pour("fill", setup.pourers[0], st.pour_cap)
    runner.settle("settle", st.settle_cap)
    kept, struck = strike_off(setup.sim, setup.info["radius"], setup.info["height"])
    setup.struck.extend(int(i) for i in struck)
    mass = float(setup.sim.model.host["body_mass"][kept].sum())
    if runner.writer is not None:
        runner.writer.write()
    setup.info.update(kept=int(len(kept)), kept_mass=mass, struck=int(len(struck)),
                      bulk_density=mass / setup.info["container_volume"])
