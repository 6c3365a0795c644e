"""Bulk density (paper, section 3): a cylinder of known volume filled by pouring, left to
settle and struck level; bulk density = kept mass / container volume.

Kept-particle criterion of the strike-off: a body is kept if its centre of mass lies
below the rim (z < H) and inside the cylinder (radial distance < R); every other active
body of the world is taken out. The container volume is exactly ``pi R^2 H``.
KPI: ``bulk_density`` (kg/m^3).
"""

import math

import numpy as np

from dem.render import Camera

from .base import IMAGE_MARGIN, Rig, WorldSetup, default_mm_per_px, poured_mass, sample_pool
from .params import SingleParams
from .pouring import Inlet, Pourer
from .stages import Act, Pour, Settle


class BulkDensityRig(Rig):
    name = "bulk_density"
    config_kind = "bulk_density"
    Params = SingleParams
    kpi_names = ("bulk_density",)
    aor_kind = None
    image_mm_per_px = 0.5

    def default_params(self, material="pellet", seed=1):
        return SingleParams(material, sliding=0.5, rolling=0.3, seed=seed)

    def domain(self, cfg):
        g = cfg.geometry
        R = 0.5 * g.inner_diameter
        return (-R - 0.1, -R - 0.1, -0.05), (R + 0.1, R + 0.1, g.height + g.drop_height + 0.5)

    def build_world(self, b, world, cfg, ids, rng):
        g = cfg.geometry
        R, H = 0.5 * g.inner_diameter, g.height
        z_in = H + g.drop_height
        cyl = b.add_cylinder(world, (0.0, 0.0, H / 2), R, H, ids["geometry"], bottom=True, name="cylinder")
        volume = math.pi * R * R * H
        mass = poured_mass(cfg, cfg.material, g.overfill * volume, g.packing_fraction)
        pool = sample_pool(b, world, cfg, ids, cfg.material, mass, rng, park=(0.0, 0.0, z_in))
        inlet = Inlet((0.0, 0.0), z_in, radius=R - 0.002, speed=1.0)
        cam = Camera.fit_box((-R, -R, 0.0), (R, R, H), view=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0),
                             mm_per_px=default_mm_per_px(cfg, self.image_mm_per_px), margin=IMAGE_MARGIN)
        info = dict(container_volume=volume, radius=R, height=H, poured_mass_target=mass, particles=len(pool.ids))
        return WorldSetup(world, [Pourer(pool, inlet, g.pour_rate, rng)], cam, (-R, R), rng, walls=dict(cylinder=cyl),
                          info=info)

    def stages(self, cfg, setup):
        """fill (pour) -> settle -> strike off -> bulk density."""
        st = cfg.stages
        return [Pour("fill", 0, st.pour_cap), Settle("settle", st.settle_cap), Act("strike_off")]

    def act_strike_off(self, sim, setup, cfg):
        kept, struck = strike_off(sim, setup.world, setup.info["radius"], setup.info["height"])
        setup.struck.extend(int(i) for i in struck)
        mass = float(sim.model.host["body_mass"][kept].sum())
        setup.info.update(kept=int(len(kept)), kept_mass=mass, struck=int(len(struck)),
                          bulk_density=mass / setup.info["container_volume"])

    def measure(self, image, spheres, setup, cfg):
        bd = setup.info.get("bulk_density")
        return {} if bd is None else dict(bulk_density=bd)


def strike_off(sim, world: int, radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Take out every active body of ``world`` whose centre is not below the rim and inside
    the cylinder; returns ``(kept ids, struck ids)``."""
    x = sim.state.positions()
    act = sim.state.active() & (sim.model.host["body_world"] == world)
    inside = (x[:, 2] < height) & (np.hypot(x[:, 0], x[:, 1]) < radius)
    kept = np.flatnonzero(act & inside)
    struck = np.flatnonzero(act & ~inside)
    sim.deactivate(struck)
    return kept, struck
