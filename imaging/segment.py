"""Segmentation of a green-background image into material and background, and of a
mixture into pellets (painted white), sinter (dark) and background.

Colour spaces: material vs background uses the green dominance ``G - max(R, B)``
(1 for pure green, about 0 for the achromatic materials); pellet vs sinter uses the
luma ``Y = 0.299 R + 0.587 G + 0.114 B`` of the material pixels. Both thresholds are
found by Otsu's method unless given.

Dark gaps between particles (shadows in a photo, the background seen between spheres in
a screenshot) are **neither pellet nor sinter**: they are background, for the tile
occupancy too. In a photo a gap is a pixel darker than :data:`GAP_FRACTION` of the
local sinter luma (the mean luma of the sinter pixels around it), so the rule follows
uneven lighting; a flat-coloured screenshot has no such pixels. The blurred rim between
a gap and a pellet passes through the sinter luma; its pixels go to the gap or the pellet,
whichever they are closer to in luma, never to sinter (:func:`resolve_gap_rims`), over a
rim width that follows the photo's measured blur (:func:`edge_spread_px`, :func:`rim_px`).
A gap too thin for its blurred luma to reach the gap level is a thin dark valley; the
pellet rims on its bright side are given back to the pellets (:func:`resolve_thin_valleys`).
With the automatic threshold these decisions are made on the luma divided by the
large-scale illumination (:func:`illumination_map`), so vignetting and side light do not
move them.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy import ndimage
from skimage import filters, morphology

from imaging.io import as_float

log = logging.getLogger(__name__)

#: Labels of :func:`segment_mixture`.
BACKGROUND, PELLET, SINTER = 0, 1, 2
#: A material pixel darker than this fraction of the local sinter luma is a gap (background).
GAP_FRACTION = 0.6
#: Half width (px, at the working resolution) of the blurred rim between a gap and a pellet
#: that is given to the gap or the pellet rather than to sinter (see :func:`resolve_gap_rims`).
RIM_PX = 2


def green_dominance(image):
    """``G - max(R, B)`` of an RGB image in [0, 1]: 1 for pure green, <= 0 for greys."""
    rgb = as_float(image)
    return rgb[..., 1] - np.maximum(rgb[..., 0], rgb[..., 2])


def luma(image):
    """Rec. 601 luma of an RGB image, in [0, 1]."""
    rgb = as_float(image)
    return rgb @ np.array([0.299, 0.587, 0.114], np.float32)


def _split(values):
    """Otsu's two-class split of ``values``: the threshold, the class means and the upper share.

    Otsu's criterion is flat across the gap between the largest value of the lower class
    and the smallest of the upper one; the threshold is put in the middle of that gap, so
    flat colours (rendered screenshots) are split halfway between them rather than on the
    lower one.
    """
    t = filters.threshold_otsu(values)
    above = values > t
    lo_v, hi_v = values[~above], values[above]
    threshold = 0.5 * (float(lo_v.max()) + float(hi_v.min()))
    return threshold, float(lo_v.mean()), float(hi_v.mean()), hi_v.size / values.size


def _otsu(values, lo, hi):
    """Automatic threshold of ``values`` (see :func:`_split`), kept inside [lo, hi]."""
    if values.size == 0 or values.min() == values.max():
        return 0.5 * (lo + hi)
    return float(np.clip(_split(values)[0], lo, hi))


def clean_mask(mask, *, min_size=64, hole_size=64, opening_px=0):
    """Morphological clean-up: optional opening, drop small objects, fill small holes.

    Parameters
    ----------
    mask : ndarray of bool
    min_size : int
        Objects smaller than this (px, 8-connected) are removed; 0 keeps all.
    hole_size : int
        Holes smaller than this (px) are filled; 0 fills none.
    opening_px : int
        Radius of a disc opening applied first; 0 skips it.
    """
    mask = np.asarray(mask, dtype=bool)
    if opening_px > 0:
        mask = ndimage.binary_opening(mask, structure=morphology.disk(opening_px))
    if min_size > 0:
        mask = morphology.remove_small_objects(mask, max_size=min_size - 1, connectivity=2)
    if hole_size > 0:
        mask = morphology.remove_small_holes(mask, max_size=hole_size - 1)
    return mask


def segment_material(image, *, threshold=None, min_size=64, hole_size=64, opening_px=0):
    """Material mask of an image whose background is green.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB image with a (pure or keyed) green background, e.g. from
        :func:`replace_background` or a rendered screenshot.
    threshold : float, optional
        Green-dominance threshold in [0, 1]; pixels below it are material. Default:
        Otsu, limited to [0.15, 0.85].
    min_size, hole_size, opening_px : int
        Clean-up, see :func:`clean_mask`.

    Returns
    -------
    ndarray of bool, shape (H, W)
        True where there is material.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import segment_material
    >>> img = np.zeros((20, 20, 3), np.uint8); img[:] = (0, 255, 0); img[10:] = 255
    >>> int(segment_material(img, min_size=0).sum())
    200
    """
    feature = green_dominance(image)
    if threshold is None:
        threshold = _otsu(feature.ravel(), 0.15, 0.85)
    elif not 0 < threshold < 1:
        raise ValueError(f"material threshold must lie in (0, 1), got {threshold!r}")
    log.debug("material threshold %.3f", threshold)
    return clean_mask(feature < threshold, min_size=min_size, hole_size=hole_size, opening_px=opening_px)


def _bimodal_otsu(values, min_contrast):
    """Otsu threshold of a block if it holds both components (else NaN)."""
    if values.size < 50 or values.min() == values.max():
        return np.nan
    t, low, high, share = _split(values)
    if not 0.05 <= share <= 0.95 or high - low < min_contrast:
        return np.nan
    return t


def luma_threshold_map(y, material, *, block_px, min_contrast=0.25):
    """Pellet/sinter luma threshold per pixel, from Otsu on blocks, for uneven lighting.

    Each ``block_px`` square block that holds both components (Otsu classes of at least
    5% each whose mean lumas differ by ``min_contrast``) gets its own Otsu threshold;
    other blocks take the nearest valid block's; the block values are smoothed and
    interpolated bilinearly to every pixel. With no valid block the global Otsu
    threshold of the material is used everywhere.

    Parameters
    ----------
    y : ndarray of float, shape (H, W)
        Luma (see :func:`luma`).
    material : ndarray of bool, shape (H, W)
    block_px : int
        Block side, px.
    min_contrast : float
        Minimum luma difference of the two classes for a block to count.

    Returns
    -------
    ndarray of float32, shape (H, W)
    """
    height, width = y.shape
    rows, cols = max(1, round(height / block_px)), max(1, round(width / block_px))
    ri = np.linspace(0, height, rows + 1).astype(int)
    ci = np.linspace(0, width, cols + 1).astype(int)
    grid = np.full((rows, cols), np.nan)
    for r in range(rows):
        for c in range(cols):
            block = material[ri[r] : ri[r + 1], ci[c] : ci[c + 1]]
            grid[r, c] = _bimodal_otsu(y[ri[r] : ri[r + 1], ci[c] : ci[c + 1]][block], min_contrast)
    valid = np.isfinite(grid)
    if not valid.any():
        return np.full(y.shape, _otsu(y[material], 0.05, 0.95), np.float32)
    _, (ii, jj) = ndimage.distance_transform_edt(~valid, return_indices=True)
    grid = ndimage.uniform_filter(grid[ii, jj], size=3, mode="nearest") if grid.size > 1 else grid
    return cv2.resize(grid.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)


def dark_gaps(y, sinter, *, sigma_px):
    """Gaps between particles: sinter-class pixels darker than :data:`GAP_FRACTION` of the local sinter luma.

    Parameters
    ----------
    y : ndarray of float, shape (H, W)
        Luma.
    sinter : ndarray of bool, shape (H, W)
        Pixels classed as sinter (the dark class, where gaps fall).
    sigma_px : float
        Gaussian window of the local sinter luma, px.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.segment import dark_gaps
    >>> y = np.full((20, 20), 0.3, np.float32); y[8:11, 8:11] = 0.04
    >>> int(dark_gaps(y, np.ones((20, 20), bool), sigma_px=5).sum())
    9
    """
    weight = cv2.GaussianBlur(sinter.astype(np.float32), (0, 0), sigma_px)
    level = cv2.GaussianBlur(np.where(sinter, y, 0).astype(np.float32), (0, 0), sigma_px) / np.maximum(weight, 1e-6)
    return sinter & (y < GAP_FRACTION * level)


def _smooth(values, sigma_px):
    """Gaussian blur with a large ``sigma_px``, done on an image reduced to about sigma/4 px a pixel."""
    height, width = values.shape
    factor = max(1, int(sigma_px // 4))
    small = cv2.resize(values, (max(1, width // factor), max(1, height // factor)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma_px / factor, borderType=cv2.BORDER_REPLICATE)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)


def illumination_map(y, material, bright, *, sigma_px=None, min_share=0.02):
    """Large-scale illumination of a mixture: the luma it would have if every particle were a pellet.

    The pellet and sinter pixels away from their class borders (eroded by 2 px) estimate the
    light: a pellet's luma as it is, a sinter pixel's divided by the global sinter/pellet
    luma ratio. Both are averaged with Gaussian weights (``sigma_px``, default a sixth of
    the shorter side) and divided by the weight, so segregated regions of either class
    give the light where they are. Dividing the luma by it leaves pellets near 1 and sinter
    near the ratio whatever the vignetting or side light. ``None`` when either class holds
    less than ``min_share`` of the material (nothing to normalise by).

    Parameters
    ----------
    y : ndarray of float32, shape (H, W)
        Luma.
    material : ndarray of bool
    bright : ndarray of bool
        A first pellet guess (e.g. the block threshold map's).
    """
    pellet = material & bright
    sinter = material & ~bright
    n = max(1, int(material.sum()))
    if pellet.sum() < min_share * n or sinter.sum() < min_share * n:
        return None
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    core_p = cv2.erode(pellet.astype(np.uint8), disc) > 0
    core_s = cv2.erode(sinter.astype(np.uint8), disc) > 0
    if not core_p.any() or not core_s.any():
        return None
    ratio = float(np.median(y[core_s])) / max(float(np.median(y[core_p])), 1e-6)
    core_s &= y > 0.6 * ratio * float(np.median(y[core_p]))  # dark gaps do not tell the light
    if sigma_px is None:
        sigma_px = max(16.0, min(y.shape) / 6)
    weight = (core_p | core_s).astype(np.float32)
    value = np.where(core_p, y, 0) + np.where(core_s, y / max(ratio, 1e-3), 0)
    light = _smooth(value.astype(np.float32), sigma_px) / np.maximum(_smooth(weight, sigma_px), 1e-6)
    fallback = float(np.median(y[core_p]))
    light = np.where(_smooth(weight, sigma_px) > 1e-3, light, fallback)
    return np.maximum(light, 1e-3).astype(np.float32)


def edge_spread_px(y, pellet, sinter, material):
    """Blur of a mixture photo, px: the Gaussian sigma of its pellet-sinter edges.

    A step of height ``h`` blurred by a Gaussian of sigma ``s`` has a largest gradient of
    ``h / (s sqrt(2 pi))``; ``h`` is the median pellet luma less the median sinter luma,
    the gradient the 90th percentile of the Sobel gradient on the pixels next to both
    classes, at least 3 px inside the material. Pixel size, JPEG and the particles' own
    shading are included (generated photos: blur 0.7 -> 0.88, 1 -> 1.07, 1.5 -> 1.37,
    2 -> 1.63). ``nan`` when there are fewer than 50 such pixels.
    """
    ring = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
    border = (cv2.dilate(pellet.astype(np.uint8), ring) > 0) & (cv2.dilate(sinter.astype(np.uint8), ring) > 0)
    border &= cv2.erode(material.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    if border.sum() < 50 or not pellet.any() or not sinter.any():
        return float("nan")
    y = np.asarray(y, np.float32)
    gradient = np.hypot(cv2.Sobel(y, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(y, cv2.CV_32F, 0, 1, ksize=3)) / 8
    step = float(np.median(y[pellet]) - np.median(y[sinter]))
    g90 = float(np.percentile(gradient[border], 90))
    return step / (np.sqrt(2 * np.pi) * g90) if g90 > 0 and step > 0 else float("nan")


def rim_px(spread_px):
    """Half width of the gap-pellet rim: the 5-95 % transition of a step blurred by
    ``spread_px`` (1.645 sigma), rounded up, at least :data:`RIM_PX`."""
    if not np.isfinite(spread_px):
        return RIM_PX
    return max(RIM_PX, int(np.ceil(1.645 * spread_px)))


def segment_mixture(image, *, material=None, threshold=None, material_threshold=None, block_px=None, min_size=0):
    """Label pellets (bright), sinter (dark) and background.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB image with a green background.
    material : ndarray of bool, optional
        Material mask; default :func:`segment_material` without clean-up (so that a
        rendered screenshot is labelled exactly).
    threshold : float, optional
        Luma threshold in (0, 1): pellet above it, sinter at or below. Default: a
        threshold map from Otsu on blocks (:func:`luma_threshold_map`), which follows
        uneven lighting.
    material_threshold : float, optional
        Passed to :func:`segment_material` as ``threshold``.
    block_px : int, optional
        Block side of the threshold map; default a quarter of the shorter image side
        (at least 32 px).
    min_size : int
        Pellet or sinter specks smaller than this (px) are given to the other
        component; 0 (default) keeps the pixel classification as it is, which is
        exact for rendered screenshots.

    Returns
    -------
    ndarray of uint8, shape (H, W)
        :data:`BACKGROUND` (0), :data:`PELLET` (1) or :data:`SINTER` (2); dark gaps
        between particles (see :func:`dark_gaps`) are background.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import segment_mixture
    >>> img = np.zeros((10, 30, 3), np.uint8); img[:] = (0, 255, 0)
    >>> img[:, 10:20] = 255; img[:, 20:] = 80
    >>> np.bincount(segment_mixture(img).ravel()).tolist()
    [100, 100, 100]
    """
    return _segment_mixture(image, material=material, threshold=threshold, material_threshold=material_threshold,
                            block_px=block_px, min_size=min_size)[0]


def _segment_mixture(image, *, material, threshold, material_threshold, block_px, min_size):
    """:func:`segment_mixture`'s labels, with the luma and the threshold (map) it decided on."""
    if material is None:
        material = segment_material(image, threshold=material_threshold, min_size=0, hole_size=0)
    material = np.asarray(material, dtype=bool)
    y = luma(image)
    if threshold is None:
        if block_px is None:
            block_px = max(32, min(y.shape) // 4)
        elif not block_px >= 1:
            raise ValueError(f"block_px must be a positive number of pixels, got {block_px!r}")
        threshold = luma_threshold_map(y, material, block_px=int(block_px))
        illumination = illumination_map(y, material, y > threshold)
        if illumination is not None:
            y = y / illumination
            threshold = luma_threshold_map(y, material, block_px=int(block_px), min_contrast=0.25 / 0.9)
        log.debug("pellet/sinter luma threshold %.3f-%.3f", threshold.min(), threshold.max())
    elif not 0 < threshold < 1:
        raise ValueError(f"pellet/sinter threshold must lie in (0, 1), got {threshold!r}")
    pellet = material & (y > threshold)
    if min_size > 0:
        pellet = material & clean_mask(pellet, min_size=min_size, hole_size=min_size)
    labels = np.full(material.shape, BACKGROUND, np.uint8)
    labels[material] = SINTER
    labels[pellet] = PELLET
    sinter = labels == SINTER
    gaps = dark_gaps(y, sinter, sigma_px=max(8.0, min(y.shape) / 16))
    labels[gaps] = BACKGROUND
    if gaps.any():
        spread = edge_spread_px(y, labels == PELLET, sinter & ~gaps, material)
        radius = rim_px(spread)
        if radius > 0:
            # both rules decide by the same half-depth map: computed once
            mid = _half_depth(y.astype(np.float32, copy=False), _disc(radius))
            resolve_gap_rims(labels, y, gaps, radius_px=radius, half_depth=mid)
            resolve_thin_valleys(labels, y, radius_px=radius, half_depth=mid)
    return labels, y, threshold


def _disc(radius_px):
    """Disc of radius ``radius_px`` (the rim width) as an OpenCV structuring element."""
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))


