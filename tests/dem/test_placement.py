"""Tests for dem.placement: lattices and random sequential addition in box / cylinder."""

import doctest
import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

import dem.placement
from dem.placement import lattice_in_box, lattice_positions, random_in_box, random_in_cylinder


def _max_overlap(pos, radii):
    """Largest pairwise overlap (r_i + r_j - distance) by brute force with a KD-tree."""
    tree = cKDTree(pos)
    pairs = tree.query_pairs(2.0 * radii.max(), output_type="ndarray")
    if len(pairs) == 0:
        return -np.inf
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    return float(np.max(radii[pairs[:, 0]] + radii[pairs[:, 1]] - d))


def _polydisperse(n, seed=0):
    return np.random.default_rng(seed).uniform(0.5e-3, 1.5e-3, size=n)


# ------------------------------------------------------------------------ lattices


def test_lattice_positions_counts_spacing_order():
    p = lattice_positions((3, 2, 4), 0.01, origin=(1.0, 2.0, 3.0))
    assert p.shape == (24, 3)
    assert np.allclose(p[0], [1.005, 2.005, 3.005])
    # x fastest, then y, then z.
    assert np.allclose(p[1] - p[0], [0.01, 0, 0])
    assert np.allclose(p[3] - p[0], [0, 0.01, 0])
    assert np.allclose(p[6] - p[0], [0, 0, 0.01])
    for axis, n in enumerate((3, 2, 4)):
        vals = np.unique(np.round(p[:, axis], 12))
        assert len(vals) == n
        assert np.allclose(np.diff(vals), 0.01)
    q = lattice_positions(2, (0.1, 0.2, 0.3))
    assert q.shape == (8, 3)
    assert np.allclose(q[-1], [0.15, 0.3, 0.45])


def test_lattice_in_box_counts_and_centering():
    p = lattice_in_box((0, 0, 0), (0.1, 0.055, 0.02), 0.01)
    assert p.shape == (10 * 5 * 2, 3)
    assert np.allclose(p.min(axis=0), [0.005, 0.0075, 0.005])
    assert np.allclose(p.max(axis=0), [0.095, 0.0475, 0.015])
    d, _ = cKDTree(p).query(p, k=2)
    assert np.allclose(d[:, 1], 0.01)
    # Exact multiple: no rounding loss.
    assert lattice_in_box((0, 0, 0), (0.3, 0.3, 0.3), 0.1).shape == (27, 3)


@pytest.mark.parametrize(
    "call, fragment",
    [
        (lambda: lattice_positions((2, 0, 1), 1.0), "n_per_axis must be"),
        (lambda: lattice_positions(2.5, 1.0), "n_per_axis must be"),
        (lambda: lattice_positions(2, -1.0), "spacing must be"),
        (lambda: lattice_positions(2, 1.0, origin=(0, 0)), "origin.* 3 are required"),
        (lambda: lattice_in_box((0, 0, 0), (1, 1, 0), 0.1), "hi must be > lo"),
        (lambda: lattice_in_box((0, 0, 0), (1, 1, 1), 2.0), "larger than the box extent"),
    ],
)
def test_lattice_errors(call, fragment):
    with pytest.raises(ValueError, match=fragment):
        call()


# ------------------------------------------------------------------------ random box


def test_random_in_box_no_overlap_inside_reproducible():
    radii = _polydisperse(2000)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([0.03, 0.03, 0.06])
    t0 = time.perf_counter()
    p = random_in_box(radii, lo, hi, rng=np.random.default_rng(42), wall_gap=1e-4)
    elapsed = time.perf_counter() - t0
    assert p.shape == (2000, 3)
    assert _max_overlap(p, radii) <= 1e-15
    assert np.all(p - radii[:, None] >= lo + 1e-4 - 1e-15)
    assert np.all(p + radii[:, None] <= hi - 1e-4 + 1e-15)
    q = random_in_box(radii, lo, hi, rng=np.random.default_rng(42), wall_gap=1e-4)
    assert np.array_equal(p, q)
    r = random_in_box(radii, lo, hi, rng=np.random.default_rng(43), wall_gap=1e-4)
    assert not np.array_equal(p, r)
    assert elapsed < 10.0


def test_random_in_box_order_preserved():
    radii = _polydisperse(300, seed=5)
    lo, hi = (0, 0, 0), (0.02, 0.02, 0.03)
    p = random_in_box(radii, lo, hi, rng=7)
    perm = np.random.default_rng(1).permutation(300)
    q = random_in_box(radii[perm], lo, hi, rng=7)
    # Placement is by decreasing radius, so the same seed gives the same spheres;
    # only the output order follows the input order.
    assert np.array_equal(q, p[perm])
    # Row k holds sphere k: each fits with its own radius.
    assert np.all(p - radii[:, None] >= 0) and np.all(p + radii[:, None] <= hi)


