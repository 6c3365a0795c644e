"""Square tiles of a physical size over a label image, their occupancy and component fractions.

The grid has lines at ``origin + k * tile`` (k any integer) in both directions, in mm
from the image's top-left corner (y down); a pixel belongs to the tile that holds its
centre. Only tiles lying completely inside the image are formed. Occupancy is
(pellet + sinter pixels) / tile pixels; tiles below ``min_occupancy`` are dropped.
For a kept tile k the fraction of component i is ``C_ik = N_ik / (N_pellet,k + N_sinter,k)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imaging.scale import check_mm_per_px, check_positive
from imaging.segment import PELLET, SINTER

DEFAULT_TILE_MM = 100.0
DEFAULT_MIN_OCCUPANCY = 0.20


def _edges(length, origin_px, tile_px):
    k0 = math.ceil(-origin_px / tile_px - 1e-9)
    k1 = math.floor((length - origin_px) / tile_px + 1e-9)
    lines = origin_px + np.arange(k0, k1 + 1) * tile_px
    return np.ceil(lines - 0.5 - 1e-9).astype(int).clip(0, length)


@dataclass(frozen=True)
class TileFractions:
    """Per-tile pixel counts and fractions; arrays have shape (rows, columns) of tiles.

    ``x_edges``/``y_edges`` are pixel indices: tile (r, c) is
    ``labels[y_edges[r]:y_edges[r+1], x_edges[c]:x_edges[c+1]]``.
    """

    x_edges: np.ndarray
    y_edges: np.ndarray
    tile_px: float
    min_occupancy: float
    pellet: np.ndarray = field(repr=False)
    sinter: np.ndarray = field(repr=False)
    tile_pixels: np.ndarray = field(repr=False)

    @property
    def occupancy(self):
        return (self.pellet + self.sinter) / self.tile_pixels

    @property
    def kept(self):
        return self.occupancy >= self.min_occupancy

    @property
    def tiles_kept(self):
        return int(np.count_nonzero(self.kept))

    @property
    def tiles_dropped(self):
        return int(self.kept.size - self.tiles_kept)

    @property
    def pellet_fraction(self):
        """C_pellet per tile; NaN for tiles without material."""
        total = self.pellet + self.sinter
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, self.pellet / total, np.nan)

    @property
    def sinter_fraction(self):
        """C_sinter per tile; NaN for tiles without material."""
        total = self.pellet + self.sinter
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, self.sinter / total, np.nan)

    def shifted(self, dx, dy):
        """The same tiles with edges moved by (dx, dy) pixels (ROI -> full image)."""
        return TileFractions(
            self.x_edges + dx, self.y_edges + dy, self.tile_px, self.min_occupancy,
            self.pellet, self.sinter, self.tile_pixels,
        )


def tile_fractions(labels, *, mm_per_px, tile_mm=DEFAULT_TILE_MM, origin_mm=(0.0, 0.0),
                   min_occupancy=DEFAULT_MIN_OCCUPANCY):
    """Count pellet and sinter pixels in square tiles.

    Parameters
    ----------
    labels : ndarray of int, shape (H, W)
        Labels from :func:`segment_mixture` (0 background, 1 pellet, 2 sinter).
    mm_per_px : float
        Pixel scale.
    tile_mm : float
        Tile side, mm (default 100).
    origin_mm : (float, float)
        A grid corner (x, y) in mm from the image's top-left corner.
    min_occupancy : float
        Tiles whose material fraction is below this (default 0.20) are dropped.

    Returns
    -------
    TileFractions

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import tile_fractions
    >>> lab = np.zeros((100, 200), np.uint8); lab[:, :100] = 1; lab[50:, 100:] = 2
    >>> t = tile_fractions(lab, mm_per_px=1.0, tile_mm=100)
    >>> t.pellet.tolist(), t.sinter.tolist(), t.tiles_kept
    ([[10000, 0]], [[0, 5000]], 2)
    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"labels must be 2-D (H, W), got shape {labels.shape}")
    scale = check_mm_per_px(mm_per_px)
    tile_px = check_positive(tile_mm, "tile_mm") / scale
    if not 0 <= float(min_occupancy) <= 1:
        raise ValueError(f"min_occupancy must lie in [0, 1], got {min_occupancy!r}")
    height, width = labels.shape
    x_edges = _edges(width, origin_mm[0] / scale, tile_px)
    y_edges = _edges(height, origin_mm[1] / scale, tile_px)
    if x_edges.size < 2 or y_edges.size < 2:
        shape = (max(y_edges.size - 1, 0), max(x_edges.size - 1, 0))
        empty = np.zeros(shape, np.int64)
        return TileFractions(x_edges, y_edges, tile_px, float(min_occupancy), empty, empty, empty)

    def count(component):
        sub = (labels[y_edges[0] : y_edges[-1], x_edges[0] : x_edges[-1]] == component).astype(np.int64)
        rows = np.add.reduceat(sub, y_edges[:-1] - y_edges[0], axis=0)
        return np.add.reduceat(rows, x_edges[:-1] - x_edges[0], axis=1)

    tile_pixels = np.outer(np.diff(y_edges), np.diff(x_edges))
    return TileFractions(x_edges, y_edges, tile_px, float(min_occupancy), count(PELLET), count(SINTER), tile_pixels)
