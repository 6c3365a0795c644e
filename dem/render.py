"""Screenshots of the spheres: an orthographic view, flat colours, pure green background.

The pictures are what :mod:`imaging` measures (angle of repose, segregation RSD), so they
follow its conventions (see :mod:`imaging`): RGB arrays of shape (H, W, 3), uint8, row 0
at the top, a known ``mm_per_px`` (the same in x and y), background exactly (0, 255, 0).
Walls are not drawn: the view looks through them (the ledge box's side, the bin's front);
``Camera.depth_range`` keeps only the spheres whose centres lie in a slab along the view.

Everything runs in Warp kernels on the simulation's device (no OpenGL): the spheres are
splatted, and each pixel shows the sphere whose front surface is nearest along the view.

Image convention (one place, used by every function here)
----------------------------------------------------------
A :class:`Camera` looks along ``view`` with ``up`` pointing to the image's top. The image's
right is ``right = cross(view, up)`` (after ``up`` is made orthogonal to ``view``): the
picture an observer sees, not its mirror image. Looking along +y with +z up, +x is to the
right; looking along -y with +z up, -x is to the right. For a world point ``p``::

    col = W / 2 + dot(p - center, right) / px
    row = H / 2 - dot(p - center, up) / px          (px = mm_per_px / 1000, in m)

so ``center`` is at the middle of the image, pixel (row i, column j) covers
``[j, j+1) x [i, i+1)`` and its centre is ``(j + 0.5, i + 0.5)``. The depth of ``p`` is
``dot(p - center, view)``: smaller is nearer to the observer. A pixel shows the sphere
whose disc (projected outline, ``|pixel centre - projected centre| <= radius``) contains
its centre and whose front surface there is nearest; ties go to the lower sphere index.

Examples
--------
>>> import numpy as np
>>> from dem.render import Camera, render_spheres
>>> cam = Camera(center=(0, 0, 0), view=(0, 1, 0), up=(0, 0, 1), width=0.1, height=0.05, mm_per_px=1.0)
>>> img = render_spheres(np.array([[0.02, 0.0, 0.0]]), np.array([0.01]), np.array([[255, 255, 255]]), cam)
>>> img.shape, img[25, 70].tolist(), img[25, 30].tolist()
((50, 100, 3), [255, 255, 255], [0, 255, 0])
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from . import precision as _precision  # noqa: F401  (the engine's Warp configuration)
from .launch import chunk_size

log = logging.getLogger(__name__)

#: Background colour of every screenshot (pure green, what ``imaging`` keys out exactly).
GREEN = (0, 255, 0)
#: Colours of the two calibration materials.
PELLET_COLOR = (255, 255, 255)
SINTER_COLOR = (80, 80, 80)
# further materials: far from green, white and the sinter grey, and from each other
_OTHER_COLORS = ((200, 60, 60), (60, 90, 200), (230, 150, 40), (150, 60, 170), (170, 170, 170),
                 (140, 100, 60), (40, 160, 170), (120, 20, 60))
_MAX_PIXELS = 2**30
_NONE = wp.constant(2**31 - 1)  # index buffer value of a pixel no sphere covers


# ----------------------------------------------------------------------------- camera


def _vec(value, name):
    try:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"Camera {name} must be three numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"Camera {name} must be three finite numbers, got {value!r}")
    return v


@dataclass(frozen=True)
class Camera:
    """An orthographic camera: what part of the world a screenshot shows, and at what scale.

    Parameters
    ----------
    center : (3,) float
        World point (m) at the middle of the image.
    view : (3,) float
        Direction the camera looks along, into the scene; normalised on entry.
    up : (3,) float
        World direction that points to the image's top; made orthogonal to ``view`` and
        normalised on entry (it must not be parallel to ``view``).
    width, height : float
        Physical extent of the image (m). The image has ``W = round(width * 1000 / mm_per_px)``
        columns and ``H`` rows likewise; the scale is exactly ``mm_per_px``, so the extent
        shown is ``W * mm_per_px`` mm, which may differ from ``width`` by under half a pixel.
    mm_per_px : float
        Scale, > 0.
    depth_range : (float, float), optional
        ``(near, far)`` (m) along ``view`` from the plane through ``center``: only spheres
        whose centres have ``near <= dot(x - center, view) <= far`` are drawn. Default: all.

    Notes
    -----
    ``right = cross(view, up)``; see the module docstring for the pixel convention.

    Examples
    --------
    >>> cam = Camera(center=(0, 0, 0), view=(0, 2, 0), up=(0, 0.1, 1), width=0.2, height=0.1, mm_per_px=0.5)
    >>> cam.shape, cam.view, cam.up, cam.right
    ((200, 400), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    >>> cam.pixel_of([[0.01, 0.5, 0.02]]).tolist()
    [[220.0, 60.0]]
    >>> cam.world_of_pixel(220.0, 60.0).round(12).tolist()
    [0.01, 0.0, 0.02]
    """

    center: tuple
    view: tuple
    up: tuple
    width: float
    height: float
    mm_per_px: float
    depth_range: tuple | None = None

    def __post_init__(self):
        c = _vec(self.center, "center")
        v = _vec(self.view, "view")
        u0 = _vec(self.up, "up")
        nv = np.linalg.norm(v)
        if nv == 0.0:
            raise ValueError(f"Camera view must be a non-zero direction, got {self.view!r}")
        v = v / nv
        u = u0 - np.dot(u0, v) * v
        nu = np.linalg.norm(u)
        if nu == 0.0 or nu < 1e-9 * np.linalg.norm(u0):
            raise ValueError(f"Camera up {self.up!r} must not be parallel to view {self.view!r}")
        u = u / nu
        for name in ("width", "height", "mm_per_px"):
            val = getattr(self, name)
            if not isinstance(val, (int, float, np.integer, np.floating)) or not math.isfinite(val) or val <= 0:
                raise ValueError(f"Camera {name} must be a finite number > 0, got {val!r}")
        w = int(round(self.width * 1000.0 / self.mm_per_px))
        h = int(round(self.height * 1000.0 / self.mm_per_px))
        if w < 1 or h < 1:
            raise ValueError(f"Camera width x height = {self.width!r} x {self.height!r} m at mm_per_px="
                             f"{self.mm_per_px!r} gives a {w} x {h} px image; it needs at least 1 x 1")
        if w * h > _MAX_PIXELS:
            raise ValueError(f"Camera image of {w} x {h} px exceeds the limit of {_MAX_PIXELS} pixels "
                             f"(mm_per_px={self.mm_per_px!r} too small?)")
        dr = self.depth_range
        if dr is not None:
            try:
                near, far = (float(t) for t in dr)
            except (TypeError, ValueError):
                raise ValueError(f"Camera depth_range must be (near, far) in m, got {dr!r}") from None
            if not (near <= far) or math.isnan(near) or math.isnan(far):
                raise ValueError(f"Camera depth_range must be (near, far) with near <= far, got {dr!r}")
            dr = (near, far)
        set_ = object.__setattr__
        set_(self, "center", tuple(float(t) for t in c))
        set_(self, "view", tuple(float(t) for t in v))
        set_(self, "up", tuple(float(t) for t in u))
        set_(self, "width", float(self.width))
        set_(self, "height", float(self.height))
        set_(self, "mm_per_px", float(self.mm_per_px))
        set_(self, "depth_range", dr)

    @classmethod
    def fit_box(cls, lo, hi, *, view, up, mm_per_px, margin=0.0, depth_range=None) -> "Camera":
        """The camera centred on an axis-aligned box whose image just holds the box.

        Parameters
        ----------
        lo, hi : (3,) float
            Opposite corners of the box (m), e.g. a ledge box's inside.
        view, up, mm_per_px, depth_range
            As for :class:`Camera`.
        margin : float
            Extra border (m) on every side of the image.

        Examples
        --------
        >>> cam = Camera.fit_box((0, 0, 0), (0.3, 0.05, 0.2), view=(0, 1, 0), up=(0, 0, 1), mm_per_px=1.0)
        >>> cam.center, cam.shape
        ((0.15, 0.025, 0.1), (200, 300))
        """
        lo, hi = _vec(lo, "lo"), _vec(hi, "hi")
        if np.any(hi < lo):
            raise ValueError(f"fit_box needs lo <= hi component-wise, got lo={lo.tolist()}, hi={hi.tolist()}")
        if not (isinstance(margin, (int, float)) and margin >= 0):
            raise ValueError(f"margin must be a number >= 0 (m), got {margin!r}")
        probe = cls(center=(0, 0, 0), view=view, up=up, width=1.0, height=1.0, mm_per_px=1.0)
        half = 0.5 * (hi - lo)
        corners = half * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        ext_r = np.abs(corners @ np.array(probe.right)).max()
        ext_u = np.abs(corners @ np.array(probe.up)).max()
        return cls(center=0.5 * (lo + hi), view=probe.view, up=probe.up, width=2 * (ext_r + margin),
                   height=2 * (ext_u + margin), mm_per_px=mm_per_px, depth_range=depth_range)

    @property
    def right(self) -> tuple:
        """Unit world direction of the image's +column axis: ``cross(view, up)``."""
        return tuple(float(t) for t in np.cross(self.view, self.up))

    @property
    def shape(self) -> tuple:
        """``(H, W)``: rows and columns of the image."""
        return (int(round(self.height * 1000.0 / self.mm_per_px)), int(round(self.width * 1000.0 / self.mm_per_px)))

    @property
    def px(self) -> float:
        """Pixel size in m."""
        return self.mm_per_px / 1000.0

    def pixel_of(self, points) -> np.ndarray:
        """Pixel coordinates of world points.

        Parameters
        ----------
        points : array_like, shape (..., 3)
            World points (m).

        Returns
        -------
        ndarray, shape (..., 2)
            ``(col, row)`` as floats: column to the right, row down, pixel (i, j) spanning
            ``[j, j+1) x [i, i+1)`` (its centre is ``(j + 0.5, i + 0.5)``).
        """
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        h, w = self.shape
        d = p - np.array(self.center)
        col = 0.5 * w + (d @ np.array(self.right)) / self.px
        row = 0.5 * h - (d @ np.array(self.up)) / self.px
        return np.stack([col, row], axis=-1)

    def world_of_pixel(self, col, row) -> np.ndarray:
        """World points (m) on the plane through ``center`` at pixel coordinates ``(col, row)``.

        The inverse of :meth:`pixel_of` on that plane; arrays broadcast, the result has
        shape ``broadcast(col, row).shape + (3,)``.
        """
        col, row = np.broadcast_arrays(np.asarray(col, np.float64), np.asarray(row, np.float64))
        h, w = self.shape
        a = (col - 0.5 * w) * self.px
        b = (0.5 * h - row) * self.px
        return np.array(self.center) + a[..., None] * np.array(self.right) + b[..., None] * np.array(self.up)

    def depth_of(self, points) -> np.ndarray:
        """Depth (m) of world points along ``view`` from the plane through ``center``."""
        p = np.asarray(points, dtype=np.float64)
        return (p - np.array(self.center)) @ np.array(self.view)


# ----------------------------------------------------------------------------- kernels


@wp.struct
class _CameraParams:
    center: wp.vec3d
    right: wp.vec3d
    up: wp.vec3d
    view: wp.vec3d
    px: wp.float64  # m per pixel
    half_w: wp.float64
    half_h: wp.float64
    near: wp.float64  # m; clip only if clip != 0
    far: wp.float64
    clip: wp.int32


@wp.kernel
def _project(x: wp.array(dtype=Any), radius: wp.array(dtype=Any), visible: wp.array(dtype=wp.int32),
             cam: _CameraParams, out: wp.array(dtype=wp.vec4d), n: int, chunk: int):
    """Per sphere: (col, row, depth in px, radius in px); radius -1 for a sphere not drawn."""
    t = wp.tid()
    for s in range(t * chunk, wp.min(t * chunk + chunk, n)):
        p = x[s]
        d = wp.vec3d(wp.float64(p[0]), wp.float64(p[1]), wp.float64(p[2])) - cam.center
        depth = wp.dot(d, cam.view)
        keep = True
        if visible.shape[0] > 0:
            if visible[s] == 0:
                keep = False
        if cam.clip != 0:
            if not (depth >= cam.near and depth <= cam.far):
                keep = False
        rp = wp.float64(radius[s]) / cam.px
        if keep and rp > wp.float64(0.0):
            out[s] = wp.vec4d(cam.half_w + wp.dot(d, cam.right) / cam.px, cam.half_h - wp.dot(d, cam.up) / cam.px,
                              depth / cam.px, rp)
        else:
            out[s] = wp.vec4d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(-1.0))


