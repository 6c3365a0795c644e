"""The fit-scatter gate and the particle size: a pile of coarse particles has a rough edge."""

import numpy as np
import pytest

from imaging import angle_of_repose, measure_aor
from imaging.quality import GRAIN_ROUGHNESS, aor_reasons


def _bumpy_slope(grain_px):
    """A 30 deg slope whose edge is a row of half discs of diameter ``grain_px`` (the top of
    a layer of particles), 300 x 300 px."""
    yy, xx = np.mgrid[:300, :300] + 0.5
    r = 0.5 * grain_px
    base = 60 + np.tan(np.radians(30.0)) * xx
    phase = np.mod(xx, grain_px) - r
    bump = np.sqrt(np.clip(r * r - phase * phase, 0.0, None))
    return yy > base - bump + r


def test_a_rough_granular_edge_is_suspect_unless_the_grain_size_allows_it():
    mask = _bumpy_slope(48.0)
    res = angle_of_repose(mask)
    assert abs(res.aor_deg - 30.0) < 1.0
    assert res.residual_px > 3.0  # rougher than the fixed limit
    assert any("scatters" in r for r in aor_reasons(res, mask))
    assert not any("scatters" in r for r in aor_reasons(res, mask, grain_px=48.0))
    assert res.residual_px < GRAIN_ROUGHNESS * 48.0


def test_grain_mm_needs_a_scale():
    image = np.zeros((50, 50, 3), np.uint8)
    with pytest.raises(ValueError, match="grain_mm"):
        measure_aor(image, grain_mm=10.0, background="exact")
