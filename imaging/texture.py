"""Material vs background without a plate or a screen: the granular region resting on the floor.

The material is the textured region that touches the ROI's bottom rows (the rig floor);
the background is whatever lies above it, smooth (a painted wall, a board, a gradient of
light, vignetting) or not (labels, tape, tools). Two cues are used together:

1. **Texture.** The local standard deviation of the colour (RMS over the R, G and B
   channels, after a light blur that removes sensor noise and JPEG blocks) over a Gaussian
   window of :data:`TEXTURE_SIGMA_PX`; for grey content it equals that of the luma, and it
   also sees particles that differ from the wall in hue only (neutral sinter against a
   blue-grey wall of the same brightness, white pellets against an off-white wall).
   A bed of particles has it high everywhere (rims, shadows, particle-to-particle
   changes); a wall has it near the noise floor. The threshold lies halfway (on a log
   scale) between the texture of the floor rows and the smooth part of the ROI, and no
   threshold is found at all when the floor rows are not textured (an empty rig, a plain
   frame): then there is no material. Textured regions that do not connect to the floor
   (a printed label, tools on the wall) are dropped.
2. **Colour.** The texture window smears the mask a few pixels beyond the material; its
   boundary band (the mask less the mask eroded by :data:`INNER_DEPTH` windows) is decided
   by colour (:func:`boundary_by_colour`): a pixel is background when it is a blend of the
   background seen outside (the nearest pixel of sure background, so gradients and
   vignetting are followed) and the material inside it (the nearest pixel of the eroded
   mask) with less than half of the material in it, so the boundary lies mid-edge also
   where the background is as dark as sinter; a pixel that is no such blend (another
   particle) is material. Deeper in, and where background and material differ by less
   than :data:`MIN_EDGE_CONTRAST`, a pixel is background when its colour is within a
   tolerance of the background's (this cuts a label or tool that the texture window
   joined to the crest along its background-coloured gap). Where the material's own
   colour mostly cannot be told from the background's (white pellets on a white wall)
   only the blend rule is applied, and texture decides the rest.

A bed whose floor rows are too smooth for the texture threshold (dark sinter of one
colour: texture 0.010-0.015 against a wall's 0.004) is found by colour instead
(:func:`material_by_colour`): the background is grown from the ROI's top rows over the
pixels of its local colour, the material is what it leaves on the floor, and that must be
textured (more than the background) and the background mostly one smooth surface.
Against a busy background (clutter: flat-coloured shapes, bars, posters; more than
:data:`imaging.clutter.MAX_QUIET_SHARE` of the background textured) the textured edges of
the shapes would join the material; the bed is then found by :mod:`imaging.clutter`
(isotropic texture, flat background regions, the outline by local colours). Which route
found the bed is returned by :func:`floor_material_and_route` and recorded as a result's
``background_method`` (``"texture"``, ``"colour"`` or ``"clutter"``).

Holes enclosed by the material are filled: the scene cannot be seen through a bed, and
dark gaps between particles are a matter for :func:`imaging.segment.segment_mixture`.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy import ndimage
from skimage import morphology

from imaging import clutter as _clutter
from imaging.errors import NoMaterialError
from imaging.io import as_float

log = logging.getLogger(__name__)

#: The routes of :func:`floor_material_and_route`, recorded as a result's ``background_method``:
#: the bed found by its texture, or (floor rows too smooth) by colour (:func:`material_by_colour`).
TEXTURE_ROUTE = "texture"
COLOUR_ROUTE = "colour"
#: Gaussian window (sigma, px at working resolution) of the local texture measure.
TEXTURE_SIGMA_PX = 3.0
#: Floor rows whose texture is below this (colour std in [0, 1]) hold no granular material.
MIN_TEXTURE = 0.02
#: What to do when the floor is not textured enough for this method.
NO_TEXTURE_ADVICE = ("if material is there (a bed of fine or dark particles such as sinter shows too little "
                     "texture), measure it with a background plate (photo of the empty rig) or a colour screen")
#: The floor's texture must exceed the smooth part of the ROI by this factor.
MIN_TEXTURE_CONTRAST = 2.5
#: Colour distance (RGB in [0, 1]) below which a band pixel matches the background.
COLOUR_TOLERANCE = 0.10
#: Farthest from sure background (in texture window sigmas) that a pixel is still compared
#: with its colour: far enough to reach across a label or tool joined to the crest.
COLOUR_REACH = 40
#: Share of the material's pixels that must differ from the background for the colour cue.
MIN_COLOUR_SEPARATION = 0.8
#: Depth (in texture window sigmas) of the mask's boundary band decided by the colour of
#: the background against that of the material inside it (:func:`boundary_by_colour`):
#: the texture at half the window reaches 4-5 px beyond the edge, so 7 px reaches about
#: 2-3 px into the material.
INNER_DEPTH = 7.0 / 3.0
#: A band pixel is decided by colour only when it is a blend of the two colours: within this
#: colour distance of the segment between them (a pellet next to sinter that is nearer to the
#: edge is not, nor a sinter pixel darker than the wall next to a pellet).
BLEND_TOLERANCE = 0.05
#: Smallest colour distance of the background and the material inside the band for that
#: decision; where they are closer, the tolerance rule (or texture) decides.
MIN_EDGE_CONTRAST = 0.05
#: :func:`material_by_colour` (a floor too smooth for the texture threshold, such as a bed
#: of sinter): a pixel joins the background grown from the ROI's top rows when its log-RGB
#: colour is within this distance of the background around it (sinter against a grey board
#: about 1.0, against the darkest corner of the generated gradient wall, of the sinter's
#: luma, 0.26).
GROWN_BACKGROUND_TOLERANCE = 0.12
#: Gaussian window (sigma, a fraction of the ROI's shorter side: 8 px on 400 rows) of the
#: local background colour the grown background follows; relative, so that a gradient of
#: light is followed in the same number of growth steps at any resolution.
GROWN_BACKGROUND_WINDOW = 0.02
#: Gaussian sigma (px) of the smoothing before the colours are compared (noise, JPEG, gaps).
GROWN_COLOUR_SMOOTH_PX = 1.5
#: Erosion (px) of the grown background before its colour is averaged: blended edge pixels
#: (a label's print) do not shift the local background colour.
GROWN_CORE_PX = 2
#: Most growth steps of the background.
GROWN_STEPS = 12
#: Depth (px) of the outline band decided by the blend rule (:func:`boundary_by_colour`).
GROWN_BAND_PX = 5.0
#: A bed found by colour must be this many times as textured (median) as the background.
MIN_BED_TEXTURE_RATIO = 1.5
#: Largest share of the ROI outside the bed that is neither grown background nor bed:
#: regions of other colours (labels, tape, tools) not reached from the top rows. Generated
#: smooth walls with up to three such objects give 0.04-0.08, clutter 0.087-0.39 (a thin
#: margin: the one generated clutter photo found below it is `suspect` by the edge gates).
MAX_OTHER_COLOUR_SHARE = 0.09


def texture_energy(image, *, sigma=TEXTURE_SIGMA_PX):
    """Local standard deviation of the colour over a Gaussian window.

    The RMS over the three channels of each channel's local standard deviation, after a
    Gaussian blur of 1 px: the luma's for grey content, more where the colour changes at
    constant brightness.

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
    >>> from imaging.texture import texture_energy
    >>> flat = np.full((40, 40, 3), 0.5, np.float32)
    >>> float(texture_energy(flat).max())
    0.0
    >>> chequer = np.indices((40, 40)).sum(axis=0) // 4 % 2
    >>> round(float(texture_energy(np.repeat(chequer[..., None], 3, 2).astype(np.float32))[20, 20]), 2)
    0.25
    >>> hue = np.where(chequer[..., None] == 1, (0.20, 0.25, 0.30), (0.25, 0.24, 0.23)).astype(np.float32)
    >>> round(float(texture_energy(hue)[20, 20]), 3)  # luma 0.241 and 0.242: only the hue changes
    0.012
    """
    rgb = cv2.GaussianBlur(as_float(image), (0, 0), 1.0)
    mean = cv2.GaussianBlur(rgb, (0, 0), sigma)
    mean2 = cv2.GaussianBlur(rgb * rgb, (0, 0), sigma)
    return np.sqrt(np.maximum(mean2 - mean * mean, 0.0).mean(axis=2))


def _seed_rows(height):
    return max(3, height // 25)


def floor_texture(image, *, sigma=TEXTURE_SIGMA_PX, energy=None):
    """Texture of an image, of its floor rows and of its smooth part; raise if the floor is not textured.

    The floor is the middle half of the bottom rows (1/25 of the height, at least 3); the
    smooth part is the 5th percentile of the texture.

    Returns
    -------
    energy : ndarray of float32
        :func:`texture_energy` of the image.
    floor, smooth : float

    ``energy``, when given, is the image's :func:`texture_energy` at ``sigma`` (computed by the
    caller, who needs it too).

    Raises
    ------
    NoMaterialError
        If the floor's texture is below :data:`MIN_TEXTURE` or below
        :data:`MIN_TEXTURE_CONTRAST` times the smooth part's (a plain frame, an empty rig).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.texture import floor_texture
    >>> floor_texture(np.full((100, 100, 3), 255, np.uint8))
    Traceback (most recent call last):
    ...
    imaging.errors.NoMaterialError: no textured material on the floor of the ROI (texture 0.000 of the bottom rows, 0.000 of the smooth part; material needs >= 0.02 and 2.5 x the smooth part); if material is there ...
    """
    rgb = as_float(image)
    height, width = rgb.shape[:2]
    if height < 8 * sigma or width < 8 * sigma:
        raise NoMaterialError(f"ROI of {width} x {height} px is too small for the texture measure (sigma {sigma} px)")
    if energy is None:
        energy = texture_energy(rgb, sigma=sigma)
    rows = _seed_rows(height)
    floor = float(np.median(energy[-rows:, width // 4 : width - width // 4]))
    smooth = float(np.percentile(energy, 5))
    log.debug("texture: floor %.4f, smooth part %.4f", floor, smooth)
    if floor < MIN_TEXTURE or floor < MIN_TEXTURE_CONTRAST * smooth:
        raise NoMaterialError(
            f"no textured material on the floor of the ROI (texture {floor:.3f} of the bottom rows, "
            f"{smooth:.3f} of the smooth part; material needs >= {MIN_TEXTURE:g} and "
            f"{MIN_TEXTURE_CONTRAST:g} x the smooth part); {NO_TEXTURE_ADVICE}"
        )
    return energy, floor, smooth


def floor_components(mask):
    """The components of a material mask that reach the ROI's floor (its bottom rows).

    Objects that do not connect to the material on the floor (labels, tape or tools in
    the background, seen in front of a screen or missed by a plate) are dropped; holes
    are left as they are.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.texture import floor_components
    >>> m = np.zeros((100, 50), bool); m[60:] = True; m[10:20, 5:15] = True
    >>> int(floor_components(m).sum())
    2000
    """
    mask = np.asarray(mask, dtype=bool)
    lab, n = ndimage.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return mask
    floor = np.unique(lab[-_seed_rows(mask.shape[0]):])
    return np.isin(lab, floor[floor > 0])


def _floor_connected(mask, seed_rows):
    """The components of ``mask`` that reach into the bottom ``seed_rows`` rows, with every
    background region that does not reach the top row filled (the floor and the sides
    count as closed: nothing is seen through the bed)."""
    lab, n = ndimage.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return mask
    floor = np.unique(lab[-seed_rows:])
    kept = np.pad(np.isin(lab, floor[floor > 0]), ((0, 1), (1, 1)), constant_values=True)
    return ndimage.binary_fill_holes(kept)[:-1, 1:-1]


def _disc(radius):
    return morphology.disk(max(1, int(round(radius))))


def floor_material(image, *, sigma=TEXTURE_SIGMA_PX, tolerance=COLOUR_TOLERANCE):
    """Material mask of a photo without plate or screen: the textured region on the floor.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB photo of the region of interest, the material standing on its bottom rows.
    sigma : float
        Texture window sigma, px (see :func:`texture_energy`).
    tolerance : float
        Colour distance (RGB in [0, 1]) below which a pixel of the boundary band is
        background.

    Returns
    -------
    ndarray of bool, shape (H, W)
        True for material.

    Raises
    ------
    NoMaterialError
        If the floor rows are not textured and :func:`material_by_colour` finds no bed
        either (an empty rig, a plain frame).

    Examples
    --------
    >>> from imaging.synthetic import photo_like, slope_image
    >>> sample = slope_image(angle_deg=30.0, material="mixture", seed=3)
    >>> photo = photo_like(sample, background="wall", seed=4)
    >>> mask = floor_material(photo.image)
    >>> bool((mask != (sample.labels > 0)).mean() < 0.01)
    True
    """
    return floor_material_and_route(image, sigma=sigma, tolerance=tolerance)[0]


def floor_material_and_route(image, *, sigma=TEXTURE_SIGMA_PX, tolerance=COLOUR_TOLERANCE, clutter=True):
    """:func:`floor_material`'s mask and the route that found it.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB photo of the region of interest, the material standing on its bottom rows.
    sigma, tolerance : float
        As for :func:`floor_material`.
    clutter : bool
        Look whether the background is busy (:func:`imaging.clutter.busy_share`) and, if it
        is, find the material with :func:`imaging.clutter.material_in_clutter`; False keeps
        to the texture route whatever the background.

    Returns
    -------
    material : ndarray of bool, shape (H, W)
        True for material.
    route : {"texture", "colour", "clutter"}
        :data:`TEXTURE_ROUTE` where the floor rows were textured enough for the texture
        threshold, :data:`COLOUR_ROUTE` where they were not and :func:`material_by_colour`
        found the bed (a bed of sinter on a smooth board or wall),
        :data:`imaging.clutter.CLUTTER_ROUTE` where the floor was textured and the
        background busy (more than :data:`imaging.clutter.MAX_QUIET_SHARE` of it textured).

    Raises
    ------
    NoMaterialError
        As :func:`floor_material`.

    Examples
    --------
    >>> from imaging.synthetic import photo_like, slope_image
    >>> sample = slope_image(angle_deg=33.0, material="sinter", seed=4)
    >>> photo = photo_like(sample, background="board", jpeg_quality=75, gaps=True, seed=5)
    >>> floor_material_and_route(photo.image)[1]
    'colour'
    """
    rgb = as_float(image)
    energy = texture_energy(rgb, sigma=sigma)  # once, for the texture route and the colour route alike
    try:
        energy, floor, smooth = floor_texture(rgb, sigma=sigma, energy=energy)
    except NoMaterialError as untextured:
        return material_by_colour(rgb, untextured=untextured, sigma=sigma, energy=energy), COLOUR_ROUTE
    seed_rows = _seed_rows(rgb.shape[0])
    if clutter:
        core = _clutter.isotropic_core(rgb, seed_rows=seed_rows)
        busy = _clutter.busy_share(rgb, core, seed_rows=seed_rows)
        log.debug("texture: busy share of the background %.3f (quiet up to %g)", busy, _clutter.MAX_QUIET_SHARE)
        if busy > _clutter.MAX_QUIET_SHARE:
            return _clutter.material_in_clutter(rgb, core=core), _clutter.CLUTTER_ROUTE
    threshold = float(np.sqrt(floor * max(smooth, 0.25 * MIN_TEXTURE)))
    coarse = _floor_connected(energy > threshold, seed_rows)
    if not coarse.any():
        raise NoMaterialError("no textured region reaches the floor of the ROI")
    return _refine_by_colour(rgb, coarse, sigma, tolerance, seed_rows), TEXTURE_ROUTE


def _refine_by_colour(rgb, coarse, sigma, tolerance, seed_rows):
    """Cut the texture mask down to the pixels textured at half the window, then decide its
    boundary by colour (see the module docstring and :func:`boundary_by_colour`)."""
    fine_energy = texture_energy(rgb, sigma=0.5 * sigma)
    floor = float(np.median(fine_energy[-seed_rows:]))
    material = coarse & (fine_energy > np.sqrt(floor * max(float(np.percentile(fine_energy, 5)), 0.25 * MIN_TEXTURE)))
    sure_background = ~(cv2.dilate(coarse.astype(np.uint8), _disc(3 * sigma).astype(np.uint8)) > 0)
    core = ndimage.binary_erosion(coarse, structure=_disc(3 * sigma), border_value=1)
    if sure_background.sum() >= 0.01 * coarse.size and core.any():
        smooth = cv2.GaussianBlur(rgb, (0, 0), 1.0)
        reach, (ii, jj) = ndimage.distance_transform_edt(~sure_background, return_indices=True)
        background = smooth[ii, jj]
        distance = np.linalg.norm(smooth - background, axis=2)
        ring = core & ~ndimage.binary_erosion(core, structure=_disc(3 * sigma), border_value=1)
        separation = float(np.mean(distance[ring] > tolerance)) if ring.any() else 0.0
        log.debug("colour separation of material and background: %.3f", separation)
        within = reach <= COLOUR_REACH * sigma
        if separation >= MIN_COLOUR_SEPARATION:
            cut = within & (distance <= tolerance)
        else:
            cut = np.zeros_like(material)
        # untextured particle interiors (holes of the fine mask) are decided with their edge
        material = _floor_connected(material, seed_rows)
        band, behind = boundary_by_colour(smooth, background, material, depth_px=INNER_DEPTH * sigma)
        cut = np.where(band & within, behind, cut)
        material &= ~cut
    material = morphology.remove_small_objects(material, max_size=int(4 * sigma * sigma), connectivity=2)
    return _floor_connected(material, seed_rows)


def _local_colour(values, mask, sigma):
    """Gaussian-weighted mean of ``values`` over ``mask``, extended to the pixels far from it by the
    nearest pixel where it is defined; computed on a grid of about a quarter of ``sigma`` (it is
    smooth on that scale) and brought back by bilinear interpolation."""
    height, width = mask.shape
    step = max(1, int(sigma // 4))
    size = (max(1, width // step), max(1, height // step))
    weight = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    total = cv2.resize(values * mask[..., None], size, interpolation=cv2.INTER_AREA)
    weight = cv2.GaussianBlur(weight, (0, 0), sigma / step)
    mean = cv2.GaussianBlur(total, (0, 0), sigma / step) / np.maximum(weight, 1e-6)[..., None]
    _, (ii, jj) = ndimage.distance_transform_edt(weight <= 0.05, return_indices=True)
    return cv2.resize(mean[ii, jj], (width, height), interpolation=cv2.INTER_LINEAR)


def _top_connected(mask, seed_rows):
    lab, _ = ndimage.label(mask, structure=np.ones((3, 3)))
    top = np.unique(lab[:seed_rows])
    return np.isin(lab, top[top > 0])


def material_by_colour(image, *, untextured=None, sigma=TEXTURE_SIGMA_PX, tolerance=GROWN_BACKGROUND_TOLERANCE,
                       energy=None):
    """Material mask of a photo whose bed is too smooth for the texture threshold (sinter).

    The background is grown from the ROI's top rows (which must show background): a pixel
    joins it when its colour (log RGB, after a blur of :data:`GROWN_COLOUR_SMOOTH_PX`) is
    within ``tolerance`` of the local background colour (Gaussian mean over the grown
    background, eroded by :data:`GROWN_CORE_PX`, window :data:`GROWN_BACKGROUND_WINDOW`;
    beyond its reach the nearest such mean), and it is connected to the top rows; the
    growth is repeated until it stops (at most :data:`GROWN_STEPS` times), so a gradient of
    light or vignetting is followed. The material is what is not background and reaches
    the floor rows, holes filled; its outline band (:data:`GROWN_BAND_PX`) is then decided
    by :func:`boundary_by_colour` against the local background colour, so the boundary lies
    mid-edge. Log colours compare hue and brightness relative to the light: neutral sinter
    against a blue-grey wall of its own luma is 0.26 away, against a grey board about 1.

    Texture and colour together: the bed found must be textured (median texture at least
    :data:`MIN_BED_TEXTURE_RATIO` times the background's; a smooth strip of another colour on
    the floor is not a bed), and the background must be mostly one smooth surface (at most
    :data:`MAX_OTHER_COLOUR_SHARE` of the ROI outside the bed in regions of other colours:
    clutter is refused rather than measured).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB photo of the region of interest, background on its top rows, the material
        standing on its bottom rows.
    untextured : NoMaterialError, optional
        The texture measure's refusal, repeated in this function's own.
    sigma : float
        Texture window sigma, px (see :func:`texture_energy`).
    tolerance : float
        Log-RGB distance below which a pixel is background.
    energy : ndarray, optional
        The image's :func:`texture_energy` at ``sigma``, if the caller has it.

    Returns
    -------
    ndarray of bool, shape (H, W)
        True for material.

    Raises
    ------
    NoMaterialError
        If no bed is found, it is not textured, or the background is not one smooth surface.
    ValueError
        If ``tolerance`` is not positive.

    Examples
    --------
    >>> from imaging.synthetic import photo_like, slope_image
    >>> sample = slope_image(angle_deg=33.0, material="sinter", seed=4)
    >>> photo = photo_like(sample, background="board", jpeg_quality=75, gaps=True, seed=5)
    >>> mask = material_by_colour(photo.image)
    >>> bool((mask != (sample.labels > 0)).mean() < 0.01)
    True
    """
    if not tolerance > 0:
        raise ValueError(f"tolerance must be positive, got {tolerance!r}")
    rgb = as_float(image)
    height, width = rgb.shape[:2]
    if height < 8 * sigma or width < 8 * sigma:
        raise NoMaterialError(f"ROI of {width} x {height} px is too small for the colour measure (sigma {sigma} px)")
    refused = "" if untextured is None else f"{untextured}; "
    seed_rows = _seed_rows(height)
    window = GROWN_BACKGROUND_WINDOW * min(height, width)
    log_colour = np.log(np.maximum(cv2.GaussianBlur(rgb, (0, 0), GROWN_COLOUR_SMOOTH_PX), 1.0 / 255.0))
    background = np.zeros((height, width), bool)
    background[:seed_rows] = True
    core_disc = _disc(GROWN_CORE_PX)
    for step in range(GROWN_STEPS):
        core = ndimage.binary_erosion(background, structure=core_disc)
        local = _local_colour(log_colour, core if core.any() else background, window)
        grown = _top_connected(np.linalg.norm(log_colour - local, axis=2) <= tolerance, seed_rows)
        if np.array_equal(grown, background):
            break
        background = grown
    log.debug("colour: background grown in %d steps over %.3f of the ROI", step + 1, background.mean())
    material = _floor_connected(~background, seed_rows)
    if not material.any():
        raise NoMaterialError(f"{refused}by colour too: the background grown from the top rows covers the floor")
    _, behind = boundary_by_colour(cv2.GaussianBlur(rgb, (0, 0), 1.0), np.exp(local).astype(np.float32),
                                   material, depth_px=GROWN_BAND_PX)
    material = _floor_connected(material & ~behind, seed_rows)
    if energy is None:
        energy = texture_energy(rgb, sigma=sigma)
    outside = ~material
    if not material.any() or not outside.any():
        raise NoMaterialError(f"{refused}by colour too: no bed with background above it on the floor of the ROI")
    ratio = float(np.median(energy[material]) / max(float(np.median(energy[outside])), 1e-6))
    other = float(np.mean(outside & ~background) / np.mean(outside))
    log.debug("colour: bed texture %.2f x the background's, other colours %.3f", ratio, other)
    if ratio < MIN_BED_TEXTURE_RATIO:
        raise NoMaterialError(
            f"{refused}by colour: the region on the floor is not textured like a bed of particles "
            f"(texture {ratio:.2f} x the background's, need {MIN_BED_TEXTURE_RATIO:g})")
    if other > MAX_OTHER_COLOUR_SHARE:
        raise NoMaterialError(
            f"{refused}by colour: the background is not one smooth surface ({other:.0%} of it in other colours, "
            f"allowed {MAX_OTHER_COLOUR_SHARE:.0%}); {NO_TEXTURE_ADVICE}")
    return material


def boundary_by_colour(smooth, background, material, *, depth_px, min_contrast=MIN_EDGE_CONTRAST):
    """Which pixels of a texture mask's boundary band are background: those closer in colour
    to the background behind them than to the material inside them.

    The texture measure smears a mask a few pixels beyond the material (its window), and a
    pixel on a blurred edge is a blend of the two colours. A pixel of the band (the mask
    less the mask eroded by ``depth_px``) is compared with two colours: ``background`` (the
    background colour next to it, e.g. of the nearest sure background) and the colour of
    the nearest pixel of the eroded mask (the material on the inner side of the edge, so
    the particle at the edge rather than a class average). It is background when its
    projection on the line between the two lies on the background's half (blend weight
    of the material <= 0.5), which puts the boundary mid-edge whatever the contrast, also
    where the background is as dark as sinter. A pixel farther than
    :data:`BLEND_TOLERANCE` from the segment between the two colours is no such blend (a
    sinter rim darker than the wall with a pellet inside it, a pellet next to sinter
    nearer to the edge) and is material. Where the two colours differ by less than
    ``min_contrast`` the colour cannot tell; the pixel is left out of ``band`` (the
    caller decides it).

    Parameters
    ----------
    smooth : ndarray of float32, shape (H, W, 3)
        RGB image in [0, 1], lightly smoothed (noise).
    background : ndarray of float32, shape (H, W, 3)
        Background colour per pixel.
    material : ndarray of bool, shape (H, W)
        Texture mask (reaching beyond the material).
    depth_px : float
        Erosion (px) of the mask to the material's own colour; more than the texture
        window's reach beyond the edge.
    min_contrast : float
        Smallest colour distance (RGB in [0, 1]) of background and material for a decision.

    Returns
    -------
    band : ndarray of bool, shape (H, W)
        Pixels decided by colour (background and material apart by ``min_contrast``).
    behind : ndarray of bool, shape (H, W)
        Those of ``band`` that are background.

    Examples
    --------
    >>> import cv2, numpy as np
    >>> from imaging.texture import boundary_by_colour
    >>> img = np.full((40, 60, 3), 0.25, np.float32); img[20:] = (0.9, 0.9, 0.9)  # pellets below a dark wall
    >>> img = cv2.GaussianBlur(img, (0, 0), 1.0)
    >>> mask = np.zeros((40, 60), bool); mask[15:] = True  # texture reaching 5 px above the edge
    >>> band, behind = boundary_by_colour(img, np.full_like(img, 0.25), mask, depth_px=7)
    >>> int(np.argmax(~behind[:, 30] & mask[:, 30]))  # first material row: the edge
    20
    """
    inner = ndimage.binary_erosion(material, structure=_disc(depth_px), border_value=1)
    edge = material & ~inner
    if not inner.any() or not edge.any():
        return np.zeros_like(material), np.zeros_like(material)
    _, (ii, jj) = ndimage.distance_transform_edt(~inner, return_indices=True)
    rows, cols = np.nonzero(edge)
    c, b = smooth[rows, cols], background[rows, cols]
    step = smooth[ii[rows, cols], jj[rows, cols]] - b
    contrast2 = np.einsum("ij,ij->i", step, step)
    weight = np.einsum("ij,ij->i", c - b, step) / np.maximum(contrast2, 1e-12)
    off_line = np.linalg.norm(c - b - np.clip(weight, 0, 1)[:, None] * step, axis=1)
    decided = contrast2 >= min_contrast * min_contrast
    band = np.zeros_like(material)
    behind = np.zeros_like(material)
    band[rows[decided], cols[decided]] = True
    behind[rows[decided], cols[decided]] = (weight[decided] <= 0.5) & (off_line[decided] <= BLEND_TOLERANCE)
    return band, behind
