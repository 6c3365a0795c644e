"""A rig scene run into a run folder: what ``calibrate rig SCENE --out DIR`` does.

:func:`run_rig_folder` uses the engine's run-folder conventions (:mod:`dem.runfolder`):
the folder is refused if it holds a previous run unless ``mode="overwrite"`` (start clean)
or ``mode="resume"`` (continue from the last snapshot); ``run.log`` and ``provenance/``
(the scene file and the data files it names, the resolved options, version, git revision,
command line) are kept; SIGINT, SIGTERM or a wall-time limit stop the run at the next
stage check with a snapshot that holds every world's stage progress and a partial
``result.json`` that says how to continue. A resumed run ends with the same result as an
uninterrupted one.

``result.json`` of a rig run: ``status`` is the run's ("running", "partial", "complete",
"failed"); ``kpi_status`` the world's verdict ("ok", "suspect", "failed", see
:class:`~calibrate.rigs.batch.WorldResult`); then the world's result.
"""

import dataclasses
import json
import logging
import time
from pathlib import Path

from dem import runfolder
from dem.scenerun import AppendingWriter, progress_figures
from dem.snapshots import list_snapshots, restore, snapshot_attrs

from .batch import build_batch, results_of, scene_params
from .config import load_rig_scene
from .output import BatchOutput
from .stages import PROGRESS_ATTR, BatchDriver, Pour, RunFor, Settle

log = logging.getLogger(__name__)


def _total_time(runs) -> float:
    """An upper bound of the simulated time (s): the sum of the stage caps."""
    total = 0.0
    for st in runs[0].stages:
        if isinstance(st, (Pour, Settle)):
            total += st.cap
        elif isinstance(st, RunFor):
            total += st.duration
    return total


