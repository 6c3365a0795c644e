import numpy as np
import pytest

from imaging import background_mask, replace_background
from imaging.synthetic import photo_like, slope_image


@pytest.fixture(scope="module")
def slope():
    return slope_image(angle_deg=35.0, material="mixture", seed=4)


def test_exact_background_of_a_screenshot_is_the_drawn_background(slope):
    np.testing.assert_array_equal(background_mask(slope.image, method="exact"), slope.labels == 0)


def test_replace_background_keeps_material_and_dtype_16_bit(slope):
    img16 = slope.image.astype(np.uint16) * 257
    img16[slope.labels == 0] = (1000, 60000, 2000)  # a green screen, not pure green
    out = replace_background(img16, method="key")
    assert out.dtype == np.uint16
    assert (out[slope.labels == 0] == (0, 65535, 0)).all()
    np.testing.assert_array_equal(out[slope.labels > 0], img16[slope.labels > 0])


def test_key_separates_an_unevenly_lit_green_screen(slope):
    photo = photo_like(slope, background="green", seed=1)
    screen = (38, 191, 64)  # the generator's green screen
    error = np.mean(background_mask(photo.image, method="key", key_colour=screen) != (slope.labels == 0))
    assert error < 0.005
    error = np.mean(background_mask(photo.image, method="auto") != (slope.labels == 0))
    assert error < 0.005


def test_plate_separates_a_cluttered_background(slope):
    photo = photo_like(slope, background="clutter", seed=2)
    error = np.mean(background_mask(photo.image, method="plate", plate=photo.plate) != (slope.labels == 0))
    assert error < 0.01


def test_auto_picks_plate_key_or_texture(slope):
    from imaging.background import choose_method

    photo = photo_like(slope, background="clutter", seed=3)
    assert choose_method(photo.image, plate=photo.plate) == "plate"
    assert choose_method(slope.image) == "key"
    assert choose_method(photo.image) == "texture"


def test_grabcut_finds_most_of_a_heap_without_plate():
    from imaging.synthetic import heap_image

    heap = heap_image(left_deg=30.0, right_deg=26.0, material="mixture", seed=1)
    photo = photo_like(heap, background="clutter", seed=31)
    error = np.mean(background_mask(photo.image, method="grabcut") != (heap.labels == 0))
    assert error < 0.02


def test_unknown_method_and_missing_plate_are_clear_errors(slope):
    with pytest.raises(ValueError, match="unknown background method 'magic'; allowed: auto"):
        background_mask(slope.image, method="magic")
    with pytest.raises(ValueError, match="needs a plate"):
        background_mask(slope.image, method="plate")
    with pytest.raises(ValueError, match="plate shape"):
        background_mask(slope.image, method="plate", plate=slope.image[:10])
