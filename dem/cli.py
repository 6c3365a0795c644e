"""Command line.

``dem run SCENE.toml --device cpu|cuda:0 --out DIR`` runs a scene: a generic scene of
:mod:`dem.scene`, or a rig scene (a file with a ``[rig]`` table, see ``assets/scenes/``),
which runs the paper's test through its stages and prints its KPIs.
``dem render OUT [--step N] [--out PNG]`` draws a screenshot of saved output and
``dem measure OUT [--step N]`` measures it again (AoR by image and positions, bulk
density, RSD), without re-simulating.
"""

import json
import logging
import math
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
@click.option("--coarse", type=float, default=None, help="Rig scenes: particle size factor (overrides [rig] coarse)")
@click.option("--seed", type=int, default=None, help="Rig scenes: random seed (overrides [rig] seed)")
def run(scene, device, out_dir, vtk, coarse, seed):
    """Run SCENE (a TOML scene file) and write HDF5 snapshots and VTK files."""
    device = _device(device)
    if _is_rig_scene(scene):
        _run_rig(scene, device, out_dir, vtk, coarse, seed)
        return
    if coarse is not None or seed is not None:
        raise click.UsageError("--coarse and --seed apply to rig scenes (files with a [rig] table) only")
    _run_generic(scene, device, out_dir, vtk)


def _progress_bar():
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                    TimeElapsedColumn(), transient=not sys.stderr.isatty())


def _run_rig(scene, device, out_dir, vtk, coarse, seed):
    import dataclasses

    from .rigs.config import ConfigError, load_rig_scene
    from .rigs.run import run_rig
    from .solver import NonFiniteStateError

    try:
        cfg = load_rig_scene(scene)
        changes = {k: v for k, v in (("coarse", coarse), ("seed", seed)) if v is not None}
        if changes:
            cfg = dataclasses.replace(cfg, **changes)
    except (ConfigError, ValueError) as e:
        raise click.ClickException(f"{scene}: {e}") from None
    with _progress_bar() as bar:
        task = bar.add_task(scene.name, total=1.0, info="")
        state = {"stage": None}

        def progress(stage, t, cap):
            if stage != state["stage"]:
                state["stage"] = stage
            bar.update(task, description=f"{scene.name}: {stage}", completed=min(1.0, t / cap) if cap > 0 else 0,
                       info=f"{t:.2f} / {cap:.2f} s")

        try:
            res = run_rig(cfg, device, out_dir=out_dir, progress=progress)
        except NonFiniteStateError as e:
            raise click.ClickException(f"run stopped: {e}") from None
        except ValueError as e:
            raise click.ClickException(f"{scene}: {e}") from None
    res.pop("image", None)
    walls = res.pop("walls", None)
    _echo_result(scene.name, res)
    if vtk and res.get("files", {}).get("snapshots"):
        try:
            from .vtk_export import export_file

            paths = export_file(res["files"]["snapshots"], out_dir / "vtk", walls)
            click.echo(f"vtk: {out_dir / 'vtk'} ({len(paths)} files)")
        except (RuntimeError, TypeError, ValueError) as e:
            click.echo(f"vtk export skipped: {e}", err=True)


def _fmt(v, spec=".2f"):
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _echo_result(name, res):
    mb = res["mass_balance"]
    stages = ", ".join(f"{s['name']} {s['t_end'] - s['t_start']:.2f} s ({s['ended']})" for s in res["stages"])
    click.echo(f"{name}: {res['rig']} {res['material']} at coarse x{res['coarse']:g}, seed {res['seed']}, "
               f"{res['n_bodies']} bodies, dt {res['dt']:.3g} s, {res['sim_time']:.3f} s simulated in {res['wall_s']:.1f} s "
               f"on {res['device']}")
    click.echo(f"stages: {stages}")
    click.echo(f"mass balance: inserted {mb['inserted']} ({mb['inserted_mass']:.3f} kg) = inside {mb['inside']} "
               f"({mb['inside_mass']:.3f} kg) + removed {mb['removed']} ({mb['removed_mass']:.3f} kg) + struck "
               f"{mb['struck']} ({mb['struck_mass']:.3f} kg): {'ok' if mb['balanced'] else 'MISMATCH'}")
    _echo_kpis(res["kpis"])
    for k, v in res.get("files", {}).items():
        if v:
            click.echo(f"{k}: {v}")


