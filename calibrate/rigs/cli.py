"""``calibrate rig SCENE``, ``calibrate render OUT`` and ``calibrate measure OUT``: one rig
scene run as a batch of one, and its saved output drawn and measured again."""

import json
import math
from pathlib import Path
from types import SimpleNamespace

import click

from .base import tidy


def register(group):
    """Add the rig commands to the ``calibrate`` click group."""
    for cmd in (rig, render, measure):
        group.add_command(cmd)


def _device(value: str) -> str:
    import warp as wp

    from dem import precision  # noqa: F401  (quiets Warp's banner before it initialises)

    wp.init()
    allowed = ["cpu"] + [d.alias for d in wp.get_cuda_devices()]
    if value not in allowed:
        raise click.BadParameter(f"{value!r} is not available here; choose one of {allowed}", param_hint="--device")
    return value


def _fmt(v, spec=".2f"):
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def echo_kpis(kpis: dict, measurement: dict | None = None):
    """The KPI lines of a rig result."""
    if "bulk_density" in kpis:
        click.echo(f"bulk density: {_fmt(kpis['bulk_density'], '.1f')} kg/m3")
    if "aor" in kpis or "aor_positions" in kpis:
        line = f"AoR: image {_fmt(kpis.get('aor'))} deg, positions {_fmt(kpis.get('aor_positions'))} deg"
        if "aor_left" in kpis:
            line += f" (flanks left/right {_fmt(kpis['aor_left'])}/{_fmt(kpis['aor_right'])} deg)"
        click.echo(line)
    if "rsd_pellet" in kpis:
        click.echo(f"RSD: pellet {_fmt(kpis['rsd_pellet'], '.3f')}, sinter {_fmt(kpis['rsd_sinter'], '.3f')}")
    for k, v in ((measurement or {}).get("errors") or {}).items():
        click.echo(f"{k}: not measured ({v})")


@click.command()
@click.argument("scene", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda:N")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("out"),
              show_default=True, help="Output folder (snapshots.h5, screenshot.png, result.json, run.log, provenance/, vtk/)")
@click.option("--vtk/--no-vtk", default=True, show_default=True, help="Also export VTK files for ParaView")
@click.option("--coarse", type=float, default=None, help="Particle size factor (overrides [rig] coarse)")
@click.option("--seed", type=int, default=None, help="Insertion seed (overrides [rig] seed)")
@click.option("--overwrite", is_flag=True, help="Start clean in an output folder that holds a previous run (its files "
              "are removed)")
@click.option("--resume", is_flag=True, help="Continue the run in the output folder from its last snapshot")
@click.option("--time-limit", type=click.FloatRange(min=0), default=None,
              help="Wall seconds after which the run stops cleanly (snapshot, partial result; continue with --resume)")
@click.option("--progress-interval", type=click.FloatRange(min=0), default=5.0, show_default=True,
              help="Wall seconds between progress lines (in run.log; on stdout when it is not a terminal)")
def rig(scene, device, out_dir, vtk, coarse, seed, overwrite, resume, time_limit, progress_interval):
    """Run a rig SCENE (a TOML file with a [rig] table) through its stages and print its KPIs."""
    from dem.runfolder import RunFolderError
    from dem.solver import NonFiniteStateError

    from .config import ConfigError
    from .rundir import run_rig_folder

    if overwrite and resume:
        raise click.UsageError("--overwrite and --resume exclude each other: start clean or continue, not both")
    device = _device(device)
    ctx = click.get_current_context()
    argv = ["calibrate", "rig", str(scene)] + [a for k, v in ctx.params.items() if k != "scene" and v not in (None, False)
                                               and not (k == "vtk" and v) and not (k == "progress_interval" and v == 5.0)
                                               for a in _option(k, v)]
    try:
        d = run_rig_folder(scene, device=device, out_dir=out_dir,
                           mode="overwrite" if overwrite else "resume" if resume else "new", coarse=coarse, seed=seed,
                           vtk=vtk, time_limit_s=time_limit, progress_interval_s=progress_interval, argv=argv)
    except (RunFolderError, ConfigError) as e:
        raise click.ClickException(str(e)) from None
    except NonFiniteStateError as e:
        raise click.ClickException(f"run stopped: {e}") from None
    if d.get("already_complete"):
        click.echo(f"{out_dir}: the run is complete; nothing to resume")
        return
    if d["status"] == "partial":
        click.echo(f"stopped ({d['stopped_by']}) at step {d['steps']} (t = {d['time']:.4f} s); continue with: "
                   f"{d['continue_with']}")
        ctx.exit(3)
    mb = d["mass_balance"]
    stages = ", ".join(f"{s['name']} {s['t_end'] - s['t_start']:.2f} s ({s['ended']})" for s in d["stages"])
    click.echo(f"{scene.name}: {d['rig']} at coarse x{d['coarse']:g}, seed {d['params']['seed']}, "
               f"{mb['inserted']} particles, dt {d['dt']:.3g} s, {d['time']:.3f} s simulated in {d['wall_s']:.1f} s "
               f"on {device}")
    click.echo(f"stages: {stages}")
    click.echo(f"mass balance: inserted {mb['inserted']} ({mb['inserted_mass']:.3f} kg) = inside {mb['inside']} "
               f"({mb['inside_mass']:.3f} kg) + removed {mb['removed']} ({mb['removed_mass']:.3f} kg) + struck "
               f"{mb['struck']} ({mb['struck_mass']:.3f} kg): {'ok' if mb['balanced'] else 'MISMATCH'}")
    echo_kpis(d["kpis"], d.get("measurement"))
    click.echo(f"status: {d['kpi_status']}" + (f" ({d['error']})" if d.get("error") else ""))
    for w in d.get("warnings", []):
        click.echo(f"warning: {w}", err=True)
    for k, v in d.get("files", {}).items():
        if v:
            click.echo(f"{k}: {v}")
    if d["kpi_status"] == "failed":
        raise click.ClickException(f"the run failed: {d['error']}")


