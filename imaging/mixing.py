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
    ``background`` (asked for), ``background_method`` (resolved), ``working_scale`` and
    the material ``outline`` (see :class:`imaging.AorResult`). ``labelling_noise_sd`` is
    the square root of the labelling-noise variance subtracted from the between-tile
    variance of both RSDs (see :func:`labelling_noise_variance`; 0 for a screenshot).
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

    def settings(self):
        """How it was measured, JSON-able (for a rig's ``result.json``)."""
        return {"roi": None if self.roi is None else self.roi.as_text(), "mm_per_px": self.mm_per_px,
                "tile_mm": self.tile_mm, "origin_mm": None if self.origin_mm is None else list(self.origin_mm),
                "min_occupancy": self.tiles.min_occupancy, "ddof": self.ddof, "background": self.background,
                "background_method": self.background_method, "working_scale": self.working_scale,
                "labelling_noise_sd": self.labelling_noise_sd, "status": self.status,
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
