"""Photos as a lab takes them, without plate or screen: smooth and gradient walls, objects
above the material, vignetting, side light, JPEG 60-90; and images that must not be "ok"."""

import numpy as np
import pytest

from imaging import NoMaterialError, NoMixtureError, Roi, angle_of_repose, measure_aor, measure_rsd, working_shape
from imaging.errors import ImagingError
from imaging.quality import aor_reasons
from imaging.resolution import WORKING_MAX_PIXELS
from imaging.synthetic import heap_image, mixture_image, photo_like, slope_image

# (angle, descends, scene, objects, vignette, side light, JPEG quality)
LEDGES = [
    (21.0, "right", "wall", ("crest", "toe"), 0.0, 0.0, 90),
    (33.5, "left", "board", ("beside", "toe"), 0.3, 0.0, 60),
    (47.0, "right", "gradient", ("crest", "beside", "toe"), 0.3, 0.3, 75),
]


@pytest.mark.parametrize("angle, descends, scene, objects, vignette, side, quality", LEDGES)
def test_ledge_photo_without_plate_within_1_degree(angle, descends, scene, objects, vignette, side, quality):
    sample = slope_image(angle_deg=angle, descends=descends, material="mixture", seed=int(angle))
    photo = photo_like(sample, background=scene, objects=objects, vignette=vignette, side_light=side,
                       jpeg_quality=quality, gaps=True, seed=int(angle) + 2)
    result = measure_aor(photo.image)
    assert result.background_method == "texture"
    assert abs(result.aor_deg - angle) < 1.0
    assert result.status == "ok", result.reasons


def test_heap_photo_without_plate_flanks_within_1_5_degrees():
    sample = heap_image(left_deg=31.0, right_deg=27.0, material="mixture", seed=8)
    photo = photo_like(sample, background="gradient", objects=("crest", "toe"), vignette=0.3, side_light=0.3,
                       jpeg_quality=70, gaps=True, seed=9)
    result = measure_aor(photo.image, kind="heap")
    assert abs(result.aor_left_deg - 31.0) < 1.5
    assert abs(result.aor_right_deg - 27.0) < 1.5
    assert result.status == "ok", result.reasons


# (left, right, apex x, objects, vignette, JPEG quality, seed): labels and tape joined to the crest before
BOARD_HEAPS = [
    (24.3, 31.0, 416, ("crest", "beside", "toe"), 0.3, 75, 11),
    (36.1, 32.9, 434, ("crest", "beside", "toe"), 0.0, 60, 21),
    (22.9, 31.1, 403, ("beside", "toe"), 0.3, 75, 29),
]


@pytest.mark.parametrize("left, right, apex_x, objects, vignette, quality, seed", BOARD_HEAPS)
def test_heap_on_a_board_with_objects_is_ok_within_1_5_degrees(left, right, apex_x, objects, vignette, quality, seed):
    sample = heap_image(left_deg=left, right_deg=right, apex_x=apex_x, material="pellet", seed=seed)
    photo = photo_like(sample, background="board", objects=objects, vignette=vignette, jpeg_quality=quality,
                       gaps=True, seed=100 + seed)
    result = measure_aor(photo.image, kind="heap")
    assert abs(result.aor_left_deg - left) < 1.5
    assert abs(result.aor_right_deg - right) < 1.5
    assert result.status == "ok", result.reasons


def test_pellet_ledge_with_a_label_above_the_crest_is_ok_within_1_degree():
    sample = slope_image(angle_deg=40.5, descends="left", material="pellet", seed=0)
    photo = photo_like(sample, background="board", objects=("crest",), jpeg_quality=75, gaps=True, seed=100)
    result = measure_aor(photo.image)
    assert abs(result.aor_deg - 40.5) < 1.0
    assert result.status == "ok", result.reasons


def test_sinter_bed_on_a_smooth_board_is_measured_by_colour_and_with_a_plate():
    sample = slope_image(angle_deg=33.0, material="sinter", seed=4)
    photo = photo_like(sample, background="board", objects=("crest", "toe"), jpeg_quality=75, gaps=True, seed=5)
    result = measure_aor(photo.image)  # too smooth for the texture threshold: found by colour
    assert abs(result.aor_deg - 33.0) < 1.0 and result.status == "ok"
    result = measure_aor(photo.image, plate=photo.plate)
    assert abs(result.aor_deg - 33.0) < 1.0 and result.status == "ok"


