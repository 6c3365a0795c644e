"""Ledge test (paper, section 2.2): a box L x W x H filled with the door (the +x end wall)
closed, left to settle; the door is lifted and material drains until it is at rest,
leaving a slope that is photographed through the side wall (y < 0, looking along +y).

Coordinates: the box's inside spans x in [-L/2, L/2], y in [-W/2, W/2], z in [0, H].
KPIs: ``aor`` (deg, the screenshot measured by :mod:`imaging`) and ``aor_positions``
(deg, the particles' silhouette: a cross-check sharing no code with the image pipeline).
"""

from dem.motion import Motion
from dem.render import Camera

from .base import IMAGE_MARGIN, Rig, WorldSetup, default_mm_per_px, poured_mass, sample_pool
from .kpis import measure_slope
from .params import SingleParams
from .pouring import Inlet, Pourer
from .stages import Act, Pour, Settle


def _largest_grain(cfg) -> float:
    """Diameter (m) of the largest grain of the rig's material at its coarseness."""
    return cfg.materials.materials[cfg.material].sieve.scaled(cfg.coarse).d_max


class LedgeRig(Rig):
    name = "ledge"
    config_kind = "ledge"
    Params = SingleParams
    kpi_names = ("aor", "aor_positions")
    aor_kind = "ledge"
    image_mm_per_px = 0.5

    def default_params(self, material="pellet", seed=1):
        return SingleParams(material, sliding=0.5, rolling=0.3, seed=seed)

    def domain(self, cfg):
        """The box and the pour above it. What leaves the box is taken out one largest grain
        past the door's edge or half of one below the floor (it falls off the rig, into the lab's
        tray): falling on, it would count as the bed still moving (a pellet at 1 m/s is 1.2e-4
        J/kg of a paper-scale bed, above the settle threshold) and set the lists' rebuilds."""
        g = cfg.geometry
        z_in = g.height + g.drop_height
        d = _largest_grain(cfg)
        return (-g.length / 2 - 0.05, -g.width / 2 - 0.05, -0.5 * d), (g.length / 2 + d, g.width / 2 + 0.05, z_in + 0.5)

    def build_world(self, b, world, cfg, ids, rng):
        g = cfg.geometry
        L, W, H = g.length, g.width, g.height
        z_in = H + g.drop_height
        geo = ids["geometry"]
        b.add_box(world, (0.0, 0.0, H / 2), (L / 2, W / 2, H / 2), geo, open_faces=("+x", "+z"), name="box")
        t_lift = g.door_lift / g.door_speed
        door = b.add_rect(world, (L / 2, 0.0, H / 2), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), W / 2, H / 2, geo,
                          motion=Motion(translation=[(0.0, (0.0, 0.0, g.door_speed)), (t_lift, (0.0, 0.0, 0.0))],
                                        held=True), name="door")
        mass = poured_mass(cfg, cfg.material, g.fill_level * L * W * H, g.packing_fraction)
        pool = sample_pool(b, world, cfg, ids, cfg.material, mass, rng, park=(0.0, 0.0, z_in))
        gap = 0.002
        inlet = Inlet((0.0, 0.0), z_in, half_xy=(L / 2 - gap, W / 2 - gap), speed=1.0)
        # headroom above the box: a grain resting on the fill at the back wall stands up to its size above
        # the rim (at coarse x3 the largest pellet is 48 mm, more than the image margin), and a
        # screenshot that cuts it off is `suspect` (the top edge on the ROI's border)
        top = H + _largest_grain(cfg)
        cam = Camera.fit_box((-L / 2, -W / 2, 0.0), (L / 2, W / 2, top), view=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0),
                             mm_per_px=default_mm_per_px(cfg, self.image_mm_per_px), margin=IMAGE_MARGIN)
        s_range = (-L / 2 + g.roi_margin, L / 2 - g.roi_margin)
        info = dict(box_volume=L * W * H, poured_mass_target=mass, particles=len(pool.ids), door_lift_time=t_lift)
        return WorldSetup(world, [Pourer(pool, inlet, g.pour_rate, rng)], cam, s_range, rng, walls=dict(door=door),
                          info=info)

    def stages(self, cfg, setup):
        """fill (pour) -> settle -> the door opens -> material drains until at rest."""
        st = cfg.stages
        t_lift = setup.info["door_lift_time"]
        return [Pour("fill", 0, st.pour_cap), Settle("settle", st.settle_cap), Act("open_door"),
                Settle("drain", st.drain_cap + t_lift, min_time=t_lift)]

    def act_open_door(self, sim, setup, cfg):
        setup.info["door_opened_at"] = sim.time
        sim.start_motion(setup.walls["door"])

    def measure(self, image, spheres, setup, cfg):
        return measure_slope(image, spheres, setup, "ledge")
