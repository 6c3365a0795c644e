"""Running a generic scene file into a run folder: what ``dem run SCENE`` does.

:func:`run_scene` loads and builds the scene, refuses deep initial overlaps (or moves
the bodies apart), prepares the output folder (:mod:`dem.runfolder`: new, overwrite or
resume), keeps provenance and ``run.log``, and advances in chunks of at most
:data:`CHECK_STEPS` steps, ending each at the scene's output times. After every chunk it
checks the speed bound (:class:`dem.stability.SpeedGuard`), the share of bodies lost
from the domain and whether a stop was asked (SIGINT, SIGTERM, a time limit). A stop
writes a snapshot with restart data and ``result.json`` with ``status = "partial"``;
``resume=True`` restores the last snapshot and ends with the same state as an
uninterrupted run.

``result.json`` holds: status ("running" until the run ends, then "complete", "partial" or
"failed"; a run killed outright stays "running" and resumes from its last snapshot), scene, device, dt,
steps, time, duration, n_bodies, n_worlds, removed and removed_fraction per world,
warnings, stopped_by, error, continue_with, wall_s, and the files written.
"""

import logging
import time
from pathlib import Path

import h5py
import numpy as np

from . import runfolder
from .snapshots import SnapshotWriter, list_snapshots, restore

log = logging.getLogger(__name__)

CHECK_STEPS = 200  # most steps between two checks (speed bound, lost bodies, stop request)
DEFAULT_MAX_REMOVED = 0.01  # share of a world's bodies that may leave its domain without a warning


class AppendingWriter(SnapshotWriter):
    """A :class:`SnapshotWriter` that continues an existing file (resume): the file's
    ``/model`` and earlier snapshots are kept, new ones are added (a step written again
    replaces its group). Restore the simulation from the file first
    (:func:`dem.snapshots.restore`), which checks that it is the same scene."""

    def __init__(self, path, sim, *, restart: bool = True):  # noqa: D107 - as SnapshotWriter
        self.sim = sim
        self.restart = restart
        self.path = str(path)
        self._f = h5py.File(self.path, "a")


def progress_figures(sim) -> tuple[float, float, int]:
    """(kinetic energy J, contacts per active particle, bodies removed) of ``sim`` now: the
    figures of a progress line (:meth:`dem.runfolder.Progress.update`)."""
    from .diagnostics import contact_counts, kinetic_energy

    st = sim.state
    n_active = max(int(st.active().sum()), 1)
    pp, pw = contact_counts(sim)
    return kinetic_energy(sim.model, st), (2 * pp + pw) / n_active, int(st.removed_counts().sum())


def output_steps(duration: float, interval: float, dt: float) -> list[int]:
    """Steps of the snapshots: the step nearest k * interval for k = 1 ... and the last."""
    total = max(1, round(duration / dt))
    n_out = int(duration / interval + 1e-9)
    return sorted({min(total, round(k * interval / dt)) for k in range(1, n_out + 1)} | {total})


