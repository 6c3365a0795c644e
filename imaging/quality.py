"""Quality gates: the checks that turn a measurement that cannot be trusted into ``"suspect"``.

A measurement is ``"ok"`` only when none of these fire; otherwise its status is
``"suspect"`` and its reasons say which did. The thresholds are deliberately loose: a
clean screenshot or photo of a real pile passes them by a wide margin, and what they
catch (the image's top or a label taken for the material, one flank of 5 degrees) fails
them by a wide margin.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage
from scipy.ndimage import uniform_filter1d

from imaging.io import as_float

#: Material must cover between these fractions of the ROI.
MATERIAL_FRACTION = (0.02, 0.97)
#: Largest share of edge columns that may lie on the ROI's top row.
MAX_TOP_BORDER_SHARE = 0.02
#: Smallest share of the band's height that the inliers of a fit must span.
MIN_BAND_COVERAGE = 0.6
#: Smallest share of the columns of a fit's x range that must hold an inlier.
MIN_COLUMN_COVERAGE = 0.4
#: A slope below this many pixels of height cannot be fitted reliably.
MIN_RISE_PX = 10.0
#: Largest robust scatter (MAD scale) of the edge about a fit, px and share of the band's height.
MAX_RESIDUAL = (3.0, 0.03)
#: A granular edge is as rough as its particles: given their typical diameter, the scatter
#: allowed about a fit is at least this share of it.
GRAIN_ROUGHNESS = 0.5
#: Heap flanks disagree wildly when the steeper is more than this times the shallower.
MAX_FLANK_RATIO = 2.0
#: Median colour distance (RGB in [0, 1]) between the pellets along the material's outline
#: and the background just outside it, below which the outline cannot be trusted.
MIN_OUTLINE_CONTRAST = 0.2
#: Columns of the window over which the top edge is taken for straight, and the largest
#: 90th percentile of its scatter about those local lines (px): a heap or a bed of
#: particles stays below about 3 px, background shapes joined to it reach 6 px and more.
ROUGHNESS_WINDOW = 41
MAX_ROUGHNESS_PX = 5.0
#: End thirds of a ledge's band whose slopes differ in sign by more than this (deg) each.
SIGN_CHANGE_DEG = 3.0
#: A heap cannot stand above its flanks' lines: largest share of its edge columns that may
#: rise above the lower of the two fitted lines by more than max(3 px, 3 x the fits'
#: scatter, one particle diameter when given) (an object standing on the apex, taken for
#: material).
MAX_ABOVE_ROOF_SHARE = 0.02
#: Largest 90th percentile of the top edge's scatter about local lines (:func:`outline_roughness`,
#: px) of an outline found against a cluttered background (:mod:`imaging.clutter`) for an angle:
#: generated clutter photos measured within their target give up to 9.9 px (a ledge's crest and
#: toe bends count too), a mixture bed whose sinter-rich surface the route lost 12 px.
MAX_CLUTTER_ROUGHNESS_PX = 10.0
#: Largest edge spread (Gaussian sigma of the pellet-sinter edges, px at the working
#: resolution, :func:`imaging.segment.edge_spread_px`) of a mixture photo for its RSD:
#: generated photos give 0.88 at blur 0.7, 1.07 at blur 1, 1.37 at blur 1.5; at blur 1.5
#: narrow gaps and particle rims can no longer be told from sinter (RSD off by up to 0.02).
MAX_EDGE_SPREAD_PX = 1.25


def material_reasons(material):
    """Reasons (list of str) why a material mask of the ROI is implausible.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.quality import material_reasons
    >>> material_reasons(np.ones((10, 10), bool))
    ['material fills 100% of the ROI (allowed 2-97%): the background was not found or the ROI lies inside the material']
    """
    fraction = float(np.mean(material))
    lo, hi = MATERIAL_FRACTION
    if fraction > hi:
        return [f"material fills {100 * fraction:.0f}% of the ROI (allowed {100 * lo:.0f}-{100 * hi:.0f}%): "
                "the background was not found or the ROI lies inside the material"]
    if fraction < lo:
        return [f"material covers only {100 * fraction:.1f}% of the ROI (allowed {100 * lo:.0f}-{100 * hi:.0f}%)"]
    return []


def _fit_reasons(fit, edge_x, edge_y, name, grain_px=None):
    reasons = []
    lo_y, hi_y = fit.band_y_px
    if hi_y - lo_y < MIN_RISE_PX * (fit.band[1] - fit.band[0]):
        reasons.append(f"{name}: the slope is only {(hi_y - lo_y) / (fit.band[1] - fit.band[0]):.0f} px high "
                       f"(need {MIN_RISE_PX:g})")
        return reasons
    limit = max(MAX_RESIDUAL[0], MAX_RESIDUAL[1] * (hi_y - lo_y), GRAIN_ROUGHNESS * (grain_px or 0.0))
    if fit.residual_px > limit:
        reasons.append(f"{name}: the edge scatters {fit.residual_px:.1f} px about the fitted line (allowed "
                       f"{limit:.1f} px): it is not one straight slope (an object joined to the material?)")
        return reasons
    x0, x1 = fit.x_range
    inside = (edge_x >= x0) & (edge_x <= x1) & (edge_y >= lo_y) & (edge_y <= hi_y)
    y_line = fit.intercept + fit.slope * edge_x
    near = inside & (np.abs(edge_y - y_line) <= max(3.0, 3 * fit.residual_px))
    if near.any():
        covered = (edge_y[near].max() - edge_y[near].min()) / (hi_y - lo_y)
        if covered < MIN_BAND_COVERAGE:
            reasons.append(f"{name}: the edge points on the line cover {100 * covered:.0f}% of the band's height "
                           f"(need {100 * MIN_BAND_COVERAGE:.0f}%)")
    columns = max(1.0, x1 - x0 + 1)
    if np.count_nonzero(near) < MIN_COLUMN_COVERAGE * columns:
        reasons.append(f"{name}: only {100 * np.count_nonzero(near) / columns:.0f}% of the band's columns lie on "
                       f"the fitted line (need {100 * MIN_COLUMN_COVERAGE:.0f}%)")
    return reasons


def _sign_change(fit, edge_x, edge_y):
    lo_y, hi_y = fit.band_y_px
    inside = (edge_y >= lo_y) & (edge_y <= hi_y)
    x, y = edge_x[inside], edge_y[inside]
    if x.size < 30:
        return []
    x0, x1 = np.percentile(x, [33.3, 66.7])
    slopes = []
    for part in (x <= x0, x >= x1):
        if np.count_nonzero(part) < 10 or np.ptp(x[part]) == 0:
            return []
        slopes.append(np.polyfit(x[part], y[part], 1)[0])
    angles = np.degrees(np.arctan(slopes))
    if angles[0] * angles[1] < 0 and min(abs(angles)) > SIGN_CHANGE_DEG:
        return [f"the slope changes sign along the ledge ({angles[0]:+.1f} and {angles[1]:+.1f} deg at its ends)"]
    return []


def above_roof(result, *, grain_px=None):
    """Edge points of a heap (bool per point of ``result.edge_x``) that rise above the roof
    of its two fitted flank lines (the lower of the two) by more than max(3 px, 3 x the
    fits' scatter, ``grain_px``).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import angle_of_repose
    >>> from imaging.quality import above_roof
    >>> yy, xx = np.mgrid[:200, :300] + 0.5
    >>> heap = yy > 60 + np.abs(xx - 150) * np.tan(np.radians(30))
    >>> int(above_roof(angle_of_repose(heap, kind="heap")).sum())
    0
    >>> heap[30:, 140:170] = True  # a tool standing on the apex, taken for material
    >>> int(above_roof(angle_of_repose(heap, kind="heap")).sum())
    30
    """
    x, y = np.asarray(result.edge_x, float), np.asarray(result.edge_y, float)
    return y < _roof(result, x) - _roof_tolerance(result, grain_px)


def _roof(result, x):
    """The lower of the two flank lines at columns ``x`` (image rows grow downwards: the larger y)."""
    left, right = result.fits
    return np.maximum(left.intercept + left.slope * x, right.intercept + right.slope * x)


def _roof_tolerance(result, grain_px):
    return max(MAX_RESIDUAL[0], 3 * max(f.residual_px for f in result.fits), grain_px or 0.0)


def _above_roof(result, grain_px):
    above = above_roof(result, grain_px=grain_px)
    share = float(np.mean(above)) if above.size else 0.0
    if share > MAX_ABOVE_ROOF_SHARE:
        x, y = result.edge_x[above], result.edge_y[above]
        height = float(np.max(_roof(result, x) - y))
        return [f"the top edge rises above the two flanks' lines in {100 * share:.0f}% of its columns (up to "
                f"{height:.0f} px; allowed {100 * MAX_ABOVE_ROOF_SHARE:.0f}% beyond "
                f"{_roof_tolerance(result, grain_px):.1f} px): a heap cannot stand above its flanks (an object on "
                "or behind the apex taken for material?)"]
    return []


def aor_reasons(result, material, *, grain_px=None):
    """Reasons (list of str) why an angle of repose cannot be trusted; empty when it can.

    Parameters
    ----------
    result : AorResult
        In the frame of ``material`` (the ROI).
    material : ndarray of bool
        The material mask it was measured on.
    grain_px : float, optional
        Typical particle diameter in pixels: the edge of a pile of particles that large
        scatters about its fitted line by up to :data:`GRAIN_ROUGHNESS` of it.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import angle_of_repose
    >>> from imaging.quality import aor_reasons
    >>> yy, xx = np.mgrid[:200, :300] + 0.5
    >>> mask = yy > 40 + 0.5 * xx
    >>> aor_reasons(angle_of_repose(mask), mask)
    []
    >>> mask[:3, 200:] = True  # a strip of the image's top taken for material
    >>> aor_reasons(angle_of_repose(mask), mask)[0]
    "the top edge runs along the ROI's top border in 33% of its columns (allowed 2%): ..."
    """
    reasons = material_reasons(material)
    x, y = result.edge_x, result.edge_y
    on_top = float(np.mean(y <= 0)) if y.size else 0.0
    if on_top > MAX_TOP_BORDER_SHARE:
        reasons.append(f"the top edge runs along the ROI's top border in {100 * on_top:.0f}% of its columns "
                       f"(allowed {100 * MAX_TOP_BORDER_SHARE:.0f}%): the material's top is not in the ROI, "
                       "or background was taken for material")
    names = ("slope",) if len(result.fits) == 1 else ("left flank", "right flank")
    for fit, name in zip(result.fits, names):
        reasons += _fit_reasons(fit, x, y, name, grain_px)
    if result.kind == "ledge":
        reasons += _sign_change(result.fits[0], x, y)
    else:
        reasons += _above_roof(result, grain_px)
        lo, hi = sorted((result.aor_left_deg, result.aor_right_deg))
        if hi > MAX_FLANK_RATIO * lo:
            reasons.append(f"the heap's flanks disagree wildly ({result.aor_left_deg:.1f} and "
                           f"{result.aor_right_deg:.1f} deg; allowed a ratio of {MAX_FLANK_RATIO:g})")
    return reasons


def is_grayscale(image):
    """True when all three channels of an RGB image are equal within 2 levels of 255.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.quality import is_grayscale
    >>> is_grayscale(np.full((2, 2, 3), 90, np.uint8)), is_grayscale(np.array([[[0, 255, 0]]], np.uint8))
    (True, False)
    """
    rgb = as_float(image)
    return bool(np.ptp(rgb, axis=2).max() <= 2.0 / 255.0)


def outline_contrast(image, labels):
    """Median colour distance between the pellets along the outline and the background next to them.

    The pellet pixels within 6 px of the material's outline (holes filled, the floor rows
    left out) are compared with the nearest background pixel 3-8 px outside it, after a blur of 1 px.
    A pellet-coloured wall (off-white paint behind white pellets) gives about 0.13, a
    grey board or a coloured wall 0.3 or more.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        RGB image.
    labels : ndarray of int, shape (H, W)
        Mixture labels of ``image`` (0 background, 1 pellet, 2 sinter).

    Returns
    -------
    float
        ``inf`` when there is no pellet on the outline or no background next to it.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.quality import outline_contrast
    >>> labels = np.zeros((60, 60), np.uint8); labels[30:] = 1
    >>> image = np.zeros((60, 60, 3), np.float32); image[30:] = 0.9
    >>> round(outline_contrast(image, labels), 3)
    1.548
    >>> image[:30] = 0.85
    >>> round(outline_contrast(image, labels), 3)
    0.086
    """
    material = ndimage.binary_fill_holes(np.asarray(labels) > 0)  # gaps between particles are not outside
    rgb = cv2.GaussianBlur(as_float(image), (0, 0), 1.0)
    outside = ndimage.distance_transform_edt(~material)
    inside = ndimage.distance_transform_edt(material)
    background = (outside >= 3) & (outside <= 8)
    rim = (inside <= 6) & (np.asarray(labels) == 1)
    rim[-max(3, material.shape[0] // 25):] = False
    if not background.any() or not rim.any():
        return float("inf")
    _, (ii, jj) = ndimage.distance_transform_edt(~background, return_indices=True)
    distance = np.linalg.norm(rgb[rim] - rgb[ii[rim], jj[rim]], axis=1)
    return float(np.median(distance))


def outline_roughness(material, *, window=ROUGHNESS_WINDOW):
    """90th percentile over the columns of the top edge's scatter about its local straight line.

    The top material pixel of every column is fitted by least squares over a window of
    ``window`` columns centred on it; the scatter is the root-mean-square residual.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.quality import MAX_ROUGHNESS_PX, outline_roughness
    >>> yy, xx = np.mgrid[:200, :300]
    >>> outline_roughness(yy > 50 + 0.5 * xx) < 0.5
    True
    >>> bumpy = (yy > 50 + 0.5 * xx) | ((xx // 30) % 2 == 1) & (yy > 20)  # blocks joined along the top
    >>> outline_roughness(bumpy) > MAX_ROUGHNESS_PX
    True
    """
    material = np.asarray(material, dtype=bool)
    top = np.where(material.any(axis=0), material.argmax(axis=0), material.shape[0]).astype(float)
    x = np.arange(top.size, dtype=float)

    def mean(v):
        return uniform_filter1d(v, window, mode="nearest")

    mx, my = mean(x), mean(top)
    var_x, var_y, cov = mean(x * x) - mx * mx, mean(top * top) - my * my, mean(x * top) - mx * my
    scatter = np.sqrt(np.maximum(var_y - cov * cov / np.maximum(var_x, 1e-9), 0.0))
    return float(np.percentile(scatter, 90))


def outline_reasons(image, labels):
    """Reasons (list of str) why the material's outline found by texture cannot be trusted for tiles.

    Pellets of the background's colour along the outline (:func:`outline_contrast`), or a
    top edge too rough for a pile of particles (:func:`outline_roughness`: background
    shapes taken for material).

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.quality import outline_reasons
    >>> labels = np.zeros((60, 60), np.uint8); labels[30:] = 1
    >>> outline_reasons(np.full((60, 60, 3), 0.85, np.float32), labels)[0][:40]
    'the pellets have the colour of the backg'
    """
    reasons = []
    contrast = outline_contrast(image, labels)
    if contrast < MIN_OUTLINE_CONTRAST:
        reasons.append(f"the pellets have the colour of the background behind them (outline contrast "
                       f"{contrast:.2f}, need {MIN_OUTLINE_CONTRAST:g}): the material's outline comes from texture "
                       "alone and biases the tiles along it; use a background plate, a screen or a background of "
                       "another colour")
    roughness = outline_roughness(ndimage.binary_fill_holes(np.asarray(labels) > 0))
    if roughness > MAX_ROUGHNESS_PX:
        reasons.append(f"the material's top edge is too rough for a pile of particles ({roughness:.1f} px about "
                       f"local lines, allowed {MAX_ROUGHNESS_PX:g}): background shapes were taken for material; "
                       "use a background plate or a screen")
    return reasons


def clutter_reasons(material):
    """Reasons (list of str) why an outline found against a cluttered background cannot be trusted
    for an angle: its top edge scatters about local lines (:func:`outline_roughness`, holes
    filled) by more than :data:`MAX_CLUTTER_ROUGHNESS_PX`.

    Examples
    --------
    >>> import numpy as np
    >>> from imaging.quality import clutter_reasons
    >>> yy, xx = np.mgrid[:200, :300]
    >>> clutter_reasons(yy > 50 + 0.5 * xx)
    []
    >>> notched = (yy > 50 + 0.5 * xx) & ~(((xx // 20) % 3 == 1) & (yy < 80 + 0.5 * xx))
    >>> clutter_reasons(notched)[0][:45]
    'the outline against the cluttered background '
    """
    roughness = outline_roughness(ndimage.binary_fill_holes(np.asarray(material, bool)))
    if roughness <= MAX_CLUTTER_ROUGHNESS_PX:
        return []
    return [f"the outline against the cluttered background is too rough ({roughness:.1f} px about local lines, "
            f"allowed {MAX_CLUTTER_ROUGHNESS_PX:g}): parts of the bed or of the background were taken for the "
            "other; use a background plate or a screen"]


def blur_reasons(spread_px):
    """Reasons (list of str) why a mixture photo is too blurred for tiles: its pellet-sinter
    edges spread over more than :data:`MAX_EDGE_SPREAD_PX` (sigma, px).

    Examples
    --------
    >>> from imaging.quality import blur_reasons
    >>> blur_reasons(1.0), len(blur_reasons(1.4))
    ([], 1)
    """
    if not np.isfinite(spread_px) or spread_px <= MAX_EDGE_SPREAD_PX:
        return []
    return [f"the photo is too blurred for tiles (pellet-sinter edges spread over sigma {spread_px:.2f} px at the "
            f"working resolution, allowed {MAX_EDGE_SPREAD_PX:g}): narrow gaps and particle rims cannot be told "
            "from sinter; focus the camera or take it closer"]
