import math

import numpy as np
import pytest
from scipy import stats

from imaging import NoTilesError, lacey_index, measure_rsd, mixing_indices, relative_std, summarize, tile_fractions
from imaging.synthetic import mixture_image, tile_truth


def test_tile_counts_and_occupancy_by_hand():
    labels = np.zeros((200, 300), np.uint8)
    labels[:100, :100] = 1  # full pellet tile
    labels[:100, 100:150] = 2  # half-full sinter tile
    labels[100:110, 200:300] = 1  # 10% occupied: dropped
    t = tile_fractions(labels, mm_per_px=0.5, tile_mm=50)
    assert t.pellet.tolist() == [[10000, 0, 0], [0, 0, 1000]]
    assert t.sinter.tolist() == [[0, 5000, 0], [0, 0, 0]]
    assert t.tiles_kept == 2 and t.tiles_dropped == 4
    np.testing.assert_allclose(t.occupancy, [[1, 0.5, 0], [0, 0, 0.1]])


def test_grid_origin_and_incomplete_tiles():
    labels = np.ones((250, 250), np.uint8)
    t = tile_fractions(labels, mm_per_px=1.0, tile_mm=100, origin_mm=(30, 60))
    assert t.x_edges.tolist() == [30, 130, 230]
    assert t.y_edges.tolist() == [60, 160]
    assert (t.tile_pixels == 10000).all()


def test_fractional_tile_size_assigns_pixels_by_centre():
    labels = np.ones((10, 10), np.uint8)
    t = tile_fractions(labels, mm_per_px=1.0, tile_mm=2.5)
    assert t.x_edges.tolist() == [0, 2, 5, 7, 10]  # grid lines at 2.5 and 7.5: centres 2.5, 7.5 go right
    assert t.pellet.sum() == 100


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_screenshot_rsd_equals_the_drawn_truth(seed):
    sample = mixture_image(seed=seed)
    result = measure_rsd(sample.image, mm_per_px=1.0, background="exact")
    assert result.rsd_pellet == pytest.approx(sample.truth["rsd_pellet"], abs=1e-12)
    assert result.rsd_sinter == pytest.approx(sample.truth["rsd_sinter"], abs=1e-12)
    assert (result.tiles_kept, result.tiles_dropped) == (sample.truth["tiles_kept"], sample.truth["tiles_dropped"])
    np.testing.assert_array_equal(result.tiles.pellet, sample.truth["pellet_px"])


def test_ddof_zero_matches_population_truth():
    sample = mixture_image(seed=4)
    result = measure_rsd(sample.image, mm_per_px=1.0, ddof=0)
    assert result.rsd_pellet == pytest.approx(sample.truth["rsd_pellet_ddof0"], abs=1e-12)
    assert result.ddof == 0


def test_other_scale_and_occupancy_threshold():
    sample = mixture_image(seed=5, mm_per_px=2.0, tile_mm=100.0, min_occupancy=0.5)
    result = measure_rsd(sample.image, mm_per_px=2.0, tile_mm=100.0, min_occupancy=0.5)
    assert result.rsd_pellet == pytest.approx(sample.truth["rsd_pellet"], abs=1e-12)
    assert result.tiles_kept == sample.truth["tiles_kept"]


def test_tile_truth_of_a_designed_image():
    labels = np.zeros((100, 300), np.uint8)
    for c, pellets in enumerate((20, 50, 80)):  # C_pellet = 0.2, 0.5, 0.8 by design
        labels[:, c * 100 : c * 100 + pellets] = 1
        labels[:, c * 100 + pellets : (c + 1) * 100] = 2
    expected = np.std([0.2, 0.5, 0.8], ddof=1) / 0.5
    assert tile_truth(labels, tile_px=100)["rsd_pellet"] == pytest.approx(expected)
    result = mixing_indices(tile_fractions(labels, mm_per_px=1.0, tile_mm=100))
    assert result.rsd_pellet == pytest.approx(expected)
    assert result.rsd_sinter == pytest.approx(np.std([0.8, 0.5, 0.2], ddof=1) / 0.5)
    assert result.lacey == pytest.approx((0.25 - 0.09) / 0.25)


def test_lacey_index_limits():
    assert lacey_index([0.5, 0.5, 0.5]) == pytest.approx(1.0)
    assert lacey_index([0.0, 1.0, 0.0, 1.0], ddof=0) == pytest.approx(0.0)
    # with n particles per tile the random-mixture variance p(1-p)/n is the reference
    assert lacey_index([0.4, 0.6], ddof=0, particles_per_tile=25) == pytest.approx((0.25 - 0.01) / (0.25 - 0.01))


def test_relative_std_needs_enough_values():
    assert math.isnan(relative_std([0.3]))
    assert relative_std([0.3], ddof=0) == 0.0


def test_no_kept_tile_is_an_error():
    labels = np.zeros((100, 100), np.uint8)
    labels[:5] = 1
    with pytest.raises(NoTilesError, match="occupancy 0.2"):
        mixing_indices(tile_fractions(labels, mm_per_px=1.0))


def test_bad_tile_options_are_clear_errors():
    labels = np.zeros((100, 100), np.uint8)
    with pytest.raises(ValueError, match="tile_mm"):
        tile_fractions(labels, mm_per_px=1.0, tile_mm=0)
    with pytest.raises(ValueError, match="min_occupancy"):
        tile_fractions(labels, mm_per_px=1.0, min_occupancy=1.5)
    with pytest.raises(ValueError, match="mm_per_px"):
        tile_fractions(labels, mm_per_px=-2)


def test_summary_uses_student_t():
    values = [40.1, 41.3, 39.8, 40.9, 40.4]
    s = summarize(values + [float("nan")])
    assert s["n"] == 5
    assert s["mean"] == pytest.approx(np.mean(values))
    assert s["std"] == pytest.approx(np.std(values, ddof=1))
    assert s["ci95_half_width"] == pytest.approx(2.776445 * np.std(values, ddof=1) / math.sqrt(5), rel=1e-6)
    assert stats.t.ppf(0.975, 4) == pytest.approx(2.776445, rel=1e-6)
    assert summarize([1.0])["std"] is None