def test_mixture_photo_without_plate_rsd_within_0_01():
    sample = mixture_image(seed=0)
    photo = photo_like(sample, background="board", objects=("crest", "toe"), blur=0.7, jpeg_quality=90, seed=40)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    assert abs(result.rsd_pellet - photo.truth["rsd_pellet"]) < 0.01
    assert abs(result.rsd_sinter - photo.truth["rsd_sinter"]) < 0.01
    assert result.tiles_kept == photo.truth["tiles_kept"]


def test_mixture_against_a_wall_of_the_pellets_colour_is_suspect():
    # the --lighting row "off-white wall, shadowed gaps, side light + vignetting 0.3", seed 2
    sample = mixture_image(seed=2)
    photo = photo_like(sample, background="wall", objects=("crest", "toe"), blur=1.0, jpeg_quality=75, gaps=True,
                       vignette=0.3, side_light=0.3, seed=142)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    error = max(abs(result.rsd_pellet - photo.truth["rsd_pellet"]), abs(result.rsd_sinter - photo.truth["rsd_sinter"]))
    assert error > 0.01  # the outline is off: must not be ok
    assert result.status == "suspect"
    assert any("colour of the background" in r for r in result.reasons)


def test_mixture_against_clutter_without_plate_is_suspect():
    sample = mixture_image(seed=3)
    photo = photo_like(sample, background="clutter", objects=("crest", "toe"), jpeg_quality=75, gaps=True, seed=43)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    error = max(abs(result.rsd_pellet - photo.truth["rsd_pellet"]), abs(result.rsd_sinter - photo.truth["rsd_sinter"]))
    assert error > 0.01  # the outline against clutter (imaging.clutter) is off along the surface: must not be ok
    assert result.status == "suspect"
    assert any("too rough" in r for r in result.reasons)


def test_objects_in_front_of_a_green_screen_are_dropped():
    sample = mixture_image(seed=1)
    photo = photo_like(sample, background="green", objects=("crest", "toe"), blur=0.7, jpeg_quality=90, seed=41)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    assert abs(result.rsd_sinter - photo.truth["rsd_sinter"]) < 0.01
    assert result.tiles_kept == photo.truth["tiles_kept"]


def test_dark_gaps_count_as_background():
    sample = mixture_image(seed=2)
    photo = photo_like(sample, background="clutter", gaps=True, blur=0, noise=0.0, jpeg_quality=None, seed=3)
    from imaging import segment_image

    labels = segment_image(photo.image, plate=photo.plate)
    assert np.mean(labels[sample.gaps] == 0) > 0.95


@pytest.mark.parametrize("value", [255, 0, 128])
def test_plain_frame_has_no_material(value):
    frame = np.full((400, 600, 3), value, np.uint8)
    with pytest.raises(NoMaterialError, match="no textured material"):
        measure_aor(frame)
    with pytest.raises(NoMaterialError):
        measure_aor(frame, background="grabcut")


@pytest.mark.parametrize("value", [0, 128])
def test_plain_frame_as_a_screenshot_is_no_mixture(value):
    with pytest.raises(NoMixtureError, match="two distinguishable components"):
        measure_rsd(np.full((300, 400, 3), value, np.uint8), mm_per_px=1.0, background="exact")


def test_empty_rig_is_not_measured():
    sample = slope_image(angle_deg=30.0, seed=1)
    photo = photo_like(sample, background="board", objects=("crest", "beside", "toe"), seed=2)
    with pytest.raises(ImagingError):
        measure_aor(photo.plate)


def test_grayscale_mixture_is_suspect():
    sample = mixture_image(seed=3)
    grey = np.repeat(np.round(sample.image @ np.array([0.299, 0.587, 0.114]))[..., None], 3, 2).astype(np.uint8)
    result = measure_rsd(grey, mm_per_px=1.0)
    assert result.status == "suspect"
    assert any("grayscale" in r for r in result.reasons)


def test_material_filling_the_roi_is_suspect():
    sample = slope_image(angle_deg=30.0, material="mixture", seed=5)
    photo = photo_like(sample, background="wall", seed=6)
    result = measure_aor(photo.image, roi=Roi(0, 300, 600, 400))
    assert result.status == "suspect"
    assert any("top border" in r or "fills" in r for r in result.reasons)


