"""Command line: ``imaging aor|rsd|segment PATH`` measure every image of a folder, or one image file.

Each command writes its table(s), ``summary.json`` and overlay PNGs to ``--out``
(default ``FOLDER/imaging``, or the file's folder's ``imaging``). An image that cannot
be read or measured gets a row with its status and reason; the others are measured. A
folder without images is an error. A background plate in the folder (a file whose name
starts with ``plate``, as the samples ship it, or the ``--plate`` file) is never
measured; when ``--plate`` is not given and the folder holds exactly one, it is used as
the plate for ``--background auto|plate``.
"""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path

import click
import cv2
from rich.logging import RichHandler
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from imaging.background import METHODS
from imaging.edge import DEFAULT_BAND, KINDS
from imaging.io import list_images, read_image, write_image
from imaging.measure import measure_aor, measure_rsd, prepare, segment_image
from imaging.mixing import DEFAULT_DDOF
from imaging.overlay import draw_aor, draw_tiles, render_labels
from imaging.results import (AOR_COLUMNS, AOR_METRICS, RSD_COLUMNS, RSD_METRICS, aor_row, folder_summary,
                             rsd_row, write_csv, write_summary)
from imaging.roi import parse_roi
from imaging.scale import check_mm_per_px, mm_per_px_from_points
from imaging.segment import PELLET, SINTER
from imaging.tiles import DEFAULT_MIN_OCCUPANCY, DEFAULT_TILE_MM

log = logging.getLogger("imaging")


def _numbers(text, count, param, what):
    parts = [p for p in str(text).replace(" ", "").split(",") if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != count:
        raise click.BadParameter(f"expected {what}, got {text!r}", param=param)
    return values


def _mm_per_px(ctx, param, value):
    if value is None:
        return None
    try:
        return check_mm_per_px(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param=param) from None


def _scale_points(ctx, param, value):
    if value is None:
        return None
    x0, y0, x1, y1, dist = _numbers(value, 5, param, "x0,y0,x1,y1,DISTANCE_MM")
    try:
        return mm_per_px_from_points((x0, y0), (x1, y1), dist)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param=param) from None


def _band(ctx, param, value):
    lo, hi = _numbers(value, 2, param, "two fractions lo,hi")
    if not 0 <= lo < hi <= 1:
        raise click.BadParameter(f"band must satisfy 0 <= lo < hi <= 1, got {value!r}", param=param)
    return lo, hi


def _pair(ctx, param, value):
    return tuple(_numbers(value, 2, param, "two numbers x,y"))


def _colour(ctx, param, value):
    rgb = _numbers(value, 3, param, "an 8-bit colour r,g,b")
    if not all(0 <= v <= 255 for v in rgb):
        raise click.BadParameter(f"colour components must lie in 0-255, got {value!r}", param=param)
    return tuple(int(v) for v in rgb)


def _fraction(ctx, param, value):
    if value is not None and not 0 <= value <= 1:
        raise click.BadParameter(f"must lie in [0, 1], got {value!r}", param=param)
    return value


