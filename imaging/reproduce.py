"""The ``imaging`` command line that reproduces a measurement made in memory.

A rig measures its screenshots with :func:`imaging.measure_aor` / :func:`imaging.measure_rsd`
and an ROI, scale and background mode of its own; :func:`reproduce_command` writes them
out as the CLI call that measures the saved image the same way, with every setting
explicit (so a later change of a default cannot change the answer).
"""

from __future__ import annotations

import shlex

from imaging.edge import DEFAULT_BAND, KINDS
from imaging.mixing import DEFAULT_DDOF
from imaging.tiles import DEFAULT_MIN_OCCUPANCY, DEFAULT_TILE_MM

#: What :func:`reproduce_command` measures: a ledge or heap angle, or a mixture's RSD.
COMMAND_KINDS = KINDS + ("rsd",)


def _number(value):
    return repr(float(value)) if float(value) != int(float(value)) else str(int(float(value)))


def reproduce_command(kind, path, *, roi=None, mm_per_px=None, background="auto", band=DEFAULT_BAND,
                      tile_mm=DEFAULT_TILE_MM, origin_mm=(0.0, 0.0), min_occupancy=DEFAULT_MIN_OCCUPANCY,
                      ddof=DEFAULT_DDOF, plate=None):
    """The ``imaging`` CLI line that measures the image at ``path`` as given.

    Parameters
    ----------
    kind : {"ledge", "heap", "rsd"}
        ``"ledge"``/``"heap"``: ``imaging aor --kind KIND``; ``"rsd"``: ``imaging rsd``.
    path : str or pathlib.Path
        The saved image (the CLI takes a single file as well as a folder).
    roi : Roi, optional
        Region of interest in pixels.
    mm_per_px : float, optional
        Pixel scale; required for ``"rsd"``.
    background : str
        Background mode (see :mod:`imaging.background`); ``"plate"`` needs ``plate``.
    band : (float, float)
        Fit band of ``"ledge"``/``"heap"``.
    tile_mm, origin_mm, min_occupancy, ddof
        Tile grid of ``"rsd"``.
    plate : str or pathlib.Path, optional
        Background plate file.

    Returns
    -------
    str
        A shell-quoted command line.

    Examples
    --------
    >>> from imaging import Roi, reproduce_command
    >>> reproduce_command("ledge", "run 1/shot.png", roi=Roi(12, 0, 500, 400), mm_per_px=0.5,
    ...                   background="exact")
    "imaging aor 'run 1/shot.png' --kind ledge --roi 12,0,500,400 --band 0.15,0.85 --background exact --mm-per-px 0.5"
    >>> reproduce_command("rsd", "mix.png", mm_per_px=2.0, background="exact", origin_mm=(10.5, 0))
    'imaging rsd mix.png --mm-per-px 2 --tile-mm 100 --origin-mm 10.5,0 --min-occupancy 0.2 --ddof 1 --background exact'
    """
    if kind not in COMMAND_KINDS:
        raise ValueError(f"unknown kind {kind!r}; allowed: {', '.join(COMMAND_KINDS)}")
    if background == "plate" and plate is None:
        raise ValueError("background 'plate' needs the plate file (plate=...) to be reproducible")
    words = ["imaging"]
    if kind == "rsd":
        if mm_per_px is None:
            raise ValueError("kind 'rsd' needs mm_per_px: the tiles are sized in mm")
        words += ["rsd", str(path), "--mm-per-px", _number(mm_per_px), "--tile-mm", _number(tile_mm),
                  "--origin-mm", ",".join(_number(v) for v in origin_mm), "--min-occupancy", _number(min_occupancy),
                  "--ddof", str(int(ddof))]
        if roi is not None:
            words += ["--roi", roi.as_text()]
    else:
        words += ["aor", str(path), "--kind", kind]
        if roi is not None:
            words += ["--roi", roi.as_text()]
        words += ["--band", ",".join(_number(v) for v in band)]
    words += ["--background", background]
    if kind != "rsd" and mm_per_px is not None:
        words += ["--mm-per-px", _number(mm_per_px)]
    if plate is not None:
        words += ["--plate", str(plate)]
    return " ".join(shlex.quote(w) for w in words)
