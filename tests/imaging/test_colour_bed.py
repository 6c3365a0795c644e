"""A bed too smooth for the texture threshold (pure sinter) found by colour without a plate
(:func:`imaging.texture.material_by_colour`), on generated photos with exact truth, and its
two gates (a textured bed, one smooth background) in both directions."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from imaging import NoMaterialError, measure_aor, write_image
from imaging.cli import main
from imaging.synthetic import photo_like, slope_image
from imaging.texture import material_by_colour


def _sinter_ledge(scene, angle=33.0, **photo):
    sample = slope_image(angle_deg=angle, material="sinter", seed=4)
    settings = dict(objects=("crest", "toe"), jpeg_quality=75, gaps=True, seed=5)
    settings.update(photo)
    return sample, photo_like(sample, background=scene, **settings)


def test_pure_sinter_ledge_on_a_grey_board_is_measured_within_1_degree_without_plate():
    sample, photo = _sinter_ledge("board")
    result = measure_aor(photo.image)
    assert result.status == "ok", result.reasons
    assert result.background_method == "colour"  # the route that found the bed, not only the method asked
    assert result.settings()["background_method"] == "colour"
    assert abs(result.aor_deg - sample.truth["aor_deg"]) < 1.0


def test_pure_sinter_ledge_on_a_gradient_wall_with_side_light_is_measured_within_1_degree():
    # the wall's darkest corner has the sinter's luma; only its hue tells them apart there
    sample, photo = _sinter_ledge("gradient", angle=47.0, side_light=0.3, vignette=0.3, jpeg_quality=60)
    result = measure_aor(photo.image)
    assert result.status == "ok", result.reasons
    assert abs(result.aor_deg - 47.0) < 1.0


def test_the_colour_outline_lies_on_the_drawn_sinter_surface():
    sample, photo = _sinter_ledge("board")
    mask = material_by_colour(photo.image)
    drawn = sample.labels > 0
    top, truth = mask.argmax(axis=0), drawn.argmax(axis=0)
    columns = drawn.any(axis=0) & (truth > 20)
    assert abs(float(np.mean(top[columns] - truth[columns]))) < 0.5  # px, mean over the columns
    assert float(np.mean(mask != drawn)) < 0.005


def test_a_smooth_strip_of_another_colour_on_the_floor_is_not_a_bed():
    # texture gate, failing side: an empty grey board with a dark, smooth skirting on its floor
    _, photo = _sinter_ledge("board")
    empty = photo.plate.copy()
    empty[-60:] = (70, 70, 70)
    with pytest.raises(NoMaterialError, match="not textured like a bed"):
        measure_aor(empty)


def test_a_sinter_bed_against_clutter_is_refused_not_measured():
    # background gate, failing side (the passing side: the board and gradient wall above);
    # about a third of the ROI outside the bed is in other colours
    _, photo = _sinter_ledge("clutter", seed=7)
    with pytest.raises(NoMaterialError, match="not one smooth surface"):
        measure_aor(photo.image)


def test_clutter_under_the_share_limit_is_caught_by_the_edge_gates():
    # 8.7 % in other colours (allowed 9 %): clutter joined to the bed, the angle 32 deg off
    sample, photo = _sinter_ledge("clutter")
    result = measure_aor(photo.image)
    assert abs(result.aor_deg - sample.truth["aor_deg"]) > 1.0
    assert result.status == "suspect"


def test_an_empty_board_stays_refused():
    _, photo = _sinter_ledge("board")
    with pytest.raises(NoMaterialError, match="no textured material"):
        measure_aor(photo.plate)


@pytest.mark.parametrize("tolerance", [0.0, -0.1])
def test_a_tolerance_that_is_not_positive_is_refused(tolerance):
    _, photo = _sinter_ledge("board")
    with pytest.raises(ValueError, match=f"tolerance must be positive, got {tolerance}"):
        material_by_colour(photo.image, tolerance=tolerance)


def test_a_24_megapixel_sinter_photo_is_measured_within_1_degree_in_under_10_seconds():
    # the background window is relative to the ROI: with a fixed 8 px window the growth did not
    # reach under the label in the top corner at the 1 MP working size and the row was suspect
    import time

    import cv2

    sample, photo = _sinter_ledge("board")
    big = cv2.resize(photo.image, (6000, 4000), interpolation=cv2.INTER_LINEAR)
    start = time.perf_counter()
    result = measure_aor(big)
    assert time.perf_counter() - start < 10.0
    assert result.status == "ok", result.reasons
    assert abs(result.aor_deg - sample.truth["aor_deg"]) < 1.0


def test_the_summary_says_which_route_found_each_bed(tmp_path):
    # a pure-sinter ledge (found by colour) and a mixture ledge (found by texture), both on the board
    sinter, sinter_photo = _sinter_ledge("board")
    mixture = slope_image(angle_deg=28.0, material="mixture", seed=6)
    mixture_photo = photo_like(mixture, background="board", objects=("crest", "toe"), jpeg_quality=75, gaps=True,
                               seed=7)
    folder = tmp_path / "rig"
    folder.mkdir()
    write_image(folder / "sinter.png", sinter_photo.image)
    write_image(folder / "mixture.png", mixture_photo.image)
    result = CliRunner().invoke(main, ["aor", str(folder), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["settings"]["background"] == "auto"
    assert summary["settings"]["background_methods"] == {"colour": 1, "texture": 1}
    assert summary["measured"] == 2
    mean = (sinter.truth["aor_deg"] + 28.0) / 2
    assert abs(summary["metrics"]["aor_deg"]["mean"] - mean) < 1.0
