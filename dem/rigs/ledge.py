"""Ledge test (paper, section 2.2): a box L x W x H filled with the door (the +x end wall)
closed, left to settle; the door is lifted and material drains until it is at rest,
leaving a slope that is photographed through the side wall (y < 0, looking along +y).

Coordinates: the box's inside spans x in [-L/2, L/2], y in [-W/2, W/2], z in [0, H].
"""

import numpy as np

from ..motion import Motion
from ..render import Camera
from .common import IMAGE_MARGIN, default_mm_per_px, make_simulation, new_builder, poured_mass, sample_pool
from .pouring import Inlet, Pourer
from .settle import PARKED, start_motion
from .setup import RigSetup


def build_ledge(cfg, device="cpu") -> RigSetup:
    """Build the ledge test of ``cfg`` (a :class:`~dem.rigs.config.RigConfig` of kind "ledge")."""
    g = cfg.geometry
    L, W, H = g.length, g.width, g.height
    rng = np.random.default_rng(cfg.seed)
    z_in = H + g.drop_height
    b, w, ids = new_builder(cfg, (-L / 2 - 0.05, -W / 2 - 0.05, -0.05), (L / 2 + 0.3, W / 2 + 0.05, z_in + 0.5))
    geo = ids["geometry"]
    b.add_box(w, (0.0, 0.0, H / 2), (L / 2, W / 2, H / 2), geo, open_faces=("+x", "+z"), name="box")
    t_lift = g.door_lift / g.door_speed
    door = b.add_rect(w, (L / 2, 0.0, H / 2), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), W / 2, H / 2, geo,
                      motion=Motion(translation=[(PARKED, (0.0, 0.0, g.door_speed)), (PARKED + t_lift, (0.0, 0.0, 0.0))]),
                      name="door")
    mass = poured_mass(cfg, cfg.material, g.fill_level * L * W * H, g.packing_fraction)
    pool = sample_pool(b, w, cfg, ids, cfg.material, mass, rng, park=(0.0, 0.0, z_in))
    gap = 0.002
    inlet = Inlet((0.0, 0.0), z_in, half_xy=(L / 2 - gap, W / 2 - gap), speed=1.0)
    sim = make_simulation(b, cfg, device)
    pourer = Pourer(pool, inlet, g.pour_rate, rng)
    cam = Camera.fit_box((-L / 2, -W / 2, 0.0), (L / 2, W / 2, H), view=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0),
                         mm_per_px=default_mm_per_px(cfg, 0.5), margin=IMAGE_MARGIN)
    s_range = (-L / 2 + g.roi_margin, L / 2 - g.roi_margin)
    info = dict(box_volume=L * W * H, poured_mass_target=mass, particles=len(pool.ids), door_lift_time=t_lift)
    return RigSetup(sim, [pourer], cam, s_range, "ledge", walls=dict(door=door), info=info)


def run_ledge_stages(setup: RigSetup, runner, cfg):
    """fill (pour) -> settle -> door opens and material drains until at rest."""
    st = cfg.stages
    runner.pour("fill", setup.pourers[0], st.pour_cap)
    runner.settle("settle", st.settle_cap)
    setup.info["door_opened_at"] = setup.sim.time
    start_motion(setup.sim, setup.walls["door"], setup.sim.time)
    runner.settle("drain", st.drain_cap + setup.info["door_lift_time"], min_time=setup.info["door_lift_time"])
