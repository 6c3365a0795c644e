"""Filling the bin (paper, sections 2.2 and 2.3): a bucket (cylinder, closed bottom) is
filled by pouring, then tilted over a quasi-3D bin with an open top; the heap that forms
is photographed through the bin's front wall (y < 0, looking along +y). The mixture
variant fills the bucket in layers (``geometry.layers``, bottom to top, equal volumes).

Coordinates: the bin's inside spans x in [-W/2, W/2] (width), y in [-D/2, D/2] (depth),
z in [0, H]; the bucket's mouth is centred at (0, 0, H + gap) and it turns about the x
axis through the mouth's centre by ``tilt`` in ``tilt_time``.
"""

import numpy as np

from ..motion import Motion
from ..render import Camera
from .common import IMAGE_MARGIN, default_mm_per_px, make_simulation, new_builder, poured_mass, sample_pool
from .pouring import Inlet, Pourer
from .settle import PARKED, start_motion
from .setup import RigSetup


def build_bin(cfg, device="cpu") -> RigSetup:
    """Build the bin test (kind "bin": one material; "bin_mixture": the layered bucket)."""
    g = cfg.geometry
    Wb, Db, Hb = g.width, g.depth, g.height
    Rb, hb = 0.5 * g.bucket_diameter, g.bucket_height
    z_mouth = Hb + g.bucket_gap
    z_in = z_mouth + g.drop_height
    reach = hb + Rb + 0.05
    rng = np.random.default_rng(cfg.seed)
    b, w, ids = new_builder(cfg, (-Wb / 2 - 0.05, -max(Db / 2, reach) - 0.05, -0.05),
                            (Wb / 2 + 0.05, max(Db / 2, reach) + 0.05, z_in + 0.6))
    geo = ids["geometry"]
    b.add_box(w, (0.0, 0.0, Hb / 2), (Wb / 2, Db / 2, Hb / 2), geo, open_faces=("+z",), name="bin")
    omega = g.tilt / g.tilt_time
    bucket = b.add_cylinder(w, (0.0, 0.0, z_mouth - hb / 2), Rb, hb, geo, bottom=True, name="bucket",
                            motion=Motion(rotation=[(PARKED, omega), (PARKED + g.tilt_time, 0.0)],
                                          pivot=(0.0, 0.0, z_mouth), axis=(1.0, 0.0, 0.0)))
    layers = g.layers if cfg.kind == "bin_mixture" else (cfg.material,)
    v_bucket = np.pi * Rb * Rb * hb
    inlet = Inlet((0.0, 0.0), z_in, radius=Rb - 0.002, speed=1.0)
    pourers = []
    for name in layers:
        mass = poured_mass(cfg, name, g.fill_level * v_bucket / len(layers), g.packing_fraction)
        pool = sample_pool(b, w, cfg, ids, name, mass, rng, park=(0.0, 0.0, z_in))
        pourers.append(Pourer(pool, inlet, g.pour_rate, rng))
    sim = make_simulation(b, cfg, device)
    cam = Camera.fit_box((-Wb / 2, -Db / 2, 0.0), (Wb / 2, Db / 2, Hb), view=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0),
                         mm_per_px=default_mm_per_px(cfg, 1.0), margin=IMAGE_MARGIN)
    s_range = (-Wb / 2 + g.roi_margin, Wb / 2 - g.roi_margin)
    info = dict(bucket_volume=v_bucket, layers=list(layers), particles=[len(p.pool.ids) for p in pourers],
                poured_mass_target=[p.pool.total_mass for p in pourers], z_mouth=z_mouth)
    return RigSetup(sim, pourers, cam, s_range, "heap", walls=dict(bucket=bucket), info=info)


def in_bucket(sim, info, geometry) -> np.ndarray:
    """Active bodies whose centre lies inside the (untilted) bucket."""
    x = sim.state.positions()
    r = 0.5 * geometry.bucket_diameter
    z0 = info["z_mouth"] - geometry.bucket_height
    return sim.state.active() & (np.hypot(x[:, 0], x[:, 1]) < r) & (x[:, 2] > z0) & (x[:, 2] < info["z_mouth"] + 0.5)


def run_bin_stages(setup: RigSetup, runner, cfg):
    """fill the bucket (layer by layer) -> settle -> remove spill -> tilt -> heap settles."""
    st = cfg.stages
    g = cfg.geometry
    n = len(setup.pourers)
    for k, p in enumerate(setup.pourers):
        suffix = "" if n == 1 else f" layer {k + 1} ({p.pool.material})"
        runner.pour("fill" + suffix, p, st.pour_cap)
        if k + 1 < n:
            runner.settle("settle" + suffix, 0.5 * st.settle_cap)
    runner.settle("settle", st.settle_cap)
    sim = setup.sim
    z = sim.state.positions()[:, 2]
    act = sim.state.active()
    setup.info["layer_mean_z"] = [float(z[p.pool.ids][act[p.pool.ids]].mean()) for p in setup.pourers]
    spilled = np.flatnonzero(sim.state.active() & ~in_bucket(sim, setup.info, g))
    if len(spilled):
        sim.deactivate(spilled)
        setup.struck.extend(int(i) for i in spilled)
    setup.info["spilled_while_filling"] = int(len(spilled))
    setup.info["tilt_started_at"] = sim.time
    start_motion(sim, setup.walls["bucket"], sim.time)
    runner.run_for("tilt", g.tilt_time)
    runner.settle("heap", st.drain_cap)
    setup.info["left_in_bucket"] = int(np.count_nonzero(sim.state.active() & (sim.state.positions()[:, 2] > g.height)))
