"""Photos against a cluttered background without plate or screen (:mod:`imaging.clutter`), on
generated photos with exact truth: the cases of the accuracy table of docs/imaging.md
(``python -m tests.imaging.photo_accuracy``, scene "clutter"), measured within their targets,
the route chosen only where the background is busy, and cases that must stay refused."""

import numpy as np
import pytest

from imaging import measure_aor, measure_rsd
from imaging.clutter import CLUTTER_ROUTE, busy_share, isotropic_core, material_in_clutter, MAX_QUIET_SHARE
from imaging.errors import ImagingError
from imaging.synthetic import heap_image, mixture_image, photo_like, slope_image
# the accuracy table's photo settings for case i
from tests.imaging.photo_accuracy import OBJECTS, TOUCHING, _photo


def _ledge(i, material="pellet", scene="clutter", touching=False):
    angle = 15.0 + 40.0 * i / 11
    if touching:
        material = ("pellet", "mixture")[i % 2]
    seed = i + 20 * ("pellet", "mixture", "sinter").index(material) + (50 if touching else 0)
    sample = slope_image(angle_deg=angle, descends=("right", "left")[(i // 2) % 2], material=material, seed=seed)
    extra = {"objects": TOUCHING[i % len(TOUCHING)], "object_clearance": (0, -15)[(i // 6) % 2]} if touching else {}
    return angle, sample, _photo(sample, scene, i, 100 + i, **extra)


def _heap(i, scene="clutter"):
    left, right = 22.0 + 18.0 * i / 11, 40.0 - 18.0 * ((5 * i) % 12) / 11
    sample = heap_image(left_deg=left, right_deg=right, apex_x=320 + 160 * i / 11,
                        material=("pellet", "mixture")[i % 2], seed=60 + i)
    return (left, right), sample, _photo(sample, scene, i, 300 + i)


@pytest.mark.parametrize("i", [3, 8, 11])
def test_pellet_ledge_against_clutter_is_measured_within_1_degree(i):
    angle, _, photo = _ledge(i)
    result = measure_aor(photo.image)
    assert result.background_method == CLUTTER_ROUTE
    assert result.status == "ok", result.reasons
    assert abs(result.aor_deg - angle) < 1.0


def test_mixture_ledge_against_clutter_is_measured_within_1_degree():
    angle, _, photo = _ledge(9, material="mixture")
    result = measure_aor(photo.image)
    assert result.status == "ok", result.reasons
    assert abs(result.aor_deg - angle) < 1.0


def test_heap_against_clutter_is_measured_within_1_5_degrees():
    (left, right), _, photo = _heap(7)
    result = measure_aor(photo.image, kind="heap")
    assert result.background_method == CLUTTER_ROUTE
    assert result.status == "ok", result.reasons
    assert abs(result.aor_left_deg - left) < 1.5
    assert abs(result.aor_right_deg - right) < 1.5


def _new_heap(i, bed_seed, photo_seed):
    """A heap of the new photos against clutter of docs/imaging.md (in no table)."""
    left, right = 23.0 + 16.0 * ((5 * i) % 24) / 23, 39.0 - 16.0 * ((7 * i) % 24) / 23
    sample = heap_image(left_deg=left, right_deg=right, apex_x=330 + 140 * ((11 * i) % 24) / 23,
                        material=("pellet", "mixture")[i % 2], seed=bed_seed + i)
    photo = _photo(sample, "clutter", i, photo_seed + i, objects=TOUCHING[i % 6], object_clearance=(10, 0, -15)[i % 3])
    return (left, right), photo


def test_a_dark_bar_along_a_heaps_flank_is_cut_as_a_colour_foreign_to_the_bed():
    # a dark blue bar touches the right flank along its upper half; the bed's dark gaps made it
    # nearer to the material's colours than to the wall's, and it was joined (2.8 deg off)
    (left, right), photo = _new_heap(22, 900, 1000)
    result = measure_aor(photo.image, kind="heap")
    assert abs(result.aor_left_deg - left) < 1.5
    assert abs(result.aor_right_deg - right) < 1.5


def test_a_heap_against_clutter_is_not_refitted_without_the_columns_above_its_flanks():
    # with the roof refit this heap came back ok 2.7 deg off: the object on the apex was left out,
    # but the flanks were bent as well
    (left, right), photo = _new_heap(9, 2900, 3000)
    result = measure_aor(photo.image, kind="heap")
    error = max(abs(result.aor_left_deg - left), abs(result.aor_right_deg - right))
    assert error > 1.5  # the premise: the left flank is bent by the object on the apex
    assert result.status == "suspect"
    assert result.dropped_columns == 0


def test_ledge_with_an_object_touching_it_against_clutter_is_measured_within_1_degree():
    angle, _, photo = _ledge(4, touching=True)
    result = measure_aor(photo.image)
    assert result.status == "ok", result.reasons
    assert abs(result.aor_deg - angle) < 1.0


def test_the_outline_against_clutter_lies_on_the_drawn_surface():
    _, sample, photo = _ledge(3)
    mask = material_in_clutter(photo.image)
    drawn = sample.labels > 0
    top, truth = mask.argmax(axis=0), drawn.argmax(axis=0)
    columns = drawn.any(axis=0)
    offset = top[columns] - truth[columns]
    assert abs(float(np.median(offset))) <= 1.5  # px: the outline lies on the particles' edge ...
    assert float(np.mean(np.abs(offset) <= 3)) > 0.75  # ... in most columns (the label at the toe stays joined)


def test_the_route_is_taken_only_where_the_background_is_busy():
    _, _, board = _ledge(3, scene="board")
    _, _, clutter = _ledge(3)
    quiet = busy_share(board.image, isotropic_core(board.image))
    busy = busy_share(clutter.image, isotropic_core(clutter.image))
    assert quiet < MAX_QUIET_SHARE < busy
    assert measure_aor(board.image).background_method == "texture"


def test_mixture_ledge_whose_sinter_surface_is_lost_against_clutter_is_not_ok():
    # the table's ledge, mixture, clutter, case 2: sinter-rich patches on the slope are smooth for the core
    angle, _, photo = _ledge(2, material="mixture")
    try:
        result = measure_aor(photo.image)
    except ImagingError:
        return  # refused is allowed
    assert abs(result.aor_deg - angle) > 1.0  # the premise: this outline is wrong
    assert result.status == "suspect"


def test_mixture_rsd_against_clutter_stays_suspect():
    photo = photo_like(mixture_image(seed=1), background="clutter", objects=("crest", "toe"), blur=1.0,
                       jpeg_quality=75, gaps=True, seed=41)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    assert result.background_method == CLUTTER_ROUTE
    assert result.status == "suspect"


def test_where_the_clutter_routes_angle_is_suspect_the_texture_routes_is_measured_on_its_own_gates():
    # the table's ledge, mixture, clutter, case 1: the clutter route's outline is 2 deg off and suspect;
    # the texture route's passes its gates and is within 1 deg, as before the clutter route
    angle, _, photo = _ledge(1, material="mixture")
    result = measure_aor(photo.image)
    assert result.background_method == "texture"
    assert result.status == "ok", result.reasons
    assert abs(result.aor_deg - angle) < 1.0
