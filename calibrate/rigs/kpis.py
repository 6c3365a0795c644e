"""KPIs as the paper measured them: from the screenshot with :mod:`imaging`, and from the
particle positions as a cross-check.

The position method computes the exact top silhouette of the spheres in the camera's
view (for every column position ``s`` along the image's right axis, the highest point
``u_i + sqrt(r_i^2 - (s - s_i)^2)`` of the spheres covering it), keeps the same height
band as :mod:`imaging` (toe = 2nd, crest = 98th percentile of the profile; a heap's
crest is its apex) and fits a straight line by ordinary least squares. It shares no code
with the image pipeline, so agreement checks the renderer, the segmentation and the
edge fit together.
"""

import math

import numpy as np
from scipy import ndimage

BAND = (0.15, 0.85)


def camera_dict(cam) -> dict:
    """A JSON-able description of a :class:`dem.render.Camera`."""
    return dict(center=list(cam.center), view=list(cam.view), up=list(cam.up), width=cam.width, height=cam.height,
                mm_per_px=cam.mm_per_px, depth_range=None if cam.depth_range is None else list(cam.depth_range))


def camera_from_dict(d: dict, mm_per_px: float | None = None):
    from dem.render import Camera

    d = dict(d)
    if mm_per_px is not None:
        d["mm_per_px"] = mm_per_px
    return Camera(**d)


def roi_pixels(cam, s_range: tuple):
    """The :class:`imaging.Roi` of the full image height between right-axis positions
    ``s_range = (s0, s1)`` (m, relative to the camera centre)."""
    from imaging import Roi

    h, w = cam.shape
    x0 = int(math.ceil(0.5 * w + s_range[0] / cam.px))
    x1 = int(math.floor(0.5 * w + s_range[1] / cam.px))
    return Roi(max(0, x0), 0, min(w, x1), h)


def silhouette(sphere_x, radii, cam, s_samples) -> np.ndarray:
    """Top of the spheres' silhouette (m along the camera's up, relative to its centre) at
    right-axis positions ``s_samples`` (m); NaN where no sphere covers a position."""
    c = np.asarray(cam.center)
    d = np.asarray(sphere_x, float) - c
    s = d @ np.asarray(cam.right)
    u = d @ np.asarray(cam.up)
    r = np.asarray(radii, float)
    if cam.depth_range is not None:
        depth = d @ np.asarray(cam.view)
        keep = (depth >= cam.depth_range[0]) & (depth <= cam.depth_range[1])
        s, u, r = s[keep], u[keep], r[keep]
    out = np.full(len(s_samples), -np.inf)
    order = np.argsort(s)
    s, u, r = s[order], u[order], r[order]
    r_max = r.max() if len(r) else 0.0
    for k, x in enumerate(np.asarray(s_samples, float)):
        i0, i1 = np.searchsorted(s, [x - r_max, x + r_max])
        dx = x - s[i0:i1]
        rr = r[i0:i1]
        cover = np.abs(dx) <= rr
        if np.any(cover):
            out[k] = np.max(u[i0:i1][cover] + np.sqrt(rr[cover] ** 2 - dx[cover] ** 2))
    out[~np.isfinite(out)] = np.nan
    return out


def _fit_band(s, z, band, crest=None):
    ok = np.isfinite(z)
    s, z = s[ok], z[ok]
    if len(z) < 5:
        raise ValueError("fewer than 5 surface points: no slope to fit")
    toe = np.percentile(z, 2)
    top = np.percentile(z, 98) if crest is None else crest
    if top - toe <= 0:
        raise ValueError("the surface is flat: no slope to fit")
    h = (z - toe) / (top - toe)
    inside = (h >= band[0]) & (h <= band[1])
    if np.count_nonzero(inside) < 5:
        raise ValueError("fewer than 5 surface points in the fit band")
    slope, _ = np.polyfit(s[inside], z[inside], 1)
    return math.degrees(math.atan(abs(slope))), slope