def run_rig_folder(scene_path, *, device="cpu", out_dir, mode="new", coarse=None, seed=None, vtk=True,
                   time_limit_s=None, progress_interval_s=5.0, terminal=None, argv=None, on_check=None) -> dict:
    """Run a rig scene file into ``out_dir``; returns the document written to ``result.json``.

    Parameters
    ----------
    scene_path : Path
    device : str
    out_dir : Path
    mode : {"new", "overwrite", "resume"}
        See :func:`dem.runfolder.prepare`.
    coarse, seed : optional
        Overrides of the scene's ``[rig] coarse`` and ``seed``.
    vtk : bool
        Export ``vtk/`` when the run completes.
    time_limit_s : float, optional
        Wall seconds after which the run stops cleanly (status "partial").
    progress_interval_s : float
        Wall seconds between plain progress lines when stdout is not a terminal.
    terminal : bool, optional
        Force the progress display (default: whether stdout is a terminal).
    argv : list of str, optional
        The command line for provenance and the continue hint.
    on_check : callable, optional
        ``on_check(driver)`` after every wake of the batch driver (a stage end, a pour, a snapshot or
        a launch's worth of steps; a :class:`~calibrate.rigs.stages.BatchDriver`).

    Raises
    ------
    dem.runfolder.RunFolderError, calibrate.rigs.config.ConfigError
    """
    from dem.precision import PRECISION

    from . import rig_for_kind

    scene_path = Path(scene_path)
    out_dir = Path(out_dir)
    cfg = load_rig_scene(scene_path)
    changes = {k: v for k, v in (("coarse", coarse), ("seed", seed)) if v is not None}
    cfg = dataclasses.replace(cfg, **changes) if changes else cfg
    runfolder.check(out_dir, mode)
    h5 = out_dir / "snapshots.h5"
    if mode == "resume":
        folder = runfolder.prepare(out_dir, mode)
        previous = folder.read_result() or {}
        if previous.get("status") == "complete":
            log.info("%s: the run in %s is complete; nothing to resume", scene_path, folder.path)
            return dict(previous, already_complete=True)
        if not folder.scene_unchanged(scene_path):
            raise runfolder.RunFolderError(
                f"{folder.path} was run from another scene (or one changed since: provenance/scene/{scene_path.name} "
                "differs); resume it with that scene, or pass --overwrite to start again")
        if not h5.exists() or not list_snapshots(h5):
            raise runfolder.RunFolderError(f"{folder.path} holds no snapshot to resume from; pass --overwrite")
    rig = rig_for_kind(cfg.kind)
    batch = build_batch(rig, [scene_params(rig, cfg)], cfg, device)
    sim = batch.sim
    runs = batch.world_runs()
    stored = None
    if mode == "resume":
        restore(sim, h5)
        attrs = snapshot_attrs(h5)
        if PROGRESS_ATTR not in attrs:
            raise runfolder.RunFolderError(f"{h5}'s last snapshot holds no stage progress; pass --overwrite")
        stored = json.loads(attrs[PROGRESS_ATTR])
    else:
        folder = runfolder.prepare(out_dir, mode)
    argv = list(argv) if argv is not None else None
    progress = folder.open_log(_total_time(runs), loggers=("dem", "calibrate"), interval_s=progress_interval_s,
                               description=scene_path.name, terminal=terminal)
    options = dict(device=device, precision=PRECISION, dt=sim.dt, rig=rig.name, coarse=cfg.coarse, seed=cfg.seed,
                   params=batch.params[0].as_dict(), stages=dataclasses.asdict(cfg.stages),
                   output_interval=cfg.output_interval, time_limit_s=time_limit_s)
    includes = [Path(p) for p in {cfg.materials.source} if p and Path(p).exists()]
    folder.write_provenance(scene_path, includes, options, argv=argv)
    out = BatchOutput(out_dir, batch, single=True, writer=AppendingWriter(h5, sim) if stored else None)
    t0 = time.perf_counter()

    def doc(status, **extra):
        d = dict(status=status, scene=str(scene_path), rig=rig.name, device=device, dt=sim.dt, steps=sim.state.step,
                 time=sim.state.time, wall_s=time.perf_counter() - t0, files=dict(snapshots=str(h5),
                 log=str(folder.file(runfolder.LOG_NAME))), **extra)
        if status != "complete":
            d["continue_with"] = runfolder.continue_hint(argv)
        return d

    with runfolder.StopControl(time_limit_s) as stop:
        def checked(d):
            progress.update(sim.state.time, sim.state.step, lambda: progress_figures(sim))
            if on_check is not None:
                on_check(d)

        driver = BatchDriver(sim, runs, out.writer, cfg.output_interval, progress=checked,
                             stop=lambda: stop.reason is not None)
        try:
            if stored is None:
                folder.write_result(doc("running"))  # what a killed run leaves behind
                driver.start()
            else:
                driver.load(stored)
            progress.start(sim.state.time)
            driver.run()
            if not driver.interrupted:
                driver.write()
        except BaseException as e:
            out.close()
            progress.close()
            if isinstance(e, Exception):
                folder.write_result(doc("failed", error=f"{type(e).__name__}: {e}"))
            folder.close_log()
            raise
        out.close()
        reason = stop.reason
    try:
        progress.close(sim.state.time, sim.state.step, lambda: progress_figures(sim))
        if driver.interrupted:
            d = folder.write_result(doc("partial", stopped_by=reason))
            folder.record(logging.WARNING, f"run stopped ({reason}) at step {sim.state.step} (t = {sim.state.time:.6g} "
                          f"s); snapshot with the stage progress in {h5}; continue with: {d['continue_with']}")
            return d
        res = results_of(batch, runs, time.perf_counter() - t0)[0]
        world_doc = out.write_worlds([res])[0]
        world_doc["kpi_status"] = world_doc.pop("status")
        d = dict(doc("complete"), **{k: v for k, v in world_doc.items() if k not in ("steps",)})
        d["files"] = dict(doc("complete")["files"], **world_doc["files"])
        if vtk:
            d["files"]["vtk"] = _export_vtk(h5, out_dir, sim, d)
        folder.write_result(d)
        log.info("rig run complete at step %d (t = %.6g s): %s", sim.state.step, sim.state.time, res.kpis)
        return d
    finally:
        folder.close_log()


def _export_vtk(h5, out_dir, sim, d):
    try:
        from dem.vtk_export import export_file

        paths = export_file(h5, out_dir / "vtk", sim.model.wall_specs)
        return f"{out_dir / 'vtk'} ({len(paths)} files)"
    except (RuntimeError, TypeError, ValueError) as e:
        d.setdefault("warnings", []).append(f"vtk export skipped: {e}")
        return None