def test_random_in_box_dense_monodisperse():
    radii = np.full(900, 1e-3)
    lo, hi = (0, 0, 0), (0.025, 0.025, 0.025)  # packing fraction 0.24 (RSA with walls jams near 0.28 here)
    p = random_in_box(radii, lo, hi, rng=3)
    assert _max_overlap(p, radii) <= 1e-15


def test_random_in_box_too_small_region():
    with pytest.raises(ValueError, match=r"placed 0 of 100 spheres.*does not fit"):
        random_in_box(np.ones(100), (0, 0, 0), (1, 1, 1), rng=0)
    with pytest.raises(ValueError) as info:
        random_in_box(np.full(100, 0.2), (0, 0, 0), (1, 1, 1), rng=0)
    msg = str(info.value)
    assert "placed" in msg and "of 100 spheres" in msg
    assert "packing fraction 0." in msg
    assert "taller region" in msg


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(radii=[[1e-3]]), "radii must be a 1-D array"),
        (dict(radii=[1e-3, -1e-3]), "radii must all be finite and > 0"),
        (dict(lo=(0, 0)), "lo.* 3 are required"),
        (dict(hi=(1, 1, -1)), "hi must be > lo"),
        (dict(rng=None), "rng must be a numpy.random.Generator or an integer seed"),
        (dict(max_attempts_per_particle=0), "max_attempts_per_particle must be an integer >= 1"),
        (dict(wall_gap=-1.0), "wall_gap = .*(must be >= 0|not finite)"),
    ],
)
def test_random_in_box_invalid(kwargs, fragment):
    args = dict(radii=[1e-3, 1e-3], lo=(0, 0, 0), hi=(0.01, 0.01, 0.01), rng=0)
    args.update(kwargs)
    radii, lo, hi = args.pop("radii"), args.pop("lo"), args.pop("hi")
    with pytest.raises(ValueError, match=fragment):
        random_in_box(radii, lo, hi, **args)


def test_random_in_box_empty():
    assert random_in_box([], (0, 0, 0), (1, 1, 1), rng=0).shape == (0, 3)


# ------------------------------------------------------------------------ random cylinder


def test_random_in_cylinder_no_overlap_inside_reproducible():
    radii = _polydisperse(1500, seed=2)
    center, big_r, z0, z1, gap = (0.1, -0.2), 0.02, 0.5, 0.56, 2e-4
    p = random_in_cylinder(radii, center, big_r, z0, z1, rng=np.random.default_rng(9), wall_gap=gap)
    assert p.shape == (1500, 3)
    assert _max_overlap(p, radii) <= 1e-15
    rho = np.hypot(p[:, 0] - center[0], p[:, 1] - center[1])
    assert np.all(rho + radii <= big_r - gap + 1e-12)
    assert np.all(p[:, 2] - radii >= z0 + gap - 1e-12)
    assert np.all(p[:, 2] + radii <= z1 - gap + 1e-12)
    q = random_in_cylinder(radii, center, big_r, z0, z1, rng=np.random.default_rng(9), wall_gap=gap)
    assert np.array_equal(p, q)
    # Uniform over the disc: mean radial position of a uniform disc is 2/3 of its radius.
    small = radii < 0.6e-3
    assert abs(np.mean(rho[small]) / (big_r - 1.5e-3) - 2 / 3) < 0.1


def test_random_in_cylinder_order_preserved():
    radii = _polydisperse(200, seed=8)
    p = random_in_cylinder(radii, (0, 0), 0.015, 0.0, 0.03, rng=4)
    perm = np.arange(200)[::-1]
    q = random_in_cylinder(radii[perm], (0, 0), 0.015, 0.0, 0.03, rng=4)
    assert np.array_equal(q, p[perm])


def test_random_in_cylinder_too_small_region():
    with pytest.raises(ValueError, match=r"placed 0 of 10 spheres.*does not fit"):
        random_in_cylinder(np.ones(10), (0, 0), 0.5, 0.0, 10.0, rng=0)
    with pytest.raises(ValueError) as info:
        random_in_cylinder(np.full(100, 0.2), (0, 0), 0.6, 0.0, 1.0, rng=0)
    msg = str(info.value)
    assert "of 100 spheres" in msg and "packing fraction" in msg and "larger z_hi" in msg


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(center_xy=(0, 0, 0)), "center_xy must be 2 finite numbers"),
        (dict(radius=0.0), "radius = 0 is not allowed; it must be > 0"),
        (dict(z_hi=-1.0), "z_hi must be > z_lo"),
        (dict(wall_gap=float("nan")), "wall_gap = .*(must be >= 0|not finite)"),
    ],
)
def test_random_in_cylinder_invalid(kwargs, fragment):
    args = dict(center_xy=(0, 0), radius=0.01, z_lo=0.0, z_hi=0.01, rng=0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=fragment):
        random_in_cylinder(
            [1e-3], args.pop("center_xy"), args.pop("radius"), args.pop("z_lo"), args.pop("z_hi"), **args
        )


def test_docstring_examples():
    result = doctest.testmod(dem.placement)
    assert result.attempted > 0 and result.failed == 0
