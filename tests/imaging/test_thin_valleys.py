"""Thin dark valleys next to pellets (gaps too narrow to reach the gap level after the
blur): their bright side goes to the pellets, on generated mixture photos with exact truth."""

import numpy as np
import pytest
from scipy import ndimage

from imaging import measure_rsd, segment_image
from imaging.segment import BACKGROUND, PELLET, SINTER, resolve_thin_valleys
from imaging.synthetic import mixture_image, photo_like


def _lighting_photo(scene, seed):
    # the --lighting rows "<scene>, shadowed gaps, even light" (photo seed = seed + 140)
    return photo_like(mixture_image(seed=seed), background=scene, objects=(("crest", "toe"), ("beside",))[seed % 2],
                      blur=1.0, jpeg_quality=75, gaps=True, seed=seed + 140)


def test_a_wide_sinter_band_and_a_pellet_are_left_as_they_are():
    y = np.full((20, 30), 0.9, np.float32)
    y[:, 10:20] = 0.3
    labels = np.where(y > 0.6, PELLET, SINTER).astype(np.uint8)
    labels[:, :2] = BACKGROUND
    before = labels.copy()
    assert (resolve_thin_valleys(labels, y, radius_px=2) == before).all()


@pytest.mark.parametrize("scene, seed", [("gradient", 2), ("board", 4)])
def test_mixture_with_shadowed_gaps_once_0_011_off_is_within_0_01(scene, seed):
    # before this rule: 0.0110 (gradient wall, seed 2) and 0.0111 (board, seed 4), both "ok"; now 0.0096 and 0.0098
    photo = _lighting_photo(scene, seed)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    assert result.status == "ok", result.reasons
    assert abs(result.rsd_pellet - photo.truth["rsd_pellet"]) < 0.01
    assert abs(result.rsd_sinter - photo.truth["rsd_sinter"]) < 0.01


def test_pellet_rims_next_to_gaps_are_less_often_sinter():
    sample = mixture_image(seed=2)
    photo = _lighting_photo("gradient", 2)
    labels = segment_image(photo.image)
    rim = (photo.labels == PELLET) & ndimage.binary_dilation(sample.gaps, iterations=2)
    assert rim.sum() > 3000
    assert np.mean(labels[rim] == SINTER) < 0.08  # 0.090 before the rule, 0.072 with it
