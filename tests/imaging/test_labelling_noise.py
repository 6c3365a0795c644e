"""The labelling-noise variance subtracted from the RSD's between-tile variance, on
generated mixture photos with exact truth and on rendered screenshots."""

import numpy as np
import pytest
from scipy import ndimage

from imaging import measure_rsd
from imaging.mixing import labelling_noise_variance, relative_std
from imaging.synthetic import mixture_image, photo_like


def _lit_photo(scene, seed):
    # the --lighting rows "<scene>, shadowed gaps, side light + vignetting 0.3" (photo seed = seed + 140)
    return photo_like(mixture_image(seed=seed), background=scene, objects=(("crest", "toe"), ("beside",))[seed % 2],
                      blur=1.0, jpeg_quality=75, gaps=True, vignette=0.3, side_light=0.3, seed=seed + 140)


def test_relative_std_less_a_noise_variance():
    values = np.array([0.4, 0.5, 0.6])
    assert relative_std(values, noise_var=0.0) == pytest.approx(0.2)
    assert relative_std(values, noise_var=0.01 - 0.0064) == pytest.approx(0.08 / 0.5)
    assert relative_std(values, noise_var=1.0) == 0.0


def test_gradient_wall_side_light_seed_9_once_0_0101_off_is_within_0_01():
    # before the noise subtraction: 0.0101 off (pellet RSD too high), "ok"; now 0.0099
    photo = _lit_photo("gradient", 9)
    res = measure_rsd(photo.image, mm_per_px=1.0)
    assert res.status == "ok"
    assert 0.003 < res.labelling_noise_sd < 0.007
    assert abs(res.rsd_pellet - photo.truth["rsd_pellet"]) < 0.01
    assert abs(res.rsd_sinter - photo.truth["rsd_sinter"]) < 0.01


def test_the_estimate_is_near_the_true_per_tile_labelling_error():
    # the spread of (measured - drawn) pellet fraction over the kept tiles is 0.0054 here
    photo = _lit_photo("gradient", 9)
    res = measure_rsd(photo.image, mm_per_px=1.0)
    kept = res.tiles.kept
    measured = res.tiles.pellet_fraction[kept]
    pellet, sinter = np.array(photo.truth["pellet_px"]), np.array(photo.truth["sinter_px"])
    drawn = (pellet / np.maximum(pellet + sinter, 1))[kept]
    true_sd = float(np.std(measured - drawn, ddof=1))
    assert 0.5 * true_sd < res.labelling_noise_sd < 2 * true_sd


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_screenshots_have_no_labelling_noise(seed):
    sample = mixture_image(seed=seed)
    res = measure_rsd(sample.image, mm_per_px=1.0, background="exact")
    assert res.labelling_noise_sd == 0.0
    assert res.rsd_pellet == pytest.approx(sample.truth["rsd_pellet"], abs=1e-12)


def test_flat_colours_give_zero_and_a_blurred_step_does_not():
    y = np.where(np.arange(400) % 20 < 10, 0.9, 0.3)[None, :].repeat(200, 0).astype(np.float32)
    labels = np.where(y > 0.6, 1, 2).astype(np.uint8)
    edges = dict(x_edges=np.arange(0, 401, 100), y_edges=np.arange(0, 201, 100), kept=np.ones((2, 4), bool))
    assert labelling_noise_variance(y, 0.6, labels, **edges) == 0.0
    # stripes 8.65 px wide (edges at every sub-pixel phase), blurred by sigma 1.5 px
    stripes = np.where(np.sin(2 * np.pi * np.arange(400) / 17.3) > 0, 0.9, 0.3)[None, :].repeat(200, 0)
    rng = np.random.default_rng(0)
    blurred = (ndimage.gaussian_filter(stripes, 1.5) + rng.normal(0, 0.01, y.shape)).astype(np.float32)
    threshold = np.full(y.shape, 0.6, np.float32)
    threshold[:, 200:] = 0.63  # a map 0.03 off in half the tiles
    labels = np.where(blurred > threshold, 1, 2).astype(np.uint8)
    assert labelling_noise_variance(blurred, threshold, labels, **edges) > 0
