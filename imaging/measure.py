"""The whole measurement of one image in memory: ROI -> background -> segmentation -> KPI -> quality gates.

These are the functions ``calibrate/`` calls on rendered screenshots and the CLI calls on
photos; nothing here knows where an image came from. Results are in full-image pixel
coordinates (the ROI offset is added back) and carry their status (``"ok"`` or
``"suspect"`` with reasons, see :mod:`imaging.quality`) and the settings they were
measured with. Photos are segmented at the working resolution of
:mod:`imaging.resolution`; rendered screenshots (``background="exact"``) at full size.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from imaging.background import (FLOOR_METHODS, GREEN, METHODS, replace_background, resolved_background_mask,
                                with_green_background)
from imaging.edge import DEFAULT_BAND, AorResult, angle_of_repose, heap_from_edge
from imaging.errors import ImagingError, NoEdgeError, NoMaterialError, NoMixtureError
from imaging.mixing import DEFAULT_DDOF, RsdResult, border_shift_pixels, labelling_noise_variance, mixing_indices
from imaging.clutter import CLUTTER_ROUTE
from imaging.quality import (MAX_ABOVE_ROOF_SHARE, above_roof, aor_reasons, blur_reasons, clutter_reasons,
                             is_grayscale, material_reasons, outline_contrast, outline_reasons)
from imaging.resolution import enlarge_mask, reduce, working_shape
from imaging.roi import crop
from imaging.scale import check_mm_per_px
from imaging.texture import floor_components
from imaging.segment import (BACKGROUND, PELLET, SINTER, _segment_mixture, edge_spread_px, luma,
                             segment_material, segment_mixture)
from imaging.tiles import DEFAULT_MIN_OCCUPANCY, DEFAULT_TILE_MM, tile_fractions

#: Pellets and sinter must differ by this much in mean luma to count as two components.
MIN_MIXTURE_CONTRAST = 0.15
#: ... and the smaller of them must hold at least this share of the material.
MIN_COMPONENT_SHARE = 0.005


class _Segmented:
    """The ROI of one image segmented at the working resolution."""

    def __init__(self, image, *, roi, background, plate, key_colour, tolerance, threshold, min_size, clutter=True):
        if background not in METHODS:
            raise ValueError(f"unknown background method {background!r}; allowed: {', '.join(METHODS)}")
        self.part = crop(np.asarray(image), roi)
        self.shape = self.part.shape[:2]
        plate_part = None if plate is None else crop(np.asarray(plate), roi)
        if plate_part is not None and plate_part.shape != self.part.shape:
            raise ValueError(f"plate shape {np.shape(plate)} differs from image shape {np.shape(image)}")
        shape = self.shape if background == "exact" else working_shape(self.shape)
        self.work = reduce(self.part, shape)
        work_plate = None if plate_part is None else reduce(plate_part, shape)
        self.scale = shape[1] / self.shape[1]
        mask, self.method = resolved_background_mask(self.work, method=background, plate=work_plate,
                                                     key_colour=key_colour, tolerance=tolerance, clutter=clutter)
        self.green = with_green_background(self.work, mask)
        self.material = material_of(self.green, threshold=threshold, min_size=round(min_size * self.scale**2))
        if background != "exact":
            self.material = floor_components(self.material)

    def full(self, mask):
        """A working-resolution mask at the ROI's full size."""
        return enlarge_mask(mask, self.shape)

    def full_labels(self, labels):
        if labels.shape == self.shape:
            return labels
        return cv2.resize(labels, (self.shape[1], self.shape[0]), interpolation=cv2.INTER_NEAREST)

    def outline(self):
        """The material mask's outer outline, (N, 2) arrays of (x, y) ROI pixels."""
        contours, _ = cv2.findContours(self.material.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        return tuple(c.reshape(-1, 2).astype(float) / self.scale for c in contours)


def prepare(image, *, roi=None, background="auto", plate=None, key_colour=GREEN, tolerance=None):
    """Crop to the ROI and replace the background with pure green (the paper's post-processed image).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
    roi : Roi, optional
    background, plate, key_colour, tolerance
        See :func:`imaging.background.background_mask`; ``plate`` is the full-size plate
        (it is cropped with the image). Photos are segmented at the working resolution
        and the mask brought back to full size (see :mod:`imaging.resolution`).

    Returns
    -------
    ndarray
        The cropped image with green background, same dtype as ``image``.
    """
    image = np.asarray(image)
    if background == "exact":
        return replace_background(crop(image, roi), method="exact")
    seg = _Segmented(image, roi=roi, background=background, plate=plate, key_colour=key_colour,
                     tolerance=tolerance, threshold=None, min_size=0)
    out = seg.part.copy()
    top = {np.dtype(np.uint8): 255, np.dtype(np.uint16): 65535}.get(out.dtype, 1.0)
    out[~seg.full(seg.material)] = (0, top, 0)
    return out


def material_of(green, *, threshold=None, min_size=64):
    """Material mask of a prepared image; raises NoMaterialError when there is none.

    Specks smaller than ``min_size`` px are removed; holes are kept (background seen
    through gaps between particles is not material).
    """
    mask = segment_material(green, threshold=threshold, min_size=min_size, hole_size=0)
    if not mask.any():
        raise NoMaterialError("no material found in the region of interest")
    return mask


def _status(reasons):
    return ("suspect" if reasons else "ok"), tuple(reasons)


#: Columns on each side of those standing above a heap's flanks that are left out with them.
ROOF_MARGIN_COLUMNS = 3
#: The heap refitted without them must agree with the first fit within this (deg) per flank.
ROOF_AGREEMENT_DEG = 0.5
#: ... and, with ``texture``, the outline contrast must reach this: generated off-white walls
#: give 0.15-0.25 (their flanks are less certain: refits there came out 2 deg off), grey
#: boards and a gradient wall 0.38 and more.
ROOF_REFIT_MIN_CONTRAST = 0.3


def _outline_trusted(seg):
    """False when the outline was found on the floor without plate or screen along pellets near
    the background's colour: outline contrast (:func:`imaging.quality.outline_contrast`) below
    :data:`ROOF_REFIT_MIN_CONTRAST`; and always for an outline found against clutter
    (:mod:`imaging.clutter`)."""
    if seg.method not in FLOOR_METHODS:
        return True
    if seg.method == CLUTTER_ROUTE:  # a bar of the background along a flank can bend the first fit and the refit alike
        return False
    labels = segment_mixture(seg.green, material=seg.material)
    return outline_contrast(seg.work, labels) >= ROOF_REFIT_MIN_CONTRAST


def _without_columns_above_roof(result, material, band, grain_px, *, trusted):
    """A heap refitted without the edge columns that rise above its flanks' lines, when that
    changes nothing that matters.

    A heap cannot stand above the lines of its flanks; columns that do are an object on or
    behind the apex taken for material (no background between them). They and
    :data:`ROOF_MARGIN_COLUMNS` on each side are left out and the heap fitted again. The
    refit replaces the first fit only when it passes every quality gate (its own columns
    against its own lines) and both flanks agree with the first fit within
    :data:`ROOF_AGREEMENT_DEG`: the object then did not bend the fit. Otherwise the first
    fit is kept, and its gates make it suspect. Not tried where the outline is not trusted
    (``trusted()`` false, see :func:`_outline_trusted`): there the flanks themselves are less certain.
    """
    above = above_roof(result, grain_px=grain_px)
    if np.mean(above) <= MAX_ABOVE_ROOF_SHARE or not trusted():
        return result
    drop = np.convolve(above, np.ones(2 * ROOF_MARGIN_COLUMNS + 1), mode="same") > 0
    try:
        refit = heap_from_edge(result.edge_x[~drop], result.edge_y[~drop], band=band)
    except NoEdgeError:
        return result
    agree = max(abs(refit.aor_left_deg - result.aor_left_deg),
                abs(refit.aor_right_deg - result.aor_right_deg)) <= ROOF_AGREEMENT_DEG
    if not agree or aor_reasons(refit, material, grain_px=grain_px):
        return result
    return replace(refit, dropped_columns=int(np.count_nonzero(drop)))


def _aor_of(seg, kind, band, grain_px):
    """The angle of repose of a segmented ROI with its status and reasons (full-size ROI pixels)."""
    material = seg.full(seg.material)
    result: AorResult = angle_of_repose(material, kind=kind, band=band)
    if kind == "heap":
        result = _without_columns_above_roof(result, material, band, grain_px, trusted=lambda: _outline_trusted(seg))
    reasons = aor_reasons(result, material, grain_px=grain_px)
    if seg.method == CLUTTER_ROUTE:
        reasons += clutter_reasons(seg.material)
    status, reasons = _status(reasons)
    return result, status, reasons


def measure_aor(image, *, kind="ledge", roi=None, band=DEFAULT_BAND, background="auto", plate=None,
                key_colour=GREEN, tolerance=None, threshold=None, min_size=64, mm_per_px=None, grain_mm=None):
    """Angle of repose of one image.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB photo or screenshot (uint8, uint16 or float in [0, 1]).
    kind : {"ledge", "heap"}
        One slope, or a heap with two flanks.
    roi : Roi, optional
        Region measured; default the whole image. The material must stand on its bottom
        rows for ``background="texture"`` (the default for photos without plate or screen).
    band : (float, float)
        Fit band, fractions of the slope height from toe (0) to crest (1).
    background, plate, key_colour, tolerance
        Background replacement, see :mod:`imaging.background`.
    threshold : float, optional
        Material threshold override, see :func:`segment_material`.
    min_size : int
        Clean-up size (px) of specks and holes.
    mm_per_px : float, optional
        Pixel scale; not needed for an angle, recorded in the result (and in its
        :meth:`~imaging.AorResult.reproduce_command`).
    grain_mm : float, optional
        Typical particle diameter (mm; needs ``mm_per_px``): the edge of a pile of coarse
        particles is rough, so the scatter the quality gate allows about the fitted line
        is at least half of it (see :func:`imaging.quality.aor_reasons`).

    Returns
    -------
    AorResult
        In full-image pixel coordinates; ``status`` ``"ok"`` or ``"suspect"`` (see
        :mod:`imaging.quality`), and the settings used.

    Raises
    ------
    NoMaterialError, NoEdgeError
        No material in the ROI, or no slope to fit.

    Examples
    --------
    >>> from imaging import measure_aor
    >>> from imaging.synthetic import slope_image
    >>> sample = slope_image(angle_deg=35.0, seed=1)
    >>> res = measure_aor(sample.image, kind="ledge", background="exact")
    >>> abs(res.aor_deg - 35.0) < 0.5, res.status
    (True, 'ok')
    """
    scale = None if mm_per_px is None else check_mm_per_px(mm_per_px)
    if grain_mm is not None and (scale is None or not (np.isfinite(grain_mm) and grain_mm > 0)):
        raise ValueError(f"grain_mm = {grain_mm!r} needs a pixel scale (mm_per_px) and a particle diameter > 0 mm")
    grain_px = None if grain_mm is None else float(grain_mm) / scale
    settings = dict(roi=roi, background=background, plate=plate, key_colour=key_colour, tolerance=tolerance,
                    threshold=threshold, min_size=min_size)
    seg = _Segmented(image, **settings)
    try:
        result, status, reasons = _aor_of(seg, kind, band, grain_px)
    except NoEdgeError:
        if seg.method != CLUTTER_ROUTE:
            raise
        result, status, reasons = None, None, ()
    if seg.method == CLUTTER_ROUTE and status != "ok":
        # the texture route's outline (every textured region on the floor) stands on its own gates, as
        # without the clutter route; it is taken only where it passes them and the clutter route's did not
        try:
            plain = _Segmented(image, clutter=False, **settings)
            plain_result, plain_status, plain_reasons = _aor_of(plain, kind, band, grain_px)
        except ImagingError:
            if result is None:
                raise
            plain_status = None
        if plain_status == "ok" or result is None:
            seg, result, status, reasons = plain, plain_result, plain_status, plain_reasons
    result = replace(result, status=status, reasons=reasons, roi=roi, mm_per_px=scale, background=background,
                     background_method=seg.method, working_scale=seg.scale, outline=seg.outline(),
                     grain_mm=None if grain_mm is None else float(grain_mm))
    return result if roi is None else result.shifted(roi.x0, roi.y0)


def _labels(seg, threshold):
    """Working-resolution labels, with the luma and threshold (map) they were decided on."""
    labels, decided_y, decided_threshold = _segment_mixture(seg.green, material=seg.material, threshold=threshold,
                                                            material_threshold=None, block_px=None, min_size=0)
    pellet, sinter = np.count_nonzero(labels == PELLET), np.count_nonzero(labels == SINTER)
    share = min(pellet, sinter) / max(1, pellet + sinter)
    y = luma(seg.green)
    contrast = float(y[labels == PELLET].mean() - y[labels == SINTER].mean()) if min(pellet, sinter) else 0.0
    if share < MIN_COMPONENT_SHARE or contrast < MIN_MIXTURE_CONTRAST:
        raise NoMixtureError(
            f"the material does not hold two distinguishable components (smaller share {share:.3f}, "
            f"luma contrast {contrast:.3f}; need >= {MIN_COMPONENT_SHARE:g} and >= {MIN_MIXTURE_CONTRAST:g})"
        )
    return labels, decided_y, decided_threshold


def segment_image(image, *, roi=None, background="auto", plate=None, key_colour=GREEN, tolerance=None,
                  threshold=None, material_threshold=None, min_size=0):
    """Mixture labels (0 background, 1 pellet, 2 sinter) of the ROI of one image.

    Arguments as for :func:`measure_aor`; ``threshold`` is the pellet/sinter luma threshold
    and ``material_threshold`` the material one. Specks are kept by default (``min_size=0``)
    so that a rendered screenshot is labelled exactly. Dark gaps between particles are
    background (see :func:`imaging.segment.segment_mixture`).
    """
    seg = _Segmented(image, roi=roi, background=background, plate=plate, key_colour=key_colour,
                     tolerance=tolerance, threshold=material_threshold, min_size=min_size)
    return seg.full_labels(segment_mixture(seg.green, material=seg.material, threshold=threshold))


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
        Both RSDs have the image's labelling-noise variance subtracted from the variance
        between tiles (:func:`imaging.mixing.labelling_noise_variance`; recorded as
        ``labelling_noise_sd``, 0 for a sharp screenshot); in a photo (every method
        except ``exact``) each tile's pellet and sinter counts are first corrected for
        where the threshold sits on its pellet-sinter borders relative to the other
        tiles (:func:`imaging.mixing.border_shift_pixels`). Tile edges in full-image
        pixels; ``status`` ``"ok"`` or ``"suspect"`` (material filling the ROI or nearly
        absent, a grayscale image, pellets of the background's colour along an outline
        found by texture), and the settings used.

    Raises
    ------
    NoMaterialError, NoMixtureError, NoTilesError
        No material; not two distinguishable components; no tile kept.

    Examples
    --------
    >>> from imaging import measure_rsd
    >>> from imaging.synthetic import mixture_image
    >>> sample = mixture_image(seed=2)
    >>> res = measure_rsd(sample.image, mm_per_px=sample.truth["mm_per_px"], background="exact")
    >>> abs(res.rsd_pellet - sample.truth["rsd_pellet"]) < 1e-9, res.status
    (True, 'ok')
    """
    scale = check_mm_per_px(mm_per_px)
    seg = _Segmented(image, roi=roi, background=background, plate=plate, key_colour=key_colour,
                     tolerance=tolerance, threshold=material_threshold, min_size=min_size)
    work_labels, decided_y, decided_threshold = _labels(seg, threshold)
    labels = seg.full_labels(work_labels)
    x0, y0 = (0, 0) if roi is None else (roi.x0, roi.y0)
    origin = (origin_mm[0] - x0 * scale, origin_mm[1] - y0 * scale)
    tiles = tile_fractions(labels, mm_per_px=scale, tile_mm=tile_mm, origin_mm=origin, min_occupancy=min_occupancy)
    noise_var = 0.0
    moved = 0.0
    if tiles.kept.any():
        work_h, work_w = work_labels.shape
        work_edges = dict(kept=tiles.kept,
                          x_edges=np.round(tiles.x_edges * work_w / labels.shape[1]).astype(int).clip(0, work_w),
                          y_edges=np.round(tiles.y_edges * work_h / labels.shape[0]).astype(int).clip(0, work_h))
        noise_var = labelling_noise_variance(decided_y, decided_threshold, work_labels, **work_edges)
        if seg.method != "exact":
            spread = edge_spread_px(decided_y, work_labels == PELLET, work_labels == SINTER, seg.material)
            shift = border_shift_pixels(decided_y, decided_threshold, work_labels, spread_px=spread,
                                        **work_edges) / seg.scale**2
            shift = np.clip(shift, -tiles.pellet, tiles.sinter)
            tiles = replace(tiles, pellet=tiles.pellet + shift, sinter=tiles.sinter - shift)
            moved = float(np.abs(shift[tiles.kept]).sum())
    result: RsdResult = mixing_indices(tiles.shifted(x0, y0), ddof=ddof, particles_per_tile=particles_per_tile,
                                       noise_var=noise_var)
    reasons = material_reasons(labels != BACKGROUND)
    if seg.method in FLOOR_METHODS:
        reasons += outline_reasons(seg.work, work_labels)
    if seg.method != "exact":
        reasons += blur_reasons(edge_spread_px(luma(seg.green), work_labels == PELLET, work_labels == SINTER,
                                               seg.material))
    if is_grayscale(seg.work):
        reasons.append("grayscale image: pellets, sinter and background are told apart by colour as well as "
                       "brightness; measure a colour image")
    status, reasons = _status(reasons)
    outline = tuple(c + (x0, y0) for c in seg.outline())
    return replace(result, status=status, reasons=reasons, roi=roi, mm_per_px=scale, tile_mm=float(tile_mm),
                   origin_mm=(float(origin_mm[0]), float(origin_mm[1])), background=background,
                   background_method=seg.method, working_scale=seg.scale, outline=outline, border_shift_px=moved)
