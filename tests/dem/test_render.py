"""Feature tests of dem.render: exact orthographic silhouettes with visibility, the image
orientation and scale, agreement of every device with a brute-force numpy renderer, and a
rendered slope measured by imaging."""

import math

import numpy as np
import pytest
import warp as wp

from dem.builder import ModelBuilder
from dem.materials import Interaction, Material
from dem.render import (GREEN, PELLET_COLOR, SINTER_COLOR, Camera, default_colors, render_simulation,
                        render_snapshot, render_spheres)
from dem.simulation import Simulation
from dem.snapshots import SnapshotWriter, read_snapshot

WHITE = (255, 255, 255)
GREY = (80, 80, 80)
RED = (200, 60, 60)


def front_camera(**kw):
    """Looking along +y with +z up, centred on the origin."""
    args = dict(center=(0.0, 0.0, 0.0), view=(0.0, 1.0, 0.0), up=(0.0, 0.0, 1.0), width=0.1, height=0.08,
                mm_per_px=0.5)
    args.update(kw)
    return Camera(**args)


def reference_render(centers, radii, colors, cam, visible=None, background=GREEN):
    """Brute force: for every pixel centre, the nearest front surface among the spheres whose
    projected disc contains it (lowest index on ties)."""
    h, w = cam.shape
    px = cam.mm_per_px / 1000.0
    c = np.asarray(centers, np.float64)
    d = c - np.array(cam.center)
    col = 0.5 * w + (d @ np.array(cam.right)) / px
    row = 0.5 * h - (d @ np.array(cam.up)) / px
    depth = (d @ np.array(cam.view)) / px
    rp = np.asarray(radii, np.float64) / px
    keep = rp > 0 if visible is None else (rp > 0) & np.asarray(visible, bool)
    if cam.depth_range is not None:
        dm = d @ np.array(cam.view)
        keep &= (dm >= cam.depth_range[0]) & (dm <= cam.depth_range[1])
    jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    best = np.full((h, w), np.inf)
    idx = np.full((h, w), -1)
    for s in np.flatnonzero(keep):
        q2 = (jj - col[s]) ** 2 + (ii - row[s]) ** 2
        inside = q2 <= rp[s] ** 2
        z = np.where(inside, depth[s] - np.sqrt(np.maximum(rp[s] ** 2 - q2, 0.0)), np.inf)
        better = inside & (z < best)
        best[better] = z[better]
        idx[better] = s
    img = np.empty((h, w, 3), np.uint8)
    img[:] = background
    img[idx >= 0] = np.asarray(colors, np.uint8)[idx[idx >= 0]]
    return img


def mask_of(img, color):
    return np.all(img == np.array(color, np.uint8), axis=2)


# ----------------------------------------------------------------------------- camera


def test_camera_convention():
    cam = front_camera()
    assert cam.shape == (160, 200)
    assert cam.right == (1.0, 0.0, 0.0)
    # right-handed, non-mirrored: (right, up, towards the observer) is a right-handed frame
    assert np.allclose(np.cross(cam.right, cam.up), -np.array(cam.view))
    assert cam.pixel_of([0.0, 0.3, 0.0]).tolist() == [100.0, 80.0]
    assert cam.pixel_of([[0.01, 0.0, 0.02]]).tolist() == [[120.0, 40.0]]
    p = np.array([[0.013, 0.0, -0.021], [-0.04, 0.0, 0.03]])
    cr = cam.pixel_of(p)
    assert np.allclose(cam.world_of_pixel(cr[:, 0], cr[:, 1]), p, atol=1e-15)
    back = Camera(center=(0, 0, 0), view=(0, -1, 0), up=(0, 0, 1), width=0.1, height=0.08, mm_per_px=0.5)
    assert back.right == (-1.0, 0.0, 0.0)
    tilted = Camera(center=(0, 0, 0), view=(0, 3, 0), up=(0, 1, 1), width=0.1, height=0.1, mm_per_px=1.0)
    assert tilted.view == (0.0, 1.0, 0.0) and np.allclose(tilted.up, (0, 0, 1))