def _half_depth(y, disc):
    """Midpoint of the brightest and darkest luma (float32) within ``disc`` of each pixel:
    where a blurred edge between them lies."""
    return 0.5 * (cv2.dilate(y, disc) + cv2.erode(y, disc))


def resolve_gap_rims(labels, y, gaps, *, radius_px=RIM_PX, half_depth=None):
    """Give the blurred rims between dark gaps and bright pellets to the gap or the pellet, never to sinter.

    A blurred edge from a gap (near black) to a pellet (white) passes through the sinter
    luma, so its middle pixels would be counted as sinter. A sinter-class pixel with both a
    gap pixel and a pellet pixel within ``radius_px`` lies on such a rim: it is pellet
    when it is brighter than the midpoint of the brightest and darkest luma within
    ``radius_px``, background (gap) otherwise. Sinter away from gaps, and sinter next
    to gaps but away from pellets, is left as it is. ``labels`` is changed in place and
    returned.

    Parameters
    ----------
    labels : ndarray of uint8, shape (H, W)
        Labels with the gaps already set to :data:`BACKGROUND`.
    y : ndarray of float32, shape (H, W)
        Luma.
    gaps : ndarray of bool, shape (H, W)
        Dark gaps (see :func:`dark_gaps`).
    radius_px : int
        Half width of the rim, px; 0 leaves the labels as they are.
    half_depth : ndarray of float32, shape (H, W), optional
        That midpoint map for ``y`` and ``radius_px``, where the caller already has it
        (computed here otherwise).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.segment import resolve_gap_rims
    >>> y = np.array([[0.9, 0.9, 0.6, 0.3, 0.05, 0.05, 0.3, 0.3, 0.3, 0.3]], np.float32)
    >>> labels = np.array([[1, 1, 1, 2, 0, 0, 2, 2, 2, 2]], np.uint8)
    >>> resolve_gap_rims(labels, y, labels == 0, radius_px=2).tolist()
    [[1, 1, 1, 0, 0, 0, 2, 2, 2, 2]]
    """
    if radius_px <= 0 or not gaps.any():
        return labels
    disc = _disc(radius_px)
    near_gap = cv2.dilate(gaps.astype(np.uint8), disc) > 0
    near_pellet = cv2.dilate((labels == PELLET).astype(np.uint8), disc) > 0
    rim = (labels == SINTER) & near_gap & near_pellet
    if not rim.any():
        return labels
    y = np.asarray(y, np.float32)
    mid = _half_depth(y, disc) if half_depth is None else half_depth
    labels[rim & (y > mid)] = PELLET
    labels[rim & (y <= mid)] = BACKGROUND
    return labels


