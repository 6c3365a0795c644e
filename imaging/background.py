"""Background replacement: every pixel that is not material becomes pure green (0, 255, 0).

Methods (``method=``):

``"exact"``
    For rendered screenshots: background is exactly pure green already; nothing is guessed.
``"key"``
    Colour keying for photos taken against a coloured screen: a pixel is background
    when its chromaticity ``rgb / (r + g + b)`` is within ``tolerance`` of the key
    colour's. Chromaticity ignores brightness, so uneven lighting of the screen is
    tolerated; the dark sinter and white pellets are achromatic and far from any
    saturated key.
``"plate"``
    Background plate for photos with an arbitrary (cluttered) background: a photo of
    the empty rig from the same camera position. A pixel is background when its colour
    differs from the plate's by less than ``tolerance`` (Euclidean distance of RGB in
    [0, 1], after a light blur that suppresses sensor noise) and is not enclosed by
    material (a particle that matches the scene behind it is still material). This is the recommended
    method for lab photos: it makes no assumption about the colours of the scene.
``"texture"``
    For photos without plate or screen (a painted wall, a grey board, a gradient of
    light, labels or tools on the wall): the material is the textured region that rests
    on the ROI's bottom rows; texture and colour together, see :mod:`imaging.texture`
    (a bed too smooth for the texture threshold, such as sinter, is found as what a
    background grown by colour from the ROI's top rows leaves on the floor; a result then
    records ``background_method`` ``"colour"``, see :func:`resolved_background_mask`);
    against a busy, cluttered background the material is found by :mod:`imaging.clutter`
    (``background_method`` ``"clutter"``). The recommended method when no plate exists.
``"grabcut"``
    OpenCV's GrabCut for a cluttered background when no plate exists, seeded by the
    region of interest: its top 5% of rows are background and the middle half of its
    bottom 5% of rows are material (draw the ROI so that this holds: a slope or heap
    standing on the ROI's bottom edge, clear sky above); every other pixel starts as
    probably background and colour models plus a smoothness prior grow the material.
    It needs the material's colours to differ from the background's and is markedly
    less reliable than a plate or ``"texture"`` (see docs/imaging.md). A uniform image
    or one without texture on its floor (a white frame, an empty rig) is refused with
    :class:`NoMaterialError` instead of being handed to GrabCut, which takes minutes on it.
``"auto"``
    ``"plate"`` if a plate is given; else ``"key"`` when at least 2% of the pixels are
    strongly green (screenshots and green screens), keyed on the median colour of those
    pixels; else ``"texture"``.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy import ndimage

from imaging.io import as_float, to_uint8
from imaging.clutter import CLUTTER_ROUTE
from imaging.texture import COLOUR_ROUTE, TEXTURE_ROUTE, floor_material_and_route, floor_texture

log = logging.getLogger(__name__)

#: The replacement colour, 8-bit RGB.
GREEN = (0, 255, 0)
METHODS = ("auto", "exact", "key", "plate", "texture", "grabcut")
#: The resolved methods (``background_method``) that found the material on the floor without plate
#: or screen: method ``"texture"`` by texture, or by colour where the floor was too smooth for it.
FLOOR_METHODS = (TEXTURE_ROUTE, COLOUR_ROUTE, CLUTTER_ROUTE)
#: Default tolerances per method (chromaticity distance for "key", RGB distance for "plate").
DEFAULT_TOLERANCE = {"key": 0.25, "plate": 0.12}
_GRABCUT_MAX_SIDE = 900


def _green_dominance(rgb):
    return rgb[..., 1] - np.maximum(rgb[..., 0], rgb[..., 2])


def choose_method(image, *, plate=None):
    """The method ``"auto"`` resolves to for this image (see the module docstring)."""
    if plate is not None:
        return "plate"
    rgb = as_float(image)
    if np.mean(_green_dominance(rgb) > 0.4) >= 0.02:
        return "key"
    log.debug("no plate and no green background: the textured material on the floor")
    return "texture"


def background_mask(image, *, method="auto", key_colour=GREEN, tolerance=None, plate=None, grabcut_iterations=5):
    """Classify each pixel as background (True) or material (False).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB image (uint8, uint16 or float in [0, 1]).
    method : {"auto", "exact", "key", "plate", "texture", "grabcut"}
        See the module docstring.
    key_colour : (int, int, int)
        8-bit RGB colour of the screen for ``"key"``; pure green by default.
    tolerance : float, optional
        Chromaticity distance (``"key"``, default 0.25) or RGB distance in [0, 1]
        (``"plate"``, default 0.12).
    plate : ndarray, optional
        The background plate, same shape as ``image``; required for ``"plate"``.
    grabcut_iterations : int
        Iterations of GrabCut.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Raises
    ------
    NoMaterialError
        ``"texture"`` or ``"grabcut"`` on an image without textured material on its floor
        or without any colour variation.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import background_mask
    >>> img = np.zeros((4, 4, 3), np.uint8); img[:] = (0, 255, 0); img[2:] = 200
    >>> int(background_mask(img, method="exact").sum())
    8
    """
    return resolved_background_mask(image, method=method, key_colour=key_colour, tolerance=tolerance, plate=plate,
                                    grabcut_iterations=grabcut_iterations)[0]


def resolved_background_mask(image, *, method="auto", key_colour=GREEN, tolerance=None, plate=None,
                             grabcut_iterations=5, clutter=True):
    """:func:`background_mask` with the method that made it.

    Parameters
    ----------
    image, method, key_colour, tolerance, plate, grabcut_iterations
        As for :func:`background_mask`.
    clutter : bool
        With ``"texture"``: look for a cluttered background and, where it is, find the
        material by :func:`imaging.clutter.material_in_clutter` (method ``"clutter"``);
        False keeps to the texture route.

    Returns
    -------
    mask : ndarray of bool, shape (H, W)
        True for background.
    method : str
        The method used: ``"auto"`` resolved (see :func:`choose_method`), and ``"texture"``
        resolved to the route that found the bed (:func:`imaging.texture.floor_material_and_route`):
        ``"texture"``, or ``"colour"`` where the floor rows were too smooth for the texture
        threshold and the bed was found by colour, or ``"clutter"`` where the background was
        busy (:mod:`imaging.clutter`). The methods of :data:`FLOOR_METHODS`
        found the material on the floor without plate or screen.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.background import resolved_background_mask
    >>> img = np.zeros((4, 4, 3), np.uint8); img[:] = (0, 255, 0); img[2:] = 200
    >>> mask, method = resolved_background_mask(img)
    >>> int(mask.sum()), method
    (8, 'key')
    """
    if method not in METHODS:
        raise ValueError(f"unknown background method {method!r}; allowed: {', '.join(METHODS)}")
    rgb = as_float(image)
    if method == "auto":
        method = choose_method(image, plate=plate)
        if method == "key":
            key_colour = tuple(255 * np.median(rgb[_green_dominance(rgb) > 0.4], axis=0))
        log.debug("background method auto -> %s (key colour %s)", method, key_colour)
    if method == "exact":
        return (rgb[..., 0] == 0) & (rgb[..., 1] == 1) & (rgb[..., 2] == 0), method
    if method == "key":
        return _key(rgb, key_colour, DEFAULT_TOLERANCE["key"] if tolerance is None else tolerance), method
    if method == "plate":
        if plate is None:
            raise ValueError("background method 'plate' needs a plate image (plate=...)")
        return _plate(rgb, plate, DEFAULT_TOLERANCE["plate"] if tolerance is None else tolerance), method
    if method == "texture":
        material, route = floor_material_and_route(rgb, clutter=clutter)
        return ~material, route
    return _grabcut(image, grabcut_iterations), method


def replace_background(image, *, method="auto", key_colour=GREEN, tolerance=None, plate=None, grabcut_iterations=5):
    """Return a copy of ``image`` with every background pixel set to pure green.

    Takes the same arguments as :func:`background_mask`; the result has the input's dtype
    (green is (0, 65535, 0) in 16-bit images and (0, 1, 0) in float images).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import replace_background
    >>> img = np.zeros((2, 2, 3), np.uint8); img[:] = (30, 200, 40); img[1] = 250
    >>> replace_background(img, method="key", key_colour=(30, 200, 40))[:, 0].tolist()
    [[0, 255, 0], [250, 250, 250]]
    """
    mask = background_mask(
        image, method=method, key_colour=key_colour, tolerance=tolerance, plate=plate,
        grabcut_iterations=grabcut_iterations,
    )
    return with_green_background(image, mask)


def with_green_background(image, mask):
    """A copy of ``image`` with the pixels of ``mask`` set to pure green in its dtype.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB image (uint8, uint16 or float in [0, 1]).
    mask : ndarray of bool, shape (H, W)
        The background pixels.

    Returns
    -------
    ndarray
        The copy; green is (0, 255, 0) in 8-bit images, (0, 65535, 0) in 16-bit and (0, 1, 0)
        in float images.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.background import with_green_background
    >>> with_green_background(np.full((1, 2, 3), 200, np.uint8), np.array([[True, False]])).tolist()
    [[[0, 255, 0], [200, 200, 200]]]
    """
    image = np.asarray(image)
    out = image.copy()
    top = {np.dtype(np.uint8): 255, np.dtype(np.uint16): 65535}.get(image.dtype, 1.0)
    out[mask] = (0, top, 0)
    return out


def _key(rgb, key_colour, tolerance):
    key = np.asarray(key_colour, dtype=np.float32)
    if key.shape != (3,) or key.sum() <= 0:
        raise ValueError(f"key_colour must be an 8-bit RGB triple, not black; got {key_colour!r}")
    if not tolerance > 0:
        raise ValueError(f"tolerance must be positive, got {tolerance!r}")
    total = rgb.sum(axis=2, keepdims=True)
    chroma = rgb / np.maximum(total, 1e-6)
    distance = np.linalg.norm(chroma - key / key.sum(), axis=2)
    return (distance < tolerance) & (total[..., 0] > 0.15)


def _plate(rgb, plate, tolerance):
    plate = as_float(plate)
    if plate.shape != rgb.shape:
        raise ValueError(f"plate shape {plate.shape} differs from image shape {rgb.shape}")
    if not tolerance > 0:
        raise ValueError(f"tolerance must be positive, got {tolerance!r}")
    a = cv2.GaussianBlur(rgb, (0, 0), 1.0)
    b = cv2.GaussianBlur(plate, (0, 0), 1.0)
    material = np.linalg.norm(a - b, axis=2) >= tolerance
    # where a particle happens to match the scene behind it the difference vanishes;
    # the scene cannot be seen through the bed, so enclosed holes are material
    return ~ndimage.binary_fill_holes(material)


def _grabcut(image, iterations):
    # GrabCut runs for minutes on a frame without structure (a white frame: its graph has
    # no contrast to cut along); such a frame holds no material, so it is refused first
    floor_texture(image)
    bgr = cv2.cvtColor(to_uint8(image), cv2.COLOR_RGB2BGR)
    height, width = bgr.shape[:2]
    factor = min(1.0, _GRABCUT_MAX_SIDE / max(height, width))
    small = cv2.resize(bgr, None, fx=factor, fy=factor, interpolation=cv2.INTER_AREA) if factor < 1 else bgr
    h, w = small.shape[:2]
    seed = max(2, h // 20)
    mask = np.full((h, w), cv2.GC_PR_BGD, np.uint8)
    mask[:seed] = cv2.GC_BGD
    mask[-seed:, w // 4 : w - w // 4] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(small, mask, None, bgd, fgd, int(iterations), cv2.GC_INIT_WITH_MASK)
    material = ndimage.binary_fill_holes((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)).astype(np.uint8)
    if factor < 1:
        material = cv2.resize(material, (width, height), interpolation=cv2.INTER_NEAREST)
    return material == 0
