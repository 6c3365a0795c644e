"""Overlay images that show what was measured: ROI, material outline, edge points, fitted
lines and angles, tiles, and the status.

Drawn with OpenCV on a uint8 RGB copy of the image; coordinates are full-image pixels.
Captions are white text on a filled dark box, one stroke width, sized to the image.
"""

from __future__ import annotations

import cv2
import numpy as np

from imaging.io import to_uint8

ROI_RGB = (255, 255, 0)
EDGE_RGB = (255, 0, 255)
OUTLIER_RGB = (255, 140, 0)
LINE_RGB = (255, 0, 0)
TEXT_RGB = (255, 255, 255)
OUTLINE_RGB = (0, 255, 255)
SUSPECT_RGB = (255, 60, 60)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img, text, org, scale, colour=TEXT_RGB):
    """Caption at ``org`` (its baseline's left end) on a filled dark box."""
    thickness = max(1, int(round(2 * scale)))
    (w, h), base = cv2.getTextSize(text, _FONT, scale, thickness)
    x, y = int(org[0]), int(org[1])
    pad = max(2, thickness)
    cv2.rectangle(img, (x - pad, y - h - pad), (x + w + pad, y + base + pad), (0, 0, 0), -1)
    cv2.putText(img, text, (x, y), _FONT, scale, colour, thickness, cv2.LINE_AA)


def _caption_scale(img):
    return max(0.4, img.shape[1] / 1400)


def _outline(img, outline):
    if outline:
        contours = [np.round(c).astype(np.int32).reshape(-1, 1, 2) for c in outline]
        cv2.polylines(img, contours, True, OUTLINE_RGB, max(1, img.shape[1] // 600), cv2.LINE_AA)


def _status(img, result, scale, row):
    if result.status != "ok":
        step = int(32 * scale) + 6
        _text(img, f"SUSPECT: {result.reasons[0][:90]}", (10, row), scale, SUSPECT_RGB)
        for k, reason in enumerate(result.reasons[1:3]):
            _text(img, reason[:100], (10, row + (k + 1) * step), 0.8 * scale, SUSPECT_RGB)


def _roi(img, roi):
    if roi is not None:
        cv2.rectangle(img, (roi.x0, roi.y0), (roi.x1 - 1, roi.y1 - 1), ROI_RGB, 2)


def render_labels(labels):
    """Flat-colour picture of mixture labels: background green, pellets white, sinter grey (80)."""
    palette = np.array([(0, 255, 0), (255, 255, 255), (80, 80, 80)], np.uint8)
    return palette[np.asarray(labels)]


def draw_aor(image, result, *, roi=None):
    """Overlay of an angle-of-repose measurement.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        The measured image.
    result : AorResult
        In full-image coordinates (as returned by :func:`imaging.measure_aor`).
    roi : Roi, optional
        Drawn as a rectangle.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        Material outline (cyan), edge points (magenta), fit band limits (thin), fitted
        lines (red) with their angle, the status when not ok (red captions).
    """
    img = to_uint8(image).copy()
    _roi(img, roi)
    _outline(img, result.outline)
    scale = _caption_scale(img)
    for x, y in zip(result.edge_x.astype(int), result.edge_y.astype(int)):
        cv2.circle(img, (int(x), int(y)), 1, EDGE_RGB, -1)
    for fit in result.fits:
        x0, x1 = fit.x_range
        p0 = (int(round(x0)), int(round(fit.intercept + fit.slope * x0)))
        p1 = (int(round(x1)), int(round(fit.intercept + fit.slope * x1)))
        cv2.line(img, p0, p1, LINE_RGB, 2, cv2.LINE_AA)
        for yb in fit.band_y_px:
            cv2.line(img, (int(x0), int(yb)), (int(x1), int(yb)), OUTLIER_RGB, 1)
        mid = ((p0[0] + p1[0]) // 2, (p0[1] + p1[1]) // 2 - 10)
        _text(img, f"{fit.angle_deg:.2f} deg", mid, scale)
    top = int(30 * scale) + 8
    _text(img, f"AoR {result.aor_deg:.2f} deg ({result.kind}), residual {result.residual_px:.2f} px",
          (10, top), scale)
    _status(img, result, scale, 2 * top)
    return img


def draw_tiles(image, result, *, roi=None):
    """Overlay of an RSD measurement: kept tiles shaded by pellet fraction, dropped tiles crossed.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
    result : RsdResult
        In full-image coordinates (as returned by :func:`imaging.measure_rsd`).
    roi : Roi, optional

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        Kept tiles tinted from blue (no pellets) to red (all pellets) with C_pellet printed;
        dropped tiles outlined in grey with a cross; the material outline (cyan).
    """
    img = to_uint8(image).copy()
    tint = img.astype(np.float32)
    tiles = result.tiles
    fraction = tiles.pellet_fraction
    kept = tiles.kept
    scale = max(0.35, tiles.tile_px / 300)
    for r in range(kept.shape[0]):
        for c in range(kept.shape[1]):
            x0, x1 = tiles.x_edges[c], tiles.x_edges[c + 1]
            y0, y1 = tiles.y_edges[r], tiles.y_edges[r + 1]
            if kept[r, c]:
                f = float(fraction[r, c])
                tint[y0:y1, x0:x1] = 0.55 * tint[y0:y1, x0:x1] + 0.45 * np.array((255 * f, 0, 255 * (1 - f)))
    img = np.clip(tint, 0, 255).astype(np.uint8)
    for r in range(kept.shape[0]):
        for c in range(kept.shape[1]):
            x0, x1 = int(tiles.x_edges[c]), int(tiles.x_edges[c + 1]) - 1
            y0, y1 = int(tiles.y_edges[r]), int(tiles.y_edges[r + 1]) - 1
            if kept[r, c]:
                cv2.rectangle(img, (x0, y0), (x1, y1), (255, 255, 255), 1)
                _text(img, f"{fraction[r, c]:.2f}", (x0 + 4, y0 + int(20 * scale) + 4), scale)
            else:
                cv2.rectangle(img, (x0, y0), (x1, y1), (128, 128, 128), 1)
                cv2.line(img, (x0, y0), (x1, y1), (128, 128, 128), 1)
    _roi(img, roi)
    _outline(img, result.outline)
    caption = _caption_scale(img)
    top = int(30 * caption) + 8
    _text(img, f"RSD pellet {result.rsd_pellet:.3f}  sinter {result.rsd_sinter:.3f}  "
               f"tiles {result.tiles_kept} kept / {result.tiles_dropped} dropped", (10, top), caption)
    _status(img, result, caption, 2 * top)
    return img
