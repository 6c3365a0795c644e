"""Filling the bin (paper, sections 2.2 and 2.3): a bucket (cylinder, closed bottom) is
filled by pouring, then tilted over a quasi-3D bin with an open top; the heap that forms
is photographed through the bin's front wall (y < 0, looking along +y). The mixture
variant fills the bucket in layers (``geometry.layers``, bottom to top, equal volumes).

Coordinates: the bin's inside spans x in [-W/2, W/2] (width), y in [-D/2, D/2] (depth),
z in [0, H]; the bucket's mouth is centred at (0, 0, H + gap) and it turns about the x
axis through the mouth's centre by ``tilt`` in ``tilt_time``.
KPIs: ``aor`` (the mean of the two flanks), ``aor_left``, ``aor_right`` (deg, screenshot),
``aor_positions`` (deg, silhouette); the mixture adds ``rsd_pellet`` and ``rsd_sinter``
(tile RSD of the screenshot).
"""

import numpy as np

from dem.motion import Motion
from dem.render import Camera

from .base import IMAGE_MARGIN, Rig, WorldSetup, default_mm_per_px, poured_mass, sample_pool
from .kpis import measure_rsd_image, measure_slope
from .params import MixtureParams, SingleParams
from .pouring import Inlet, Pourer
from .stages import Act, Pour, RunFor, Settle


class BinRig(Rig):
    name = "bin"
    config_kind = "bin"
    Params = SingleParams
    kpi_names = ("aor", "aor_left", "aor_right", "aor_positions")
    aor_kind = "heap"
    image_mm_per_px = 1.0

    def default_params(self, material="pellet", seed=1):
        return SingleParams(material, sliding=0.5, rolling=0.3, seed=seed)

    def layers(self, cfg) -> tuple:
        return (cfg.material,)

    def domain(self, cfg):
        g = cfg.geometry
        z_in = g.height + g.bucket_gap + g.drop_height
        reach = g.bucket_height + 0.5 * g.bucket_diameter + 0.05
        y = max(g.depth / 2, reach) + 0.05
        return (-g.width / 2 - 0.05, -y, -0.05), (g.width / 2 + 0.05, y, z_in + 0.6)

    def build_world(self, b, world, cfg, ids, rng):
        g = cfg.geometry
        Wb, Db, Hb = g.width, g.depth, g.height
        Rb, hb = 0.5 * g.bucket_diameter, g.bucket_height
        z_mouth = Hb + g.bucket_gap
        z_in = z_mouth + g.drop_height
        geo = ids["geometry"]
        b.add_box(world, (0.0, 0.0, Hb / 2), (Wb / 2, Db / 2, Hb / 2), geo, open_faces=("+z",), name="bin")
        omega = g.tilt / g.tilt_time
        bucket = b.add_cylinder(world, (0.0, 0.0, z_mouth - hb / 2), Rb, hb, geo, bottom=True, name="bucket",
                                motion=Motion(rotation=[(0.0, omega), (g.tilt_time, 0.0)], pivot=(0.0, 0.0, z_mouth),
                                              axis=(1.0, 0.0, 0.0), held=True))
        layers = self.layers(cfg)
        v_bucket = np.pi * Rb * Rb * hb
        inlet = Inlet((0.0, 0.0), z_in, radius=Rb - 0.002, speed=1.0)
        pourers = []
        for name in layers:
            mass = poured_mass(cfg, name, g.fill_level * v_bucket / len(layers), g.packing_fraction)
            pool = sample_pool(b, world, cfg, ids, name, mass, rng, park=(0.0, 0.0, z_in))
            pourers.append(Pourer(pool, inlet, g.pour_rate, rng))
        cam = Camera.fit_box((-Wb / 2, -Db / 2, 0.0), (Wb / 2, Db / 2, Hb), view=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0),
                             mm_per_px=default_mm_per_px(cfg, self.image_mm_per_px), margin=IMAGE_MARGIN)
        s_range = (-Wb / 2 + g.roi_margin, Wb / 2 - g.roi_margin)
        info = dict(bucket_volume=v_bucket, layers=list(layers), particles=[len(p.pool.ids) for p in pourers],
                    poured_mass_target=[p.pool.total_mass for p in pourers], z_mouth=z_mouth)
        return WorldSetup(world, pourers, cam, s_range, rng, walls=dict(bucket=bucket), info=info)

    def stages(self, cfg, setup):
        """fill the bucket (layer by layer) -> settle -> take out the spill -> tilt -> the heap settles."""
        st = cfg.stages
        n = len(setup.pourers)
        out = []
        for k, p in enumerate(setup.pourers):
            suffix = "" if n == 1 else f" layer {k + 1} ({p.pool.material})"
            out.append(Pour("fill" + suffix, k, st.pour_cap))
            if k + 1 < n:
                out.append(Settle("settle" + suffix, 0.5 * st.settle_cap))
        g = cfg.geometry
        return out + [Settle("settle", st.settle_cap), Act("start_tilt"), RunFor("tilt", g.tilt_time),
                      Settle("heap", st.drain_cap), Act("count_left")]

    def act_start_tilt(self, sim, setup, cfg):
        """Record the layers' heights, take out what spilled while filling, start the tilt."""
        g = cfg.geometry
        w = setup.world
        z = sim.state.positions()[:, 2]
        act = sim.state.active()
        setup.info["layer_mean_z"] = [float(z[p.pool.ids][act[p.pool.ids]].mean()) for p in setup.pourers]
        mine = sim.model.host["body_world"] == w
        spilled = np.flatnonzero(act & mine & ~in_bucket(sim, setup.info, g))
        if len(spilled):
            sim.deactivate(spilled)
            setup.struck.extend(int(i) for i in spilled)
        setup.info["spilled_while_filling"] = int(len(spilled))
        setup.info["tilt_started_at"] = sim.time
        sim.start_motion(setup.walls["bucket"])

    def act_count_left(self, sim, setup, cfg):
        mine = sim.model.host["body_world"] == setup.world
        setup.info["left_in_bucket"] = int(np.count_nonzero(
            sim.state.active() & mine & (sim.state.positions()[:, 2] > cfg.geometry.height)))

    def measure(self, image, spheres, setup, cfg):
        return measure_slope(image, spheres, setup, "heap")