@wp.kernel
def _splat(proj: wp.array(dtype=wp.vec4d), zbuf: wp.array(dtype=wp.float64), ibuf: wp.array(dtype=wp.int32),
           width: int, height: int, mode: int, n: int, chunk: int):
    """Loop over the pixels of each sphere's projected square. Mode 0: depth buffer = nearest
    front-surface depth; mode 1: index buffer = lowest index of the spheres at that depth.
    One kernel for both modes, so that the depth is computed by the same instructions."""
    t = wp.tid()
    half = wp.float64(0.5)
    for s in range(t * chunk, wp.min(t * chunk + chunk, n)):
        p = proj[s]
        cx = p[0]
        cy = p[1]
        rp = p[3]
        if rp > wp.float64(0.0):
            if cx + rp > wp.float64(0.0) and cx - rp < wp.float64(width) and cy + rp > wp.float64(0.0) and cy - rp < wp.float64(height):
                # rows and columns with one pixel of slack; the disc test decides
                zero = wp.float64(0.0)
                # clamped before the conversion to int, which huge values would overflow
                i0 = int(wp.max(wp.floor(cy - rp - half), zero))
                i1 = int(wp.min(wp.ceil(cy + rp - half), wp.float64(height - 1)))
                r2 = rp * rp
                for i in range(i0, i1 + 1):
                    dy = wp.float64(i) + half - cy
                    # the row's chord, one pixel of slack on each side
                    hw = wp.sqrt(wp.max(r2 - dy * dy, zero))
                    j0 = int(wp.max(wp.floor(cx - hw - half), zero))
                    j1 = int(wp.min(wp.ceil(cx + hw - half), wp.float64(width - 1)))
                    for j in range(j0, j1 + 1):
                        dx = wp.float64(j) + half - cx
                        q2 = dx * dx + dy * dy
                        if q2 <= r2:
                            z = p[2] - wp.sqrt(r2 - q2)
                            k = i * width + j
                            if mode == 0:
                                wp.atomic_min(zbuf, k, z)
                            elif z == zbuf[k]:
                                wp.atomic_min(ibuf, k, s)