def aor_from_positions(sphere_x, radii, cam, s_range, *, kind="ledge", band=BAND, step=None) -> dict:
    """Angle of repose (deg) from the top silhouette of the spheres between ``s_range``
    (m along the camera's right axis, relative to its centre).

    Returns ``{"aor_deg", "aor_left_deg", "aor_right_deg"}`` (NaN flanks for a ledge).
    """
    if kind not in ("ledge", "heap"):
        raise ValueError(f"kind = {kind!r} is not allowed; use 'ledge' or 'heap'")
    step = cam.px if step is None else step
    s = np.arange(s_range[0] + 0.5 * step, s_range[1], step)
    z = silhouette(sphere_x, radii, cam, s)
    if kind == "ledge":
        a, _ = _fit_band(s, z, band)
        return dict(aor_deg=a, aor_left_deg=math.nan, aor_right_deg=math.nan)
    ok = np.isfinite(z)
    zs = ndimage.median_filter(np.where(ok, z, np.nanmin(z)), size=max(5, (ok.sum() // 25) | 1), mode="nearest")
    top = np.flatnonzero(zs == zs.max())
    apex = s[top[len(top) // 2]]
    left, _ = _fit_band(s[s < apex], z[s < apex], band, crest=zs.max())
    right, _ = _fit_band(s[s > apex], z[s > apex], band, crest=zs.max())
    return dict(aor_deg=0.5 * (left + right), aor_left_deg=left, aor_right_deg=right)


def measure_image(image, cam, s_range, *, kind, band=BAND) -> dict:
    """AoR (deg) of a screenshot by :func:`imaging.measure_aor` inside the ROI ``s_range``."""
    from imaging import measure_aor

    roi = roi_pixels(cam, s_range)
    res = measure_aor(image, kind=kind, roi=roi, band=band, background="exact")
    return dict(aor_deg=float(res.aor_deg), aor_left_deg=float(res.aor_left_deg), aor_right_deg=float(res.aor_right_deg),
                residual_px=float(res.residual_px), roi=[roi.x0, roi.y0, roi.x1, roi.y1], band=list(band),
                background="exact", mm_per_px=cam.mm_per_px, status=str(getattr(res, "status", "ok")))


def measure_rsd_image(image, cam, s_range, *, origin_world, tile, min_occupancy) -> dict:
    """RSD of pellets and sinter of a screenshot by :func:`imaging.measure_rsd`; the tile
    grid has a corner at the world point ``origin_world``."""
    from imaging import measure_rsd

    col, row = cam.pixel_of(np.asarray(origin_world, float))
    res = measure_rsd(image, mm_per_px=cam.mm_per_px, roi=roi_pixels(cam, s_range), tile_mm=tile * 1000.0,
                      origin_mm=(col * cam.mm_per_px, row * cam.mm_per_px), min_occupancy=min_occupancy,
                      background="exact")
    return dict(rsd_pellet=float(res.rsd_pellet), rsd_sinter=float(res.rsd_sinter), lacey=float(res.lacey),
                tiles_kept=int(getattr(res, "tiles_kept", -1)))


def measure_slope(image, spheres, setup, kind: str) -> dict:
    """``aor`` (image), ``aor_positions`` and, for a heap, ``aor_left`` / ``aor_right`` of
    one world; the image measurement's details (ROI, band, background mode) under
    ``image``. A measurement that fails gives no KPI and its reason under ``errors``."""
    out, errors = {}, {}
    try:
        img = measure_image(image, setup.camera, setup.s_range, kind=kind)
        out["aor"] = img["aor_deg"]
        if kind == "heap":
            out["aor_left"], out["aor_right"] = img["aor_left_deg"], img["aor_right_deg"]
        out["image"] = img
    except Exception as e:  # an imaging error is this world's result, not the batch's
        errors["aor"] = f"{type(e).__name__}: {e}"
    try:
        pos = aor_from_positions(*spheres, setup.camera, setup.s_range, kind=kind)
        out["aor_positions"] = pos["aor_deg"]
        if kind == "heap":
            out["aor_positions_left"], out["aor_positions_right"] = pos["aor_left_deg"], pos["aor_right_deg"]
    except ValueError as e:
        errors["aor_positions"] = str(e)
    if errors:
        out["errors"] = errors
    return out