def test_the_image_top_taken_for_material_is_suspect():
    sample = slope_image(angle_deg=21.0, material="mixture", seed=6)
    image = sample.image.copy()
    image[:4, 300:] = (255, 255, 255)  # a bright strip along the top, not green
    result = measure_aor(image, background="exact")
    assert result.status == "suspect"


def test_an_edge_scattering_about_its_fit_is_suspect():
    yy, xx = np.mgrid[:400, :600] + 0.5
    rough = np.random.default_rng(0).uniform(-20, 20, 600)  # +-20 px per column, as an object's outline
    mask = yy > np.clip(60 + 0.6 * (xx - 100), 60, 330) + rough
    reasons = aor_reasons(angle_of_repose(mask), mask)
    assert reasons and "scatters 9.8 px" in reasons[-1]


def test_wildly_disagreeing_heap_flanks_are_suspect():
    sample = heap_image(left_deg=40.0, right_deg=12.0, material="pellet", seed=2)
    result = measure_aor(sample.image, kind="heap", background="exact")
    assert result.status == "suspect"
    assert "disagree" in result.reasons[-1]


def test_screenshot_of_a_pile_is_ok_and_records_its_settings():
    sample = slope_image(angle_deg=38.0, material="mixture", seed=7)
    roi = Roi(40, 0, 560, 400)
    result = measure_aor(sample.image, roi=roi, background="exact", mm_per_px=0.5, band=(0.2, 0.8))
    assert result.status == "ok" and abs(result.aor_deg - 38.0) < 0.5
    assert (result.roi, result.mm_per_px, result.background, result.band) == (roi, 0.5, "exact", (0.2, 0.8))
    assert result.working_scale == 1.0
    assert result.reproduce_command("shot.png") == (
        "imaging aor shot.png --kind ledge --roi 40,0,560,400 --band 0.2,0.8 --background exact --mm-per-px 0.5")


def test_photos_are_segmented_at_the_working_resolution():
    height, width = working_shape((4000, 6000))
    assert height * width <= WORKING_MAX_PIXELS
    assert working_shape((400, 600)) == (400, 600)
    sample = slope_image(angle_deg=35.0, shape=(1000, 1400), mm_per_px=0.5, material="mixture", seed=9)
    photo = photo_like(sample, background="board", seed=10, blur=1.5)
    result = measure_aor(photo.image)
    assert result.working_scale == pytest.approx(working_shape((1000, 1400))[1] / 1400)
    assert abs(result.aor_deg - 35.0) < 1.0
    assert result.edge_x.max() > 1300  # results in full-image pixels


@pytest.mark.parametrize("scene, seed", [("board", 5), ("gradient", 1), ("green", 5)])
def test_mixture_with_shadowed_gaps_rsd_within_0_01(scene, seed):
    # blur 1 and JPEG 75 spread each gap's shadow over the pellets' rims; they were counted as sinter
    sample = mixture_image(seed=seed)
    photo = photo_like(sample, background=scene, objects=("crest", "toe"), blur=1.0, jpeg_quality=75, gaps=True,
                       vignette=0.3 if seed >= 4 else 0.0, seed=seed + 40)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    assert result.status == "ok", result.reasons
    assert abs(result.rsd_pellet - photo.truth["rsd_pellet"]) < 0.01
    assert abs(result.rsd_sinter - photo.truth["rsd_sinter"]) < 0.01
    assert result.tiles_kept == photo.truth["tiles_kept"]


def test_gap_rims_next_to_pellets_are_not_sinter():
    from scipy import ndimage

    from imaging import segment_image

    sample = mixture_image(seed=5)
    photo = photo_like(sample, background="green", blur=1.0, jpeg_quality=75, gaps=True, seed=45)
    labels = segment_image(photo.image)
    near_pellet = sample.gaps & ndimage.binary_dilation(photo.labels == 1, iterations=2)
    assert near_pellet.sum() > 1000
    assert np.mean(labels[near_pellet] == 2) < 0.35  # 0.75 when the rim was left to the luma threshold
    pellet_rim = (photo.labels == 1) & ndimage.binary_dilation(sample.gaps)
    assert np.mean(labels[pellet_rim] == 2) < 0.2  # 0.33 before


