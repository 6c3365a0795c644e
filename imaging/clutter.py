"""Material vs a cluttered background without a plate: isotropic texture, flat regions, local colours.

The texture route of :mod:`imaging.texture` takes every textured region on the floor for
material. Against a cluttered background (posters, tools, cables, flat-coloured shapes)
the edges of the shapes are textured too: they join the material along its outline, and
the shapes they enclose are filled as holes. This route tells the two kinds of texture
apart:

1. **Isotropic texture** (:func:`isotropic_texture`). A bed of particles changes colour in
   every direction at the particle scale (rims, gaps, neighbours); the edge of a
   flat-coloured shape or a bar changes it in one direction only. The smaller eigenvalue
   of the colour structure tensor (window :data:`ISOTROPIC_SIGMA_PX`) measures the change in
   the weakest direction: high in a bed, near the noise on a shape's edge. The **core** is
   where it exceeds :data:`CORE_FRACTION` of the floor rows' value (and the geometric mean of
   the floor's and the smooth part's), connected to the floor, holes filled, then opened
   with a disc of :data:`CORE_OPENING_PX` so that the corners and crossings of shapes next
   to the bed (small isotropic spots) come off.
2. **Flat background** (:func:`flat_background`). Pixels smooth at the fine scale
   (texture of :data:`FLAT_SIGMA_PX` below :data:`FLAT_NOISE_FACTOR` times the noise of the
   background far from the core) connected to pixels outside the core: the interiors of
   the shapes and of the wall, up to a pixel or two from their edges. A smooth patch
   inside the bed (a saturated pellet) is not reached from outside.
3. **The outline by local colours.** The core reaches a few pixels beyond the material
   (the window). Its band (the core less the core eroded by :data:`BAND_DEPTH_PX`) is
   decided pixel by pixel: a band pixel is material when its colour is nearer to the
   nearest-coloured material pixel within :data:`PALETTE_REACH_PX` (the eroded core) than
   to the nearest-coloured background pixel within that reach (flat background and
   everything outside the core). Every shape next to the bed is its own background
   colour, so the boundary lies mid-edge against each, whatever its colour; a blended
   pixel goes to the side it is nearer.

A background counts as cluttered when more than :data:`MAX_QUIET_SHARE` of it away from the
core is textured at the fine scale (:func:`busy_share`: generated smooth walls and boards
with labels, tape and tools give 0.00-0.09, the generated clutter 0.14-0.43). Only then is
this route taken (:func:`imaging.texture.floor_material_and_route`), and the result records
``background_method`` ``"clutter"``.

Known limits: a mixture bed whose surface is rich in sinter (texture a third of the
pellets') loses those regions from the core, and the measurement is then suspect at best
(:func:`imaging.quality.clutter_reasons`); an object of the material's colours touching the
bed is not separated from it.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy import ndimage
from skimage import morphology

from imaging.io import as_float

log = logging.getLogger(__name__)

#: The route recorded as a result's ``background_method`` when the material was found by this module.
CLUTTER_ROUTE = "clutter"
#: Gaussian window (sigma, px at working resolution) of the structure tensor.
ISOTROPIC_SIGMA_PX = 3.0
#: The core is where the isotropic texture exceeds this fraction of the floor rows' median.
CORE_FRACTION = 0.5
#: Radius (px) of the opening of the core: isotropic spots narrower than twice this (crossings
#: and corners of the background's shapes next to the bed) come off.
CORE_OPENING_PX = 12
#: Gaussian window (sigma, px) of the fine texture that finds the flat background regions.
FLAT_SIGMA_PX = 1.5
#: A pixel is flat when its fine texture is below this many times the background's noise.
FLAT_NOISE_FACTOR = 4.0
#: The flat background is not looked for deeper in the core than this (px).
FLAT_CORE_DEPTH_PX = 6
#: Depth (px) of the core's band decided by local colours.
BAND_DEPTH_PX = 7
#: Farthest (px) a band pixel looks for the material and background colours it is compared with.
PALETTE_REACH_PX = 10
#: The bed's colours are those of the core eroded by this (px) and of the floor rows ...
PALETTE_CORE_DEPTH_PX = 20
#: ... quantised to this many levels per channel (bins seen at least :data:`PALETTE_MIN_COUNT` times);
PALETTE_LEVELS = 32
PALETTE_MIN_COUNT = 3
#: a pixel of the mask farther than this (RGB in [0, 1]) from every colour of the bed is no
#: part of it (a shape's corner or a bar left in the core) and is cut.
MAX_FOREIGN_DISTANCE = 0.15
#: Radius (px) of the final opening: hairlines of a shape's edge left on the outline come off.
FINAL_OPENING_PX = 2
#: Largest share of the background away from the core textured at the fine scale for a
#: background to count as quiet (the texture route); more is clutter (this route).
MAX_QUIET_SHARE = 0.11
#: Distance (px) from the core beyond which the background is sampled for :func:`busy_share`.
BUSY_MARGIN_PX = 15
#: A background pixel is busy when its fine texture exceeds this many times the background's
#: median and this fraction of the floor rows' fine texture.
BUSY_NOISE_FACTOR = 4.0
BUSY_FLOOR_FRACTION = 0.4


def _disc(radius):
    return morphology.disk(max(1, int(round(radius)))).astype(np.uint8)


def _seed_rows(height):
    return max(3, height // 25)


def _floor_connected(mask, seed_rows):
    lab, n = ndimage.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return mask
    floor = np.unique(lab[-seed_rows:])
    kept = np.pad(np.isin(lab, floor[floor > 0]), ((0, 1), (1, 1)), constant_values=True)
    return ndimage.binary_fill_holes(kept)[:-1, 1:-1]


def _texture(rgb, sigma):
    smooth = cv2.GaussianBlur(rgb, (0, 0), 1.0)
    mean = cv2.GaussianBlur(smooth, (0, 0), sigma)
    mean2 = cv2.GaussianBlur(smooth * smooth, (0, 0), sigma)
    return np.sqrt(np.maximum(mean2 - mean * mean, 0.0).mean(axis=2))


def isotropic_texture(image, *, sigma=ISOTROPIC_SIGMA_PX):
    """Colour change in the weakest direction: the square root of the smaller eigenvalue of the
    colour structure tensor over a Gaussian window.

    The gradients of R, G and B (Sobel, after a blur of 1 px) are summed into one tensor per
    pixel and averaged over the window. A straight edge or a bar has all its gradient in one
    direction (smaller eigenvalue near 0); particles, gaps and rims have it in all.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB image (uint8, uint16 or float in [0, 1]).
    sigma : float
        Window sigma, px.

    Returns
    -------
    ndarray of float32, shape (H, W)

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.clutter import isotropic_texture
    >>> edge = np.zeros((60, 60, 3), np.float32); edge[:, 30:] = 1.0  # a straight edge
    >>> float(isotropic_texture(edge)[30, 30]) < 1e-3
    True
    >>> stripes = (np.indices((60, 60)).sum(axis=0) // 4 % 2).astype(np.float32)  # diagonal bars
    >>> float(isotropic_texture(np.repeat(stripes[..., None], 3, 2))[30, 30]) < 1e-3
    True
    >>> i, j = np.indices((60, 60))
    >>> chequer = ((i // 4 + j // 4) % 2).astype(np.float32)  # a change in every direction
    >>> float(isotropic_texture(np.repeat(chequer[..., None], 3, 2))[30, 30]) > 0.05
    True
    """
    rgb = cv2.GaussianBlur(as_float(image), (0, 0), 1.0)
    gx = cv2.Sobel(rgb, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(rgb, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    jxx = cv2.GaussianBlur((gx * gx).sum(axis=2), (0, 0), sigma)
    jyy = cv2.GaussianBlur((gy * gy).sum(axis=2), (0, 0), sigma)
    jxy = cv2.GaussianBlur((gx * gy).sum(axis=2), (0, 0), sigma)
    trace = jxx + jyy
    spread = np.sqrt((jxx - jyy) ** 2 + 4.0 * jxy * jxy)
    return np.sqrt(np.maximum(0.5 * (trace - spread), 0.0))


def isotropic_core(image, *, seed_rows=None):
    """The region textured in every direction that rests on the floor (see the module docstring, 1).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB photo of the ROI, the material on its bottom rows.
    seed_rows : int, optional
        Floor rows; default 1/25 of the height, at least 3.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Examples
    --------
    >>> from imaging.synthetic import photo_like, slope_image
    >>> sample = slope_image(angle_deg=30.0, seed=3)
    >>> core = isotropic_core(photo_like(sample, seed=4).image)
    >>> bool(((core != (sample.labels > 0)).mean()) < 0.06)  # it reaches a few px beyond the material
    True
    """
    rgb = as_float(image)
    height, width = rgb.shape[:2]
    seed_rows = _seed_rows(height) if seed_rows is None else seed_rows
    iso = isotropic_texture(rgb)
    floor = float(np.median(iso[-seed_rows:, width // 4: width - width // 4]))
    smooth = float(np.percentile(iso, 5))
    core = _floor_connected(iso > max(np.sqrt(floor * smooth), CORE_FRACTION * floor), seed_rows)
    core = cv2.morphologyEx(core.astype(np.uint8), cv2.MORPH_OPEN, _disc(CORE_OPENING_PX)) > 0
    return _floor_connected(core, seed_rows)


def busy_share(image, core, *, seed_rows=None):
    """Share of the background away from ``core`` that is textured at the fine scale.

    Background is the ROI farther than :data:`BUSY_MARGIN_PX` from the core; a pixel is busy
    when its texture at :data:`FLAT_SIGMA_PX` exceeds :data:`BUSY_NOISE_FACTOR` times that
    background's median (its noise) and :data:`BUSY_FLOOR_FRACTION` of the floor rows'.

    Returns
    -------
    float
        0 when no background is left (the core covers the ROI).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.clutter import busy_share
    >>> rng = np.random.default_rng(0)
    >>> img = (0.5 + rng.normal(0, 0.01, (100, 100, 3))).astype(np.float32)  # a wall with sensor noise
    >>> img[70:] = rng.random((30, 100, 3))  # the bed
    >>> core = np.zeros((100, 100), bool); core[70:] = True
    >>> busy_share(img, core)
    0.0
    >>> img[10:20, 10:40] = 0.9; img[30:45, 50:90] = 0.1  # two flat posters: their edges are busy
    >>> busy_share(img, core) > 0.2
    True

    The wall's noise is the background's median texture, so a background more than half
    of it busy reads as quiet (the texture route is then taken, as without this module).
    """
    rgb = as_float(image)
    seed_rows = _seed_rows(rgb.shape[0]) if seed_rows is None else seed_rows
    far = ~(cv2.dilate(np.asarray(core, np.uint8), _disc(BUSY_MARGIN_PX)) > 0)
    if not far.any():
        return 0.0
    fine = _texture(rgb, FLAT_SIGMA_PX)
    floor = float(np.median(fine[-seed_rows:]))
    busy = fine > max(BUSY_NOISE_FACTOR * float(np.median(fine[far])), BUSY_FLOOR_FRACTION * floor)
    return float(np.mean(busy[far]))


def flat_background(image, core):
    """Smooth regions reached from outside ``core``: the wall and the flat shapes on it (module docstring, 2).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.clutter import flat_background
    >>> rng = np.random.default_rng(0)
    >>> img = (0.5 + rng.normal(0, 0.01, (100, 100, 3))).astype(np.float32); img[70:] = rng.random((30, 100, 3))
    >>> img[20:40, 20:60] = (0.9, 0.2, 0.2)  # a red poster
    >>> core = np.zeros((100, 100), bool); core[66:] = True
    >>> flat = flat_background(img, core)
    >>> bool(flat[30, 40]), bool(flat[10, 50]), bool(flat[90, 50])
    (True, True, False)
    """
    rgb = as_float(image)
    core = np.asarray(core, bool)
    fine = _texture(rgb, FLAT_SIGMA_PX)
    far = ~(cv2.dilate(core.astype(np.uint8), _disc(BUSY_MARGIN_PX)) > 0)
    noise = float(np.median(fine[far])) if far.any() else float(np.percentile(fine, 5))
    flat = fine < FLAT_NOISE_FACTOR * noise
    flat &= ~(cv2.erode(core.astype(np.uint8), _disc(FLAT_CORE_DEPTH_PX)) > 0)
    lab, _ = ndimage.label(flat)
    seeds = np.unique(lab[~core])
    return np.isin(lab, seeds[seeds > 0])


def _offsets(reach):
    """Integer offsets on rings of radius 1 .. ``reach`` px, about 16 per ring at the outermost."""
    out = set()
    for radius in range(1, int(reach) + 1):
        count = max(8, int(round(16 * radius / reach)))
        for angle in np.linspace(0.0, 2 * np.pi, count, endpoint=False):
            out.add((int(round(radius * np.sin(angle))), int(round(radius * np.cos(angle)))))
    out.discard((0, 0))
    return sorted(out)


def nearest_colour_distance(colours, rows, cols, reference, *, reach=PALETTE_REACH_PX):
    """For each pixel (``rows``, ``cols``), the smallest colour distance to a pixel of ``reference``
    within ``reach`` px (``inf`` where there is none).

    Parameters
    ----------
    colours : ndarray of float32, shape (H, W, 3)
    rows, cols : ndarray of int
        The pixels asked for.
    reference : ndarray of bool, shape (H, W)
    reach : float
        Largest offset, px (sampled on rings, see the source).

    Returns
    -------
    ndarray of float32

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.clutter import nearest_colour_distance
    >>> img = np.zeros((20, 20, 3), np.float32); img[:, 10:] = 1.0
    >>> ref = np.zeros((20, 20), bool); ref[:, 15:] = True
    >>> d = nearest_colour_distance(img, np.array([5, 5]), np.array([12, 2]), ref, reach=5)
    >>> d.tolist()
    [0.0, inf]
    """
    height, width = reference.shape
    best = np.full(rows.size, np.inf, np.float32)
    own = colours[rows, cols]
    for dy, dx in _offsets(reach):
        r, c = rows + dy, cols + dx
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        r, c = np.clip(r, 0, height - 1), np.clip(c, 0, width - 1)
        usable = inside & reference[r, c]
        distance = np.linalg.norm(colours[r, c] - own, axis=1)
        best = np.where(usable & (distance < best), distance, best)
    return best


def foreign_colour_distance(colours, bed):
    """Distance (RGB in [0, 1]) of every pixel's colour to the nearest colour seen in ``bed``.

    The colours of ``bed`` are quantised to :data:`PALETTE_LEVELS` levels per channel; the bins
    seen at least :data:`PALETTE_MIN_COUNT` times are the bed's palette, and each pixel gets the
    Euclidean distance of its bin to the nearest palette bin (in level units / levels).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.clutter import foreign_colour_distance
    >>> img = np.zeros((10, 10, 3), np.float32); img[:5] = 0.9; img[5:, :5] = 0.2; img[5:, 5:] = (0.8, 0.2, 0.1)
    >>> bed = np.zeros((10, 10), bool); bed[:5] = True; bed[5:, :5] = True
    >>> d = foreign_colour_distance(img, bed)
    >>> float(d[0, 0]), float(d[7, 2]), bool(d[7, 7] > 0.5)
    (0.0, 0.0, True)
    """
    levels = PALETTE_LEVELS
    q = np.clip((np.asarray(colours, np.float32) * levels).astype(np.int32), 0, levels - 1)
    index = (q[..., 0] * levels + q[..., 1]) * levels + q[..., 2]
    counts = np.bincount(index[np.asarray(bed, bool)], minlength=levels ** 3).reshape(levels, levels, levels)
    seen = counts >= PALETTE_MIN_COUNT
    if not seen.any():
        return np.zeros(index.shape, np.float32)
    distance = ndimage.distance_transform_edt(~seen).astype(np.float32) / levels
    return distance.ravel()[index]


def material_in_clutter(image, *, core=None):
    """Material mask of a photo against a cluttered background, without plate or screen.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB photo of the ROI, the material on its bottom rows.
    core : ndarray of bool, optional
        :func:`isotropic_core` of the image, if the caller has it.

    Returns
    -------
    ndarray of bool, shape (H, W)
        True for material: the core, its band decided by local colours (module docstring,
        3), connected to the floor, holes filled, hairlines opened away.

    Examples
    --------
    >>> from imaging.synthetic import photo_like, slope_image
    >>> sample = slope_image(angle_deg=30.0, seed=3)
    >>> photo = photo_like(sample, background="clutter", seed=4)
    >>> mask = material_in_clutter(photo.image)
    >>> bool((mask != (sample.labels > 0)).mean() < 0.05)
    True
    """
    rgb = as_float(image)
    height = rgb.shape[0]
    seed_rows = _seed_rows(height)
    core = isotropic_core(rgb, seed_rows=seed_rows) if core is None else np.asarray(core, bool)
    flat = flat_background(rgb, core)
    reference_background = flat | ~core
    inner = cv2.erode(core.astype(np.uint8), _disc(BAND_DEPTH_PX)) > 0
    inner[-seed_rows:] |= core[-seed_rows:]
    band = core & ~inner & ~flat
    colours = cv2.GaussianBlur(rgb, (0, 0), 1.0)
    rows, cols = np.nonzero(band)
    to_material = nearest_colour_distance(colours, rows, cols, inner)
    to_background = nearest_colour_distance(colours, rows, cols, reference_background)
    material = inner.copy()
    material[rows, cols] = to_material <= to_background
    bed = cv2.erode(core.astype(np.uint8), _disc(PALETTE_CORE_DEPTH_PX)) > 0
    bed[-seed_rows:] = True
    material &= foreign_colour_distance(colours, bed) <= MAX_FOREIGN_DISTANCE
    material = _floor_connected(material, seed_rows)
    material = cv2.morphologyEx(material.astype(np.uint8), cv2.MORPH_OPEN, _disc(FINAL_OPENING_PX)) > 0
    log.debug("clutter: core %.3f of the ROI, flat background %.3f, band %d px, material %.3f",
              core.mean(), flat.mean(), rows.size, material.mean())
    return _floor_connected(material, seed_rows)
