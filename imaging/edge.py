"""Top edge of the material and robust line fits: the angle of repose.

Coordinates are pixels of the mask given, x to the right (column centres at
``j + 0.5``), y down (the top edge of a column is the row index of its first material
pixel, i.e. the upper boundary of that pixel). Slopes ``dy/dx`` are in that frame; angles
are reported in degrees from horizontal, always positive, with the side the surface
descends towards.

The fit band is a fraction of the slope's height: 0 at the toe, 1 at the crest (the
heap's apex); the default ``(0.15, 0.85)`` leaves out the toe and the rounded crest.
Toe and crest heights are the 98th and 2nd percentiles of the edge's y, so a few stray
points do not move them. Within the band the line is fitted by a Tukey-biweight
M-estimator (started from the Theil-Sen line, scale from the MAD of the residuals);
points whose weight drops to zero are outliers. The residual is the RMS perpendicular
distance of the inliers to the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage, stats

from imaging.errors import NoEdgeError, NoMaterialError

KINDS = ("ledge", "heap")
DEFAULT_BAND = (0.15, 0.85)
_TUKEY_C = 4.685
_MIN_SCALE_PX = 0.5


@dataclass(frozen=True)
class LineFit:
    """A straight line ``y = intercept + slope * x`` fitted to edge points (pixels)."""

    slope: float
    intercept: float
    angle_deg: float
    descends: str
    residual_px: float
    band: tuple[float, float]
    band_y_px: tuple[float, float]
    x_range: tuple[float, float]
    n_points: int
    n_inliers: int

    def shifted(self, dx, dy):
        """The same line in a frame whose origin is moved by (-dx, -dy) (crop -> full image)."""
        return replace(
            self,
            intercept=self.intercept + dy - self.slope * dx,
            band_y_px=(self.band_y_px[0] + dy, self.band_y_px[1] + dy),
            x_range=(self.x_range[0] + dx, self.x_range[1] + dx),
        )


@dataclass(frozen=True)
class AorResult:
    """Angle of repose of one image.

    ``aor_deg`` is the ledge slope, or the mean of a heap's two flanks, whose angles are
    ``aor_left_deg`` and ``aor_right_deg`` (NaN for a ledge). ``fits`` holds the
    :class:`LineFit` of each slope; ``edge_x``/``edge_y`` the edge points (pixels).

    ``status`` is ``"ok"`` or ``"suspect"`` (then ``reasons`` says why; see
    :mod:`imaging.quality`). :func:`imaging.measure_aor` records how it measured:
    ``roi``, ``mm_per_px``, ``background`` (the mode asked for), ``background_method``
    (what it resolved to: ``"exact"``, ``"key"``, ``"plate"``, ``"grabcut"``, or for
    ``"texture"`` the route that found the bed, ``"texture"`` or ``"colour"``; see
    :func:`imaging.background.resolved_background_mask`), ``working_scale`` (see :mod:`imaging.resolution`) and
    ``outline``, the material mask's outline as (N, 2) arrays of (x, y) full-image pixels.
    ``dropped_columns`` counts the edge columns left out of a heap's fit because they rose
    above its flanks' lines (an object on or behind the apex; see :func:`imaging.measure_aor`).
    """

    kind: str
    aor_deg: float
    aor_left_deg: float
    aor_right_deg: float
    residual_px: float
    band: tuple[float, float]
    fits: tuple[LineFit, ...]
    edge_x: np.ndarray = field(repr=False)
    edge_y: np.ndarray = field(repr=False)
    apex_x: float | None = None
    status: str = "ok"
    reasons: tuple[str, ...] = ()
    roi: object = None
    mm_per_px: float | None = None
    background: str | None = None
    background_method: str | None = None
    working_scale: float = 1.0
    outline: tuple = field(default=(), repr=False)
    grain_mm: float | None = None
    dropped_columns: int = 0

    def shifted(self, dx, dy):
        """The result in a frame moved by (-dx, -dy), e.g. from ROI to full-image pixels."""
        return replace(
            self,
            fits=tuple(f.shifted(dx, dy) for f in self.fits),
            edge_x=self.edge_x + dx,
            edge_y=self.edge_y + dy,
            apex_x=None if self.apex_x is None else self.apex_x + dx,
            outline=tuple(c + (dx, dy) for c in self.outline),
        )

    def settings(self):
        """How it was measured, JSON-able (for a rig's ``result.json``)."""
        return {"kind": self.kind, "roi": None if self.roi is None else self.roi.as_text(), "band": list(self.band),
                "mm_per_px": self.mm_per_px, "background": self.background,
                "background_method": self.background_method, "working_scale": self.working_scale,
                "status": self.status, "reasons": list(self.reasons)}

    def reproduce_command(self, path):
        """The ``imaging aor`` line that measures the image saved at ``path`` the same way."""
        from imaging.reproduce import reproduce_command

        return reproduce_command(self.kind, path, roi=self.roi, mm_per_px=self.mm_per_px,
                                 background=self.background or "auto", band=self.band, grain_mm=self.grain_mm)


def top_edge(mask):
    """Top edge of a material mask, column by column.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)

    Returns
    -------
    x, y : ndarray of float
        Column centres (``j + 0.5``) and the row of the first material pixel of every
        column that holds material.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import top_edge
    >>> m = np.zeros((5, 3), bool); m[2:, 0] = True; m[4:, 2] = True
    >>> top_edge(m)
    (array([0.5, 2.5]), array([2., 4.]))
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D (H, W), got shape {mask.shape}")
    columns = np.flatnonzero(mask.any(axis=0))
    rows = mask[:, columns].argmax(axis=0)
    return columns + 0.5, rows.astype(float)


def fit_line(x, y):
    """Robust straight-line fit ``y = a + b x`` (Theil-Sen start, Tukey biweight IRLS).

    Parameters
    ----------
    x, y : array_like
        At least 3 points.

    Returns
    -------
    slope, intercept : float
    inliers : ndarray of bool
        Points with non-zero final weight.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.edge import fit_line
    >>> x = np.arange(50.0); y = 2 + 0.5 * x; y[[5, 30]] += 40
    >>> b, a, inl = fit_line(x, y)
    >>> round(b, 6), round(a, 6), int(inl.sum())
    (0.5, 2.0, 48)
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.size < 3:
        raise NoEdgeError(f"need at least 3 edge points to fit a line, got {x.size}")
    step = max(1, x.size // 400)
    b = stats.theilslopes(y[::step], x[::step])[0]
    a = float(np.median(y - b * x))
    weights = np.ones_like(x)
    for _ in range(100):
        r = y - (a + b * x)
        scale = max(1.4826 * np.median(np.abs(r - np.median(r))), _MIN_SCALE_PX)
        u = r / (_TUKEY_C * scale)
        weights = np.where(np.abs(u) < 1, (1 - u**2) ** 2, 0.0)
        if np.count_nonzero(weights) < 3:
            raise NoEdgeError("robust line fit lost all its points")
        sw = weights.sum()
        xm, ym = (weights * x).sum() / sw, (weights * y).sum() / sw
        sxx = (weights * (x - xm) ** 2).sum()
        if sxx == 0:
            raise NoEdgeError("edge points are all in one column; cannot fit a slope")
        b_new = (weights * (x - xm) * (y - ym)).sum() / sxx
        a_new = ym - b_new * xm
        done = abs(b_new - b) < 1e-10 and abs(a_new - a) < 1e-8
        a, b = a_new, b_new
        if done:
            break
    return float(b), float(a), weights > 0


def _check_band(band):
    try:
        lo, hi = (float(v) for v in band)
    except (TypeError, ValueError):
        raise ValueError(f"band must be two fractions (lo, hi), got {band!r}") from None
    if not 0 <= lo < hi <= 1:
        raise ValueError(f"band must satisfy 0 <= lo < hi <= 1 (fractions of the slope height), got {band!r}")
    return lo, hi


def fit_slope(x, y, *, band=DEFAULT_BAND, crest_y=None, min_points=10):
    """Fit one slope to edge points within a height band.

    Parameters
    ----------
    x, y : ndarray
        Edge points in pixels (see :func:`top_edge`).
    band : (float, float)
        Fractions of the height from toe (0) to crest (1) that are fitted.
    crest_y : float, optional
        Row of the crest; default the 2nd percentile of ``y`` (the toe is always the
        98th percentile).
    min_points : int
        Fewer points in the band raise :class:`NoEdgeError`.

    Returns
    -------
    LineFit

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.edge import fit_slope
    >>> x = np.arange(200) + 0.5; y = np.clip(300 - x, 150, 250)
    >>> fit = fit_slope(x, y)
    >>> round(fit.angle_deg, 3), fit.descends
    (45.0, 'left')
    """
    lo, hi = _check_band(band)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.size < min_points:
        raise NoEdgeError(f"only {x.size} edge points; need at least {min_points}")
    y_toe = float(np.percentile(y, 98))
    y_crest = float(np.percentile(y, 2)) if crest_y is None else float(crest_y)
    rise = y_toe - y_crest
    if rise <= 1:
        raise NoEdgeError(f"the edge is flat (toe-to-crest rise {rise:.1f} px); no slope to fit")
    height = (y_toe - y) / rise
    inside = (height >= lo) & (height <= hi)
    if np.count_nonzero(inside) < min_points:
        raise NoEdgeError(
            f"only {np.count_nonzero(inside)} edge points in band {lo:g}-{hi:g}; need at least {min_points}"
        )
    xb, yb = x[inside], y[inside]
    slope, intercept, inliers = fit_line(xb, yb)
    r = (yb - (intercept + slope * xb))[inliers]
    residual = float(np.sqrt(np.mean(r**2)) / math.hypot(1.0, slope))
    return LineFit(
        slope=slope,
        intercept=intercept,
        angle_deg=math.degrees(math.atan(abs(slope))),
        descends="right" if slope > 0 else "left",
        residual_px=residual,
        band=(lo, hi),
        band_y_px=(y_toe - hi * rise, y_toe - lo * rise),
        x_range=(float(xb[inliers].min()), float(xb[inliers].max())),
        n_points=int(xb.size),
        n_inliers=int(np.count_nonzero(inliers)),
    )


def find_apex(x, y):
    """Apex (x, y) of a heap: the middle of the highest run of the median-smoothed edge."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    size = max(5, (x.size // 25) | 1)
    smooth = ndimage.median_filter(y, size=size, mode="nearest")
    top = np.flatnonzero(smooth == smooth.min())
    return float(x[top[top.size // 2]]), float(smooth.min())


def angle_of_repose(mask, *, kind="ledge", band=DEFAULT_BAND, min_points=10):
    """Angle of repose of a material mask.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
        Material mask, row 0 at the top.
    kind : {"ledge", "heap"}
        ``"ledge"``: one slope, descending either way (detected). ``"heap"``: two
        flanks around the highest point; reports left, right and their mean.
    band : (float, float)
        Fit band as fractions of each slope's height, toe 0 to crest 1.
    min_points : int
        Minimum number of edge points per slope in the band.

    Returns
    -------
    AorResult

    Raises
    ------
    NoMaterialError, NoEdgeError

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import angle_of_repose
    >>> yy, xx = np.mgrid[:200, :300] + 0.5
    >>> heap = yy > 50 + np.abs(xx - 150) * np.tan(np.radians(30))
    >>> res = angle_of_repose(heap, kind="heap")
    >>> round(res.aor_left_deg, 1), round(res.aor_right_deg, 1)
    (30.0, 30.0)
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; allowed: {', '.join(KINDS)}")
    band = _check_band(band)
    x, y = top_edge(mask)
    if x.size == 0:
        raise NoMaterialError("no material pixels in the mask")
    if kind == "ledge":
        fit = fit_slope(x, y, band=band, min_points=min_points)
        return AorResult(
            kind=kind, aor_deg=fit.angle_deg, aor_left_deg=math.nan, aor_right_deg=math.nan,
            residual_px=fit.residual_px, band=band, fits=(fit,), edge_x=x, edge_y=y,
        )
    return heap_from_edge(x, y, band=band, min_points=min_points)


def heap_from_edge(x, y, *, band=DEFAULT_BAND, min_points=10):
    """A heap's :class:`AorResult` from its top edge points ``x``, ``y`` (pixels), as
    :func:`angle_of_repose` fits it: the apex, then each flank within the band."""
    band = _check_band(band)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.size < 2 * min_points:
        raise NoEdgeError(f"only {x.size} edge columns; a heap needs at least {2 * min_points}")
    apex, crest = find_apex(x, y)
    span = x.max() - x.min()
    if not x.min() + 0.05 * span < apex < x.max() - 0.05 * span:
        raise NoEdgeError(f"heap apex at x = {apex:.0f} px is at the edge of the image; is this a ledge?")
    left = fit_slope(x[x < apex], y[x < apex], band=band, crest_y=crest, min_points=min_points)
    right = fit_slope(x[x > apex], y[x > apex], band=band, crest_y=crest, min_points=min_points)
    if left.descends != "left" or right.descends != "right":
        raise NoEdgeError("the flanks do not descend away from the apex; not a heap")
    residual = math.sqrt(
        (left.residual_px**2 * left.n_inliers + right.residual_px**2 * right.n_inliers)
        / (left.n_inliers + right.n_inliers)
    )
    return AorResult(
        kind="heap", aor_deg=0.5 * (left.angle_deg + right.angle_deg),
        aor_left_deg=left.angle_deg, aor_right_deg=right.angle_deg, residual_px=residual,
        band=band, fits=(left, right), edge_x=x, edge_y=y, apex_x=apex,
    )
