"""Command line.

``dem run SCENE.toml --device cpu|cuda:0 --out DIR`` runs a generic scene of
:mod:`dem.scene`; a rig scene (a file with a ``[rig]`` table) runs with ``calibrate rig``.
``dem render OUT [--step N] [--out PNG]`` draws a side view of saved output; ``dem info
OUT`` lists what a run folder holds.

A generic run (:mod:`dem.scenerun`) refuses a folder that holds a previous run unless
``--overwrite`` (start clean) or ``--resume`` (continue from the last snapshot); it
writes ``run.log``, ``provenance/`` and ``result.json``, and stops cleanly on SIGINT,
SIGTERM or ``--time-limit`` with a partial result.
"""

import json
import logging
import sys
import tomllib
from pathlib import Path

import click


def _version() -> str:
    from .runfolder import git_revision, package_version

    rev = git_revision()
    return package_version() + (f" (git {rev})" if rev else "")


def _print_version(ctx, _param, value):
    """``--version``: the installed version and the checkout's revision; "unknown" when run
    from a source tree that was not installed (click's own option raises there)."""
    if value and not ctx.resilient_parsing:
        click.echo(f"segcal dem {_version()}")
        ctx.exit()


@click.group()
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
              help="Show the version and exit.")
@click.option("-v", "--verbose", is_flag=True, help="Log progress details.")
def main(verbose):
    """segcal DEM engine."""
    level = logging.INFO if verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for h in logging.getLogger().handlers:  # a run sets the dem logger to INFO for run.log: keep stderr at `level`
        if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler):
            h.setLevel(level)


def _device(value: str) -> str:
    from .devices import check_device

    try:
        return check_device(value)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--device") from None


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
              show_default=True, help="Output folder (snapshots.h5, vtk/, run.log, result.json, provenance/)")
@click.option("--vtk/--no-vtk", default=True, show_default=True, help="Also export VTK files for ParaView")
@click.option("--overwrite", is_flag=True, help="Start clean in an output folder that holds a previous run (its files "
              "are removed)")
@click.option("--resume", is_flag=True, help="Continue the run in the output folder from its last snapshot")
@click.option("--time-limit", type=click.FloatRange(min=0), default=None,
              help="Wall seconds after which the run stops cleanly (snapshot, partial result; continue with --resume)")
@click.option("--strict", is_flag=True, help="Bodies lost from the domain beyond the allowed share are an error")
@click.option("--max-removed", type=click.FloatRange(0, 1), default=None,
              help="Share of a world's bodies that may leave the domain (default: simulation.max_removed_fraction, "
                   "else 0.01)")
@click.option("--separate-overlaps", is_flag=True, help="Move bodies inserted deep into each other apart before the run")
@click.option("--contacts", is_flag=True, help="Also write the contact network (normal force, overlap) as VTK lines")
@click.option("--progress-interval", type=click.FloatRange(min=0), default=5.0, show_default=True,
              help="Wall seconds between progress lines (in run.log; on stdout when it is not a terminal)")
def run(scene, device, out_dir, vtk, overwrite, resume, time_limit, strict, max_removed,
        separate_overlaps, contacts, progress_interval):
    """Run SCENE (a TOML scene file) and write HDF5 snapshots and VTK files."""
    if _is_rig_scene(scene):
        raise click.ClickException(f"{scene} is a rig scene (it has a [rig] table): run it with "
                                   f"`calibrate rig {scene} --device {device} --out {out_dir}`")
    device = _device(device)
    if overwrite and resume:
        raise click.UsageError("--overwrite and --resume exclude each other: start clean or continue, not both")
    _run_generic(scene, device, out_dir, vtk, mode="overwrite" if overwrite else "resume" if resume else "new",
                 time_limit=time_limit, strict=strict, max_removed=max_removed, separate=separate_overlaps,
                 contacts=contacts, progress_interval=progress_interval)


def _command_line() -> list[str]:
    """The current command as ``dem <command> ARGS --option value ...`` (flags only where
    set): what provenance records and what a resume repeats."""
    ctx = click.get_current_context()
    out = ["dem", ctx.info_name]
    for p in ctx.command.params:
        v = ctx.params.get(p.name)
        if isinstance(p, click.Argument):
            out.append(str(v))
        elif p.is_flag:
            if v != p.get_default(ctx):
                out.append(max(p.opts, key=len) if v or not p.secondary_opts else p.secondary_opts[0])
        elif v is not None:
            out += [max(p.opts, key=len), str(v)]
    return out


def _scene_message(scene: Path, e: Exception) -> str:
    """The error's message with the scene file named once."""
    msg = str(e)
    return msg if str(scene) in msg else f"{scene}: {msg}"


