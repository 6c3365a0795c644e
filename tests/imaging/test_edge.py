import math

import numpy as np
import pytest

from imaging import NoEdgeError, NoMaterialError, angle_of_repose, fit_slope, measure_aor, top_edge
from imaging.edge import fit_line
from imaging.synthetic import heap_image, slope_image

ANGLES = [15.0, 25.0, 35.0, 45.0, 55.0]


def test_top_edge_is_the_first_material_row_per_column():
    mask = np.zeros((6, 4), bool)
    mask[3:, 0] = True
    mask[1:, 1] = True
    mask[5, 3] = True
    x, y = top_edge(mask)
    assert x.tolist() == [0.5, 1.5, 3.5]
    assert y.tolist() == [3.0, 1.0, 5.0]


def test_fit_line_rejects_outliers():
    x = np.arange(100.0)
    y = 10 + 0.7 * x
    y[::10] -= 30  # particles flying above the surface
    slope, intercept, inliers = fit_line(x, y)
    assert slope == pytest.approx(0.7, abs=1e-9)
    assert intercept == pytest.approx(10.0, abs=1e-7)
    assert inliers.sum() == 90


@pytest.mark.parametrize("descends", ["left", "right"])
@pytest.mark.parametrize("angle", ANGLES)
def test_flat_slope_angle_is_exact(angle, descends):
    sample = slope_image(angle_deg=angle, descends=descends, texture=False)
    result = angle_of_repose(sample.labels > 0)
    assert result.aor_deg == pytest.approx(angle, abs=0.05)
    assert result.fits[0].descends == descends


@pytest.mark.parametrize("angle", ANGLES)
def test_granular_screenshot_slope_within_half_a_degree(angle):
    sample = slope_image(angle_deg=angle, material="mixture", seed=int(angle))
    result = measure_aor(sample.image, background="exact")
    assert abs(result.aor_deg - angle) < 0.5
    assert math.isnan(result.aor_left_deg) and math.isnan(result.aor_right_deg)


def test_band_leaves_out_crest_and_toe_plateaus():
    sample = slope_image(angle_deg=30.0, texture=False)
    result = angle_of_repose(sample.labels > 0, band=(0.1, 0.9))
    fit = result.fits[0]
    y = sample.labels.shape[0]
    crest, toe = 0.15 * y, 0.15 * y + 0.7 * 600 * math.tan(math.radians(30))  # the drawn plateaus
    assert fit.band_y_px[0] == pytest.approx(crest + 0.1 * (toe - crest), abs=1.0)
    assert fit.band_y_px[1] == pytest.approx(crest + 0.9 * (toe - crest), abs=1.0)
    assert fit.residual_px < 0.5
    assert result.band == (0.1, 0.9)


def test_outliers_above_the_surface_are_rejected():
    sample = slope_image(angle_deg=40.0, texture=False)
    mask = sample.labels > 0
    _, surface = top_edge(mask)
    for x in range(200, 400, 25):  # particles flying 12-15 px above the slope
        y0 = int(surface[x]) - 12
        mask[y0 - 3 : y0, x : x + 3] = True
    result = angle_of_repose(mask)
    assert result.aor_deg == pytest.approx(40.0, abs=0.1)
    assert result.fits[0].n_inliers < result.fits[0].n_points


@pytest.mark.parametrize("left, right", [(20.0, 35.0), (30.0, 30.0), (42.0, 25.0)])
def test_heap_flanks_within_half_a_degree(left, right):
    sample = heap_image(left_deg=left, right_deg=right, material="mixture", seed=int(left))
    result = measure_aor(sample.image, kind="heap", background="exact")
    assert abs(result.aor_left_deg - left) < 0.5
    assert abs(result.aor_right_deg - right) < 0.5
    assert result.aor_deg == pytest.approx(0.5 * (result.aor_left_deg + result.aor_right_deg))
    assert [f.descends for f in result.fits] == ["left", "right"]


def test_roi_results_are_in_full_image_coordinates():
    from imaging import Roi

    sample = slope_image(angle_deg=35.0, texture=False)
    whole = angle_of_repose(sample.labels > 0)
    part = measure_aor(sample.image, roi=Roi(50, 0, 600, 400), background="exact")
    line = part.fits[0]
    x = 300.0
    assert line.intercept + line.slope * x == pytest.approx(whole.fits[0].intercept + whole.fits[0].slope * x, abs=0.5)
    assert part.edge_x.min() >= 50


def test_no_material_and_no_edge_are_reported():
    empty = np.zeros((50, 80), bool)
    with pytest.raises(NoMaterialError):
        angle_of_repose(empty)
    flat = empty.copy()
    flat[30:] = True
    with pytest.raises(NoEdgeError, match="flat"):
        angle_of_repose(flat)
    slope = slope_image(angle_deg=30.0, texture=False).labels > 0
    with pytest.raises(NoEdgeError):
        angle_of_repose(slope, kind="heap")


def test_bad_kind_and_band_are_clear_errors():
    mask = slope_image(angle_deg=30.0, texture=False).labels > 0
    with pytest.raises(ValueError, match="unknown kind 'cone'; allowed: ledge, heap"):
        angle_of_repose(mask, kind="cone")
    with pytest.raises(ValueError, match="0 <= lo < hi <= 1"):
        angle_of_repose(mask, band=(0.9, 0.1))
    with pytest.raises(NoEdgeError, match="band"):
        fit_slope(np.arange(20.0), np.arange(20.0), band=(0.0, 0.01))
