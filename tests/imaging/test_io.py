import numpy as np
import pytest

from imaging import ImageReadError, as_float, list_images, read_image, write_image


def _colours():
    img = np.zeros((4, 5, 3), np.uint8)
    img[0] = (255, 0, 0)
    img[1] = (0, 255, 0)
    img[2] = (0, 0, 255)
    img[3] = (80, 80, 80)
    return img


@pytest.mark.parametrize("suffix", [".png", ".tif", ".tiff"])
def test_round_trip_keeps_rgb_order_8_bit(tmp_path, suffix):
    img = _colours()
    write_image(tmp_path / f"a{suffix}", img)
    out = read_image(tmp_path / f"a{suffix}")
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, img)


@pytest.mark.parametrize("suffix", [".png", ".tif"])
def test_round_trip_16_bit(tmp_path, suffix):
    img = _colours().astype(np.uint16) * 257
    img[3] = (1000, 2000, 3000)
    write_image(tmp_path / f"a{suffix}", img)
    out = read_image(tmp_path / f"a{suffix}")
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, img)


def test_jpeg_is_read_as_rgb(tmp_path):
    img = np.zeros((16, 16, 3), np.uint8)
    img[:] = (220, 30, 30)
    write_image(tmp_path / "red.jpg", img, jpeg_quality=95)
    out = read_image(tmp_path / "red.jpg").astype(int)
    assert np.abs(out - img).max() <= 4


def test_grey_image_expands_to_three_channels(tmp_path):
    write_image(tmp_path / "g.png", np.full((3, 3), 77, np.uint8))
    out = read_image(tmp_path / "g.png")
    assert out.shape == (3, 3, 3) and (out == 77).all()


def test_as_float_treats_8_and_16_bit_alike():
    img8 = _colours()
    np.testing.assert_allclose(as_float(img8), as_float(img8.astype(np.uint16) * 257), atol=1e-7)
    assert as_float(img8)[0, 0].tolist() == [1.0, 0.0, 0.0]


def test_as_float_rejects_wrong_shape():
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        as_float(np.zeros((4, 4)))


def test_unreadable_file_raises_image_read_error(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"not an image")
    with pytest.raises(ImageReadError, match="cannot decode"):
        read_image(tmp_path / "bad.png")
    with pytest.raises(ImageReadError):
        read_image(tmp_path / "missing.png")


def test_list_images_filters_and_sorts(tmp_path):
    for name in ("b.PNG", "a.jpg", "c.tiff", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub").mkdir()
    assert [p.name for p in list_images(tmp_path)] == ["a.jpg", "b.PNG", "c.tiff"]