def run_scene(scene_path, device: str, out_dir, *, mode: str = "new", vtk: bool = True, contacts: bool = False,
              time_limit_s: float | None = None, strict: bool = False, separate: bool = False,
              max_removed_fraction: float | None = None, progress_interval_s: float = 5.0,
              terminal: bool | None = None, argv=None, on_chunk=None) -> dict:
    """Run a scene file into ``out_dir``; returns the result (also in ``result.json``).

    Parameters
    ----------
    scene_path : Path
    device : str
    out_dir : Path
    mode : {"new", "overwrite", "resume"}
        See :func:`dem.runfolder.prepare`.
    vtk : bool
        Export VTK files (``vtk/``) when the run completes.
    contacts : bool
        Also write the contact network at every output (``vtk/contacts_NNNNNNNN.vtp``).
    time_limit_s : float, optional
        Wall seconds after which the run stops cleanly (partial result).
    strict : bool
        Bodies lost beyond ``max_removed_fraction`` are an error instead of a warning.
    separate : bool
        Move deeply overlapping bodies apart before the run instead of refusing it.
    max_removed_fraction : float, optional
        Share of a world's bodies that may leave the domain (default: the scene's
        ``simulation.max_removed_fraction``, else 1 %).
    progress_interval_s : float
        Wall seconds between plain progress lines when stdout is not a terminal.
    terminal : bool, optional
        Force the progress display (default: whether stdout is a terminal).
    argv : list of str, optional
        The command line for provenance and the continue hint (default ``sys.argv``).
    on_chunk : callable, optional
        ``on_chunk(sim)`` after every chunk (after the checks).

    Raises
    ------
    dem.runfolder.RunFolderError, dem.scene.SceneError, dem.overlaps.DeepOverlapError,
    dem.stability.UnstableRunError, dem.stability.LostParticlesError, dem.solver.NonFiniteStateError
    """
    from .overlaps import DEFAULT_FRACTION, DeepOverlapError, find_deep_overlaps, separate_overlaps
    from .precision import PRECISION
    from .scene import load_scene
    from .simulation import Simulation
    from .solver import NonFiniteStateError
    from .stability import LostParticlesError, SpeedGuard, UnstableRunError, removed_fraction

    scene_path = Path(scene_path)
    sc = load_scene(scene_path)
    runfolder.check(out_dir, mode)
    folder = runfolder.prepare(out_dir, mode) if mode == "resume" else None
    if mode == "resume":
        previous = folder.read_result() or {}
        if previous.get("status") == "complete":
            log.info("%s: the run in %s is complete; nothing to resume", scene_path, folder.path)
            return dict(previous, already_complete=True)
        if not folder.scene_unchanged(scene_path):
            raise runfolder.RunFolderError(
                f"{folder.path} was run from another scene (or one changed since: provenance/scene/{scene_path.name} "
                f"differs); resume it with that scene, or pass --overwrite to start again")
    model, state = sc.build(device)
    sim = Simulation(model, state, sc.options)
    h5 = Path(out_dir) / "snapshots.h5"
    guard = SpeedGuard(model, state, sim.dt)
    limit = max_removed_fraction if max_removed_fraction is not None else (
        sc.max_removed_fraction if sc.max_removed_fraction is not None else DEFAULT_MAX_REMOVED)
    warnings = []
    moved = 0
    if mode == "resume":
        if not h5.exists() or not list_snapshots(h5):
            raise runfolder.RunFolderError(f"{folder.path} holds no snapshot to resume from; pass --overwrite")
        restore(sim, h5)
    else:
        ov = find_deep_overlaps(sim, DEFAULT_FRACTION)
        guard.initial_overlap = ov.worst
        if ov and separate:
            moved = separate_overlaps(sim, DEFAULT_FRACTION)
            ov = find_deep_overlaps(sim, DEFAULT_FRACTION)
        if ov:
            hint = "" if separate else " (or pass --separate-overlaps to move them apart before the run)"
            raise DeepOverlapError(f"{scene_path}: deep overlaps at insertion: {ov.message(model, DEFAULT_FRACTION)}; "
                                   f"insert the particles apart{hint}")
        folder = runfolder.prepare(out_dir, mode)  # only now: a refused scene leaves an old run in place
    argv = list(argv) if argv is not None else None
    progress = folder.open_log(sc.duration, interval_s=progress_interval_s, description=scene_path.name,
                               terminal=terminal)
    options = dict(device=device, precision=PRECISION, dt=sim.dt, rayleigh_time=model.rayleigh_time() if model.n_spheres
                   else None, seed=sc.seed, world_seeds="one generator seeded with seed fills the worlds in order",
                   worlds=model.n_worlds, duration=sc.duration, output_interval=sc.output_interval,
                   solver=sc.options.__dict__, strict=strict, max_removed_fraction=limit, separate_overlaps=separate,
                   contacts=contacts, time_limit_s=time_limit_s)
    folder.write_provenance(scene_path, sc.included_files(), options, argv=argv)
    if moved:
        warnings.append(f"{moved} bodies were moved apart before the run (deep overlaps at insertion)")
        log.warning(warnings[-1])
    steps = output_steps(sc.duration, sc.output_interval, sim.dt)
    total = steps[-1]
    t0 = time.perf_counter()
    stopped = error = None
    warned = np.zeros(model.n_worlds, bool)
    contact_files = []
    writer_cls = AppendingWriter if folder.resuming else SnapshotWriter
    base = dict(scene=str(scene_path), device=device, dt=sim.dt, duration=sc.duration, n_bodies=model.n_bodies,
                n_worlds=model.n_worlds)

    def result(status):
        removed = sim.state.removed_counts()
        res = dict(base, status=status, steps=sim.state.step, total_steps=total, time=sim.state.time,
                   removed=removed.tolist(), removed_fraction=removed_fraction(model, sim.state).tolist(),
                   warnings=warnings, stopped_by=stopped, error=error, wall_s=time.perf_counter() - t0,
                   files=dict(snapshots=str(h5), log=str(folder.file(runfolder.LOG_NAME))))
        if status != "complete":
            res["continue_with"] = runfolder.continue_hint(argv)
        return res

    try:
        with writer_cls(h5, sim) as writer, runfolder.StopControl(time_limit_s) as stop:
            if not folder.resuming:
                writer.write()
                if contacts:
                    contact_files.append(_write_contacts(sim, folder))
            folder.write_result(result("running"))  # what a killed run (kill -9, power cut) leaves behind
            progress.start(sim.state.time)
            targets = [s for s in steps if s > sim.state.step]
            for target in targets:
                while sim.state.step < target:
                    sim.advance(min(CHECK_STEPS, target - sim.state.step))
                    guard.check(sim.state)
                    frac = removed_fraction(model, sim.state)
                    over = (frac > limit) & ~warned
                    if over.any():
                        warned |= over
                        w = int(np.nonzero(over)[0][0])
                        n_w = int(np.count_nonzero(model.host["body_world"] == w))
                        msg = (f"{int(sim.state.removed_counts()[w])} of the {n_w} bodies of world {w} "
                               f"({100 * frac[w]:.1f} %) "
                               f"left the domain by step {sim.state.step}, more than the allowed {100 * limit:g} % "
                               f"(simulation.max_removed_fraction)")
                        if strict:
                            raise LostParticlesError(msg + "; the run stops (--strict)")
                        warnings.append(msg)
                        log.warning(msg)
                    progress.update(sim.state.time, sim.state.step, lambda: progress_figures(sim))
                    if on_chunk is not None:
                        on_chunk(sim)
                    stopped = stop.reason
                    if stopped and sim.state.step < total:
                        break
                if stopped and sim.state.step < total:
                    writer.write()
                    break
                writer.write()
                if contacts:
                    contact_files.append(_write_contacts(sim, folder))
    except (UnstableRunError, LostParticlesError, NonFiniteStateError) as e:
        error = str(e)
        folder.record(logging.ERROR, f"run stopped: {e}")
        folder.write_result(result("failed"))
        progress.close()
        folder.close_log()
        raise
    except BaseException:  # KeyboardInterrupt (a second Ctrl-C) and the unforeseen: leave the log usable
        progress.close()
        folder.close_log()
        raise
    status = "partial" if sim.state.step < total else "complete"
    try:
        progress.close(sim.state.time, sim.state.step, lambda: progress_figures(sim))
        res = result(status)
        if status == "partial":
            folder.record(logging.WARNING, f"run stopped ({stopped}) at step {sim.state.step} of {total} (t = "
                          f"{sim.state.time:.6g} s); snapshot with restart data in {h5}; continue with: "
                          f"{res['continue_with']}")
        elif vtk:
            res["files"]["vtk"] = _export_vtk(h5, folder, model, contacts, sim.dt, warnings)
        folder.write_result(res)
        log.info("run %s at step %d (t = %.6g s) in %.1f s", status, sim.state.step, sim.state.time, res["wall_s"])
    finally:
        folder.close_log()
    return res


def _write_contacts(sim, folder) -> Path | None:
    from .contact_network import contact_network
    from .vtk_export import export_contacts

    try:
        return export_contacts(contact_network(sim), folder.file("vtk"), sim.state.step)
    except RuntimeError as e:  # no pyvista
        log.warning("contact network not written: %s", e)
        return None


def _export_vtk(h5, folder, model, contacts, dt, warnings):
    from .vtk_export import export_file, write_contacts_series

    try:
        paths = export_file(h5, folder.file("vtk"), model.wall_specs)
        if contacts:
            paths.append(write_contacts_series(folder.file("vtk"), dt))
        return dict(folder=str(folder.file("vtk")), count=len(paths))
    except (RuntimeError, TypeError, ValueError) as e:
        warnings.append(f"vtk export skipped: {e}")
        log.warning(warnings[-1])
        return None
