"""Mixing indices over tiles: relative standard deviation (the paper's segregation index) and Lacey.

Standard deviations use ``ddof=1`` by default (sample standard deviation: the kept tiles
are a sample of the heap's composition); pass ``ddof=0`` for the population form.

Labelling noise. In a photo each tile's pellet fraction carries a labelling error: the
pixels whose luma lies near the pellet/sinter threshold (blurred borders between
particles) go one way or the other depending on where the threshold falls in that tile.
Random per-tile errors add their variance to the spread between tiles, so
:func:`measure_rsd <imaging.measure_rsd>` subtracts an estimate of it,
``sigma^2 = max(S^2 - nu, 0)`` with ``nu`` from :func:`labelling_noise_variance`. In a
sharp screenshot no pixel lies near the threshold and ``nu`` is exactly 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imaging.errors import NoTilesError
from imaging.segment import PELLET, SINTER, _bimodal_otsu
from imaging.tiles import TileFractions

DEFAULT_DDOF = 1
#: Half width of the band around the threshold whose pixels give a tile's sensitivity to
#: its threshold, as a fraction of the pellet-sinter luma contrast (a finite difference:
#: 0.025-0.1 give the same RSDs within 0.0001 on the generated photos).
NOISE_BAND = 0.05
#: A tile's own Otsu threshold counts only where its two classes differ this much in
#: luma (as for the threshold map on the illumination-normalised luma).
NOISE_MIN_CONTRAST = 0.25 / 0.9
#: A tile's border shift (:func:`border_shift_pixels`) needs this many pixels of each class.
SHIFT_MIN_PIXELS = 20


def labelling_noise_variance(y, threshold, labels, *, x_edges, y_edges, kept, band=NOISE_BAND):
    """Variance of the per-tile labelling error of the pellet fraction, measured from the image.

    Model: tile k is labelled as if with a threshold ``eps_k`` off the right one, so its
    pellet fraction is off by ``s_k * eps_k``, where ``s_k`` is the share of the tile's
    material pixels per unit luma at the threshold (pixels within ``band`` times the
    pellet-sinter contrast of it, divided by twice that width). The scatter of ``eps``
    is taken from the image: the variance, over the kept tiles that hold both
    components, of each tile's own Otsu threshold less the mean of the threshold map
    over the tile. Returns ``nu = mean(s_k^2) * var(eps)`` over the kept tiles.

    Parameters
    ----------
    y : ndarray of float, shape (H, W)
        The luma the labels were decided on (illumination-normalised where they were).
    threshold : float or ndarray of float, shape (H, W)
        The threshold (map) they were decided with.
    labels : ndarray of uint8, shape (H, W)
        Pellet / sinter / background labels at the same resolution.
    x_edges, y_edges : ndarray of int
        Tile edges in the pixels of ``y`` (see :class:`imaging.tiles.TileFractions`).
    kept : ndarray of bool, shape (rows, columns)
        The tiles that count.
    band : float
        Half width of the band around the threshold, a fraction of the contrast.

    Returns
    -------
    float
        ``nu`` (a variance of fractions, >= 0); 0 where fewer than two kept tiles hold
        both components, or where no material pixel lies near the threshold (a sharp
        rendered screenshot).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.mixing import labelling_noise_variance
    >>> y = np.where(np.arange(200) % 20 < 10, 0.9, 0.3)[None, :].repeat(100, 0)
    >>> lab = np.where(y > 0.6, 1, 2).astype(np.uint8)
    >>> labelling_noise_variance(y, 0.6, lab, x_edges=np.array([0, 100, 200]),
    ...                          y_edges=np.array([0, 100]), kept=np.ones((1, 2), bool))
    0.0
    """
    y = np.asarray(y, np.float32)
    threshold = np.broadcast_to(np.asarray(threshold, np.float32), y.shape)
    pellet, sinter = labels == PELLET, labels == SINTER
    material = pellet | sinter
    if not pellet.any() or not sinter.any():
        return 0.0
    contrast = float(np.median(y[pellet]) - np.median(y[sinter]))
    if not contrast > 0:
        return 0.0
    half = band * contrast
    near = material & (np.abs(y - threshold) < half)
    if not near.any():
        return 0.0
    sensitivity, offsets = [], []
    for r, c in zip(*np.nonzero(kept)):
        rows, cols = slice(y_edges[r], y_edges[r + 1]), slice(x_edges[c], x_edges[c + 1])
        inside = material[rows, cols]
        n = np.count_nonzero(inside)
        if n == 0:
            continue
        sensitivity.append(np.count_nonzero(near[rows, cols]) / (2 * half * n))
        values, local = y[rows, cols][inside], threshold[rows, cols][inside]
        offsets.append(_bimodal_otsu(values, NOISE_MIN_CONTRAST) - float(local.mean()))
    offsets = np.asarray(offsets, float)
    offsets = offsets[np.isfinite(offsets)]
    if offsets.size < 2:
        return 0.0
    return float(np.mean(np.square(sensitivity)) * offsets.var(ddof=1))


def _threshold_position(values, threshold, pellet, sinter):
    """Where the mean threshold sits between the median pellet and sinter luma of one tile:
    ``(t - m) / c``, limited to +-0.45; NaN with fewer than :data:`SHIFT_MIN_PIXELS` of a class."""
    if np.count_nonzero(pellet) < SHIFT_MIN_PIXELS or np.count_nonzero(sinter) < SHIFT_MIN_PIXELS:
        return math.nan
    high, low = float(np.median(values[pellet])), float(np.median(values[sinter]))
    if not high > low:
        return math.nan
    position = float(threshold[pellet | sinter].mean()) - 0.5 * (high + low)
    return float(np.clip(position / (high - low), -0.45, 0.45))


def border_shift_pixels(y, threshold, labels, *, x_edges, y_edges, kept, spread_px):
    """Per-tile correction of the pellet pixel count for where the threshold sits on each tile's borders.

    A pellet-sinter edge blurred by a Gaussian of sigma ``spread_px`` crosses a threshold
    ``t`` at ``spread_px * sqrt(2 pi) * (t - m) / c`` px (to first order) from where it
    crosses the midpoint ``m`` of the two classes' luma (``c`` their contrast), towards the
    pellet when ``t > m``: along each px of pellet-sinter border the tile then counts that
    many pellet pixels as sinter. Per kept tile ``m`` and ``c`` are the median pellet and
    sinter luma of the tile and ``t`` the mean threshold over its material; the border
    length is the number of 4-neighbour pellet-sinter pixel pairs times ``pi / 4``. The
    level of the edge itself (particles darker at their rims) is not known, so only the
    positions relative to their border-length weighted mean over the image are corrected:
    the tiles' differences, not a common shift. Each tile's position is itself measured
    with an error (its medians depend on how its particles meet); the positions are shrunk
    by the image's reliability ``max(0, 1 - noise / var)``, ``var`` the variance of the
    relative positions over the tiles and ``noise`` that of their error, a quarter of the
    variance of the difference between each tile's left and right halves' positions.

    Parameters
    ----------
    y : ndarray of float, shape (H, W)
        The luma the labels were decided on (illumination-normalised where they were).
    threshold : float or ndarray of float, shape (H, W)
        The threshold (map) they were decided with.
    labels : ndarray of uint8, shape (H, W)
        Pellet / sinter / background labels at the same resolution.
    x_edges, y_edges : ndarray of int
        Tile edges in the pixels of ``y``.
    kept : ndarray of bool, shape (rows, columns)
        The tiles that count.
    spread_px : float
        Edge spread sigma, px (:func:`imaging.segment.edge_spread_px`); not finite: no
        correction.

    Returns
    -------
    ndarray of float, shape (rows, columns)
        Pellet pixels to add to each tile (and take from its sinter); 0 for tiles not
        kept or holding fewer than :data:`SHIFT_MIN_PIXELS` pixels of either class, and
        0 everywhere where fewer than three tiles count or no material pixel lies within
        :data:`NOISE_BAND` of the contrast of the threshold (sharp edges: a rendered
        screenshot).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.mixing import border_shift_pixels
    >>> y = np.where(np.arange(300) % 20 < 10, 0.9, 0.3)[None, :].repeat(100, 0)
    >>> lab = np.where(y > 0.6, 1, 2).astype(np.uint8)
    >>> shift = border_shift_pixels(y, 0.6, lab, x_edges=np.array([0, 100, 200, 300]), y_edges=np.array([0, 100]),
    ...                             kept=np.ones((1, 3), bool), spread_px=1.0)
    >>> bool(np.abs(shift).max() < 1e-9)
    True
    """
    shift = np.zeros(kept.shape)
    if not np.isfinite(spread_px):
        return shift
    y = np.asarray(y, np.float32)
    threshold = np.broadcast_to(np.asarray(threshold, np.float32), y.shape)
    pellet, sinter = labels == PELLET, labels == SINTER
    if not pellet.any() or not sinter.any():
        return shift
    contrast = float(np.median(y[pellet]) - np.median(y[sinter]))
    if not contrast > 0 or not np.any((pellet | sinter) & (np.abs(y - threshold) < NOISE_BAND * contrast)):
        return shift  # sharp edges (a rendered screenshot): no border pixel moves with the threshold
    pairs = np.zeros(y.shape, np.float32)
    pairs[:, 1:] += (pellet[:, 1:] & sinter[:, :-1]) | (sinter[:, 1:] & pellet[:, :-1])
    pairs[1:] += (pellet[1:] & sinter[:-1]) | (sinter[1:] & pellet[:-1])
    tiles, positions, halves, lengths = [], [], [], []
    for r, c in zip(*np.nonzero(kept)):
        rows = slice(y_edges[r], y_edges[r + 1])
        middle = (x_edges[c] + x_edges[c + 1]) // 2
        parts = [(rows, slice(x_edges[c], x_edges[c + 1])), (rows, slice(x_edges[c], middle)),
                 (rows, slice(middle, x_edges[c + 1]))]
        whole, left, right = (_threshold_position(y[p], threshold[p], pellet[p], sinter[p]) for p in parts)
        length = float(pairs[parts[0]].sum()) * np.pi / 4
        if math.isnan(whole) or length == 0:
            continue
        tiles.append((r, c))
        positions.append(whole)
        halves.append(left - right)
        lengths.append(length)
    if len(tiles) < 3:
        return shift
    positions, halves, lengths = np.asarray(positions), np.asarray(halves), np.asarray(lengths)
    positions -= float(np.sum(positions * lengths) / np.sum(lengths))
    halves = halves[np.isfinite(halves)]
    noise = float(np.var(halves)) / 4 if halves.size > 2 else 0.0
    reliability = max(0.0, 1.0 - noise / max(float(np.var(positions)), 1e-12))
    for (r, c), position, length in zip(tiles, positions, lengths):
        shift[r, c] = reliability * spread_px * math.sqrt(2 * math.pi) * position * length
    return shift


def relative_std(values, *, ddof=DEFAULT_DDOF, noise_var=0.0):
    """``sigma / mu`` of the values (NaN if fewer than ``ddof + 1`` values or mean 0).

    With ``noise_var`` > 0, ``sigma = sqrt(max(s^2 - noise_var, 0))``: the spread of the
    values less that of an independent measurement noise of that variance.

    Examples
    --------
    >>> from imaging.mixing import relative_std
    >>> round(relative_std([0.4, 0.5, 0.6]), 6)
    0.2
    """
    values = np.asarray(values, float)
    if values.size <= ddof or values.mean() == 0:
        return math.nan
    if noise_var > 0:
        return float(math.sqrt(max(values.var(ddof=ddof) - noise_var, 0.0)) / values.mean())
    return float(values.std(ddof=ddof) / values.mean())


def lacey_index(fractions, *, mean_fraction=None, ddof=DEFAULT_DDOF, particles_per_tile=None):
    """Lacey mixing index ``M = (s0^2 - S^2) / (s0^2 - sR^2)`` of one component's tile fractions.

    Parameters
    ----------
    fractions : array_like
        The component's fraction in each kept tile.
    mean_fraction : float, optional
        Overall fraction p of the component; default the mean of ``fractions``.
    ddof : int
        Delta degrees of freedom of the sample variance S^2.
    particles_per_tile : float, optional
        Particles per tile n, giving the random-mixture variance ``sR^2 = p(1-p)/n``;
        default infinity (``sR^2 = 0``), since pixel counts do not give n.

    Returns
    -------
    float
        1 for a perfectly random mixture, 0 for full segregation; NaN if undefined.
    """
    fractions = np.asarray(fractions, float)
    if fractions.size <= ddof:
        return math.nan
    p = float(fractions.mean()) if mean_fraction is None else float(mean_fraction)
    s0 = p * (1 - p)
    sr = 0.0 if particles_per_tile is None else s0 / float(particles_per_tile)
    if s0 - sr <= 0:
        return math.nan
    return float((s0 - fractions.var(ddof=ddof)) / (s0 - sr))


@dataclass(frozen=True)
class RsdResult:
    """Segregation indices of one image over its kept tiles.

    ``status`` is ``"ok"`` or ``"suspect"`` (``reasons`` says why). :func:`imaging.measure_rsd`
    records how it measured: ``roi``, ``mm_per_px``, ``tile_mm``, ``origin_mm``,
    ``background`` (asked for), ``background_method`` (resolved, ``"colour"`` where a bed
    without plate or screen was found by colour; see :class:`imaging.AorResult`), ``working_scale`` and
    the material ``outline`` (see :class:`imaging.AorResult`). ``labelling_noise_sd`` is
    the square root of the labelling-noise variance subtracted from the between-tile
    variance of both RSDs (see :func:`labelling_noise_variance`; 0 for a screenshot);
    ``border_shift_px`` the pellet pixels moved between the classes over the kept tiles by
    the border correction of a photo (the sum of the tiles' absolute shifts, full-image
    pixels; see :func:`border_shift_pixels`; 0 for a screenshot).
    """

    rsd_pellet: float
    rsd_sinter: float
    lacey: float
    tiles_kept: int
    tiles_dropped: int
    ddof: int
    tiles: TileFractions = field(repr=False)
    status: str = "ok"
    reasons: tuple[str, ...] = ()
    roi: object = None
    mm_per_px: float | None = None
    tile_mm: float | None = None
    origin_mm: tuple[float, float] | None = None
    background: str | None = None
    background_method: str | None = None
    working_scale: float = 1.0
    outline: tuple = field(default=(), repr=False)
    labelling_noise_sd: float = 0.0
    border_shift_px: float = 0.0

    def settings(self):
        """How it was measured, JSON-able (for a rig's ``result.json``)."""
        return {"roi": None if self.roi is None else self.roi.as_text(), "mm_per_px": self.mm_per_px,
                "tile_mm": self.tile_mm, "origin_mm": None if self.origin_mm is None else list(self.origin_mm),
                "min_occupancy": self.tiles.min_occupancy, "ddof": self.ddof, "background": self.background,
                "background_method": self.background_method, "working_scale": self.working_scale,
                "labelling_noise_sd": self.labelling_noise_sd, "border_shift_px": self.border_shift_px,
                "status": self.status,
                "reasons": list(self.reasons)}

    def reproduce_command(self, path):
        """The ``imaging rsd`` line that measures the image saved at ``path`` the same way."""
        from imaging.reproduce import reproduce_command

        return reproduce_command("rsd", path, roi=self.roi, mm_per_px=self.mm_per_px,
                                 background=self.background or "auto", tile_mm=self.tile_mm,
                                 origin_mm=self.origin_mm, min_occupancy=self.tiles.min_occupancy, ddof=self.ddof)


def mixing_indices(tiles, *, ddof=DEFAULT_DDOF, particles_per_tile=None, noise_var=0.0):
    """RSD of pellet and sinter fractions and the Lacey index (of pellets) over the kept tiles.

    Parameters
    ----------
    tiles : TileFractions
    ddof : int
        Delta degrees of freedom of the standard deviations (default 1).
    particles_per_tile : float, optional
        See :func:`lacey_index`.
    noise_var : float
        Labelling-noise variance of the tile fractions subtracted from their variance in
        both RSDs (see :func:`relative_std`, :func:`labelling_noise_variance`); default 0.
        The Lacey index is left as measured.

    Returns
    -------
    RsdResult

    Raises
    ------
    NoTilesError
        If no tile is kept.
    """
    kept = tiles.kept
    if not kept.any():
        raise NoTilesError(
            f"no tile reaches occupancy {tiles.min_occupancy:g} ({tiles.kept.size} tiles formed)"
        )
    pellet = tiles.pellet_fraction[kept]
    sinter = tiles.sinter_fraction[kept]
    p = tiles.pellet[kept].sum() / (tiles.pellet[kept].sum() + tiles.sinter[kept].sum())
    return RsdResult(
        rsd_pellet=relative_std(pellet, ddof=ddof, noise_var=noise_var),
        rsd_sinter=relative_std(sinter, ddof=ddof, noise_var=noise_var),
        lacey=lacey_index(pellet, mean_fraction=p, ddof=ddof, particles_per_tile=particles_per_tile),
        tiles_kept=tiles.tiles_kept,
        tiles_dropped=tiles.tiles_dropped,
        ddof=int(ddof),
        tiles=tiles,
        labelling_noise_sd=math.sqrt(max(float(noise_var), 0.0)),
    )
