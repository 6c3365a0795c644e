"""Materials and the interaction table between every pair of materials.

A material carries the bulk elastic properties of a solid (density, shear modulus,
Poisson's ratio). Walls get a material too, so that one table, indexed by a pair of
material ids, covers particle-particle and particle-geometry interactions alike.
"""

import math
from dataclasses import dataclass

from .validation import check_positive, check_range, check_nonnegative


@dataclass(frozen=True)
class Material:
    """Elastic properties of one solid.

    Parameters
    ----------
    name : str
        Unique label, used in scene files and outputs.
    density : float
        Particle (solid) density in kg/m^3, > 0. Irrelevant for walls.
    shear_modulus : float
        G in Pa, > 0.
    poisson : float
        Poisson's ratio nu, in (-1, 0.5).
    rigid : bool
        A perfectly rigid solid (for walls): its compliance drops out of E* and G*.

    Examples
    --------
    >>> m = Material("pellet", density=3985.0, shear_modulus=1e8, poisson=0.25)
    >>> round(m.youngs_modulus / 1e8, 3)
    2.5
    """

    name: str
    density: float
    shear_modulus: float
    poisson: float
    rigid: bool = False

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"material name = {self.name!r} is not allowed; a non-empty string is required")
        check_positive(f"material '{self.name}': density", self.density)
        check_positive(f"material '{self.name}': shear_modulus", self.shear_modulus)
        check_range(f"material '{self.name}': poisson", self.poisson, -1.0, 0.5, lo_open=True, hi_open=True)

    @property
    def youngs_modulus(self) -> float:
        """E = 2 G (1 + nu), in Pa."""
        return 2.0 * self.shear_modulus * (1.0 + self.poisson)


@dataclass(frozen=True)
class Interaction:
    """Contact parameters of one pair of materials.

    Parameters
    ----------
    sliding : float
        Coefficient of sliding friction mu_s, >= 0.
    rolling : float
        Coefficient of rolling friction mu_r (type C), >= 0.
    restitution : float
        Coefficient of restitution e, 0 < e <= 1.

    Examples
    --------
    >>> Interaction(sliding=0.5, rolling=0.3, restitution=0.42).beta < 0
    True
    """

    sliding: float
    rolling: float
    restitution: float

    def __post_init__(self):
        check_nonnegative("interaction sliding friction", self.sliding)
        check_nonnegative("interaction rolling friction", self.rolling)
        check_range("interaction restitution", self.restitution, 0.0, 1.0, lo_open=True)

    @property
    def beta(self) -> float:
        """Damping ratio beta = ln(e) / sqrt(ln(e)^2 + pi^2) (<= 0)."""
        le = math.log(self.restitution)
        return le / math.sqrt(le * le + math.pi * math.pi)


def _compliance_e(m: Material) -> float:
    return 0.0 if m.rigid else (1.0 - m.poisson**2) / m.youngs_modulus


def _compliance_g(m: Material) -> float:
    return 0.0 if m.rigid else (2.0 - m.poisson) / m.shear_modulus


def effective_youngs(a: Material, b: Material) -> float:
    """E* with 1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b (a rigid side contributes 0)."""
    c = _compliance_e(a) + _compliance_e(b)
    if c == 0.0:
        raise ValueError(f"materials '{a.name}' and '{b.name}' are both rigid; at least one must be elastic")
    return 1.0 / c


def effective_shear(a: Material, b: Material) -> float:
    """G* with 1/G* = (2 - nu_a)/G_a + (2 - nu_b)/G_b (a rigid side contributes 0)."""
    c = _compliance_g(a) + _compliance_g(b)
    if c == 0.0:
        raise ValueError(f"materials '{a.name}' and '{b.name}' are both rigid; at least one must be elastic")
    return 1.0 / c