def resolve_thin_valleys(labels, y, *, radius_px=RIM_PX, half_depth=None):
    """Give the bright side of thin dark valleys next to pellets to the pellets.

    A gap too narrow for its blurred luma to reach the gap level (:func:`dark_gaps`) shows
    as a thin dark valley, and with a fixed pellet/sinter threshold the pellets' rims on
    either side of it, darkened by the blur, are counted as sinter. A sinter-class
    structure narrower than the rim (removed by an opening with a disc of ``radius_px``)
    with a pellet within ``radius_px`` is such a valley; its pixels brighter than the
    midpoint of the brightest and darkest luma within ``radius_px`` (the valley's half
    depth, where a blurred edge lies) are pellet. The darker ones stay sinter: a thin
    valley may as well be a sliver of sinter between pellets, whose half depth is where
    the pellet/sinter threshold already puts its edges. ``labels`` is changed in place
    and returned.

    Parameters
    ----------
    labels : ndarray of uint8, shape (H, W)
        Labels after :func:`resolve_gap_rims`.
    y : ndarray of float32, shape (H, W)
        Luma (normalised by the illumination where :func:`segment_mixture` does so).
    radius_px : int
        Rim half width, px (:func:`rim_px`); 0 leaves the labels as they are.
    half_depth : ndarray of float32, shape (H, W), optional
        That midpoint map for ``y`` and ``radius_px``, where the caller already has it
        (computed here otherwise).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.segment import resolve_thin_valleys
    >>> y = np.tile(np.array([0.9, 0.9, 0.9, 0.7, 0.45, 0.7, 0.9, 0.9, 0.9], np.float32), (9, 1))
    >>> labels = np.where(y > 0.75, 1, 2).astype(np.uint8)
    >>> resolve_thin_valleys(labels, y, radius_px=2)[4].tolist()
    [1, 1, 1, 1, 2, 1, 1, 1, 1]
    """
    if radius_px <= 0:
        return labels
    disc = _disc(radius_px)
    sinter = (labels == SINTER).astype(np.uint8)
    thin = (sinter > 0) & (cv2.morphologyEx(sinter, cv2.MORPH_OPEN, disc) == 0)
    valley = thin & (cv2.dilate((labels == PELLET).astype(np.uint8), disc) > 0)
    if not valley.any():
        return labels
    y = np.asarray(y, np.float32)
    mid = _half_depth(y, disc) if half_depth is None else half_depth
    labels[valley & (y > mid)] = PELLET
    return labels