@pytest.mark.parametrize("kw, match", [
    (dict(view=(0, 0, 0)), "view"),
    (dict(up=(0, 2, 0)), "parallel"),
    (dict(width=-1.0), "width"),
    (dict(mm_per_px=0.0), "mm_per_px"),
    (dict(mm_per_px=float("nan")), "mm_per_px"),
    (dict(width=1e-5), "at least 1 x 1"),
    (dict(depth_range=(0.1, -0.1)), "depth_range"),
    (dict(center=(0, 0)), "center"),
])
def test_camera_rejects_bad_values(kw, match):
    with pytest.raises(ValueError, match=match):
        front_camera(**kw)


def test_fit_box():
    cam = Camera.fit_box((0.0, 0.0, 0.0), (0.4, 0.1, 0.25), view=(0, 1, 0), up=(0, 0, 1), mm_per_px=0.5, margin=0.01)
    assert cam.center == (0.2, 0.05, 0.125)
    assert cam.shape == (540, 840)
    assert np.allclose(cam.pixel_of([0.0, 0.0, 0.25]), (20.0, 20.0))


# ----------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("mm_per_px", [0.25, 0.5, 1.0])
def test_single_sphere_is_an_exact_disc(device, mm_per_px):
    cam = front_camera(mm_per_px=mm_per_px)
    x = np.array([[0.0123, 0.004, -0.0071]])
    r = 0.0093
    img = render_spheres(x, [r], [WHITE], cam, device=device)
    h, w = cam.shape
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    assert (h, w) == (round(80 / mm_per_px), round(100 / mm_per_px))
    disc = mask_of(img, WHITE)
    assert np.all(disc | mask_of(img, GREEN))  # nothing but the two colours
    rp = r * 1000 / mm_per_px
    assert abs(disc.sum() - math.pi * rp**2) < 2 * math.pi * rp
    ii, jj = np.nonzero(disc)
    centre = cam.pixel_of(x[0])
    assert np.allclose([jj.mean() + 0.5, ii.mean() + 0.5], centre, atol=1.0 / rp)
    assert abs(math.sqrt(disc.sum() / math.pi) - rp) < 0.5
    # exactly the pixels whose centres are inside the circle
    jc, ic = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    assert np.array_equal(disc, (jc - centre[0]) ** 2 + (ic - centre[1]) ** 2 <= rp**2)


def test_orientation(device):
    """+x shows right and +z top looking along +y (up +z); looking along -y, +x shows left."""
    x = np.array([[0.03, 0.0, 0.0], [0.0, 0.0, 0.025]])
    colors = [WHITE, GREY]
    img = render_spheres(x, [0.008, 0.008], colors, front_camera(), device=device)
    (iw, jw), (ig, jg) = [np.argwhere(mask_of(img, c)).mean(axis=0) for c in colors]
    h, w = img.shape[:2]
    assert jw > w / 2 + 40 and abs(iw - h / 2) < 1  # +x: right, middle row
    assert ig < h / 2 - 40 and abs(jg - w / 2) < 1  # +z: top, middle column
    back = front_camera(view=(0.0, -1.0, 0.0))
    img = render_spheres(x, [0.008, 0.008], colors, back, device=device)
    (iw, jw), (ig, jg) = [np.argwhere(mask_of(img, c)).mean(axis=0) for c in colors]
    assert jw < w / 2 - 40 and abs(iw - h / 2) < 1  # +x: left from behind
    assert ig < h / 2 - 40  # +z: still top


@pytest.mark.parametrize("order", [0, 1])
def test_nearer_sphere_shows_in_the_overlap(device, order):
    near = ([0.005, -0.02, 0.0], 0.012, GREY)
    far = ([-0.005, 0.03, 0.0], 0.015, WHITE)
    items = [near, far] if order == 0 else [far, near]
    x = np.array([it[0] for it in items])
    img = render_spheres(x, [it[1] for it in items], [it[2] for it in items], front_camera(), device=device)
    cam = front_camera()
    cn = cam.pixel_of(near[0])
    row, col = int(cn[1]), int(cn[0])
    assert img[row, col].tolist() == list(GREY)  # overlap centre: the nearer one
    assert img[row, col - 40].tolist() == list(WHITE)  # far sphere outside the near disc
    grey = mask_of(img, GREY)
    rp = near[1] * 2000
    assert abs(grey.sum() - math.pi * rp**2) < 2 * math.pi * rp  # the near disc is whole