class BinMixtureRig(BinRig):
    """The layered bucket (sinter, pellets, sinter by default) into the bin."""

    name = "bin_mixture"
    config_kind = "bin_mixture"
    Params = MixtureParams
    kpi_names = BinRig.kpi_names + ("rsd_pellet", "rsd_sinter")

    def default_params(self, material=None, seed=1):
        from .params import Friction

        return MixtureParams(pellet=Friction(0.5, 0.3), sinter=Friction(0.6, 0.1), pellet_sinter=Friction(0.55, 0.2),
                             seed=seed)

    def layers(self, cfg) -> tuple:
        return cfg.geometry.layers

    def measure(self, image, spheres, setup, cfg):
        out = super().measure(image, spheres, setup, cfg)
        g = cfg.geometry
        try:
            rsd = measure_rsd_image(image, setup.camera, setup.s_range, origin_world=(-g.width / 2, 0.0, 0.0),
                                    tile=g.tile, min_occupancy=g.min_occupancy)
            out["rsd_pellet"], out["rsd_sinter"] = rsd["rsd_pellet"], rsd["rsd_sinter"]
            out["rsd"] = rsd
        except Exception as e:
            out.setdefault("errors", {})["rsd"] = f"{type(e).__name__}: {e}"
        return out


def in_bucket(sim, info, geometry) -> np.ndarray:
    """Active bodies whose centre lies inside the (untilted) bucket."""
    x = sim.state.positions()
    r = 0.5 * geometry.bucket_diameter
    z0 = info["z_mouth"] - geometry.bucket_height
    return sim.state.active() & (np.hypot(x[:, 0], x[:, 1]) < r) & (x[:, 2] > z0) & (x[:, 2] < info["z_mouth"] + 0.5)
