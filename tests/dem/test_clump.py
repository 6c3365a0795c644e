"""Tests for dem.clump: union-of-spheres mass properties against independent references."""

import doctest
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.stats import qmc

import dem.clump
from dem.clump import (
    ClumpMassProperties,
    clump_mass_properties,
    scaled_clump,
    sinter_template,
    union_volume,
)

REL = 1e-3


def _axis_union_reference(z_centres, radii, rho):
    """Exact (quad) mass, com_z, axial and transverse moments of spheres on the z axis.

    The cross-section of the union at height z is a disc of radius
    a(z) = max_k sqrt(r_k^2 - (z - z_k)^2); the axial moment is int rho pi a^4 / 2 dz and
    the transverse moment about the com is int rho pi (a^4 / 4 + a^2 (z - z_c)^2) dz.
    """
    z_centres = np.asarray(z_centres, float)
    radii = np.asarray(radii, float)

    def a2(z):
        return max(max(r * r - (z - zk) ** 2, 0.0) for zk, r in zip(z_centres, radii))

    lo = float(np.min(z_centres - radii))
    hi = float(np.max(z_centres + radii))
    # Break points: sphere ends and pairwise crossings of the a^2(z) parabolas.
    pts = list(z_centres - radii) + list(z_centres + radii)
    for i in range(len(radii)):
        for j in range(i + 1, len(radii)):
            zi, zj, ri, rj = z_centres[i], z_centres[j], radii[i], radii[j]
            if zi != zj:
                pts.append((ri**2 - rj**2 + zj**2 - zi**2) / (2 * (zj - zi)))
    pts = sorted(p for p in pts if lo < p < hi)
    edges = [lo] + pts + [hi]

    def integrate(f):
        # a^2(z) is a polynomial on each piece, so adaptive Gauss-Kronrod is exact there.
        return sum(
            quad(f, e0, e1, epsabs=1e-14, epsrel=1e-12, limit=200)[0]
            for e0, e1 in zip(edges[:-1], edges[1:])
        )

    m = integrate(lambda z: rho * math.pi * a2(z))
    zc = integrate(lambda z: rho * math.pi * a2(z) * z) / m
    i_ax = integrate(lambda z: rho * math.pi * a2(z) ** 2 / 2)
    i_tr = integrate(lambda z: rho * math.pi * (a2(z) ** 2 / 4 + a2(z) * (z - zc) ** 2))
    return m, zc, i_ax, i_tr


def _rel(a, b):
    return abs(a - b) / abs(b)


@pytest.mark.parametrize("d", [0.3, 1.0, 1.7])
@pytest.mark.parametrize("direction", ["z", "diag"])
def test_two_equal_spheres_against_closed_form_and_quad(d, direction):
    r, rho = 1.0, 2500.0
    axis = np.array([0.0, 0.0, 1.0] if direction == "z" else [1.0, 2.0, -1.0])
    axis /= np.linalg.norm(axis)
    c0 = np.array([0.1, -0.2, 0.3])
    off = np.stack([c0 - 0.5 * d * axis, c0 + 0.5 * d * axis])
    p = clump_mass_properties(off, [r, r], rho)

    lens = math.pi * (4 * r + d) * (2 * r - d) ** 2 / 12
    v_exact = 2 * 4 / 3 * math.pi * r**3 - lens
    m, zc, i_ax, i_tr = _axis_union_reference([-0.5 * d, 0.5 * d], [r, r], rho)
    assert _rel(m, rho * v_exact) < 1e-9  # the two references agree
    assert _rel(p.volume, v_exact) < REL
    assert _rel(p.mass, rho * v_exact) < REL
    assert np.linalg.norm(p.com - c0) < REL * r
    # Prolate: the smallest moment is about the axis through both centres.
    assert _rel(p.inertia_principal[0], i_ax) < REL
    assert _rel(p.inertia_principal[1], i_tr) < REL
    assert _rel(p.inertia_principal[2], i_tr) < REL
    assert abs(abs(p.rotation[:, 0] @ axis) - 1.0) < 1e-6