def test_equal_depth_ties_go_to_the_lower_index(device):
    x = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.02, 0.0]])  # the third one behind
    img = render_spheres(x, [0.01, 0.01, 0.02], [RED, WHITE, GREY], front_camera(), device=device)
    assert img[80, 100].tolist() == list(RED)
    assert img[80, 100 + 30].tolist() == list(GREY)


def test_depth_range_clips_spheres(device):
    x = np.array([[-0.02, -0.05, 0.0], [0.0, 0.0, 0.0], [0.02, 0.05, 0.0]])
    colors = [RED, WHITE, GREY]
    full = render_spheres(x, 0.008, colors, front_camera(), device=device)
    assert all(mask_of(full, c).any() for c in colors)
    cut = render_spheres(x, 0.008, colors, front_camera(depth_range=(-0.01, 0.01)), device=device)
    assert not mask_of(cut, RED).any() and not mask_of(cut, GREY).any()
    assert np.array_equal(mask_of(cut, WHITE), mask_of(full, WHITE))
    # a sphere hidden behind a clipped one shows
    x2 = np.array([[0.0, -0.05, 0.0], [0.0, 0.0, 0.0]])
    img = render_spheres(x2, 0.008, [RED, WHITE], front_camera(depth_range=(-0.04, 1.0)), device=device)
    assert img[80, 100].tolist() == list(WHITE)


def test_off_screen_nan_and_invisible_spheres(device):
    x = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -0.2], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0], [0.049, 0.0, 0.039]])
    vis = np.array([True, True, True, False, True])
    img = render_spheres(x, 0.01, WHITE, front_camera(), visible=vis, device=device)
    cam = front_camera()
    jc, ic = np.meshgrid(np.arange(200) + 0.5, np.arange(160) + 0.5)
    corner = (jc - 198.0) ** 2 + (ic - 2.0) ** 2 <= 20.0**2  # the partly visible sphere in the corner
    assert np.array_equal(mask_of(img, WHITE), corner)
    assert cam.pixel_of(x[4]).tolist() == [198.0, 2.0]
    empty = render_spheres(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), cam, background=(1, 2, 3), device=device)
    assert np.all(empty == np.array([1, 2, 3], np.uint8))


def _random_scene(seed, n=300):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-0.06, 0.06, n), rng.uniform(-0.05, 0.05, n), rng.uniform(-0.05, 0.05, n)])
    r = rng.uniform(0.5e-3, 8e-3, n)
    r[:5] = 0.0  # zero radii are not drawn
    colors = rng.integers(0, 256, (n, 3))
    vis = rng.random(n) > 0.1
    return x, r, colors, vis


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_matches_brute_force_reference(device, dtype):
    """Every device gives exactly the brute-force image (so GPU and CPU images are identical)."""
    x, r, colors, vis = _random_scene(7)
    cams = [front_camera(mm_per_px=0.7),
            Camera(center=(0.01, 0.0, -0.005), view=(1.0, 2.0, -0.5), up=(0.0, 0.3, 1.0), width=0.13, height=0.09,
                   mm_per_px=0.6, depth_range=(-0.03, 0.04))]
    for cam in cams:
        want = reference_render(x.astype(dtype), r, colors, cam, visible=vis)
        got = render_spheres(x.astype(dtype), r, colors, cam, visible=vis, device=device)
        assert np.array_equal(got, want)
        # the same with inputs already on the device (no host copy)
        vec = wp.vec3f if dtype == np.float32 else wp.vec3d
        got = render_spheres(wp.array(x.astype(dtype), dtype=vec, device=device),
                             wp.array(r.astype(dtype), dtype=wp.float32 if dtype == np.float32 else wp.float64, device=device),
                             wp.array(colors.astype(np.uint8), dtype=wp.uint8, device=device), cam,
                             visible=wp.array(vis.astype(np.int32), dtype=wp.int32, device=device))
        assert np.array_equal(got, want)


