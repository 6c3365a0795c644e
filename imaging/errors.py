"""Exceptions raised by the measuring functions.

Every exception is a :class:`ValueError` subclass, so that callers that only
care about "this image could not be measured" can catch one type; the CLI
turns each into a status code in the result tables (see :attr:`status`).
"""


class ImagingError(ValueError):
    """Base class of the measurement failures; ``status`` names the failure."""

    status = "error"


class ImageReadError(ImagingError):
    """The file could not be decoded as an image."""

    status = "unreadable"


class NoMaterialError(ImagingError):
    """Segmentation found no material (or too little) in the region of interest."""

    status = "no_material"


class NoEdgeError(ImagingError):
    """No usable top edge or slope could be found in the material mask."""

    status = "no_edge"


class NoTilesError(ImagingError):
    """No tile passed the occupancy threshold, so no mixing index exists."""

    status = "no_tiles"


class NoMixtureError(ImagingError):
    """The material does not hold two distinguishable components (pellets and sinter)."""

    status = "no_mixture"