def test_two_unequal_spheres_against_quad():
    radii = [1.0, 0.6]
    zs = [0.0, 0.9]
    rho = 1000.0
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    off = np.array(zs)[:, None] * axis[None, :]
    p = clump_mass_properties(off, radii, rho)
    m, zc, i_ax, i_tr = _axis_union_reference(zs, radii, rho)
    assert _rel(p.mass, m) < REL
    assert np.linalg.norm(p.com - zc * axis) < REL * 1.0
    assert _rel(p.inertia_principal[0], i_ax) < REL
    assert _rel(p.inertia_principal[1], i_tr) < REL
    assert _rel(p.inertia_principal[2], i_tr) < REL
    assert _rel(union_volume(off, radii), m / rho) < 1e-9  # exact lens formula


def _qmc_reference(off, rad, rho, log2_n=22, seed=20240601):
    """Independent scrambled-Sobol quasi-Monte Carlo integral (2**22 points, fixed seed)."""
    lo = np.min(off - rad[:, None], axis=0)
    hi = np.max(off + rad[:, None], axis=0)
    sampler = qmc.Sobol(3, scramble=True, seed=seed)
    n, chunk = 2**log2_n, 2**20
    s0, s1, s2 = 0, np.zeros(3), np.zeros((3, 3))
    for _ in range(n // chunk):
        x = lo + sampler.random(chunk) * (hi - lo)
        inside = np.zeros(chunk, dtype=bool)
        for c, r in zip(off, rad):
            inside |= np.sum((x - c) ** 2, axis=1) <= r * r
        xi = x[inside]
        s0 += len(xi)
        s1 += xi.sum(axis=0)
        s2 += xi.T @ xi
    volume = s0 / n * np.prod(hi - lo)
    com = s1 / s0
    cov = s2 / s0 - np.outer(com, com)
    tensor = rho * volume * (np.trace(cov) * np.eye(3) - cov)
    return rho * volume, com, np.linalg.eigvalsh(tensor)


def test_sinter_template_against_quasi_monte_carlo():
    off, rad = sinter_template()
    assert off.shape == (3, 3) and rad.shape == (3,)
    assert np.allclose(rad, 1.0)
    assert np.allclose(off[:, 2], 0.0)
    assert np.allclose(np.linalg.norm(off, axis=1), 1 / math.sqrt(3))
    for i, j in [(0, 1), (1, 2), (0, 2)]:
        assert math.isclose(np.linalg.norm(off[i] - off[j]), 1.0)

    rho = 3000.0
    p = clump_mass_properties(off, rad, rho)
    m_ref, com_ref, i_ref = _qmc_reference(off, rad, rho)
    assert _rel(p.mass, m_ref) < REL
    assert np.linalg.norm(p.com - com_ref) < REL
    assert np.all(np.abs(p.inertia_principal - i_ref) / i_ref < REL)
    # Oblate: largest moment about z (normal of the triangle), two equal in-plane moments.
    assert abs(abs(p.rotation[2, 2]) - 1.0) < 1e-6
    assert _rel(p.inertia_principal[0], p.inertia_principal[1]) < REL


def test_non_overlapping_spheres_parallel_axis_exact():
    off = np.array([[0.0, 0.0, 0.0], [3.0, 1.0, -0.5], [-1.0, 4.0, 2.0]])
    rad = np.array([1.0, 0.5, 0.8])
    rho = 7.0
    masses = rho * 4 / 3 * math.pi * rad**3
    m = masses.sum()
    com = (masses[:, None] * off).sum(axis=0) / m
    tensor = np.zeros((3, 3))
    for mk, ck, rk in zip(masses, off, rad):
        dvec = ck - com
        tensor += 0.4 * mk * rk**2 * np.eye(3) + mk * (dvec @ dvec * np.eye(3) - np.outer(dvec, dvec))
    ev = np.linalg.eigvalsh(tensor)
    p = clump_mass_properties(off, rad, rho)
    assert _rel(p.mass, m) < REL
    assert np.linalg.norm(p.com - com) < REL * np.linalg.norm(com)
    assert np.all(np.abs(p.inertia_principal - ev) / ev < REL)
    assert _rel(union_volume(off[:2], rad[:2]), m / rho - 4 / 3 * math.pi * 0.8**3) < 1e-12


def test_single_sphere_exact():
    p = clump_mass_properties([[1.0, 2.0, 3.0]], [0.25], 1500.0)
    v = 4 / 3 * math.pi * 0.25**3
    assert isinstance(p, ClumpMassProperties)
    assert p.volume == pytest.approx(v, rel=1e-15)
    assert p.mass == pytest.approx(1500.0 * v, rel=1e-15)
    assert np.array_equal(p.com, [1.0, 2.0, 3.0])
    assert np.allclose(p.inertia_principal, 0.4 * p.mass * 0.25**2, rtol=1e-15)
    assert np.array_equal(p.rotation, np.eye(3))
    assert np.array_equal(p.offsets_principal, np.zeros((1, 3)))
    assert np.array_equal(p.radii, [0.25])


def test_rotation_proper_and_diagonalises():
    rng = np.random.default_rng(3)
    off = rng.normal(size=(4, 3)) * 0.6
    rad = rng.uniform(0.4, 0.9, size=4)
    rho = 1200.0
    p = clump_mass_properties(off, rad, rho)
    rot = p.rotation
    assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(p.inertia_principal) >= 0)
    _, com_ref, _ = _qmc_reference(off, rad, rho, log2_n=20)
    assert np.linalg.norm(p.com - com_ref) < 2e-3
    assert np.allclose(p.offsets_principal, (off - p.com) @ rot)
    assert np.allclose(p.com + p.offsets_principal @ rot.T, off)
    # Re-integrating the clump in its principal frame: com at the origin and the
    # tensor already diagonal (principal axes = coordinate axes).
    q = clump_mass_properties(p.offsets_principal, p.radii, rho)
    assert np.linalg.norm(q.com) < 1e-3
    assert np.allclose(q.inertia_principal, p.inertia_principal, rtol=2e-3)
    assert np.allclose(np.abs(np.diag(q.rotation)), 1.0, atol=1e-2)