def test_slope_measured_by_imaging(device):
    """Spheres filling the region below a crest plateau, a 35 deg slope and a toe plateau;
    the rendered screenshot's angle of repose is 35 deg within 1 deg."""
    import imaging

    angle = 35.0
    t = math.tan(math.radians(angle))
    rng = np.random.default_rng(2)
    r0 = 2e-3
    x0, x1 = 0.1, 0.35  # slope between x0 (crest) and x1 (toe), m
    z_crest = 0.22
    z_toe = z_crest - (x1 - x0) * t

    def surface(x):
        return np.clip(z_crest - (x - x0) * t, z_toe, z_crest)

    g = np.mgrid[0.0:0.45:2.8e-3, 0.0:0.25:2.8e-3].reshape(2, -1).T
    pts = []
    for y in (0.01, 0.02, 0.03):
        p = g + rng.uniform(-0.6e-3, 0.6e-3, g.shape)
        p = p[p[:, 1] < surface(p[:, 0]) - r0]
        pts.append(np.column_stack([p[:, 0], np.full(len(p), y), p[:, 1]]))
    x = np.concatenate(pts)
    r = rng.uniform(0.8 * r0, 1.2 * r0, len(x))
    colors = np.where(rng.random(len(x))[:, None] < 0.5, PELLET_COLOR, SINTER_COLOR)
    cam = Camera.fit_box((0.0, 0.0, 0.0), (0.45, 0.04, 0.25), view=(0, 1, 0), up=(0, 0, 1), mm_per_px=0.5,
                         margin=0.01)
    img = render_spheres(x, r, colors, cam, device=device)
    res = imaging.measure_aor(img, kind="ledge", background="exact")
    assert abs(res.aor_deg - angle) < 1.0
    labels = imaging.segment_image(img, background="exact")
    assert np.array_equal(labels == imaging.PELLET, mask_of(img, PELLET_COLOR))
    assert np.array_equal(labels == imaging.SINTER, mask_of(img, SINTER_COLOR))


# ----------------------------------------------------------------------------- snapshots and simulations


def _two_material_sim(device):
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    pel = b.add_material(Material("pellet", 3500.0, 1e7, 0.25))
    sin = b.add_material(Material("sinter", 3000.0, 1e7, 0.25))
    b.set_interaction(pel, pel, Interaction(0.5, 0.1, 0.5))
    b.set_interaction(pel, sin, Interaction(0.5, 0.1, 0.5))
    b.set_interaction(sin, sin, Interaction(0.5, 0.1, 0.5))
    w0, w1 = b.add_world(), b.add_world()
    b.add_spheres(w0, [[-0.02, 0.0, 0.0]], 0.01, pel)
    b.add_spheres(w0, [[0.02, 0.0, 0.0]], 0.01, sin)
    b.add_spheres(w0, [[0.0, 0.0, 0.025]], 0.01, sin, active=False)
    b.add_spheres(w1, [[0.0, 0.0, 0.0]], 0.01, pel)
    return Simulation(*b.finalize(device))


def test_render_simulation_and_snapshot(device, tmp_path):
    sim = _two_material_sim(device)
    cam = front_camera()
    img = render_simulation(sim, cam)
    assert img[80, 60].tolist() == list(PELLET_COLOR) and img[80, 140].tolist() == list(SINTER_COLOR)
    assert img[30, 100].tolist() == list(GREEN)  # the inactive sphere is not drawn
    assert img[80, 100].tolist() == list(GREEN)
    path = tmp_path / "run.h5"
    with SnapshotWriter(path, sim, restart=False) as out:
        out.write()
    snap = read_snapshot(path)
    assert np.array_equal(render_snapshot(snap, cam, device=device), img)
    assert np.array_equal(render_snapshot(snap, cam, material_colors={0: WHITE, 1: GREY}, device=device), img)
    other = render_simulation(sim, cam, world=1, material_colors={"pellet": RED, "sinter": GREY})
    assert other[80, 100].tolist() == list(RED) and not mask_of(other, GREY).any()
    assert np.array_equal(render_snapshot(snap, cam, world=1, material_colors={0: RED, 1: GREY}), other)
    sim.activate([2], [[0.0, 0.0, 0.025]])
    assert render_simulation(sim, cam)[30, 100].tolist() == list(SINTER_COLOR)
    with pytest.raises(ValueError, match="no colour for material id"):
        render_snapshot(snap, cam, material_colors={0: WHITE})
    with pytest.raises(ValueError, match="world"):
        render_simulation(sim, cam, world=2)


