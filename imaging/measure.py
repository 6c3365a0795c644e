"""The whole measurement of one image in memory: ROI -> background -> segmentation -> KPI.

These are the functions ``calibrate/`` calls on rendered screenshots and the CLI calls on
photos; nothing here knows where an image came from. Results are in full-image pixel
coordinates (the ROI offset is added back).
"""

from __future__ import annotations

import numpy as np

from imaging.background import GREEN, replace_background
from imaging.edge import DEFAULT_BAND, AorResult, angle_of_repose
from imaging.errors import NoMaterialError
from imaging.mixing import DEFAULT_DDOF, RsdResult, mixing_indices
from imaging.roi import crop
from imaging.scale import check_mm_per_px
from imaging.segment import segment_material, segment_mixture
from imaging.tiles import DEFAULT_MIN_OCCUPANCY, DEFAULT_TILE_MM, tile_fractions


def prepare(image, *, roi=None, background="auto", plate=None, key_colour=GREEN, tolerance=None):
    """Crop to the ROI and replace the background with pure green (the paper's post-processed image).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
    roi : Roi, optional
    background, plate, key_colour, tolerance
        See :func:`imaging.background.background_mask`; ``plate`` is the full-size plate
        (it is cropped with the image).

    Returns
    -------
    ndarray
        The cropped image with green background, same dtype as ``image``.
    """
    image = np.asarray(image)
    return replace_background(
        crop(image, roi), method=background, plate=None if plate is None else crop(np.asarray(plate), roi),
        key_colour=key_colour, tolerance=tolerance,
    )


def material_of(green, *, threshold=None, min_size=64):
    """Material mask of a prepared image; raises NoMaterialError when there is none.

    Specks smaller than ``min_size`` px are removed; holes are kept (background seen
    through gaps between particles is not material).
    """
    mask = segment_material(green, threshold=threshold, min_size=min_size, hole_size=0)
    if not mask.any():
        raise NoMaterialError("no material found in the region of interest")
    return mask


def measure_aor(image, *, kind="ledge", roi=None, band=DEFAULT_BAND, background="auto", plate=None,
                key_colour=GREEN, tolerance=None, threshold=None, min_size=64):
    """Angle of repose of one image.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB photo or screenshot (uint8, uint16 or float in [0, 1]).
    kind : {"ledge", "heap"}
        One slope, or a heap with two flanks.
    roi : Roi, optional
        Region measured; default the whole image.
    band : (float, float)
        Fit band, fractions of the slope height from toe (0) to crest (1).
    background, plate, key_colour, tolerance
        Background replacement, see :mod:`imaging.background`.
    threshold : float, optional
        Material threshold override, see :func:`segment_material`.
    min_size : int
        Clean-up size (px) of specks and holes.

    Returns
    -------
    AorResult
        In full-image pixel coordinates.

    Examples
    --------
    >>> from imaging import measure_aor
    >>> from imaging.synthetic import slope_image
    >>> sample = slope_image(angle_deg=35.0, seed=1)
    >>> res = measure_aor(sample.image, kind="ledge", background="exact")
    >>> abs(res.aor_deg - 35.0) < 0.5
    True
    """
    green = prepare(image, roi=roi, background=background, plate=plate, key_colour=key_colour, tolerance=tolerance)
    result: AorResult = angle_of_repose(material_of(green, threshold=threshold, min_size=min_size), kind=kind, band=band)
    return result if roi is None else result.shifted(roi.x0, roi.y0)


def segment_image(image, *, roi=None, background="auto", plate=None, key_colour=GREEN, tolerance=None,
                  threshold=None, material_threshold=None, min_size=0):
    """Mixture labels (0 background, 1 pellet, 2 sinter) of the ROI of one image.

    Arguments as for :func:`measure_aor`; ``threshold`` is the pellet/sinter luma threshold
    and ``material_threshold`` the material one. Specks are kept by default (``min_size=0``)
    so that a rendered screenshot is labelled exactly.
    """
    green = prepare(image, roi=roi, background=background, plate=plate, key_colour=key_colour, tolerance=tolerance)
    material = material_of(green, threshold=material_threshold, min_size=min_size)
    return segment_mixture(green, material=material, threshold=threshold)


def measure_rsd(image, *, mm_per_px, roi=None, tile_mm=DEFAULT_TILE_MM, origin_mm=(0.0, 0.0),
                min_occupancy=DEFAULT_MIN_OCCUPANCY, background="auto", plate=None, key_colour=GREEN,
                tolerance=None, threshold=None, material_threshold=None, min_size=0, ddof=DEFAULT_DDOF,
                particles_per_tile=None):
    """Segregation indices (RSD of pellets and sinter, Lacey) of one mixture image.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
    mm_per_px : float
        Pixel scale; sets the tile size in pixels.
    roi : Roi, optional
    tile_mm, min_occupancy : float
        Tile side (default 100 mm) and occupancy threshold (default 0.20).
    origin_mm : (float, float)
        A grid corner, mm from the full image's top-left corner (so the grid stays put
        in the scene whatever the ROI).
    ddof : int
        Delta degrees of freedom of the standard deviations (default 1).
    Other arguments as for :func:`segment_image` and :func:`imaging.mixing.lacey_index`.

    Returns
    -------
    RsdResult
        Tile edges in full-image pixels.

    Examples
    --------
    >>> from imaging import measure_rsd
    >>> from imaging.synthetic import mixture_image
    >>> sample = mixture_image(seed=2)
    >>> res = measure_rsd(sample.image, mm_per_px=sample.truth["mm_per_px"], background="exact")
    >>> abs(res.rsd_pellet - sample.truth["rsd_pellet"]) < 1e-9
    True
    """
    scale = check_mm_per_px(mm_per_px)
    labels = segment_image(
        image, roi=roi, background=background, plate=plate, key_colour=key_colour, tolerance=tolerance,
        threshold=threshold, material_threshold=material_threshold, min_size=min_size,
    )
    x0, y0 = (0, 0) if roi is None else (roi.x0, roi.y0)
    origin = (origin_mm[0] - x0 * scale, origin_mm[1] - y0 * scale)
    tiles = tile_fractions(labels, mm_per_px=scale, tile_mm=tile_mm, origin_mm=origin, min_occupancy=min_occupancy)
    result: RsdResult = mixing_indices(tiles.shifted(x0, y0), ddof=ddof, particles_per_tile=particles_per_tile)
    return result