def common_options(func):
    """Options shared by all commands."""
    options = [
        click.argument("folder", metavar="PATH", type=click.Path(exists=True, path_type=Path)),
        click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
                     help="Output folder [default: FOLDER/imaging]."),
        click.option("--mm-per-px", type=float, callback=_mm_per_px, default=None, help="Pixel scale, mm per pixel."),
        click.option("--scale-points", callback=_scale_points, default=None, metavar="X0,Y0,X1,Y1,MM",
                     help="Pixel scale from two points (px) a known distance (mm) apart."),
        click.option("--roi", default=None, metavar="X0,Y0,X1,Y1", help="Region of interest in px."),
        click.option("--roi-mm", default=None, metavar="X0,Y0,X1,Y1", help="Region of interest in mm (needs a scale)."),
        click.option("--background", type=click.Choice(METHODS), default="auto", show_default=True,
                     help="Background replacement method."),
        click.option("--plate", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
                     help="Background plate (photo of the empty rig) for --background plate/auto."),
        click.option("--key-colour", callback=_colour, default="0,255,0", show_default=True,
                     help="Screen colour for --background key."),
        click.option("--tolerance", type=click.FloatRange(min=0, min_open=True), default=None,
                     help="Keying / plate tolerance [default: 0.25 key, 0.12 plate]."),
        click.option("--overwrite", is_flag=True,
                     help="Replace the results of a previous run in the output folder (they are removed first)."),
        click.option("-v", "--verbose", is_flag=True, help="Log diagnostics."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


#: Files an imaging command writes into its output folder (tables, summary, overlays, masks).
RESULT_PATTERNS = ("aor.csv", "rsd.csv", "summary.json", "*_aor.png", "*_rsd.png", "*_green.png",
                   "*_material.png", "*_pellet.png", "*_sinter.png", "*_labels.png")


def _previous_results(out: Path) -> list:
    """The files of a previous run in ``out`` (none if it does not exist)."""
    if not out.is_dir():
        return []
    return sorted({p for pattern in RESULT_PATTERNS for p in out.glob(pattern) if p.is_file()})


class _Run:
    """Shared setup of a command: scale, ROI, plate, output folder, image list."""

    def __init__(self, folder, out, mm_per_px, scale_points, roi, roi_mm, plate, verbose, background="auto",
                 overwrite=False):
        logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING, format="%(message)s",
                            handlers=[RichHandler(show_time=False, show_path=False)], force=True)
        if mm_per_px is not None and scale_points is not None:
            raise click.UsageError("give either --mm-per-px or --scale-points, not both")
        self.mm_per_px = mm_per_px if mm_per_px is not None else scale_points
        if roi is not None and roi_mm is not None:
            raise click.UsageError("give either --roi or --roi-mm, not both")
        try:
            if roi_mm is not None:
                if self.mm_per_px is None:
                    raise click.UsageError("--roi-mm needs --mm-per-px or --scale-points")
                self.roi = parse_roi(roi_mm, mm_per_px=self.mm_per_px)
            else:
                self.roi = None if roi is None else parse_roi(roi)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--roi/--roi-mm") from None
        images = [folder] if folder.is_file() else list_images(folder)
        plates = [p for p in images if is_plate_name(p)]
        if plate is None and len(plates) == 1 and background in ("auto", "plate") and folder.is_dir():
            plate = plates[0]
            log.info("using %s in the folder as the background plate", plate.name)
        self.plate_path = plate
        self.plate = None
        if plate is not None:
            try:
                self.plate = read_image(plate)
            except ValueError as exc:
                raise click.BadParameter(str(exc), param_hint="--plate") from None
        self.images = [p for p in images if not is_plate_name(p) and (plate is None or p.resolve() != plate.resolve())]
        if not self.images:
            raise click.ClickException(
                f"no images in {folder} (looked for .png, .jpg, .jpeg, .tif, .tiff files; "
                "files named plate* are background plates, never measured)")
        base = folder.parent if folder.is_file() else folder
        self.out = out if out is not None else base / "imaging"
        previous = _previous_results(self.out)
        if previous and not overwrite:
            raise click.ClickException(
                f"{self.out} holds the results of a previous run ({', '.join(p.name for p in previous[:3])}"
                f"{', ...' if len(previous) > 3 else ''}); pass --overwrite to replace them (they are removed first) "
                "or choose another --out")
        for p in previous:
            p.unlink()
        self.out.mkdir(parents=True, exist_ok=True)

    def each(self, label):
        """Yield (path, image, None) or (path, None, the error of reading it), with a progress bar."""
        columns = (TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                   TextColumn("{task.description}"))
        with Progress(*columns) as progress:
            task = progress.add_task("", total=len(self.images))
            for path in self.images:
                progress.update(task, description=path.name)
                try:
                    yield path, read_image(path), None
                except ValueError as exc:
                    yield path, None, exc
                progress.advance(task)


def is_plate_name(path):
    """True for a file named as a background plate (``plate*``, any case), which is never measured.

    Examples
    --------
    >>> from pathlib import Path
    >>> from imaging.cli import is_plate_name
    >>> is_plate_name(Path("rig/Plate.png")), is_plate_name(Path("rig/photo_0.jpg"))
    (True, False)
    """
    return Path(path).stem.lower().startswith("plate")