# ----------------------------------------------------------------------------- colours, files, bad input


def test_default_colors():
    names = ["Pellet", "sinter", "steel", "glass"] + [f"m{i}" for i in range(20)]
    colors = default_colors(names)
    assert colors[0] == PELLET_COLOR and colors[1] == SINTER_COLOR
    others = [colors[i] for i in range(2, len(names))]
    assert len(set(others)) == len(others)
    for c in others:
        assert c not in (GREEN, PELLET_COLOR, SINTER_COLOR)
        assert all(0 <= v <= 255 for v in c)
        assert not (c[1] > 200 and c[0] < 60 and c[2] < 60)  # nowhere near pure green
    assert default_colors(["pellets_small", "sinter"])[0] == PELLET_COLOR


def test_dem_render_writes_the_png_of_a_saved_snapshot(tmp_path):
    """`dem render` of a generic run's snapshot file: the PNG holds exactly the image that
    render_snapshot gives through the same framing camera; a non-PNG name is refused."""
    from click.testing import CliRunner

    from dem.cli import main
    from imaging import read_image

    b = ModelBuilder()
    m = b.add_material(Material("pellet", 2500.0, 2e10, 0.25))
    b.set_interaction(m, m, Interaction(0.3, 0.0, 0.9))
    w = b.add_world()
    b.add_spheres(w, [[0.0, 0.0, 0.0], [0.03, 0.0, 0.01]], [0.01, 0.008], m)
    sim = Simulation(*b.finalize("cpu"))
    h5 = tmp_path / "snapshots.h5"
    with SnapshotWriter(h5, sim) as out:
        out.write()
    png = tmp_path / "sub" / "shot.png"
    r = CliRunner().invoke(main, ["render", str(h5), "--out", str(png), "--mm-per-px", "0.5"])
    assert r.exit_code == 0, r.output
    snap = read_snapshot(h5)
    act = snap["sphere_x"]
    rad = snap["sphere_radius"]
    cam = Camera.fit_box((act - rad[:, None]).min(0), (act + rad[:, None]).max(0), view=(0, 1, 0), up=(0, 0, 1),
                         mm_per_px=0.5, margin=0.01)
    assert np.array_equal(read_image(png), render_snapshot(snap, cam))
    r = CliRunner().invoke(main, ["render", str(h5), "--out", str(tmp_path / "shot.jpg")])
    assert r.exit_code != 0 and ".png" in r.output


def test_render_rejects_bad_input():
    cam = front_camera()
    x = np.zeros((2, 3))
    with pytest.raises(ValueError, match="centers"):
        render_spheres(np.zeros((2, 2)), [0.01, 0.01], WHITE, cam)
    with pytest.raises(ValueError, match="radii"):
        render_spheres(x, [0.01], WHITE, cam)
    with pytest.raises(ValueError, match="radii"):
        render_spheres(x, [0.01, -0.01], WHITE, cam)
    with pytest.raises(ValueError, match="colors"):
        render_spheres(x, 0.01, [[1, 2, 3]], cam)
    with pytest.raises(ValueError, match="colors"):
        render_spheres(x, 0.01, [300, 0, 0], cam)
    with pytest.raises(ValueError, match="background"):
        render_spheres(x, 0.01, WHITE, cam, background=(0, 255))
    with pytest.raises(ValueError, match="visible"):
        render_spheres(x, 0.01, WHITE, cam, visible=[True])
    with pytest.raises(ValueError, match="camera"):
        render_spheres(x, 0.01, WHITE, "front")
    with pytest.raises(ValueError, match="lacks"):
        render_snapshot({"sphere_x": x}, cam, material_colors={0: WHITE})
