"""Reading, writing and normalising images.

This is the only module that talks to OpenCV's codecs, and the only place where
OpenCV's BGR channel order is converted: everything it returns is RGB.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from imaging.errors import ImageReadError

#: File suffixes (lower case) treated as images when listing a folder.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")

_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}


def read_image(path):
    """Read a PNG, JPEG or TIFF file as an RGB array.

    Parameters
    ----------
    path : str or pathlib.Path
        Image file. Grey images are expanded to three equal channels; an alpha
        channel is dropped.

    Returns
    -------
    image : ndarray, shape (H, W, 3), dtype uint8 or uint16
        RGB image, row 0 at the top.

    Raises
    ------
    ImageReadError
        If the file does not exist, cannot be decoded, or has a pixel type
        other than 8 or 16 bit unsigned.

    Examples
    --------
    >>> import tempfile, pathlib, numpy as np
    >>> from imaging import read_image, write_image
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "red.png"
    >>> write_image(path, np.full((2, 3, 3), (255, 0, 0), np.uint8))
    >>> read_image(path)[0, 0].tolist()
    [255, 0, 0]
    """
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise ImageReadError(f"cannot read {path}: {exc.strerror or exc}") from exc
    raw = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if raw is None:
        raise ImageReadError(f"cannot decode {path} as an image")
    if raw.dtype not in _SCALE:
        raise ImageReadError(
            f"{path} has pixel type {raw.dtype}; only 8 and 16 bit unsigned images are supported"
        )
    if raw.ndim == 2:
        return np.repeat(raw[:, :, None], 3, axis=2)
    if raw.shape[2] == 4:
        return cv2.cvtColor(raw, cv2.COLOR_BGRA2RGB)
    if raw.shape[2] == 3:
        return cv2.cvtColor(raw, cv2.COLOR_BGR2RGB)
    raise ImageReadError(f"{path} has {raw.shape[2]} channels; expected 1, 3 or 4")


def write_image(path, image, *, jpeg_quality=95):
    """Write an RGB array (uint8 or uint16) to a file whose suffix picks the format.

    Parameters
    ----------
    path : str or pathlib.Path
        Destination; ``.png``, ``.jpg``/``.jpeg`` or ``.tif``/``.tiff``.
    image : ndarray, shape (H, W, 3) or (H, W)
        RGB or grey image, uint8 or uint16 (JPEG needs uint8). Boolean masks are
        written as 0/255.
    jpeg_quality : int, optional
        JPEG quality 1-100.
    """
    path = Path(path)
    image = np.asarray(image)
    if image.dtype == bool:
        image = image.astype(np.uint8) * 255
    if image.dtype not in _SCALE:
        raise ValueError(f"write_image needs uint8 or uint16 pixels, got {image.dtype}")
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise ValueError(f"unknown image suffix {path.suffix!r}; allowed: {', '.join(IMAGE_SUFFIXES)}")
    out = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if path.suffix.lower() in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(path.suffix, out, params)
    if not ok:
        raise ValueError(f"OpenCV could not encode {image.dtype} image as {path.suffix}")
    buf.tofile(path)


def as_float(image):
    """Return an RGB image as float32 in [0, 1], the working type of every measurement.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        uint8, uint16 or float (already in [0, 1]; values outside are clipped).

    Returns
    -------
    ndarray, shape (H, W, 3), float32

    Examples
    --------
    >>> import numpy as np
    >>> from imaging import as_float
    >>> [round(float(v), 3) for v in as_float(np.array([[[0, 128, 255]]], np.uint8))[0, 0]]
    [0.0, 0.502, 1.0]
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an RGB image of shape (H, W, 3), got shape {image.shape}")
    if image.dtype in _SCALE:
        return image.astype(np.float32) / np.float32(_SCALE[image.dtype])
    if np.issubdtype(image.dtype, np.floating):
        return np.clip(image, 0.0, 1.0).astype(np.float32)
    raise ValueError(f"unsupported pixel type {image.dtype}; allowed: uint8, uint16, float in [0, 1]")


def to_uint8(image):
    """Convert an RGB image of any supported type to uint8 (for drawing and GrabCut)."""
    return np.round(as_float(image) * 255.0).astype(np.uint8)


def list_images(folder):
    """List the image files of a folder (not recursive), sorted by name.

    Parameters
    ----------
    folder : str or pathlib.Path

    Returns
    -------
    list of pathlib.Path
        Files whose suffix is in :data:`IMAGE_SUFFIXES`, case-insensitive.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder} is not a folder")
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
