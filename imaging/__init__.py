"""segcal imaging: the measuring instrument of the calibration.

One pipeline measures lab photos and rendered DEM screenshots alike:
region of interest -> background replaced by pure green -> segmentation (material;
pellet / sinter / background) -> top edge and robust line fit (angle of repose), or
tiles (RSD of pellets and sinter, Lacey index) -> quality gates (``status`` "ok" or
"suspect" with reasons).

Conventions (they hold in every module):

- Images are numpy arrays of shape (H, W, 3) in **RGB** order, dtype uint8, uint16 or
  float in [0, 1]. OpenCV's BGR is converted once, in :mod:`imaging.io`. Internally all
  measurements work on float32 RGB in [0, 1] (:func:`as_float`), so 8 and 16 bit images
  are treated alike.
- Pixel coordinates: x is the column (to the right), y the row (down), row 0 at the top;
  a pixel (row i, column j) covers ``[j, j+1) x [i, i+1)`` with centre ``(j + 0.5, i + 0.5)``.
  Masks and label images are (H, W).
- Physical lengths are mm; the scale is ``mm_per_px`` (the same in x and y).
- Angles are degrees from horizontal, positive; a fit also records which side the
  surface descends towards.
- Labels: 0 background, 1 pellet (painted white), 2 sinter (dark).
- Functions take the image first and options keyword-only; bad options raise
  ``ValueError`` naming the value and what is allowed; images that cannot be measured
  raise subclasses of :class:`ImagingError` (``NoMaterialError``, ``NoEdgeError``, ...).
"""

from imaging.background import background_mask, replace_background
from imaging.edge import AorResult, LineFit, angle_of_repose, fit_slope, top_edge
from imaging.errors import ImageReadError, ImagingError, NoEdgeError, NoMaterialError, NoMixtureError, NoTilesError
from imaging.io import as_float, list_images, read_image, write_image
from imaging.measure import measure_aor, measure_rsd, prepare, segment_image
from imaging.mixing import RsdResult, lacey_index, mixing_indices, relative_std
from imaging.reproduce import reproduce_command
from imaging.resolution import WORKING_MAX_PIXELS, working_shape
from imaging.roi import Roi, parse_roi
from imaging.scale import mm_per_px_from_points
from imaging.segment import BACKGROUND, PELLET, SINTER, segment_material, segment_mixture
from imaging.stats import summarize
from imaging.tiles import TileFractions, tile_fractions

__all__ = [
    "AorResult", "BACKGROUND", "ImageReadError", "ImagingError", "LineFit", "NoEdgeError",
    "NoMaterialError", "NoMixtureError", "NoTilesError", "PELLET", "Roi", "RsdResult", "SINTER", "TileFractions",
    "angle_of_repose", "as_float", "background_mask", "fit_slope", "lacey_index", "list_images",
    "measure_aor", "measure_rsd", "mixing_indices", "mm_per_px_from_points", "parse_roi", "prepare",
    "read_image", "relative_std", "reproduce_command", "WORKING_MAX_PIXELS", "working_shape", "replace_background", "segment_image", "segment_material",
    "segment_mixture", "summarize", "tile_fractions", "top_edge", "write_image",
]
