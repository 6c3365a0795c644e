"""Mixing indices over tiles: relative standard deviation (the paper's segregation index) and Lacey.

Standard deviations use ``ddof=1`` by default (sample standard deviation: the kept tiles
are a sample of the heap's composition); pass ``ddof=0`` for the population form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imaging.errors import NoTilesError
from imaging.tiles import TileFractions

DEFAULT_DDOF = 1


def relative_std(values, *, ddof=DEFAULT_DDOF):
    """``sigma / mu`` of the values (NaN if fewer than ``ddof + 1`` values or mean 0).

    Examples
    --------
    >>> from imaging.mixing import relative_std
    >>> round(relative_std([0.4, 0.5, 0.6]), 6)
    0.2
    """
    values = np.asarray(values, float)
    if values.size <= ddof or values.mean() == 0:
        return math.nan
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
    the material ``outline`` (see :class:`imaging.AorResult`).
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

    def settings(self):
        """How it was measured, JSON-able (for a rig's ``result.json``)."""
        return {"roi": None if self.roi is None else self.roi.as_text(), "mm_per_px": self.mm_per_px,
                "tile_mm": self.tile_mm, "origin_mm": None if self.origin_mm is None else list(self.origin_mm),
                "min_occupancy": self.tiles.min_occupancy, "ddof": self.ddof, "background": self.background,
                "background_method": self.background_method, "working_scale": self.working_scale,
                "status": self.status, "reasons": list(self.reasons)}

    def reproduce_command(self, path):
        """The ``imaging rsd`` line that measures the image saved at ``path`` the same way."""
        from imaging.reproduce import reproduce_command

        return reproduce_command("rsd", path, roi=self.roi, mm_per_px=self.mm_per_px,
                                 background=self.background or "auto", tile_mm=self.tile_mm,
                                 origin_mm=self.origin_mm, min_occupancy=self.tiles.min_occupancy, ddof=self.ddof)


def mixing_indices(tiles, *, ddof=DEFAULT_DDOF, particles_per_tile=None):
    """RSD of pellet and sinter fractions and the Lacey index (of pellets) over the kept tiles.

    Parameters
    ----------
    tiles : TileFractions
    ddof : int
        Delta degrees of freedom of the standard deviations (default 1).
    particles_per_tile : float, optional
        See :func:`lacey_index`.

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
        rsd_pellet=relative_std(pellet, ddof=ddof),
        rsd_sinter=relative_std(sinter, ddof=ddof),
        lacey=lacey_index(pellet, mean_fraction=p, ddof=ddof, particles_per_tile=particles_per_tile),
        tiles_kept=tiles.tiles_kept,
        tiles_dropped=tiles.tiles_dropped,
        ddof=int(ddof),
        tiles=tiles,
    )
