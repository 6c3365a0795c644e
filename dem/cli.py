"""Command line: ``dem run SCENE.toml --device cpu|cuda:0 --out DIR``."""

import logging
import math
import sys
import time
from pathlib import Path

import click


@click.group()
@click.option("-v", "--verbose", is_flag=True, help="Log progress details.")
def main(verbose):
    """segcal DEM engine."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def _device(value: str) -> str:
    import warp as wp

    wp.config.quiet = True
    wp.init()
    allowed = ["cpu"] + [d.alias for d in wp.get_cuda_devices()]
    if value not in allowed:
        raise click.BadParameter(f"{value!r} is not available here; choose one of {allowed}", param_hint="--device")
    return value


@main.command()
@click.argument("scene", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda:N")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("out"),
              show_default=True, help="Output folder (snapshots.h5, vtk/)")
@click.option("--vtk/--no-vtk", default=True, show_default=True, help="Also export VTK files for ParaView")
def run(scene, device, out_dir, vtk):
    """Run SCENE (a TOML scene file) and write HDF5 snapshots and VTK files."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from .scene import SceneError, load_scene
    from .simulation import Simulation
    from .snapshots import SnapshotWriter
    from .solver import NonFiniteStateError

    device = _device(device)
    try:
        sc = load_scene(scene)
        model, state = sc.build(device)
        sim = Simulation(model, state, sc.options)
    except (SceneError, ValueError) as e:
        raise click.ClickException(f"{scene}: {e}") from None
    out_dir.mkdir(parents=True, exist_ok=True)
    h5 = out_dir / "snapshots.h5"
    steps_total = max(1, round(sc.duration / sim.dt))
    every = max(1, round(sc.output_interval / sim.dt))
    t0 = time.perf_counter()
    failed = None
    with SnapshotWriter(h5, sim) as writer, Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
        TimeRemainingColumn(), transient=not sys.stderr.isatty(),
    ) as bar:
        task = bar.add_task(scene.name, total=steps_total)
        writer.write()
        done = 0
        try:
            while done < steps_total:
                n = min(every - (done % every), steps_total - done)
                sim.advance(n)
                done += n
                bar.update(task, completed=done)
                if done % every == 0 or done == steps_total:
                    writer.write()
        except NonFiniteStateError as e:
            failed = str(e)
    wall = time.perf_counter() - t0
    removed = sim.state.removed_counts()
    click.echo(f"{scene.name}: {done} steps of {sim.dt:.3g} s ({done * sim.dt:.4g} s simulated) in {wall:.1f} s; "
               f"{model.n_bodies} bodies in {model.n_worlds} world(s); removed (left the domain): {int(removed.sum())}"
               f" {removed.tolist() if model.n_worlds > 1 else ''}".rstrip())
    click.echo(f"snapshots: {h5}")
    if vtk:
        try:
            from .vtk_export import export_file

            paths = export_file(h5, out_dir / "vtk", model.wall_specs)
            click.echo(f"vtk: {out_dir / 'vtk'} ({len(paths)} files)")
        except RuntimeError as e:
            click.echo(f"vtk export skipped: {e}", err=True)
    if failed:
        raise click.ClickException(f"run stopped: {failed}; snapshots up to the last output are in {h5}")