def _run_generic(scene, device, out_dir, vtk, *, mode, time_limit, strict, max_removed, separate, contacts,
                 progress_interval):
    from .overlaps import DeepOverlapError
    from .runfolder import RunFolderError
    from .scene import SceneError
    from .scenerun import run_scene
    from .solver import NonFiniteStateError
    from .stability import LostParticlesError, UnstableRunError

    try:
        res = run_scene(scene, device, out_dir, mode=mode, vtk=vtk, contacts=contacts, time_limit_s=time_limit,
                        strict=strict, separate=separate, max_removed_fraction=max_removed,
                        progress_interval_s=progress_interval, argv=_command_line())
    except RunFolderError as e:
        raise click.ClickException(str(e)) from None
    except (SceneError, DeepOverlapError, ValueError) as e:
        raise click.ClickException(_scene_message(scene, e)) from None
    except (UnstableRunError, LostParticlesError, NonFiniteStateError) as e:
        raise click.ClickException(f"run stopped: {e}; snapshots up to the last output are in "
                                   f"{out_dir / 'snapshots.h5'}, the log in {out_dir / 'run.log'}") from None
    if res.get("already_complete"):
        click.echo(f"{out_dir}: the run is complete (step {res['steps']}, t = {res['time']:.6g} s); nothing to resume")
        return
    removed = res["removed"]
    click.echo(f"{scene.name}: {res['steps']} steps of {res['dt']:.3g} s ({res['time']:.4g} s simulated) in "
               f"{res['wall_s']:.1f} s; {res['n_bodies']} bodies in {res['n_worlds']} world(s); removed (left the "
               f"domain): {sum(removed)} {removed if res['n_worlds'] > 1 else ''}".rstrip())
    for w in res["warnings"]:
        click.echo(f"warning: {w}", err=True)
    click.echo(f"snapshots: {res['files']['snapshots']}")
    if res["files"].get("vtk"):
        click.echo(f"vtk: {res['files']['vtk']['folder']} ({res['files']['vtk']['count']} files)")
    if res["status"] == "partial":
        click.echo(f"stopped ({res['stopped_by']}) at step {res['steps']} of {res['total_steps']}; the last snapshot "
                   f"holds the restart data. Continue with: {res['continue_with']}")
        sys.exit(3)


@main.command()
@click.argument("output", type=click.Path(exists=True, file_okay=False, path_type=Path))
def info(output):
    """List what a run folder holds: snapshots (steps, times), result, provenance, files."""
    from .runfolder import PROVENANCE_DIR, RESULT_NAME
    from .snapshots import snapshot_times

    entries = sorted(output.iterdir())
    if not entries:
        raise click.ClickException(f"{output} is empty: it holds no run")
    h5 = output / "snapshots.h5"
    click.echo(f"{output}:")
    res_path = output / RESULT_NAME
    if res_path.exists():
        res = json.loads(res_path.read_text())
        line = f"result: {res.get('status', 'written (no status field)')}"
        if isinstance(res.get("steps"), int) and "total_steps" in res:
            line += f", step {res['steps']} of {res['total_steps']}"
        if isinstance(res.get("time"), (int, float)):
            line += f", t = {res['time']:.6g} s"
        if res.get("stopped_by"):
            line += f", stopped by {res['stopped_by']}"
        if res.get("error"):
            line += f"; error: {res['error']}"
        click.echo(line)
        if res.get("continue_with"):
            click.echo(f"continue with: {res['continue_with']}")
        for w in res.get("warnings", []):
            click.echo(f"warning: {w}")
    prov = output / PROVENANCE_DIR / "provenance.json"
    if prov.exists():
        p = json.loads(prov.read_text())
        click.echo(f"provenance: segcal {p.get('version')}, git {p.get('git_revision') or 'n/a'}, started "
                   f"{p.get('started')}; command: {p.get('command')}")
        for k in p.get("resumes", []):
            click.echo(f"  resumed {k['time']}: {k['command']}")
    if h5.exists():
        try:
            times = snapshot_times(h5)
        except ValueError as e:
            raise click.ClickException(str(e)) from None
        click.echo(f"snapshots: {len(times)} in {h5.name}" + (":" if times else ""))
        for step, t, restart in times:
            click.echo(f"  step {step:>10d}  t = {t:.6g} s{'  (restart data)' if restart else ''}")
    click.echo("files:")
    for e in entries:
        if e.is_dir():
            files = [f for f in e.rglob("*") if f.is_file()]
            click.echo(f"  {e.name}/  {len(files)} files, {_size(sum(f.stat().st_size for f in files))}")
        else:
            click.echo(f"  {e.name}  {_size(e.stat().st_size)}")


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n} B"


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
