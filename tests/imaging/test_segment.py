import numpy as np
import pytest

from imaging import BACKGROUND, PELLET, SINTER, segment_material, segment_mixture
from imaging.synthetic import mixture_image


@pytest.fixture(scope="module")
def mixture():
    return mixture_image(seed=3)


def test_screenshot_mixture_labels_are_exact(mixture):
    np.testing.assert_array_equal(segment_mixture(mixture.image), mixture.labels)


def test_16_bit_screenshot_gives_the_same_labels(mixture):
    np.testing.assert_array_equal(segment_mixture(mixture.image.astype(np.uint16) * 257), mixture.labels)


def test_material_mask_removes_specks_and_can_fill_holes():
    img = np.zeros((60, 60, 3), np.uint8)
    img[:] = (0, 255, 0)
    img[30:] = 255
    img[5:7, 5:7] = 80  # a 4 px speck
    img[40:42, 40:42] = (0, 255, 0)  # a 4 px hole
    mask = segment_material(img, min_size=10, hole_size=10)
    assert mask.sum() == 30 * 60
    assert segment_material(img, min_size=0, hole_size=0).sum() == 30 * 60 + 4 - 4


def test_threshold_overrides_are_used_and_checked():
    img = np.zeros((10, 30, 3), np.uint8)
    img[:] = (0, 255, 0)
    img[:, 10:20] = 200
    img[:, 20:] = 120
    labels = segment_mixture(img, threshold=0.3)
    assert (labels[:, 20:] == PELLET).all() and (labels[:, :10] == BACKGROUND).all()
    labels = segment_mixture(img, threshold=0.6)
    assert (labels[:, 20:] == SINTER).all()
    with pytest.raises(ValueError, match=r"must lie in \(0, 1\)"):
        segment_mixture(img, threshold=1.5)
    with pytest.raises(ValueError, match=r"must lie in \(0, 1\)"):
        segment_material(img, threshold=0)


def test_uneven_lighting_is_followed_by_the_threshold_map(mixture):
    ramp = np.linspace(0.55, 1.0, mixture.image.shape[1])[None, :, None]
    dim = np.where(mixture.labels[..., None] > 0, mixture.image * ramp, mixture.image).astype(np.uint8)
    error = np.mean(segment_mixture(dim) != mixture.labels)
    assert error < 1e-3