def test_deterministic():
    off, rad = sinter_template()
    a = clump_mass_properties(off, rad, 1.0)
    b = clump_mass_properties(off, rad, 1.0)
    assert a.volume == b.volume
    assert np.array_equal(a.rotation, b.rotation)


def test_scaled_clump_volume_equivalent():
    off, rad = sinter_template()
    d_eq = 0.004
    s_off, s_rad = scaled_clump(off, rad, equivalent_diameter=d_eq)
    v = clump_mass_properties(s_off, s_rad, 1.0).volume
    assert _rel(v, math.pi * d_eq**3 / 6) < REL
    ratio = s_rad / rad
    assert np.allclose(ratio, ratio[0])
    assert np.allclose(s_off, off * ratio[0])
    # Two spheres: exact lens formula.
    o2, r2 = scaled_clump([[0, 0, 0], [1.0, 0, 0]], [1.0, 1.0], equivalent_diameter=0.01)
    assert _rel(union_volume(o2, r2), math.pi * 0.01**3 / 6) < 1e-12


Z1, Z2 = np.zeros((1, 3)), np.zeros((2, 3))


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(offsets=np.zeros((2, 2)), radii=[1, 1]), "offsets must have shape (n, 3)"),
        (dict(offsets=Z2, radii=[1]), "radii must have shape (n,)"),
        (dict(offsets=Z2, radii=[1, 0]), "radii must be finite and > 0"),
        (dict(offsets=Z2, radii=[1, np.nan]), "radii must be finite"),
        (dict(offsets=[[0, 0, np.inf]], radii=[1]), "offsets must be finite"),
        (dict(offsets=Z1, radii=[1], density=-2.0), "density = -2 is not allowed; it must be > 0"),
        (dict(offsets=Z1, radii=[1], density="x"), "density = 'x' is not a number"),
        (dict(offsets=Z1, radii=[1], method="mc"), "method must be one of"),
        (dict(offsets=Z1, radii=[1], resolution=4), "resolution must be an integer >= 16"),
        (dict(offsets=Z1, radii=[1], resolution=64.0), "resolution must be an integer"),
    ],
)
def test_invalid_input_messages(kwargs, fragment):
    kwargs = {"density": 1.0, **kwargs}
    with pytest.raises(ValueError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        clump_mass_properties(**kwargs)


def test_scaled_clump_invalid_diameter():
    off, rad = sinter_template()
    with pytest.raises(ValueError, match="equivalent_diameter = 0 is not allowed; it must be > 0"):
        scaled_clump(off, rad, equivalent_diameter=0.0)


def test_docstring_examples():
    result = doctest.testmod(dem.clump, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
