"""Regions of interest: axis-aligned rectangles in pixels (or built from millimetres)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from imaging.scale import check_mm_per_px


@dataclass(frozen=True)
class Roi:
    """A rectangle ``[x0, x1) x [y0, y1)`` in pixel indices (x = column, y = row, row 0 on top).

    Examples
    --------
    >>> from imaging import Roi
    >>> roi = Roi(10, 20, 110, 70)
    >>> roi.width, roi.height
    (100, 50)
    >>> Roi.from_mm(5, 10, 55, 35, mm_per_px=0.5)
    Roi(x0=10, y0=20, x1=110, y1=70)
    """

    x0: int
    y0: int
    x1: int
    y1: int

    def __post_init__(self):
        for name in ("x0", "y0", "x1", "y1"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value:
                raise ValueError(f"ROI {name} must be an integer pixel index, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.x0 < 0 or self.y0 < 0:
            raise ValueError(f"ROI corner ({self.x0}, {self.y0}) is negative; x0 and y0 must be >= 0")
        if self.x1 <= self.x0 or self.y1 <= self.y0:
            raise ValueError(
                f"ROI {self.as_text()} is empty; need x0 < x1 and y0 < y1 (format x0,y0,x1,y1)"
            )

    @property
    def width(self):
        return self.x1 - self.x0

    @property
    def height(self):
        return self.y1 - self.y0

    @classmethod
    def from_mm(cls, x0, y0, x1, y1, *, mm_per_px):
        """ROI from millimetre coordinates measured from the image's top-left corner."""
        s = check_mm_per_px(mm_per_px)
        return cls(round(x0 / s), round(y0 / s), round(x1 / s), round(y1 / s))

    def as_text(self):
        return f"{self.x0},{self.y0},{self.x1},{self.y1}"

    def check_inside(self, shape):
        """Raise ValueError unless the ROI lies inside an image of the given shape (H, W, ...)."""
        height, width = shape[:2]
        if self.x1 > width or self.y1 > height:
            raise ValueError(
                f"ROI {self.as_text()} reaches beyond the {width} x {height} px image "
                f"(need x1 <= {width} and y1 <= {height})"
            )


def parse_roi(text, *, mm_per_px=None):
    """Parse ``"x0,y0,x1,y1"``; numbers are pixels, or mm when ``mm_per_px`` is given.

    Examples
    --------
    >>> from imaging import parse_roi
    >>> parse_roi("0,0,300,200")
    Roi(x0=0, y0=0, x1=300, y1=200)
    >>> parse_roi("0,0,150,100", mm_per_px=0.5)
    Roi(x0=0, y0=0, x1=300, y1=200)
    """
    parts = str(text).replace(" ", "").split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"ROI must be four numbers x0,y0,x1,y1, got {text!r}")
    if mm_per_px is not None:
        return Roi.from_mm(*values, mm_per_px=mm_per_px)
    if any(v != int(v) for v in values):
        raise ValueError(f"ROI in pixels must be integers x0,y0,x1,y1, got {text!r}")
    return Roi(*(int(v) for v in values))


def crop(image, roi):
    """Return the part of an image (or mask) inside ``roi``; ``None`` returns the image itself."""
    if roi is None:
        return image
    roi.check_inside(image.shape)
    return image[roi.y0 : roi.y1, roi.x0 : roi.x1]
