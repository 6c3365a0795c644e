"""The working resolution: photos are segmented at no more than :data:`WORKING_MAX_PIXELS`.

Segmenting a photo costs time in proportion to its pixels (and GrabCut far more), while
the angle of a line fitted over hundreds of edge columns and the fractions of tiles of
hundreds of pixels do not get more accurate beyond about a megapixel. So a photo larger
than the cap is reduced (area averaging) before its background is found, and the masks
are brought back to full size for the measurement, whose results stay in full-image
pixels. Rendered screenshots (``background="exact"``) are never reduced: their pixels are
exact. This cap is what bounds the time per image, whatever the image holds.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: Largest number of pixels a photo is segmented at.
WORKING_MAX_PIXELS = 1_000_000


def working_scale(shape, *, max_pixels=WORKING_MAX_PIXELS):
    """Factor (<= 1) that brings an image of ``shape`` (H, W, ...) within ``max_pixels``.

    Examples
    --------
    >>> from imaging.resolution import working_scale
    >>> working_scale((400, 600))
    1.0
    >>> round(working_scale((4000, 6000)), 4)
    0.2041
    """
    pixels = int(shape[0]) * int(shape[1])
    if max_pixels <= 0:
        raise ValueError(f"max_pixels must be positive, got {max_pixels!r}")
    return 1.0 if pixels <= max_pixels else math.sqrt(max_pixels / pixels)


def working_shape(shape, *, max_pixels=WORKING_MAX_PIXELS):
    """(H, W) an image of ``shape`` is segmented at.

    Examples
    --------
    >>> from imaging.resolution import working_shape
    >>> working_shape((4000, 6000))
    (816, 1224)
    """
    factor = working_scale(shape, max_pixels=max_pixels)
    if factor == 1.0:
        return int(shape[0]), int(shape[1])
    return max(1, int(shape[0] * factor)), max(1, int(shape[1] * factor))


def reduce(image, shape):
    """Resize an image (or a plate) to ``shape`` (H, W) by area averaging; unchanged if equal."""
    image = np.asarray(image)
    if image.shape[:2] == tuple(shape):
        return image
    return cv2.resize(image, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)


def enlarge_mask(mask, shape):
    """Bring a boolean mask back to ``shape`` (H, W): bilinear, then thresholded at one half."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape == tuple(shape):
        return mask
    return cv2.resize(mask.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR) > 0.5
