"""The rig runner behind ``dem run`` for scene files with a ``[rig]`` table.

:func:`run_rig` builds the rig, runs its stages (writing HDF5 snapshots), renders the
screenshot, measures the KPIs (image and positions), checks the mass balance and writes
``snapshots.h5`` (with the result under ``/rig``), ``screenshot.png`` and ``result.json``.
"""

import json
import logging
import time
from pathlib import Path

from ..snapshots import SnapshotWriter
from .common import mass_balance, tidy, write_rig_metadata
from .kpis import active_spheres, aor_from_positions, camera_dict, measure_image, measure_rsd_image
from .settle import StageRunner

log = logging.getLogger(__name__)


def _rig_module(kind):
    if kind == "ledge":
        from . import ledge

        return ledge.build_ledge, ledge.run_ledge_stages
    if kind == "bulk_density":
        from . import bulk_density

        return bulk_density.build_bulk_density, bulk_density.run_bulk_density_stages
    from . import bin_test

    return bin_test.build_bin, bin_test.run_bin_stages


def measure_kpis(kind, info, image, cam, s_range, aor_kind, spheres, geometry=None) -> dict:
    """The rig's KPIs from a screenshot and the sphere positions (one place for the run
    and for ``dem measure`` on saved output)."""
    k = {}
    if kind == "bulk_density":
        k["bulk_density"] = info.get("bulk_density")
        return k
    if aor_kind is not None:
        try:
            k["aor_image"] = measure_image(image, cam, s_range, kind=aor_kind)
        except Exception as e:  # imaging errors: report, do not fail the run
            log.warning("image AoR failed: %s", e)
            k["aor_image"] = dict(error=str(e))
        try:
            k["aor_positions"] = aor_from_positions(*spheres, cam, s_range, kind=aor_kind)
        except ValueError as e:
            k["aor_positions"] = dict(error=str(e))
    if kind == "bin_mixture" and geometry is not None:
        try:
            k["rsd"] = measure_rsd_image(image, cam, s_range, origin_world=(-geometry.width / 2, 0.0, 0.0),
                                         tile=geometry.tile, min_occupancy=geometry.min_occupancy)
        except Exception as e:
            k["rsd"] = dict(error=str(e))
    return k


def run_rig(cfg, device="cpu", out_dir=None, progress=None, snapshots: bool = True) -> dict:
    """Run one rig (a :class:`~dem.rigs.config.RigConfig`) and return its result (a dict).

    Parameters
    ----------
    cfg : RigConfig
    device : str
    out_dir : path, optional
        Where to write ``snapshots.h5``, ``screenshot.png`` and ``result.json``; nothing
        is written if None.
    progress : callable, optional
        ``progress(stage, t_in_stage, cap)``.
    snapshots : bool
        Write the HDF5 file (needs ``out_dir``).
    """
    from ..render import render_simulation, write_png

    build, stages = _rig_module(cfg.kind)
    t0 = time.perf_counter()
    setup = build(cfg, device)
    t_build = time.perf_counter() - t0
    sim = setup.sim
    writer = None
    h5 = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        if snapshots:
            h5 = out_dir / "snapshots.h5"
            writer = SnapshotWriter(h5, sim)  # first snapshot after one output interval (nothing poured at t = 0)
    runner = StageRunner(sim, cfg.stages, writer, cfg.output_interval, progress)
    t1 = time.perf_counter()
    try:
        stages(setup, runner, cfg)
    finally:
        if writer is not None:
            writer.close()
    t_run = time.perf_counter() - t1
    image = render_simulation(sim, setup.camera)
    spheres = active_spheres(sim.model, sim.state)
    kpis = measure_kpis(cfg.kind, setup.info, image, setup.camera, setup.s_range, setup.aor_kind, spheres,
                        cfg.geometry)
    result = dict(
        rig=cfg.kind, material=cfg.material if cfg.kind != "bin_mixture" else list(cfg.geometry.layers),
        coarse=cfg.coarse, seed=cfg.seed, device=device, dt=sim.dt, n_bodies=sim.model.n_bodies,
        n_spheres=sim.model.n_spheres, sim_time=sim.time, steps=sim.state.step, wall_s=t_run, build_s=t_build,
        wall_s_per_sim_s=t_run / sim.time if sim.time > 0 else None,
        stages=[s.as_dict() for s in runner.stages], mass_balance=mass_balance(sim, setup.pourers, setup.struck),
        kpis=kpis, info=setup.info, camera=camera_dict(setup.camera), s_range=list(setup.s_range),
        aor_kind=setup.aor_kind, snapshot_steps=runner.snapshot_steps,
        geometry=dict(vars(cfg.geometry)) if cfg.geometry is not None else None,
        interactions={"-".join(k): dict(sliding=v.sliding, rolling=v.rolling, restitution=v.restitution)
                      for k, v in cfg.materials.interactions.items()},
    )
    result = tidy(result)
    if out_dir is not None:
        png = write_png(out_dir / "screenshot.png", image)
        result["files"] = dict(screenshot=str(png), snapshots=None if h5 is None else str(h5),
                               result=str(out_dir / "result.json"))
        if h5 is not None:
            write_rig_metadata(h5, result)
        (out_dir / "result.json").write_text(json.dumps(result, indent=1))
    result["image"] = image
    result["walls"] = sim.model.wall_specs  # for the VTK export (not part of result.json)
    return result
