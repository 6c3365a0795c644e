"""Time-step helpers: the Rayleigh time step and the Hertz contact duration."""

import math

from .validation import check_positive, check_range


def rayleigh_time(radius: float, density: float, shear_modulus: float, poisson: float) -> float:
    """Rayleigh time step T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766), in s.

    Examples
    --------
    >>> round(rayleigh_time(5e-3, 3985.0, 1e8, 0.25) * 1e6, 2)
    108.09
    """
    r = check_positive("radius", radius)
    rho = check_positive("density", density)
    g = check_positive("shear_modulus", shear_modulus)
    nu = check_range("poisson", poisson, -1.0, 0.5, lo_open=True, hi_open=True)
    return math.pi * r * math.sqrt(rho / g) / (0.1631 * nu + 0.8766)


def hertz_contact(m_star: float, r_star: float, e_star: float, v: float) -> tuple[float, float, float]:
    """Elastic Hertz impact: (contact duration t_c, peak overlap, peak force).

    t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5); delta_max = (15 m* v^2 / (16 sqrt(R*) E*))^(2/5);
    F_max = (4/3) E* sqrt(R*) delta_max^1.5, for normal impact speed ``v``.

    Examples
    --------
    >>> tc, dmax, fmax = hertz_contact(0.01, 0.005, 1e9, 1.0)
    >>> dmax > 0 and fmax > 0 and tc > 0
    True
    """
    m = check_positive("m_star", m_star)
    r = check_positive("r_star", r_star)
    e = check_positive("e_star", e_star)
    v = check_positive("impact speed", v)
    tc = 2.868 * (m * m / (r * e * e * v)) ** 0.2
    dmax = (15.0 * m * v * v / (16.0 * math.sqrt(r) * e)) ** 0.4
    fmax = 4.0 / 3.0 * e * math.sqrt(r) * dmax**1.5
    return tc, dmax, fmax