@wp.kernel
def _shade(ibuf: wp.array(dtype=wp.int32), colors: wp.array2d(dtype=wp.uint8), bg: wp.vec3i,
           img: wp.array2d(dtype=wp.uint8), n: int, chunk: int):
    t = wp.tid()
    for k in range(t * chunk, wp.min(t * chunk + chunk, n)):
        s = ibuf[k]
        if s == _NONE:
            img[k, 0] = wp.uint8(bg[0])
            img[k, 1] = wp.uint8(bg[1])
            img[k, 2] = wp.uint8(bg[2])
        else:
            img[k, 0] = colors[s, 0]
            img[k, 1] = colors[s, 1]
            img[k, 2] = colors[s, 2]


@wp.kernel
def _active_mask(body_active: wp.array(dtype=wp.int32), body: wp.array(dtype=wp.int32),
                 world: wp.array(dtype=wp.int32), w: int, out: wp.array(dtype=wp.int32), n: int, chunk: int):
    t = wp.tid()
    for s in range(t * chunk, wp.min(t * chunk + chunk, n)):
        keep = 0
        if world[s] == w:
            if body_active[body[s]] != 0:
                keep = 1
        out[s] = keep


# ----------------------------------------------------------------------------- inputs


def _rgb(value, name):
    try:
        c = np.asarray(value)
    except (TypeError, ValueError):
        c = None
    if c is None or c.shape != (3,) or not np.issubdtype(c.dtype, np.number) or np.any(c != np.round(c)) \
            or np.any(c < 0) or np.any(c > 255):
        raise ValueError(f"{name} must be an RGB triple of integers in 0..255, got {value!r}")
    return tuple(int(t) for t in c)