def _echo_kpis(k):
    if "bulk_density" in k:
        click.echo(f"bulk density: {_fmt(k['bulk_density'], '.1f')} kg/m3")
    if "aor_image" in k:
        im, po = k["aor_image"], k.get("aor_positions", {})
        line = f"AoR: image {_fmt(im.get('aor_deg'))} deg, positions {_fmt(po.get('aor_deg'))} deg"
        if im.get("aor_left_deg") is not None:
            line += (f" (left/right: image {_fmt(im.get('aor_left_deg'))}/{_fmt(im.get('aor_right_deg'))}, "
                     f"positions {_fmt(po.get('aor_left_deg'))}/{_fmt(po.get('aor_right_deg'))})")
        if "error" in im:
            line += f"; image: {im['error']}"
        click.echo(line)
    if "rsd" in k:
        r = k["rsd"]
        click.echo(f"RSD: pellet {_fmt(r.get('rsd_pellet'), '.3f')}, sinter {_fmt(r.get('rsd_sinter'), '.3f')}"
                   + (f" ({r['error']})" if "error" in r else f", {r.get('tiles_kept')} tiles"))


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
    from .rigs.common import read_rig_metadata
    from .snapshots import read_snapshot

    h5 = _h5_of(path)
    try:
        snap = read_snapshot(h5, step)
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    try:
        meta = read_rig_metadata(h5)
    except (ValueError, KeyError):
        meta = None
    return h5, snap, meta


def _camera(snap, meta, mm_per_px):
    from .render import Camera
    from .rigs.kpis import camera_from_dict

    if meta is not None:
        return camera_from_dict(meta["camera"], mm_per_px)
    act = snap["body_active"][snap["sphere_body"]] != 0
    x, r = snap["sphere_x"][act], snap["sphere_radius"][act]
    if len(x) == 0:
        raise click.ClickException("the snapshot has no active particle to frame")
    lo, hi = (x - r[:, None]).min(0), (x + r[:, None]).max(0)
    return Camera.fit_box(lo, hi, view=(0, 1, 0), up=(0, 0, 1), mm_per_px=mm_per_px or 1.0, margin=0.01)


@main.command()
@click.argument("output", type=click.Path(exists=True, path_type=Path))
@click.option("--step", type=int, default=None, help="Snapshot step (default: the last)")
@click.option("--out", "png", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG to write (default: OUTPUT/render_<step>.png)")
@click.option("--mm-per-px", type=float, default=None, help="Scale (default: the run's camera)")
@click.option("--device", default="cpu", show_default=True)
def render(output, step, png, mm_per_px, device):
    """Render a screenshot of saved output (a run's folder or its snapshots.h5)."""
    from .render import render_snapshot, write_png

    device = _device(device)
    h5, snap, meta = _load_saved(output, step)
    cam = _camera(snap, meta, mm_per_px)
    image = render_snapshot(snap, cam, device=device)
    png = png or h5.parent / f"render_{snap['step']:08d}.png"
    write_png(png, image)
    click.echo(f"{png}: step {snap['step']} (t = {snap['time']:.4f} s), {image.shape[1]} x {image.shape[0]} px at "
               f"{cam.mm_per_px:g} mm/px")


@main.command()
@click.argument("output", type=click.Path(exists=True, path_type=Path))
@click.option("--step", type=int, default=None, help="Snapshot step (default: the last)")
@click.option("--mm-per-px", type=float, default=None, help="Render scale (default: the run's camera)")
@click.option("--device", default="cpu", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the KPIs as JSON")
def measure(output, step, mm_per_px, device, as_json):
    """Measure the KPIs of saved rig output again: re-render the snapshot, AoR by imaging
    and from positions, bulk density, RSD."""
    from types import SimpleNamespace

    import numpy as np

    from .render import render_snapshot
    from .rigs.common import tidy
    from .rigs.kpis import active_spheres
    from .rigs.run import measure_kpis

    device = _device(device)
    h5, snap, meta = _load_saved(output, step)
    if meta is None:
        raise click.ClickException(f"{h5} was not written by a rig run (no /rig metadata); nothing to measure")
    cam = _camera(snap, meta, mm_per_px)
    info = dict(meta["info"])
    if meta["rig"] == "bulk_density":
        x = snap["body_x"]
        act = snap["body_active"] != 0
        kept = act & (x[:, 2] < info["height"]) & (np.hypot(x[:, 0], x[:, 1]) < info["radius"])
        info["bulk_density"] = float(snap["body_mass"][kept].sum()) / info["container_volume"]
    image = render_snapshot(snap, cam, device=device)
    geometry = SimpleNamespace(**meta["geometry"]) if meta.get("geometry") else None
    k = tidy(measure_kpis(meta["rig"], info, image, cam, tuple(meta["s_range"]), meta["aor_kind"],
                          active_spheres(None, snap), geometry))
    if as_json:
        click.echo(json.dumps(dict(step=snap["step"], time=snap["time"], kpis=k)))
        return
    click.echo(f"{h5}: {meta['rig']} step {snap['step']} (t = {snap['time']:.4f} s)")
    _echo_kpis(k)
