"""Pixel scale: millimetres per pixel, given directly or from two points a known distance apart."""

from __future__ import annotations

import math


def check_positive(value, name):
    """Return ``value`` as a float, or raise ValueError naming ``name`` if it is not positive and finite.

    Examples
    --------
    >>> from imaging.scale import check_positive
    >>> check_positive("0.5", "mm_per_px")
    0.5
    """
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not math.isfinite(number) or number <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return number


def check_mm_per_px(mm_per_px):
    """Validate a pixel scale (mm per pixel); see :func:`check_positive`."""
    return check_positive(mm_per_px, "mm_per_px")


def mm_per_px_from_points(p0, p1, distance_mm):
    """Pixel scale from two image points that are ``distance_mm`` apart in the scene.

    Parameters
    ----------
    p0, p1 : (float, float)
        Points as (x, y) in pixels (x to the right, y down).
    distance_mm : float
        Their true distance, mm; must be positive.

    Returns
    -------
    float
        Millimetres per pixel.

    Examples
    --------
    >>> from imaging import mm_per_px_from_points
    >>> mm_per_px_from_points((10, 20), (10, 420), 200.0)
    0.5
    """
    distance_mm = check_positive(distance_mm, "distance_mm")
    length_px = math.hypot(float(p1[0]) - float(p0[0]), float(p1[1]) - float(p0[1]))
    if length_px == 0:
        raise ValueError(f"the two scale points coincide ({p0} and {p1}); they must be apart")
    return distance_mm / length_px