def _launch(kernel, n, inputs, device, chunk=None):
    c = chunk or chunk_size(device)
    if n > 0:
        wp.launch(kernel, (n + c - 1) // c, inputs=inputs + [n, c], device=device)


def _is_vec3_dtype(dtype):
    return (getattr(dtype, "_length_", None) == 3 and getattr(dtype, "_wp_scalar_type_", None) in (wp.float32, wp.float64))


def _centers(centers, device):
    if isinstance(centers, wp.array):
        if not (centers.ndim == 1 and _is_vec3_dtype(centers.dtype)):
            raise ValueError(f"centers as a Warp array must be 1-d of float32 or float64 3-vectors, "
                             f"got dtype {centers.dtype} with shape {centers.shape}")
        return centers if centers.device == device else centers.to(device)
    c = np.asarray(centers)
    if c.ndim != 2 or c.shape[1] != 3 or not np.issubdtype(c.dtype, np.number):
        raise ValueError(f"centers must be an (N, 3) array of numbers, got shape {c.shape} dtype {c.dtype}")
    if c.dtype == np.float32:
        return wp.array(np.ascontiguousarray(c), dtype=wp.vec3f, device=device)
    return wp.array(np.ascontiguousarray(c, dtype=np.float64), dtype=wp.vec3d, device=device)


def _radii(radii, n, device):
    if isinstance(radii, wp.array):
        if radii.ndim != 1 or radii.dtype not in (wp.float32, wp.float64) or radii.shape[0] != n:
            raise ValueError(f"radii as a Warp array must be 1-d float32 or float64 of length {n} (one per centre), "
                             f"got dtype {radii.dtype} with shape {radii.shape}")
        return radii if radii.device == device else radii.to(device)
    r = np.asarray(radii)
    if r.ndim == 0 and np.issubdtype(r.dtype, np.number):
        r = np.full(n, float(r))
    if r.shape != (n,) or not np.issubdtype(r.dtype, np.number):
        raise ValueError(f"radii must be a number or an array of shape ({n},) (one per centre), got shape {r.shape}")
    if np.any(r < 0) or not np.all(np.isfinite(r)):
        raise ValueError("radii must be finite and >= 0 (m); got negative or non-finite values")
    return wp.array(np.ascontiguousarray(r, dtype=np.float64), dtype=wp.float64, device=device)


def _colors(colors, n, device):
    if isinstance(colors, wp.array):
        if colors.ndim != 2 or colors.dtype != wp.uint8 or colors.shape != (n, 3):
            raise ValueError(f"colors as a Warp array must be uint8 of shape ({n}, 3), "
                             f"got dtype {colors.dtype} with shape {colors.shape}")
        return colors if colors.device == device else colors.to(device)
    c = np.asarray(colors)
    if c.shape == (3,):
        c = np.broadcast_to(_rgb(c, "colors"), (n, 3))
    if c.shape != (n, 3) or not np.issubdtype(c.dtype, np.number):
        raise ValueError(f"colors must be an RGB triple or an array of shape ({n}, 3), got shape {c.shape}")
    if c.size and (c.min() < 0 or c.max() > 255 or np.any(c != np.round(c))):
        raise ValueError("colors must be integers in 0..255")
    return wp.array(np.ascontiguousarray(c, dtype=np.uint8), dtype=wp.uint8, device=device)


def _visible(visible, n, device):
    if visible is None:
        return wp.zeros(0, dtype=wp.int32, device=device)
    if isinstance(visible, wp.array):
        if visible.ndim != 1 or visible.dtype != wp.int32 or visible.shape[0] != n:
            raise ValueError(f"visible as a Warp array must be 1-d int32 of length {n}, "
                             f"got dtype {visible.dtype} with shape {visible.shape}")
        return visible if visible.device == device else visible.to(device)
    v = np.asarray(visible)
    if v.shape != (n,):
        raise ValueError(f"visible must be an array of shape ({n},) (one flag per centre), got shape {v.shape}")
    return wp.array(v.astype(np.int32) != 0, dtype=wp.int32, device=device)


def _camera_params(camera: Camera) -> _CameraParams:
    h, w = camera.shape
    p = _CameraParams()
    p.center = wp.vec3d(*camera.center)
    p.right = wp.vec3d(*camera.right)
    p.up = wp.vec3d(*camera.up)
    p.view = wp.vec3d(*camera.view)
    p.px = camera.px
    p.half_w = 0.5 * w
    p.half_h = 0.5 * h
    p.clip = 0 if camera.depth_range is None else 1
    p.near, p.far = camera.depth_range if camera.depth_range is not None else (0.0, 0.0)
    return p


# ----------------------------------------------------------------------------- rendering


def render_spheres(centers, radii, colors, camera: Camera, *, background=GREEN, visible=None, device=None) -> np.ndarray:
    """Render spheres as flat-coloured orthographic silhouettes.

    Parameters
    ----------
    centers : array_like (N, 3) or warp.array of vec3 (float32 or float64)
        Sphere centres (m). Warp arrays are used where they are (no host copy when they
        are on ``device``).
    radii : float, array_like (N,) or warp.array of float32/float64
        Radii (m), >= 0.
    colors : array_like (3,) or (N, 3), or warp.array2d of uint8 (N, 3)
        RGB colour of each sphere (one triple: all spheres).
    camera : Camera
    background : (3,) int
        Colour of pixels no sphere covers; default pure green.
    visible : array_like (N,) of bool, or warp.array of int32, optional
        Draw only spheres whose flag is non-zero. Default: all (spheres with a non-finite
        centre are never drawn).
    device : str or warp.Device, optional
        Where the kernels run; default the device of ``centers`` if it is a Warp array,
        else ``"cpu"``. Inputs elsewhere are copied there.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
        The image (``camera.shape``), RGB, row 0 at the top. Each pixel whose centre lies in
        a sphere's projected disc shows the sphere whose front surface is nearest along
        ``camera.view`` there (ties: the lower index); see the module docstring.

    Examples
    --------
    >>> import numpy as np
    >>> cam = Camera(center=(0, 0, 0), view=(0, 1, 0), up=(0, 0, 1), width=0.04, height=0.04, mm_per_px=1.0)
    >>> x = np.array([[0.0, 0.0, 0.0], [0.005, -0.1, 0.0]])          # the second is nearer
    >>> img = render_spheres(x, [0.01, 0.01], [[255, 255, 255], [80, 80, 80]], cam)
    >>> img[20, 25].tolist(), img[20, 12].tolist(), img[2, 2].tolist()
    ([80, 80, 80], [255, 255, 255], [0, 255, 0])
    """
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a dem.render.Camera, got {type(camera).__name__}")
    bg = _rgb(background, "background")
    if device is None:
        device = centers.device if isinstance(centers, wp.array) else "cpu"
    device = wp.get_device(device)
    t0 = time.perf_counter()
    x = _centers(centers, device)
    n = x.shape[0]
    r = _radii(radii, n, device)
    col = _colors(colors, n, device)
    vis = _visible(visible, n, device)
    h, w = camera.shape
    npix = h * w
    proj = wp.empty(n, dtype=wp.vec4d, device=device)
    zbuf = wp.full(npix, math.inf, dtype=wp.float64, device=device)
    ibuf = wp.full(npix, _NONE, dtype=wp.int32, device=device)
    img = wp.empty((npix, 3), dtype=wp.uint8, device=device)
    _launch(_project, n, [x, r, vis, _camera_params(camera), proj], device)
    _launch(_splat, n, [proj, zbuf, ibuf, w, h, 0], device)
    _launch(_splat, n, [proj, zbuf, ibuf, w, h, 1], device)
    _launch(_shade, npix, [ibuf, col, wp.vec3i(*bg), img], device, chunk=1 if device.is_cuda else 1024)
    out = img.numpy().reshape(h, w, 3)
    log.debug("rendered %d spheres into %d x %d px on %s in %.3f s", n, w, h, device, time.perf_counter() - t0)
    return out


def default_colors(material_names) -> dict:
    """Flat colours per material id for screenshots.

    ``"pellet..."`` (any name starting so, case-insensitive) is white (255, 255, 255),
    ``"sinter..."`` dark grey (80, 80, 80), which is what :mod:`imaging` segments; every other
    material gets a distinct colour that is never pure green, white or the sinter grey.

    Parameters
    ----------
    material_names : sequence of str
        Names in material-id order (e.g. ``read_snapshot(path)["material_names"]``).

    Returns
    -------
    dict
        material id -> (r, g, b).

    Examples
    --------
    >>> default_colors(["pellet", "sinter", "steel"])
    {0: (255, 255, 255), 1: (80, 80, 80), 2: (200, 60, 60)}
    """
    if isinstance(material_names, str):
        raise ValueError(f"material_names must be a sequence of names, got the string {material_names!r}")
    out = {}
    k = 0
    reserved = {PELLET_COLOR, SINTER_COLOR, GREEN}
    for i, name in enumerate(material_names):
        low = str(name).strip().lower()
        if low.startswith("pellet"):
            out[i] = PELLET_COLOR
        elif low.startswith("sinter"):
            out[i] = SINTER_COLOR
        else:
            if k < len(_OTHER_COLORS):
                c = _OTHER_COLORS[k]
            else:  # beyond the palette: hues stepped by the golden angle, away from green
                hue = (k * 137.508) % 360.0
                if 80.0 < hue < 160.0:
                    hue = (hue + 80.0) % 360.0
                c = tuple(int(round(160 + 80 * math.cos(math.radians(hue - a)))) for a in (0.0, 120.0, 240.0))
                if c in reserved:
                    c = (c[0], c[1] - 1, c[2])
            out[i] = c
            k += 1
    return out


def _palette(material_colors, names, used):
    """Per-material-id colour table (M, 3) uint8 covering the ids in ``used``."""
    if material_colors is None:
        if names is None:
            raise ValueError("material_colors is required when the material names are unknown")
        material_colors = default_colors(names)
    if not isinstance(material_colors, dict):
        raise ValueError(f"material_colors must be a dict material id (or name) -> RGB, got {type(material_colors).__name__}")
    table = {}
    for key, rgb in material_colors.items():
        if isinstance(key, str):
            if names is None or key not in names:
                raise ValueError(f"material_colors key {key!r} is not a material name; known: {list(names or [])}")
            key = list(names).index(key)
        elif not isinstance(key, (int, np.integer)) or key < 0:
            raise ValueError(f"material_colors keys must be material ids >= 0 or names, got {key!r}")
        table[int(key)] = _rgb(rgb, f"material_colors[{key!r}]")
    used = [int(m) for m in np.unique(used)]
    missing = [m for m in used if m not in table]
    if missing:
        label = [f"{m} ({names[m]!r})" if names is not None and m < len(names) else str(m) for m in missing]
        raise ValueError(f"material_colors has no colour for material id(s) {', '.join(label)}; "
                         f"it has ids {sorted(table)}")
    size = max(list(table) + used + [0]) + 1
    pal = np.zeros((size, 3), np.uint8)
    for m, c in table.items():
        pal[m] = c
    return pal


_SNAP_KEYS = ("sphere_x", "sphere_radius", "sphere_material", "sphere_world", "sphere_body", "body_active")


def render_snapshot(snap: dict, camera: Camera, *, material_colors=None, world: int = 0, background=GREEN,
                    device="cpu") -> np.ndarray:
    """Render the active spheres of one world of a snapshot.

    Parameters
    ----------
    snap : dict
        As returned by :func:`dem.snapshots.read_snapshot`.
    camera : Camera
    material_colors : dict, optional
        Material id (or name) -> RGB. Default :func:`default_colors` of the snapshot's
        ``material_names``. Every material of a drawn sphere needs a colour.
    world : int
        Which world; spheres of other worlds and of inactive bodies are not drawn.
    background, device
        As for :func:`render_spheres`.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8

    Examples
    --------
    >>> import numpy as np
    >>> snap = dict(sphere_x=np.array([[0.0, 0, 0], [0.0, 0, 0]]), sphere_radius=np.array([0.01, 0.01]),
    ...             sphere_material=np.array([1, 0]), sphere_world=np.array([0, 1]), sphere_body=np.array([0, 1]),
    ...             body_active=np.array([1, 1]), material_names=["pellet", "sinter"])
    >>> cam = Camera(center=(0, 0, 0), view=(0, 1, 0), up=(0, 0, 1), width=0.03, height=0.03, mm_per_px=1.0)
    >>> render_snapshot(snap, cam)[15, 15].tolist(), render_snapshot(snap, cam, world=1)[15, 15].tolist()
    ([80, 80, 80], [255, 255, 255])
    """
    missing = [k for k in _SNAP_KEYS if k not in snap]
    if missing:
        raise ValueError(f"snapshot dict lacks {missing}; pass the dict returned by dem.snapshots.read_snapshot")
    sw = np.asarray(snap["sphere_world"])
    n_worlds = len(snap["removed"]) if "removed" in snap else (int(sw.max()) + 1 if sw.size else 1)
    if not isinstance(world, (int, np.integer)) or not 0 <= world < max(n_worlds, 1):
        raise ValueError(f"world must be an int in [0, {n_worlds}), got {world!r}")
    active = np.asarray(snap["body_active"])[np.asarray(snap["sphere_body"])] != 0
    vis = active & (sw == world)
    mat = np.asarray(snap["sphere_material"])
    pal = _palette(material_colors, snap.get("material_names"), mat[vis])
    colors = pal[np.where(vis, mat, 0)]
    return render_spheres(snap["sphere_x"], snap["sphere_radius"], colors, camera, background=background,
                          visible=vis, device=device)


def render_simulation(sim, camera: Camera, *, material_colors=None, world: int = 0, background=GREEN) -> np.ndarray:
    """Render the active spheres of one world of a running simulation, on its device.

    Positions are read from ``sim.state.kin.sphere_x`` where they are (no host copy of the
    state); only the image comes back. Arguments as for :func:`render_snapshot`
    (``material_colors`` defaults to :func:`default_colors` of the model's material names).

    Examples
    --------
    >>> from dem.builder import ModelBuilder
    >>> from dem.materials import Material, Interaction
    >>> from dem.simulation import Simulation
    >>> b = ModelBuilder()
    >>> m = b.add_material(Material("pellet", 2500.0, 2e10, 0.25))
    >>> b.set_interaction(m, m, Interaction(0.3, 0.0, 0.9))
    >>> _ = b.add_sphere(b.add_world(), (0.0, 0.0, 0.0), 0.01, m)
    >>> sim = Simulation(*b.finalize("cpu"))
    >>> cam = Camera(center=(0, 0, 0), view=(0, 1, 0), up=(0, 0, 1), width=0.03, height=0.03, mm_per_px=1.0)
    >>> render_simulation(sim, cam)[15, 15].tolist()
    [255, 255, 255]
    """
    model = sim.model
    if not isinstance(world, (int, np.integer)) or not 0 <= world < model.n_worlds:
        raise ValueError(f"world must be an int in [0, {model.n_worlds}), got {world!r}")
    dev = model.device
    n = model.n_spheres
    names = [mat.name for mat in model.materials]
    host_world = model.host["sphere_world"]
    pal = _palette(material_colors, names, model.host["sphere_material"][host_world == world])
    mat = model.host["sphere_material"]
    colors = pal[np.where(host_world == world, mat, 0)]
    vis = wp.empty(n, dtype=wp.int32, device=dev)
    sp = model.spheres
    _launch(_active_mask, n, [sim.state.kin.body_active, sp.body, sp.world, int(world), vis], dev)
    return render_spheres(sim.state.kin.sphere_x, sp.radius, colors, camera, background=background,
                          visible=vis, device=dev)
