"""Illumination-normalised pellet/sinter decision, edge spread (blur) and the blur gate, on
small generated mixture photos with exact truth."""

import numpy as np
import pytest

from imaging import measure_rsd
from imaging.quality import MAX_EDGE_SPREAD_PX
from imaging.segment import PELLET, SINTER, edge_spread_px, illumination_map, luma, rim_px
from imaging.synthetic import mixture_image, photo_like

SHAPE = (250, 500)


def _photo(blur, **extra):
    sample = mixture_image(shape=SHAPE, seed=4)
    return photo_like(sample, background="green", blur=blur, jpeg_quality=75, gaps=True, seed=44, **extra)


def test_illumination_map_takes_out_side_light_and_vignetting():
    photo = _photo(1.0, lighting=0.0, side_light=0.3, vignette=0.3)
    y = luma(photo.image)
    material = photo.labels > 0
    light = illumination_map(y, material, photo.labels == PELLET)
    assert light is not None
    pellet = photo.labels == PELLET
    third = SHAPE[1] // 3
    left, right = pellet.copy(), pellet.copy()
    left[:, third:] = False
    right[:, :-third] = False
    # pellet luma, left third against right third: side light darkens the right by 0.3
    raw = np.median(y[left]) / np.median(y[right])
    normalised = np.median((y / light)[left]) / np.median((y / light)[right])
    assert raw > 1.12
    assert abs(normalised - 1.0) < 0.25 * (raw - 1.0), (raw, normalised)


def test_edge_spread_grows_with_blur_and_sets_the_rim_width():
    spreads = []
    for blur in (0.7, 1.0, 1.5):
        photo = _photo(blur)
        y = luma(photo.image)
        spreads.append(edge_spread_px(y, photo.labels == PELLET, photo.labels == SINTER, photo.labels > 0))
    assert spreads[0] < spreads[1] < spreads[2]
    # the measured sigma includes pixel size and JPEG: never far below the blur drawn
    assert spreads[1] == pytest.approx(1.0, abs=0.25) and spreads[2] == pytest.approx(1.5, abs=0.3)
    assert rim_px(spreads[1]) == 2 and rim_px(spreads[2]) == 3
    assert rim_px(float("nan")) == 2


def test_blurred_mixture_photo_is_suspect_and_sharp_one_is_not():
    sharp, blurred = _photo(1.0), _photo(1.5)
    res = measure_rsd(sharp.image, mm_per_px=1.0)
    assert not any("blurred" in r for r in res.reasons)
    assert abs(res.rsd_pellet - sharp.truth["rsd_pellet"]) < 0.02
    res = measure_rsd(blurred.image, mm_per_px=1.0)
    assert res.status == "suspect"
    assert any("too blurred" in r and f"allowed {MAX_EDGE_SPREAD_PX:g}" in r for r in res.reasons)


def test_screenshot_is_never_blur_gated():
    sample = mixture_image(shape=SHAPE, seed=4)
    res = measure_rsd(sample.image, mm_per_px=1.0, background="exact")
    assert res.status == "ok"
    assert res.rsd_pellet == pytest.approx(sample.truth["rsd_pellet"], abs=1e-9)
