"""The per-tile border shift of the pellet count (where the threshold sits on each tile's
pellet-sinter borders), on a blurred stripe pattern and generated photos with exact truth."""

import numpy as np
import pytest
from scipy import ndimage

from imaging import measure_rsd
from imaging.mixing import border_shift_pixels
from imaging.synthetic import mixture_image, photo_like


def _lit_photo(scene, seed):
    # the --lighting rows "<scene>, shadowed gaps, side light + vignetting 0.3" (photo seed = seed + 140)
    return photo_like(mixture_image(seed=seed), background=scene, objects=(("crest", "toe"), ("beside",))[seed % 2],
                      blur=1.0, jpeg_quality=75, gaps=True, vignette=0.3, side_light=0.3, seed=seed + 140)


def test_a_tile_whose_threshold_sits_towards_the_pellets_gets_pellet_pixels_back():
    # stripes 0.9 / 0.3 (8.65 px wide, edges at every sub-pixel phase: drawn at 10x and area-averaged),
    # blurred by sigma 1 px: the true edges lie at luma 0.6; tile 2's threshold is 0.66
    fine = np.sin(2 * np.pi * (np.arange(4000) + 0.5) / 173) > 0
    row = np.where(fine, 0.9, 0.3).reshape(400, 10).mean(1)
    y = ndimage.gaussian_filter1d(row, 1.0)[None, :].repeat(200, 0).astype(np.float32)
    threshold = np.full(y.shape, 0.6, np.float32)
    threshold[:, 200:] = 0.66
    labels = np.where(y > threshold, 1, 2).astype(np.uint8)
    edges = dict(x_edges=np.arange(0, 401, 100), y_edges=np.array([0, 200]), kept=np.ones((1, 4), bool))
    per_tile = border_shift_pixels(y, threshold, labels, spread_px=1.0, **edges)[0]
    assert per_tile[2] > 0 > per_tile[0] and per_tile[3] > 0 > per_tile[1]
    shift = np.array([per_tile[:2].sum(), per_tile[2:].sum()])
    measured = np.array([np.count_nonzero(labels[:, :200] == 1), np.count_nonzero(labels[:, 200:] == 1)])
    drawn = 200 * np.array([fine[:2000].sum(), fine[2000:].sum()]) / 10
    # only the difference between the halves is corrected: about 70 % of it here, the border length being taken
    # as pi / 4 of the pixel pairs (right on average over orientations, 0.79 of it for these vertical edges)
    before = (measured[1] - measured[0]) - (drawn[1] - drawn[0])
    after = (measured[1] + shift[1] - measured[0] - shift[0]) - (drawn[1] - drawn[0])
    assert abs(after) < 0.35 * abs(before)
    assert not border_shift_pixels(y, threshold, labels, spread_px=float("nan"), **edges).any()


def test_board_side_light_seed_2_once_0_0101_off_is_within_0_01():
    # before the border shift: "ok" and 0.0101 off (RSD too low); now 0.0080
    photo = _lit_photo("board", 2)
    res = measure_rsd(photo.image, mm_per_px=1.0)
    assert res.status == "ok"
    # the pixels moved are recorded with the settings: a few hundred, well under 1 % of the kept tiles' material
    material = float(res.tiles.pellet[res.tiles.kept].sum() + res.tiles.sinter[res.tiles.kept].sum())
    assert 50 < res.settings()["border_shift_px"] == res.border_shift_px < 0.01 * material
    assert abs(res.rsd_pellet - photo.truth["rsd_pellet"]) < 0.009
    assert abs(res.rsd_sinter - photo.truth["rsd_sinter"]) < 0.009


def test_clutter_with_plate_at_blur_1_seed_11_once_wrong_is_within_0_01():
    # the --gaps --no-gaps photo (blur 1, JPEG 80, photo seed 51): 0.0107 off before, 0.0038 now
    photo = photo_like(mixture_image(seed=11), background="clutter", seed=51, blur=1.0, jpeg_quality=80, gaps=False)
    res = measure_rsd(photo.image, mm_per_px=1.0, plate=photo.plate)
    assert res.status == "ok"
    assert abs(res.rsd_pellet - photo.truth["rsd_pellet"]) < 0.006
    assert abs(res.rsd_sinter - photo.truth["rsd_sinter"]) < 0.006


def test_screenshots_are_not_shifted():
    sample = mixture_image(seed=3)
    res = measure_rsd(sample.image, mm_per_px=1.0, background="exact")
    assert res.border_shift_px == 0.0
    assert res.rsd_pellet == pytest.approx(sample.truth["rsd_pellet"], abs=1e-12)
    assert res.rsd_sinter == pytest.approx(sample.truth["rsd_sinter"], abs=1e-12)
