"""Lab photos to the experimental KPI file (mean and 95% CI over the replicates).

The photo folder's layout (every image of a folder is a replicate; a file named
``plate.*`` there is the photo of the empty rig, used as the background plate)::

    PHOTOS/
      photos.toml              optional settings, see below
      bulk_density/pellet.txt  weighed bulk densities, kg/m3, one replicate per line
      bulk_density/sinter.txt
      ledge/pellet/  ledge/sinter/      ledge-test photos (one slope)
      bin/pellet/    bin/sinter/        bin photos (a heap: the mean of its two flanks)
      mixture/                          layered-bucket photos (mixture AoR, RSD of pellets and sinter)

``photos.toml`` may hold a table per folder (``ledge``, ``bin``, ``mixture``) and a
``defaults`` table with the keys of :data:`SETTINGS`; ``mm_per_px`` is required for the
mixture (the 100 mm tiles). Measurement uses :func:`imaging.measure_aor` and
:func:`imaging.measure_rsd`; the statistics :func:`imaging.summarize`.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from .calibrated import dumps
from .campaign import CampaignError, experiments_from_dict, read_toml

log = logging.getLogger(__name__)

#: Settings of ``photos.toml`` and their defaults.
SETTINGS = {"mm_per_px": None, "background": "auto", "band": None, "tile_mm": 100.0, "min_occupancy": 0.2,
            "roi": None}


class ExperimentsError(ValueError):
    """A photo folder is missing, holds no measurable image, or has too few replicates."""


def _settings(photos: Path) -> dict:
    path = photos / "photos.toml"
    data = read_toml(path, "photo settings") if path.exists() else {}
    tables = ("defaults", "ledge", "bin", "mixture")
    for key, table in data.items():
        if key not in tables:
            raise ExperimentsError(f"{path}: {key} is not a known table; allowed: {', '.join(tables)}")
        for k in table:
            if k not in SETTINGS:
                raise ExperimentsError(f"{path}: {key}.{k} is not a known key; allowed: {', '.join(SETTINGS)}")
    out = {}
    for folder in tables[1:]:
        out[folder] = dict(SETTINGS, **data.get("defaults", {}), **data.get(folder, {}))
    return out


def _images(folder: Path):
    from imaging import list_images, read_image

    if not folder.is_dir():
        raise ExperimentsError(f"{folder} does not exist (see `calibrate experiments --help` for the layout)")
    files = list_images(folder)
    plates = [f for f in files if f.stem == "plate"]
    images = [f for f in files if f.stem != "plate"]
    if not images:
        raise ExperimentsError(f"{folder} holds no images")
    return images, (read_image(plates[0]) if plates else None), read_image


def _estimate(values, where: str, unit: str) -> tuple[dict, str]:
    from imaging import summarize

    s = summarize(values)
    if s["n"] < 2:
        raise ExperimentsError(f"{where}: {s['n']} measured replicate(s); a 95% CI needs at least 2")
    line = f"{where}: {s['mean']:.4g} +- {s['ci95_half_width']:.3g} {unit} (n = {s['n']}, std {s['std']:.3g})"
    return dict(mean=s["mean"], ci95=s["ci95_half_width"], n=s["n"], std=s["std"]), line


def _roi(text):
    from imaging import parse_roi

    return None if text is None else parse_roi(text)


def _measure_folder(folder: Path, settings: dict, kind: str, rsd: bool = False) -> dict:
    """Per image its measured values (dict) or None where it could not be measured."""
    from imaging import ImagingError, measure_aor, measure_rsd

    images, plate, read_image = _images(folder)
    aor_kwargs = dict(kind=kind, roi=_roi(settings["roi"]), background=settings["background"], plate=plate)
    if settings["band"] is not None:
        aor_kwargs["band"] = tuple(settings["band"])
    out = {}
    for path in images:
        try:
            image = read_image(path)
            values = {"aor": measure_aor(image, **aor_kwargs).aor_deg}
            if rsd:
                if settings["mm_per_px"] is None:
                    raise ExperimentsError(f"{folder}: the mixture's RSD needs mm_per_px in photos.toml")
                res = measure_rsd(image, mm_per_px=settings["mm_per_px"], roi=aor_kwargs["roi"],
                                  tile_mm=settings["tile_mm"], min_occupancy=settings["min_occupancy"],
                                  background=settings["background"], plate=plate)
                values.update(rsd_pellet=res.rsd_pellet, rsd_sinter=res.rsd_sinter)
            out[path.name] = values
        except (ImagingError, ValueError) as exc:
            if isinstance(exc, ExperimentsError):
                raise
            log.warning("%s: not measured: %s", path, exc)
            out[path.name] = None
    return out


def _weighings(path: Path) -> list:
    if not path.exists():
        raise ExperimentsError(f"{path} does not exist: the weighed bulk densities (kg/m3), one per line")
    values = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = line.split("#")[0].strip()
        if line:
            try:
                values.append(float(line))
            except ValueError:
                raise ExperimentsError(f"{path}:{i}: {line!r} is not a number") from None
    return values


def measure_experiments(photos) -> tuple[dict, list]:
    """The experimental KPIs of a photo folder (layout in the module docstring).

    Returns
    -------
    (dict, list of str)
        The KPI data in the layout of ``assets/paper/kpis.toml`` (with ``n``, ``std`` and
        a ``provenance`` table), and one line per KPI for the command's output.
    """
    photos = Path(photos)
    settings = _settings(photos)
    data, lines, measured = {"bulk_density": {}, "ledge_aor": {}, "bin_aor": {}}, [], {}
    for m in ("pellet", "sinter"):
        data["bulk_density"][m], line = _estimate(_weighings(photos / "bulk_density" / f"{m}.txt"),
                                                  f"bulk density {m}", "kg/m3")
        lines.append(line)
        for rig, kind, table in (("ledge", "ledge", "ledge_aor"), ("bin", "heap", "bin_aor")):
            values = _measure_folder(photos / rig / m, settings[rig], kind)
            measured[f"{rig}/{m}"] = values
            data[table][m], line = _estimate([v["aor"] for v in values.values() if v], f"{rig} AoR {m}", "deg")
            lines.append(line)
    values = _measure_folder(photos / "mixture", settings["mixture"], "heap", rsd=True)
    measured["mixture"] = values
    data["mixture"] = {}
    for kpi, unit in (("aor", "deg"), ("rsd_pellet", ""), ("rsd_sinter", "")):
        data["mixture"][kpi], line = _estimate([v[kpi] for v in values.values() if v], f"mixture {kpi}", unit)
        lines.append(line)
    failed = sorted(f"{k}/{name}" for k, v in measured.items() for name, x in v.items() if x is None)
    data["provenance"] = dict(photos=str(photos.resolve()), measured=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                              images=sum(len(v) for v in measured.values()), not_measured=failed)
    return data, lines


def write_experiments(photos, out) -> list:
    """Measure ``photos`` and write the KPI file ``out`` (refused if it exists); the output lines."""
    out = Path(out)
    if out.exists():
        raise ExperimentsError(f"{out} exists; give another --out (nothing is overwritten)")
    data, lines = measure_experiments(photos)
    try:
        experiments_from_dict(data, str(out))
    except CampaignError as exc:  # a measured value outside what a KPI file allows
        raise ExperimentsError(str(exc)) from None
    header = "# Experimental KPIs measured from lab photos by `calibrate experiments`: mean and 95% CI half-width.\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + dumps(data), encoding="utf-8")
    return lines
