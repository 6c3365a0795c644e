"""Generated test images with exact ground truth: ledge slopes, heaps and segregated mixtures.

The generator never calls the measuring code. Angles are the drawn geometry (a surface
polyline; granular texture is drawn as discs lying wholly below it, a row of them touching
it); tile fractions and RSD are counted from the drawn label raster with plain slicing.
Colours are those of rendered screenshots: pellets white (255, 255, 255), sinter grey
(80, 80, 80), background pure green. :func:`photo_like` turns a sample into a photo:
shaded particles, a cluttered (or green-screen) background, uneven lighting, noise, blur
and JPEG compression, plus the matching background plate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy import ndimage

PELLET_RGB = (255, 255, 255)
SINTER_RGB = (80, 80, 80)
GREEN_RGB = (0, 255, 0)
#: Disc radii (mm) per label: 1 pellet (10-16 mm), 2 sinter (7-20 mm).
RADIUS_MM = {1: (5.0, 8.0), 2: (3.5, 10.0)}
MATERIALS = ("pellet", "sinter", "mixture")
_BIG = 1e5


@dataclass(frozen=True)
class Sample:
    """A generated image (uint8 RGB), its drawn label raster (0/1/2), ground truth and plate."""

    image: np.ndarray = field(repr=False)
    labels: np.ndarray = field(repr=False)
    truth: dict
    plate: np.ndarray | None = field(default=None, repr=False)
    shade: np.ndarray | None = field(default=None, repr=False)
    gaps: np.ndarray | None = field(default=None, repr=False)


def _surface(vertices):
    xs = np.array([v[0] for v in vertices], float)
    ys = np.array([v[1] for v in vertices], float)
    return lambda x: np.interp(x, xs, ys), list(zip(xs, ys))


def _inside(cx, cy, r, surface, margin=0.3):
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    bx = cx[:, None] + r[:, None] * np.cos(t)
    by = cy[:, None] + r[:, None] * np.sin(t)
    return np.all(by > surface(bx) + margin, axis=1)


def _discs(shape, surface, vertices, rng, label_of, mm_per_px):
    """Disc centres, radii and labels filling the region below ``surface``."""
    height, width = shape
    r_all = [v for lo_hi in RADIUS_MM.values() for v in lo_hi]
    r_mean = 0.5 * (min(r_all) + max(r_all)) / mm_per_px
    rows = []  # a row of discs touching the surface: points on it and the inward normal
    for (x0, y0), (x1, y1) in zip(vertices[:-1], vertices[1:]):
        length = math.hypot(x1 - x0, y1 - y0)
        ux, uy = (x1 - x0) / length, (y1 - y0) / length
        nx, ny = (-uy, ux) if ux > 0 else (uy, -ux)
        s = np.arange(0, length, 1.5 * r_mean)
        px, py = x0 + ux * s, y0 + uy * s
        keep = (px > -2 * r_mean) & (px < width + 2 * r_mean) & (py < height + 2 * r_mean)
        rows.append(np.stack([px[keep], py[keep], np.full(keep.sum(), nx), np.full(keep.sum(), ny)]))
    sx, sy, snx, sny = np.concatenate(rows, axis=1)
    # a jittered grid below it
    top = max(0.0, float(surface(np.arange(width)).min()) - 2 * r_mean)
    step = 1.4 * r_mean
    gx, gy = np.meshgrid(np.arange(-r_mean, width + r_mean, step), np.arange(top, height + r_mean, step))
    gx = gx.ravel() + rng.uniform(-0.3, 0.3, gx.size) * step
    gy = gy.ravel() + rng.uniform(-0.3, 0.3, gy.size) * step
    x = np.concatenate([sx, gx])
    y = np.concatenate([sy, gy])
    labels = label_of(x, y, rng)
    lo = np.array([RADIUS_MM[int(v)][0] for v in labels]) / mm_per_px
    hi = np.array([RADIUS_MM[int(v)][1] for v in labels]) / mm_per_px
    r = rng.uniform(lo, hi)
    n_surface = sx.size
    x[:n_surface] += snx * (r[:n_surface] + 0.4)
    y[:n_surface] += sny * (r[:n_surface] + 0.4)
    keep = _inside(x, y, r, surface)
    order = rng.permutation(np.flatnonzero(keep))
    return x[order], y[order], r[order], labels[order]


def _draw(shape, surface, vertices, rng, label_of, mm_per_px, texture):
    """Label raster, shading (1 at disc centres, darker at rims) and the enclosed gaps between
    discs of the region below ``surface``."""
    height, width = shape
    if not texture:
        yy, xx = np.mgrid[:height, :width] + 0.5
        region = yy > surface(xx)
        labels = np.where(region, label_of(xx.ravel(), yy.ravel(), rng).reshape(shape), 0).astype(np.uint8)
        return labels, np.ones(shape, np.float32), np.zeros(shape, bool)
    labels = np.zeros(shape, np.uint8)
    shade = np.ones(shape, np.float32)
    for cx, cy, r, lab in zip(*_discs(shape, surface, vertices, rng, label_of, mm_per_px)):
        i0, i1 = max(0, int(cy - r)), min(height, int(cy + r) + 2)
        j0, j1 = max(0, int(cx - r)), min(width, int(cx + r) + 2)
        if i0 >= i1 or j0 >= j1:
            continue
        yy, xx = np.mgrid[i0:i1, j0:j1] + 0.5
        d2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / r**2
        disc = d2 < 1
        labels[i0:i1, j0:j1][disc] = lab
        shade[i0:i1, j0:j1][disc] = (rng.uniform(0.88, 1.0) * (1 - 0.15 * d2))[disc]
    # enclosed gaps between discs belong to the particles behind: nearest drawn label
    material = labels > 0
    holes = ndimage.binary_fill_holes(material) & ~material
    if holes.any():
        _, (ii, jj) = ndimage.distance_transform_edt(~material, return_indices=True)
        labels[holes] = labels[ii[holes], jj[holes]]
        shade[holes] = shade[ii[holes], jj[holes]]
    return labels, shade, holes


def _label_function(material, pellet_probability=None):
    if material not in MATERIALS:
        raise ValueError(f"unknown material {material!r}; allowed: {', '.join(MATERIALS)}")
    if material == "pellet":
        return lambda x, y, rng: np.ones(np.shape(x), np.uint8)
    if material == "sinter":
        return lambda x, y, rng: np.full(np.shape(x), 2, np.uint8)
    prob = pellet_probability or (lambda x, y: np.full(np.shape(x), 0.5))
    return lambda x, y, rng: np.where(rng.random(np.shape(x)) < prob(x, y), 1, 2).astype(np.uint8)


def render(labels):
    """Flat-colour screenshot of a label raster (0 green, 1 pellet white, 2 sinter grey)."""
    palette = np.array([GREEN_RGB, PELLET_RGB, SINTER_RGB], np.uint8)
    return palette[labels]


def slope_image(*, angle_deg, shape=(400, 600), descends="right", material="pellet", texture=True,
                mm_per_px=1.0, seed=0):
    """A ledge-test slope: a flat crest, a straight slope at ``angle_deg``, a flat toe.

    The slope spans 70% of the width or 70% of the height, whichever is reached first;
    crest and toe plateaus fill the rest (the fit band must leave them out).

    Examples
    --------
    >>> from imaging.synthetic import slope_image
    >>> s = slope_image(angle_deg=40.0, seed=0)
    >>> s.image.shape, s.truth["aor_deg"], s.truth["descends"]
    ((400, 600, 3), 40.0, 'right')
    """
    if not 0 < angle_deg < 90:
        raise ValueError(f"angle_deg must lie in (0, 90), got {angle_deg!r}")
    if descends not in ("left", "right"):
        raise ValueError(f"descends must be 'left' or 'right', got {descends!r}")
    height, width = shape
    t = math.tan(math.radians(angle_deg))
    run = min(0.7 * width, 0.7 * height / t)
    x_crest = 0.5 * (width - run)
    y_crest = 0.15 * height
    vertices = [(-_BIG, y_crest), (x_crest, y_crest), (x_crest + run, y_crest + run * t), (_BIG, y_crest + run * t)]
    surface, vertices = _surface(vertices)
    rng = np.random.default_rng(seed)
    labels, shade, gaps = _draw(shape, surface, vertices, rng, _label_function(material), mm_per_px, texture)
    if descends == "left":
        labels, shade, gaps = labels[:, ::-1].copy(), shade[:, ::-1].copy(), gaps[:, ::-1].copy()
    truth = {"kind": "ledge", "aor_deg": float(angle_deg), "descends": descends, "material": material,
             "mm_per_px": float(mm_per_px), "texture": bool(texture), "seed": int(seed)}
    return Sample(render(labels), labels, truth, shade=shade, gaps=gaps)


def heap_image(*, left_deg, right_deg, shape=(400, 800), apex_x=None, material="pellet", texture=True,
               mm_per_px=1.0, pellet_probability=None, seed=0):
    """A heap standing on the bottom of the image with flanks at ``left_deg`` and ``right_deg``.

    The heap is as high as fits with both toes inside the middle 90% of the width.

    Examples
    --------
    >>> from imaging.synthetic import heap_image
    >>> s = heap_image(left_deg=25.0, right_deg=30.0, seed=0)
    >>> s.truth["aor_deg"]
    27.5
    """
    for name, value in (("left_deg", left_deg), ("right_deg", right_deg)):
        if not 0 < value < 90:
            raise ValueError(f"{name} must lie in (0, 90), got {value!r}")
    height, width = shape
    xa = 0.5 * width if apex_x is None else float(apex_x)
    tl, tr = math.tan(math.radians(left_deg)), math.tan(math.radians(right_deg))
    rise = min(0.8 * height, (xa - 0.05 * width) * tl, (0.95 * width - xa) * tr)
    ya = height - rise
    deep = height + _BIG
    vertices = [(xa - (deep - ya) / tl, deep), (xa, ya), (xa + (deep - ya) / tr, deep)]
    surface, vertices = _surface(vertices)
    rng = np.random.default_rng(seed)
    label_of = _label_function(material, pellet_probability)
    labels, shade, gaps = _draw(shape, surface, vertices, rng, label_of, mm_per_px, texture)
    truth = {"kind": "heap", "aor_left_deg": float(left_deg), "aor_right_deg": float(right_deg),
             "aor_deg": 0.5 * (left_deg + right_deg), "apex_px": [xa, ya], "material": material,
             "mm_per_px": float(mm_per_px), "texture": bool(texture), "seed": int(seed)}
    return Sample(render(labels), labels, truth, shade=shade, gaps=gaps)


def tile_truth(labels, *, tile_px, min_occupancy=0.2):
    """Per-tile counts and the RSDs (ddof 0 and 1) of a label raster, by plain slicing.

    Tiles are ``tile_px`` (an integer) square from the top-left corner; incomplete tiles at
    the right and bottom are not formed.
    """
    tile_px = int(tile_px)
    rows, cols = labels.shape[0] // tile_px, labels.shape[1] // tile_px
    pellet, sinter = np.zeros((rows, cols), int), np.zeros((rows, cols), int)
    for r in range(rows):
        for c in range(cols):
            block = labels[r * tile_px : (r + 1) * tile_px, c * tile_px : (c + 1) * tile_px]
            pellet[r, c] = int(np.sum(block == 1))
            sinter[r, c] = int(np.sum(block == 2))
    kept = (pellet + sinter) >= min_occupancy * tile_px * tile_px
    cp = pellet[kept] / (pellet[kept] + sinter[kept])
    cs = 1.0 - cp
    truth = {"tile_px": tile_px, "min_occupancy": float(min_occupancy), "tiles_kept": int(kept.sum()),
             "tiles_dropped": int(kept.size - kept.sum()), "pellet_px": pellet.tolist(),
             "sinter_px": sinter.tolist()}
    for ddof in (0, 1):
        suffix = "" if ddof == 1 else "_ddof0"
        truth["rsd_pellet" + suffix] = float(np.std(cp, ddof=ddof) / np.mean(cp))
        truth["rsd_sinter" + suffix] = float(np.std(cs, ddof=ddof) / np.mean(cs))
    return truth


def mixture_image(*, shape=(500, 1000), mm_per_px=1.0, tile_mm=100.0, segregation=0.6, left_deg=35.0,
                  right_deg=30.0, texture=True, min_occupancy=0.2, seed=0):
    """A segregated pellet-sinter heap: pellets more likely towards the toes, sinter at the core.

    The pellet probability of a disc is ``0.5 + segregation * (d - 0.5)`` with ``d`` its
    horizontal distance from the apex as a fraction of the half-width, plus a random
    offset per tile of the grid. The truth (tile counts, RSD with ddof 1 and 0, tiles
    kept/dropped) is counted from the drawn labels by :func:`tile_truth`; ``tile_mm /
    mm_per_px`` must be a whole number of pixels.

    Examples
    --------
    >>> from imaging.synthetic import mixture_image
    >>> s = mixture_image(seed=0)
    >>> s.truth["tiles_kept"] + s.truth["tiles_dropped"]
    50
    """
    tile_px = tile_mm / mm_per_px
    if abs(tile_px - round(tile_px)) > 1e-9 or tile_px < 1:
        raise ValueError(f"tile_mm / mm_per_px must be a whole number of pixels, got {tile_px}")
    tile_px = int(round(tile_px))
    height, width = shape
    rng_tiles = np.random.default_rng([seed, 1])
    offsets = rng_tiles.uniform(-0.15, 0.15, (height // tile_px + 1, width // tile_px + 1))

    def probability(x, y):
        d = np.clip(np.abs(x - 0.5 * width) / (0.45 * width), 0, 1)
        r = np.clip((y // tile_px).astype(int), 0, offsets.shape[0] - 1)
        c = np.clip((x // tile_px).astype(int), 0, offsets.shape[1] - 1)
        return np.clip(0.5 + segregation * (d - 0.5) + offsets[r, c], 0.02, 0.98)

    sample = heap_image(left_deg=left_deg, right_deg=right_deg, shape=shape, material="mixture",
                        texture=texture, mm_per_px=mm_per_px, pellet_probability=probability, seed=seed)
    truth = dict(sample.truth, tile_mm=float(tile_mm), **tile_truth(sample.labels, tile_px=tile_px,
                                                                     min_occupancy=min_occupancy))
    return replace(sample, truth=truth)


def _clutter(shape, rng):
    """A busy, non-green background: a colour gradient with random rectangles, ellipses and bars."""
    height, width = shape
    yy, xx = np.mgrid[:height, :width] / max(height, width)
    base = np.stack([0.55 + 0.2 * xx, 0.45 + 0.1 * yy, 0.6 - 0.2 * xx], axis=2)
    img = (base * 255).astype(np.uint8)

    def colour():
        hue = rng.choice([rng.uniform(0, 35), rng.uniform(85, 180)])  # OpenCV hue 0-180; skip green 35-85
        hsv = np.uint8([[[hue, rng.uniform(90, 255), rng.uniform(90, 230)]]])
        return tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])

    for _ in range(40):
        x0, y0 = int(rng.uniform(0, width)), int(rng.uniform(0, height))
        w, h = int(rng.uniform(10, width / 4)), int(rng.uniform(10, height / 4))
        kind = rng.integers(3)
        if kind == 0:
            cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), colour(), -1)
        elif kind == 1:
            cv2.ellipse(img, (x0, y0), (w // 2, h // 2), float(rng.uniform(0, 180)), 0, 360, colour(), -1)
        else:
            cv2.line(img, (x0, y0), (x0 + w, y0 + h), colour(), int(rng.integers(2, 8)))
    return img.astype(np.float32) / 255.0


#: Scenes of :func:`photo_like`: a cluttered background, a green screen, a smooth painted
#: wall, a grey board, and a wall with a strong gradient of light across it.
SCENES = ("clutter", "green", "wall", "board", "gradient")
#: Where :func:`photo_like` puts background objects: above the crest, beside it (over the
#: upper slope) and over the toe.
OBJECT_PLACES = ("crest", "beside", "toe")
GAP_RGB = (10, 9, 8)


def _smooth_scene(kind, shape):
    height, width = shape
    yy, xx = np.mgrid[:height, :width].astype(np.float32)
    scene = np.empty(shape + (3,), np.float32)
    if kind == "green":
        scene[:] = (0.15, 0.75, 0.25)
    elif kind == "wall":
        scene[:] = (0.80, 0.76, 0.68)  # an off-white painted wall
    elif kind == "board":
        scene[:] = (0.52, 0.53, 0.55)  # a grey board
    else:  # a blue-grey wall lit from the top left: 0.95 down to 0.45 of its colour
        fall = 0.95 - 0.5 * (0.6 * xx / width + 0.4 * yy / height)
        scene[:] = np.array((0.62, 0.70, 0.80), np.float32) * fall[..., None]
    return scene


def _surface_of(labels):
    """Row of the first material pixel of every column (the image height where there is none)."""
    material = labels > 0
    return np.where(material.any(axis=0), material.argmax(axis=0), labels.shape[0])


def _objects(scene, labels, places, rng, clearance=10):
    """Draw a label (paper with lines of print), a strip of tape and a dark tool above the
    material at each place, at least ``clearance`` px clear of its surface; with ``clearance``
    0 or less the object reaches down to (behind) the surface, so that the material touches it."""
    height, width = labels.shape
    top = _surface_of(labels)
    columns = np.flatnonzero(top < height)
    crest = int(np.median(columns[top[columns] <= top[columns].min() + 2]))
    toe = int(np.median(columns[top[columns] >= np.percentile(top[columns], 95)]))
    at = {"crest": crest, "beside": int(crest + 0.3 * (toe - crest)), "toe": toe}
    kinds = ("label", "tape", "tool")
    for k, place in enumerate(places):
        if place not in OBJECT_PLACES:
            raise ValueError(f"unknown object place {place!r}; allowed: {', '.join(OBJECT_PLACES)}")
        w = int(0.14 * width)
        x0 = int(np.clip(at[place] - w // 2, 2, width - w - 2))
        bottom = min(height, int(top[x0 : x0 + w].min()) - clearance)
        h = min(int(0.12 * height), bottom - 4)
        if h < 8:
            continue
        y0 = bottom - h
        kind = kinds[k % 3]
        if kind == "label":
            scene[y0:bottom, x0 : x0 + w] = (0.96, 0.95, 0.90)
            for line in range(y0 + 4, bottom - 3, 6):
                length = int(rng.uniform(0.4, 0.9) * (w - 8))
                scene[line : line + 2, x0 + 4 : x0 + 4 + length] = (0.1, 0.1, 0.15)
        elif kind == "tape":
            scene[y0 + h // 3 : y0 + 2 * h // 3, x0 : x0 + w] = (0.95, 0.80, 0.10)
        else:
            scene[y0 + h // 2 - 2 : y0 + h // 2 + 3, x0 : x0 + w] = (0.30, 0.30, 0.32)
            scene[y0 : bottom, x0 : x0 + w // 5] = (0.20, 0.12, 0.10)
    return scene


def photo_like(sample, *, background="clutter", lighting=0.25, noise=0.02, blur=1.0, jpeg_quality=80, seed=0,
               scene_seed=None, objects=(), object_clearance=10, vignette=0.0, side_light=0.0, gaps=False):
    """Turn a generated sample into a photo, with its background plate.

    Parameters
    ----------
    sample : Sample
    background : {"clutter", "green", "wall", "board", "gradient"}
        A cluttered non-green scene, an unevenly lit green screen, a smooth off-white
        painted wall, a grey board, or a blue-grey wall with a gradient of light (0.95 to
        0.45 of its colour) across it.
    lighting : float
        Amplitude of the multiplicative lighting ramp (0.25: 0.75 to 1.25).
    noise : float
        Standard deviation of Gaussian noise, in [0, 1] intensity units.
    blur : float
        Gaussian blur sigma, px (0: none).
    jpeg_quality : int or None
        JPEG round trip at this quality; None skips it.
    seed : int
        Seed of the noise.
    scene_seed : int, optional
        Seed of the clutter; default ``seed``. Replicates photographed in one rig share it
        (and so share one plate).
    objects : sequence of {"crest", "beside", "toe"}
        Background objects (a printed label, tape, a tool, in turn) above the material
        at these places (see :data:`OBJECT_PLACES`), clear of its surface.
    object_clearance : int
        Gap (px) between each object's bottom and the highest point of the material's
        surface under it; 0 puts the object on the surface (the material touches it, no
        background between them), a negative value lets it reach that far down behind
        the material (which hides that part), so it touches a slope along its width.
    vignette : float
        Vignetting: brightness falls by this fraction at the image corners.
    side_light : float
        A pile lit from one side: brightness falls linearly by this fraction from the
        left edge to the right edge (on top of ``lighting``).
    gaps : bool
        Draw the enclosed gaps between particles as dark shadows; they are then
        background in the truth (``labels`` 0, tile truth recounted), the rule of
        :mod:`imaging.segment`.

    Returns
    -------
    Sample
        Same labels and truth (with the photo settings added; with ``gaps`` the gaps
        are background), photo as ``image`` and the empty scene, photographed the same
        way with fresh noise, as ``plate``.
    """
    if background not in SCENES:
        raise ValueError(f"background must be one of {', '.join(SCENES)}; got {background!r}")
    rng = np.random.default_rng(seed)
    shape = sample.labels.shape
    scene_rng = np.random.default_rng(seed if scene_seed is None else scene_seed)
    scene = _clutter(shape, scene_rng) if background == "clutter" else _smooth_scene(background, shape)
    if objects:
        scene = _objects(scene, sample.labels, tuple(objects), scene_rng, clearance=int(object_clearance))
    colours = np.array([(0, 0, 0), PELLET_RGB, SINTER_RGB], np.float32) / 255.0
    shade = np.ones(shape, np.float32) if sample.shade is None else sample.shade
    labels = sample.labels.copy()
    material = labels > 0
    photo = scene.copy()
    photo[material] = colours[labels[material]] * 0.95 * shade[material, None]
    truth = dict(sample.truth)
    if gaps and sample.gaps is not None:
        photo[sample.gaps] = np.array(GAP_RGB, np.float32) / 255.0
        labels[sample.gaps] = 0
        if "tile_px" in truth:
            truth.update(tile_truth(labels, tile_px=truth["tile_px"], min_occupancy=truth["min_occupancy"]))
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    ramp = (xx / shape[1] + yy / shape[0]) - 1.0
    light = 1.0 + lighting * ramp - side_light * xx / shape[1]
    r2 = ((xx - 0.5 * shape[1]) / (0.5 * shape[1])) ** 2 + ((yy - 0.5 * shape[0]) / (0.5 * shape[0])) ** 2
    light = (light * (1.0 - 0.5 * vignette * r2)).astype(np.float32)[..., None]

    def shoot(img):
        img = img * light
        if blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        img = img + rng.normal(0, noise, img.shape).astype(np.float32)
        out = np.clip(np.round(img * 255), 0, 255).astype(np.uint8)
        if jpeg_quality is not None:
            bgr = cv2.cvtColor(out, cv2.COLOR_RGB2BGR)
            _, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
            out = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        return out

    truth["photo"] = {"background": background, "lighting": lighting, "noise": noise, "blur": blur,
                      "jpeg_quality": jpeg_quality, "seed": int(seed),
                      "scene_seed": int(seed if scene_seed is None else scene_seed), "objects": list(objects),
                      "object_clearance": int(object_clearance),
                      "vignette": vignette, "side_light": side_light, "gaps": bool(gaps)}
    return replace(sample, image=shoot(photo), plate=shoot(scene), labels=labels, truth=truth)


def write_samples(folder):
    """Write the shipped sample images and their ground truth (``truth.json``) to ``folder``.

    Screenshot-like ledge and heap images, photo-like versions with their plate, and
    three replicate mixture photos of one rig (one plate). Returns the truth dict.
    """
    import json
    from pathlib import Path

    folder = Path(folder)
    truth = {}

    def save(name, image, meta):
        folder.joinpath(name).parent.mkdir(parents=True, exist_ok=True)
        params = [cv2.IMWRITE_JPEG_QUALITY, 92] if name.endswith(".jpg") else []
        cv2.imwrite(str(folder / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), params)
        truth[name] = {k: v for k, v in meta.items() if k not in ("pellet_px", "sinter_px")}

    for i, angle in enumerate((40.5, 45.9)):
        s = slope_image(angle_deg=angle, material=("pellet", "sinter")[i], descends=("right", "left")[i], seed=i)
        save(f"ledge/screenshot_{i}.png", s.image, s.truth)
        p = photo_like(s, seed=10 + i, scene_seed=7)
        save(f"ledge-photo/photo_{i}.jpg", p.image, p.truth)
    save("ledge-photo/plate.png", p.plate, {"plate": True})
    h = heap_image(left_deg=27.0, right_deg=26.4, material="pellet", seed=3)
    save("heap/screenshot_0.png", h.image, h.truth)
    for i in range(3):
        m = mixture_image(seed=20 + i)
        p = photo_like(m, seed=30 + i, scene_seed=9, blur=0.7, jpeg_quality=90)
        save(f"mixture/screenshot_{i}.png", m.image, m.truth)
        save(f"mixture-photo/photo_{i}.jpg", p.image, p.truth)
    save("mixture-photo/plate.png", p.plate, {"plate": True})
    with open(folder / "truth.json", "w", encoding="utf-8") as fh:
        json.dump(truth, fh, indent=2)
        fh.write("\n")
    return truth
