"""Photo-like images: shaded particles, clutter or green screen, uneven light, noise, blur, JPEG."""

import pytest

from imaging import measure_aor, measure_rsd
from imaging.synthetic import heap_image, mixture_image, photo_like, slope_image


@pytest.mark.parametrize("angle, material", [(15.0, "pellet"), (27.0, "sinter"), (40.5, "mixture"),
                                             (45.9, "sinter"), (55.0, "pellet")])
@pytest.mark.parametrize("scene", ["clutter", "green"])
def test_photo_slope_within_1_5_degrees(angle, material, scene):
    sample = slope_image(angle_deg=angle, material=material, descends="left", seed=int(angle))
    photo = photo_like(sample, background=scene, seed=int(angle) + 1)
    result = measure_aor(photo.image, background="auto", plate=photo.plate if scene == "clutter" else None)
    assert abs(result.aor_deg - angle) < 1.5


@pytest.mark.parametrize("scene", ["clutter", "green"])
def test_photo_heap_flanks_within_1_5_degrees(scene):
    sample = heap_image(left_deg=28.0, right_deg=24.0, material="mixture", seed=5)
    photo = photo_like(sample, background=scene, seed=6, blur=1.5, jpeg_quality=60)
    result = measure_aor(photo.image, kind="heap", plate=photo.plate if scene == "clutter" else None)
    assert abs(result.aor_left_deg - 28.0) < 1.5
    assert abs(result.aor_right_deg - 24.0) < 1.5


def test_grabcut_heap_without_plate_within_1_5_degrees():
    sample = heap_image(left_deg=34.0, right_deg=30.0, material="mixture", seed=2)
    photo = photo_like(sample, background="clutter", seed=32)
    result = measure_aor(photo.image, kind="heap", background="grabcut")
    assert abs(result.aor_left_deg - 34.0) < 1.5
    assert abs(result.aor_right_deg - 30.0) < 1.5


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("scene", ["clutter", "green"])
def test_photo_mixture_rsd_within_0_01(seed, scene):
    sample = mixture_image(seed=seed)
    photo = photo_like(sample, background=scene, seed=seed + 40, blur=0.7, jpeg_quality=90)
    result = measure_rsd(photo.image, mm_per_px=1.0, plate=photo.plate if scene == "clutter" else None)
    assert abs(result.rsd_pellet - sample.truth["rsd_pellet"]) < 0.01
    assert abs(result.rsd_sinter - sample.truth["rsd_sinter"]) < 0.01
    assert result.tiles_kept == sample.truth["tiles_kept"]


def test_rsd_error_split_tells_the_labelling_from_the_outline(monkeypatch):
    """photo_accuracy --split: pellets counted as sinter inside the true outline are a labelling
    error only; material cut off the outline is an outline error only (against the drawn labels)."""
    from tests.imaging import photo_accuracy

    photo = photo_like(mixture_image(seed=3), background="green", seed=43, blur=0.7, jpeg_quality=90)
    relabelled = photo.labels.copy()
    block = relabelled[400:500, 300:400]
    block[block == 1] = 2  # one tile's pellets taken for sinter
    monkeypatch.setattr(photo_accuracy, "segment_image", lambda image, plate=None: relabelled)
    (lp, ls), (op, os_) = photo_accuracy.split_error(photo)
    assert abs(lp) > 0.01 and abs(ls) > 0.01
    assert op == 0 and os_ == 0

    cut = photo.labels.copy()
    cut[400:500, 300:350] = 0  # half a tile left outside the outline
    monkeypatch.setattr(photo_accuracy, "segment_image", lambda image, plate=None: cut)
    (lp, ls), (op, os_) = photo_accuracy.split_error(photo)
    assert lp == 0 and ls == 0
    assert abs(op) > 0.001 or abs(os_) > 0.001