def _option(name: str, value) -> list:
    flag = "--" + name.replace("_", "-")
    if name == "vtk":
        return ["--no-vtk"]
    if name == "out_dir":
        return ["--out", str(value)]
    return [flag] if value is True else [flag, str(value)]


def _saved(output: Path, step, world: int):
    from dem.snapshots import read_snapshot

    from .output import read_rig_metadata

    h5 = output / "snapshots.h5" if output.is_dir() else output
    if not h5.exists():
        raise click.ClickException(f"{h5} does not exist (give a rig run's output folder or its snapshots.h5)")
    try:
        snap = read_snapshot(h5, step)
        results = read_rig_metadata(h5)
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    if not 0 <= world < len(results):
        raise click.ClickException(f"--world {world} is not a world of {h5}; it holds worlds 0..{len(results) - 1}")
    return h5, snap, results[world]


@click.command()
@click.argument("output", type=click.Path(exists=True, path_type=Path))
@click.option("--step", type=int, default=None, help="Snapshot step (default: the last)")
@click.option("--world", type=int, default=0, show_default=True, help="World of a batch")
@click.option("--out", "png", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG to write (default: OUTPUT/render_<step>.png)")
@click.option("--mm-per-px", type=float, default=None, help="Scale (default: the run's camera)")
@click.option("--device", default="cpu", show_default=True)
def render(output, step, world, png, mm_per_px, device):
    """Render the screenshot of saved rig output (a run's folder or its snapshots.h5)."""
    from dem.render import render_snapshot
    from imaging import write_image

    from .kpis import camera_from_dict

    device = _device(device)
    h5, snap, meta = _saved(output, step, world)
    cam = camera_from_dict(meta["camera"], mm_per_px)
    image = render_snapshot(snap, cam, device=device, world=world)
    png = png or h5.parent / f"render_{snap['step']:08d}.png"
    write_image(png, image)
    click.echo(f"{png}: step {snap['step']} (t = {snap['time']:.4f} s), {image.shape[1]} x {image.shape[0]} px at "
               f"{cam.mm_per_px:g} mm/px")


@click.command()
@click.argument("output", type=click.Path(exists=True, path_type=Path))
@click.option("--step", type=int, default=None, help="Snapshot step (default: the last)")
@click.option("--world", type=int, default=0, show_default=True, help="World of a batch")
@click.option("--device", default="cpu", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the KPIs as JSON")
def measure(output, step, world, device, as_json):
    """Measure the KPIs of saved rig output again (re-render the snapshot, AoR by imaging and
    from positions, bulk density, RSD), without re-simulating."""
    from dem.render import render_snapshot

    from . import get_rig
    from .base import WorldSetup, world_spheres
    from .kpis import camera_from_dict

    device = _device(device)
    h5, snap, meta = _saved(output, step, world)
    rig_ = get_rig(meta["rig"])
    cam = camera_from_dict(meta["camera"])
    info = dict(meta["info"])
    if rig_.name == "bulk_density":
        import numpy as np

        x = snap["body_x"]
        act = (snap["body_active"] != 0) & (snap["body_world"] == world)
        kept = act & (x[:, 2] < info["height"]) & (np.hypot(x[:, 0], x[:, 1]) < info["radius"])
        info["bulk_density"] = float(snap["body_mass"][kept].sum()) / info["container_volume"]
    setup = WorldSetup(world, [], cam, tuple(meta["s_range"]), None, info=info)
    cfg = SimpleNamespace(geometry=_geometry(meta))  # what the rig's measure reads of the run's configuration
    image = render_snapshot(snap, cam, device=device, world=world)
    m = rig_.measure(image, world_spheres(None, snap, world), setup, cfg)
    kpis = tidy({k: m[k] for k in rig_.kpi_names if k in m})
    if as_json:
        click.echo(json.dumps(dict(step=snap["step"], time=snap["time"], world=world, kpis=kpis)))
        return
    click.echo(f"{h5}: {rig_.name} world {world} step {snap['step']} (t = {snap['time']:.4f} s)")
    echo_kpis(kpis, m)


def _geometry(meta):
    from .config import RIG_CLASSES

    g = meta.get("geometry")
    kind = "bin" if meta["rig"] == "bin_mixture" else meta["rig"]
    return RIG_CLASSES[kind](**g) if g else RIG_CLASSES[kind]()