def test_ledge_with_a_label_standing_on_the_crest_is_ok_within_1_degree():
    # no background between the label and the material: the colour cut cannot take it off
    sample = slope_image(angle_deg=27.0, descends="right", material="pellet", seed=3)
    photo = photo_like(sample, background="board", objects=("crest",), object_clearance=0, jpeg_quality=75, gaps=True,
                       seed=103)
    result = measure_aor(photo.image)
    assert abs(result.aor_deg - 27.0) < 1.0
    assert result.status == "ok", result.reasons


def test_heap_with_a_label_behind_its_apex_is_suspect():
    # the label's top was taken for the apex, the flanks off by 2.5 deg (--sweep, off-white wall, heap 108)
    sample = heap_image(left_deg=38.0, right_deg=28.0, apex_x=448, material="pellet", seed=1058)
    photo = photo_like(sample, background="wall", objects=("toe", "beside", "crest"), object_clearance=-30, gaps=True,
                       jpeg_quality=90, seed=1308)
    result = measure_aor(photo.image, kind="heap")
    assert max(abs(result.aor_left_deg - 38.0), abs(result.aor_right_deg - 28.0)) > 1.5
    assert result.status == "suspect"
    assert any("above the two flanks' lines" in r for r in result.reasons)


# (kind, angle or flanks, descends / apex x, material, scene, objects, clearance, seed)
TOUCHING = [
    ("ledge", (47.3,), "right", "pellet", "wall", ("toe", "beside", "crest"), 0, 8),
    ("ledge", (51.3,), "left", "mixture", "gradient", ("beside",), -15, 9),
    ("ledge", (19.3,), "left", "mixture", "clutter", ("crest", "beside"), -15, 1),
    ("heap", (34.0, 31.0), 432, "pellet", "board", ("crest", "beside"), 0, 56),
    ("heap", (22.0, 40.0), 320, "pellet", "gradient", ("crest",), -15, 50),
]


@pytest.mark.parametrize("kind, truth, where, material, scene, objects, clearance, seed", TOUCHING)
def test_object_touching_the_material_is_within_target_or_suspect(kind, truth, where, material, scene, objects,
                                                                  clearance, seed):
    if kind == "ledge":
        sample = slope_image(angle_deg=truth[0], descends=where, material=material, seed=seed)
    else:
        sample = heap_image(left_deg=truth[0], right_deg=truth[1], apex_x=where, material=material, seed=seed)
    photo = photo_like(sample, background=scene, objects=objects, object_clearance=clearance, gaps=True,
                       jpeg_quality=75, seed=200 + seed)
    try:
        result = measure_aor(photo.image, kind=kind)
    except ImagingError:
        return  # refused is allowed
    measured = (result.aor_deg,) if kind == "ledge" else (result.aor_left_deg, result.aor_right_deg)
    error = max(abs(m - t) for m, t in zip(measured, truth))
    assert result.status != "ok" or error < (1.0 if kind == "ledge" else 1.5), (error, result.reasons)


def test_heap_with_a_label_standing_on_its_apex_is_refitted_without_it():
    # --sweep, grey board, heap 16
    sample = heap_image(left_deg=34.0, right_deg=31.0, apex_x=416, material="pellet", seed=1056)
    photo = photo_like(sample, background="board", objects=("crest", "beside"), object_clearance=0, gaps=True,
                       jpeg_quality=60, seed=1306)
    result = measure_aor(photo.image, kind="heap")
    assert result.status == "ok", result.reasons
    assert result.dropped_columns > 50  # the label's columns, left out of the fit
    assert abs(result.aor_left_deg - 34.0) < 1.5
    assert abs(result.aor_right_deg - 31.0) < 1.5


def test_a_24_megapixel_photo_is_measured_in_under_10_seconds():
    import time

    import cv2

    sample = slope_image(angle_deg=33.0, shape=(400, 600), material="mixture", seed=1)
    photo = photo_like(sample, background="board", objects=("crest", "toe"), gaps=True, jpeg_quality=75, seed=2)
    big = cv2.resize(photo.image, (6000, 4000), interpolation=cv2.INTER_LINEAR)  # 24 MP
    start = time.perf_counter()
    result = measure_aor(big)
    assert time.perf_counter() - start < 10.0
    assert abs(result.aor_deg - 33.0) < 1.0 and result.status == "ok", result.reasons
    start = time.perf_counter()
    with pytest.raises(NoMaterialError):
        measure_aor(np.full((4000, 6000, 3), 255, np.uint8))
    assert time.perf_counter() - start < 10.0