def _installed_version() -> str:
    """segcal's installed version, or "unknown" when run from a source tree that was not
    installed (click's own lookup raises there)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("segcal")
    except PackageNotFoundError:
        return "unknown"


@click.group()
@click.version_option(version=_installed_version(), message="%(version)s")
def main():
    """segcal imaging: angle of repose and segregation index from photos or screenshots."""


def _measure(path, image, func):
    try:
        return func(image), None
    except (ValueError, cv2.error) as exc:
        log.debug("%s: %s", path.name, exc, exc_info=True)
        return None, exc


@main.command()
@common_options
@click.option("--kind", type=click.Choice(KINDS), default="ledge", show_default=True,
              help="ledge: one slope; heap: two flanks and their mean.")
@click.option("--band", callback=_band, default=",".join(f"{v:g}" for v in DEFAULT_BAND), show_default=True,
              help="Fit band lo,hi as fractions of the slope height (toe 0, crest 1).")
@click.option("--threshold", type=float, callback=_fraction, default=None, help="Material threshold override.")
@click.option("--overlay/--no-overlay", default=True, show_default=True, help="Write overlay PNGs.")
@click.option("--grain-mm", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Typical particle diameter, mm (needs the scale): the fit may scatter by half of it.")
def aor(folder, out, mm_per_px, scale_points, roi, roi_mm, background, plate, key_colour, tolerance, overwrite,
        verbose, kind, band, threshold, overlay, grain_mm):
    """Angle of repose of every image in PATH, a folder or one image (aor.csv, summary.json, *_aor.png)."""
    run = _Run(folder, out, mm_per_px, scale_points, roi, roi_mm, plate, verbose, background, overwrite)
    if grain_mm is not None and run.mm_per_px is None:
        raise click.UsageError("--grain-mm needs the pixel scale (--mm-per-px or --scale-points)")
    rows, methods = [], Counter()
    for path, image, error in run.each("aor"):
        result = None
        if error is None:
            result, error = _measure(path, image, lambda img: measure_aor(
                img, kind=kind, roi=run.roi, band=band, background=background, plate=run.plate,
                key_colour=key_colour, tolerance=tolerance, threshold=threshold, mm_per_px=run.mm_per_px,
                grain_mm=grain_mm))
        rows.append(aor_row(path.name, result, error))
        methods.update([] if result is None else [result.background_method])
        if result is not None and overlay:
            write_image(run.out / f"{path.stem}_aor.png", draw_aor(image, result, roi=run.roi))
    write_csv(run.out / "aor.csv", rows, AOR_COLUMNS)
    settings = {"command": "aor", "kind": kind, "band": list(band), "background": background, "grain_mm": grain_mm,
                "roi": None if run.roi is None else run.roi.as_text(), "mm_per_px": run.mm_per_px,
                "plate": None if run.plate_path is None else run.plate_path.name, "background_methods": dict(methods)}
    write_summary(run.out / "summary.json", folder_summary(rows, AOR_METRICS, settings=settings))
    _report(rows, run.out)


@main.command()
@common_options
@click.option("--tile-mm", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_TILE_MM, show_default=True,
              help="Tile side, mm.")
@click.option("--min-occupancy", type=float, callback=_fraction, default=DEFAULT_MIN_OCCUPANCY, show_default=True,
              help="Tiles with a smaller material fraction are dropped.")
@click.option("--origin-mm", callback=_pair, default="0,0", show_default=True,
              help="A corner of the tile grid, mm from the image's top-left corner.")
@click.option("--ddof", type=click.IntRange(0, 1), default=DEFAULT_DDOF, show_default=True,
              help="Delta degrees of freedom of the standard deviations.")
@click.option("--threshold", type=float, callback=_fraction, default=None,
              help="Pellet/sinter luma threshold override.")
@click.option("--overlay/--no-overlay", default=True, show_default=True, help="Write overlay PNGs.")
def rsd(folder, out, mm_per_px, scale_points, roi, roi_mm, background, plate, key_colour, tolerance, overwrite,
        verbose, tile_mm, min_occupancy, origin_mm, ddof, threshold, overlay):
    """Segregation index (RSD of pellets and sinter, Lacey) of every image in PATH, a folder or one image."""
    if mm_per_px is None and scale_points is None:
        raise click.UsageError("rsd needs the pixel scale: give --mm-per-px or --scale-points")
    run = _Run(folder, out, mm_per_px, scale_points, roi, roi_mm, plate, verbose, background, overwrite)
    rows, methods = [], Counter()
    for path, image, error in run.each("rsd"):
        result = None
        if error is None:
            result, error = _measure(path, image, lambda img: measure_rsd(
                img, mm_per_px=run.mm_per_px, roi=run.roi, tile_mm=tile_mm, origin_mm=origin_mm,
                min_occupancy=min_occupancy, background=background, plate=run.plate, key_colour=key_colour,
                tolerance=tolerance, threshold=threshold, ddof=ddof))
        rows.append(rsd_row(path.name, result, error))
        methods.update([] if result is None else [result.background_method])
        if result is not None and overlay:
            write_image(run.out / f"{path.stem}_tiles.png", draw_tiles(image, result, roi=run.roi))
    write_csv(run.out / "rsd.csv", rows, RSD_COLUMNS)
    settings = {"command": "rsd", "tile_mm": tile_mm, "min_occupancy": min_occupancy, "origin_mm": list(origin_mm),
                "ddof": ddof, "background": background, "roi": None if run.roi is None else run.roi.as_text(),
                "mm_per_px": run.mm_per_px, "plate": None if run.plate_path is None else run.plate_path.name,
                "background_methods": dict(methods)}
    write_summary(run.out / "summary.json", folder_summary(rows, RSD_METRICS, settings=settings))
    _report(rows, run.out)


@main.command()
@common_options
def segment(folder, out, mm_per_px, scale_points, roi, roi_mm, background, plate, key_colour, tolerance, overwrite,
            verbose):
    """Write the masks of every image in PATH: *_green.png, *_material.png, *_pellet.png, *_sinter.png, *_labels.png."""
    run = _Run(folder, out, mm_per_px, scale_points, roi, roi_mm, plate, verbose, background, overwrite)
    failed = {}
    for path, image, error in run.each("segment"):
        if error is None:
            def masks(img):
                kwargs = dict(roi=run.roi, background=background, plate=run.plate, key_colour=key_colour,
                              tolerance=tolerance)
                return prepare(img, **kwargs), segment_image(img, **kwargs)
            result, error = _measure(path, image, masks)
        if error is not None:
            failed[path.name] = f"{getattr(error, 'status', 'error')}: {error}"
            continue
        green, labels = result
        write_image(run.out / f"{path.stem}_green.png", green)
        write_image(run.out / f"{path.stem}_material.png", labels > 0)
        write_image(run.out / f"{path.stem}_pellet.png", labels == PELLET)
        write_image(run.out / f"{path.stem}_sinter.png", labels == SINTER)
        write_image(run.out / f"{path.stem}_labels.png", render_labels(labels))
    for name, status in failed.items():
        click.echo(f"{name}: {status}", err=True)
    click.echo(f"{len(run.images) - len(failed)} of {len(run.images)} images segmented; masks in {run.out}")


def _report(rows, out):
    for row in rows:
        if row["status"] != "ok":
            click.echo(f"{row['file']}: {row['status']}", err=True)
    ok = sum(row["status"] == "ok" for row in rows)
    click.echo(f"{ok} of {len(rows)} images measured ok (only these are summarised); results in {out}")
    if ok == 0:
        raise click.ClickException("no image could be measured ok; see the status column")


@main.command()
@click.argument("folder", type=click.Path(file_okay=False, path_type=Path))
def samples(folder):
    """Write generated sample images with their ground truth (truth.json) to FOLDER."""
    from imaging.synthetic import write_samples

    truth = write_samples(folder)
    click.echo(f"{len(truth)} files written to {folder}")
