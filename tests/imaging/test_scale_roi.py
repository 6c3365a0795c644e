import numpy as np
import pytest

from imaging import Roi, mm_per_px_from_points, parse_roi
from imaging.roi import crop
from imaging.scale import check_mm_per_px


def test_scale_from_two_points():
    assert mm_per_px_from_points((0, 0), (300, 400), 250.0) == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [0, -1, "abc", float("nan"), float("inf")])
def test_non_positive_scale_is_rejected_with_its_value(bad):
    with pytest.raises(ValueError, match="mm_per_px"):
        check_mm_per_px(bad)


def test_coincident_scale_points_are_rejected():
    with pytest.raises(ValueError, match="coincide"):
        mm_per_px_from_points((5, 5), (5, 5), 100)


def test_roi_from_mm_and_text():
    assert parse_roi("10, 20, 110, 70") == Roi(10, 20, 110, 70)
    assert parse_roi("5,10,55,35", mm_per_px=0.5) == Roi(10, 20, 110, 70)


@pytest.mark.parametrize("text, message", [
    ("1,2,3", "four numbers"),
    ("a,b,c,d", "four numbers"),
    ("10,10,5,20", "empty"),
    ("-1,0,5,5", "negative"),
    ("0.5,0,5,5", "integers"),
])
def test_bad_roi_text_is_rejected(text, message):
    with pytest.raises(ValueError, match=message):
        parse_roi(text)


def test_crop_checks_the_image_size():
    img = np.arange(6 * 8 * 3).reshape(6, 8, 3)
    np.testing.assert_array_equal(crop(img, Roi(2, 1, 5, 4)), img[1:4, 2:5])
    with pytest.raises(ValueError, match="beyond the 8 x 6 px image"):
        crop(img, Roi(0, 0, 9, 6))
