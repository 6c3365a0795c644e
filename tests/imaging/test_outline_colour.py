"""The texture outline's boundary decided by colour (background behind against material inside),
on generated photos with exact truth: on a wall as dark as sinter and on a grey board."""

import cv2
import numpy as np
import pytest
from scipy import ndimage

from imaging import measure_rsd
from imaging.synthetic import mixture_image, photo_like
from imaging.texture import boundary_by_colour, floor_material


def _lit_gap_photo(scene, seed):
    # the --lighting row "shadowed gaps, side light + vignetting 0.3" (objects above crest and toe, or beside)
    return photo_like(mixture_image(seed=seed), background=scene, objects=(("crest", "toe"), ("beside",))[seed % 2],
                      blur=1.0, jpeg_quality=75, gaps=True, vignette=0.3, side_light=0.3, seed=seed + 140)


def _step(top_rgb, bottom_rgb, edge_row=20):
    img = np.empty((40, 60, 3), np.float32)
    img[:edge_row], img[edge_row:] = top_rgb, bottom_rgb
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def test_a_blend_is_cut_at_half_way_also_where_the_wall_is_as_dark_as_sinter():
    # neutral sinter (luma 0.24) under a blue-grey wall of luma 0.24: within 0.1 of each other,
    # which the tolerance rule alone cuts whole; a texture mask reaching 5 px above the edge
    wall = (0.20, 0.25, 0.30)
    img = _step(wall, (0.24, 0.24, 0.24))
    mask = np.zeros((40, 60), bool)
    mask[15:] = True
    band, behind = boundary_by_colour(img, np.full_like(img, wall), mask, depth_px=7)
    kept = mask & ~behind
    assert np.all(kept.argmax(axis=0) == 20)  # the first material row is the drawn edge's in every column


def test_a_pixel_that_is_no_blend_of_wall_and_inner_material_is_kept():
    # a dark sinter rim above pellets on a grey board: not between the board's and the pellets' colours
    img = np.full((40, 60, 3), 0.5, np.float32)
    img[18:20] = 0.25
    img[20:] = 0.9
    mask = np.zeros((40, 60), bool)
    mask[15:] = True
    band, behind = boundary_by_colour(img, np.full_like(img, 0.5), mask, depth_px=7)
    assert not behind[18:20].any()
    assert behind[15:18].all()


@pytest.mark.parametrize("scene, seed", [("gradient", 0), ("gradient", 2), ("board", 2)])
def test_texture_outline_lies_on_the_material_edge(scene, seed):
    # the tolerance rule alone left the outline about a pixel outside the material: 1.5-1.7 wall
    # pixels per column counted as material on these photos (now 0.7-0.8)
    photo = _lit_gap_photo(scene, seed)
    mask = floor_material(photo.image)
    truth = ndimage.binary_fill_holes(photo.labels > 0)
    columns = truth.any(axis=0).sum()
    assert (mask & ~truth).sum() / columns < 1.0
    assert (truth & ~mask).sum() / columns < 1.0


@pytest.mark.parametrize("seed", [0, 10])
def test_mixture_on_a_gradient_wall_with_side_light_rsd_within_0_01(seed):
    # these were "ok" 0.013 and 0.012 off (the outline outside the material, sinter cut in the dark corner)
    photo = _lit_gap_photo("gradient", seed)
    result = measure_rsd(photo.image, mm_per_px=1.0)
    assert result.status == "ok", result.reasons
    assert abs(result.rsd_pellet - photo.truth["rsd_pellet"]) < 0.01
    assert abs(result.rsd_sinter - photo.truth["rsd_sinter"]) < 0.01


def test_sinter_as_dark_as_the_wall_is_kept_in_the_material():
    # the wall's darkest corner has the sinter's luma and differs in hue only: with the luma's
    # texture whole sinter particles there fell outside the outline (1.0 truth pixels per column
    # missed, 0.66 with the boundary decided by colour; 0.27 with the colour's texture)
    photo = _lit_gap_photo("gradient", 1)
    mask = floor_material(photo.image)
    truth = ndimage.binary_fill_holes(photo.labels > 0)
    assert (truth & ~mask).sum() / truth.any(axis=0).sum() < 0.45
