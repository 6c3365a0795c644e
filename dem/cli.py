"""Command line.

``dem run SCENE.toml --device cpu|cuda:0 --out DIR`` runs a generic scene of
:mod:`dem.scene`; a rig scene (a file with a ``[rig]`` table) runs with ``calibrate rig``.
``dem render OUT [--step N] [--out PNG]`` draws a screenshot of saved output.
"""

import logging
import sys
import time
import tomllib
from pathlib import Path

import click


@click.group()
@click.option("-v", "--verbose", is_flag=True, help="Log progress details.")
def main(verbose):
    """segcal DEM engine."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


def _device(value: str) -> str:
    import warp as wp

    from . import precision  # noqa: F401  (quiets Warp's banner before it initialises)

    wp.init()
    allowed = ["cpu"] + [d.alias for d in wp.get_cuda_devices()]
    if value not in allowed:
        raise click.BadParameter(f"{value!r} is not available here; choose one of {allowed}", param_hint="--device")
    return value


def _is_rig_scene(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return "rig" in tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return False  # the generic loader reports the error


@main.command()
@click.argument("scene", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda:N")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("out"),
              show_default=True, help="Output folder (snapshots.h5, vtk/; rigs: screenshot.png, result.json)")
@click.option("--vtk/--no-vtk", default=True, show_default=True, help="Also export VTK files for ParaView")
def run(scene, device, out_dir, vtk):
    """Run SCENE (a TOML scene file) and write HDF5 snapshots and VTK files."""
    if _is_rig_scene(scene):
        raise click.ClickException(f"{scene} is a rig scene (it has a [rig] table): run it with "
                                   f"`calibrate rig {scene} --device {device} --out {out_dir}`")
    device = _device(device)
    _run_generic(scene, device, out_dir, vtk)


def _run_generic(scene, device, out_dir, vtk):
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from .scene import SceneError, load_scene
    from .simulation import Simulation
    from .snapshots import SnapshotWriter
    from .solver import NonFiniteStateError

    try:
        sc = load_scene(scene)
        model, state = sc.build(device)
        sim = Simulation(model, state, sc.options)
    except (SceneError, ValueError) as e:
        raise click.ClickException(f"{scene}: {e}") from None
    out_dir.mkdir(parents=True, exist_ok=True)
    h5 = out_dir / "snapshots.h5"
    steps_total = max(1, round(sc.duration / sim.dt))
    # snapshot k at the step nearest k * output_interval, and one at the end
    n_out = int(sc.duration / sc.output_interval + 1e-9)
    out_steps = sorted({min(steps_total, round(k * sc.output_interval / sim.dt)) for k in range(1, n_out + 1)}
                       | {steps_total})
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
            for target in out_steps:
                sim.advance(target - done)
                done = target
                bar.update(task, completed=done)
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


# ---------------------------------------------------------------------- saved output
def _h5_of(path: Path) -> Path:
    h5 = path / "snapshots.h5" if path.is_dir() else path
    if not h5.exists():
        raise click.ClickException(f"{h5} does not exist (give a run's output folder or its snapshots.h5)")
    return h5


def _load_saved(path: Path, step):
    from .snapshots import read_snapshot

    h5 = _h5_of(path)
    try:
        return h5, read_snapshot(h5, step)
    except ValueError as e:
        raise click.ClickException(str(e)) from None


def _camera(snap, mm_per_px):
    """A side view (along +y) framing the active particles."""
    from .render import Camera

    act = snap["body_active"][snap["sphere_body"]] != 0
    x, r = snap["sphere_x"][act], snap["sphere_radius"][act]
    if len(x) == 0:
        raise click.ClickException("the snapshot has no active particle to frame")
    lo, hi = (x - r[:, None]).min(0), (x + r[:, None]).max(0)
    return Camera.fit_box(lo, hi, view=(0, 1, 0), up=(0, 0, 1), mm_per_px=mm_per_px or 1.0, margin=0.01)


def _write_png(path: Path, image):
    import cv2

    if path.suffix.lower() != ".png":
        raise click.ClickException(f"--out must name a .png file, got {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image[:, :, ::-1]):
        raise click.ClickException(f"could not write {path}")


@main.command()
@click.argument("output", type=click.Path(exists=True, path_type=Path))
@click.option("--step", type=int, default=None, help="Snapshot step (default: the last)")
@click.option("--out", "png", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG to write (default: OUTPUT/render_<step>.png)")
@click.option("--mm-per-px", type=float, default=None, help="Scale (default: 1 mm per pixel)")
@click.option("--device", default="cpu", show_default=True)
def render(output, step, png, mm_per_px, device):
    """Render a side view of saved output (a run's folder or its snapshots.h5), framing the
    particles; rig output is drawn through its own camera by ``calibrate render``."""
    from .render import render_snapshot

    device = _device(device)
    h5, snap = _load_saved(output, step)
    cam = _camera(snap, mm_per_px)
    image = render_snapshot(snap, cam, device=device)
    png = png or h5.parent / f"render_{snap['step']:08d}.png"
    _write_png(png, image)
    click.echo(f"{png}: step {snap['step']} (t = {snap['time']:.4f} s), {image.shape[1]} x {image.shape[0]} px at "
               f"{cam.mm_per_px:g} mm/px")
