"""The free parameters of a rig run: what a calibration varies from world to world.

Each rig declares one of these dataclasses as its ``Params``. Friction values are the
coefficients of the pair interactions being calibrated (dimensionless); densities are
particle densities in kg/m^3 (``None``: the value of the materials file); ``seed`` is
the insertion seed (particle sizes and pouring positions), which is what distinguishes
replicates.
"""

import math
from dataclasses import asdict, dataclass, replace

from .config import ConfigError, MaterialSet

PARTICLE_MATERIALS = ("pellet", "sinter")


def _coeff(where, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0.0 <= v <= 10.0):
        raise ConfigError(f"{where} = {v!r} is not allowed; a friction coefficient in [0, 10] is required")
    return float(v)


def _density(where, v):
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{where} = {v!r} is not allowed; a particle density > 0 in kg/m^3 (or None) is required")
    return float(v)


def _seed(v):
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ConfigError(f"seed = {v!r} is not allowed; an integer >= 0 is required")
    return v


@dataclass(frozen=True)
class Friction:
    """Sliding and rolling friction coefficients of one material pair."""

    sliding: float
    rolling: float

    def __post_init__(self):
        object.__setattr__(self, "sliding", _coeff("sliding", self.sliding))
        object.__setattr__(self, "rolling", _coeff("rolling", self.rolling))


@dataclass(frozen=True)
class SingleParams:
    """One material in a rig (bulk density, ledge, bin): its own pair's friction, its
    particle density and the insertion seed.

    Examples
    --------
    >>> SingleParams("pellet", sliding=0.5, rolling=0.3).as_dict()
    {'material': 'pellet', 'sliding': 0.5, 'rolling': 0.3, 'density': None, 'seed': 1}
    """

    material: str
    sliding: float
    rolling: float
    density: float | None = None
    seed: int = 1

    def __post_init__(self):
        if self.material not in PARTICLE_MATERIALS:
            raise ConfigError(f"material = {self.material!r} is not allowed; use one of {list(PARTICLE_MATERIALS)}")
        object.__setattr__(self, "sliding", _coeff(f"{self.material}-{self.material} sliding", self.sliding))
        object.__setattr__(self, "rolling", _coeff(f"{self.material}-{self.material} rolling", self.rolling))
        object.__setattr__(self, "density", _density(f"{self.material} density", self.density))
        _seed(self.seed)

    def as_dict(self) -> dict:
        return asdict(self)

    def apply(self, materials: MaterialSet) -> MaterialSet:
        """``materials`` with this point's pair values and density."""
        m = materials.with_interaction(self.material, self.material, sliding=self.sliding, rolling=self.rolling)
        return with_density(m, self.material, self.density)

    @property
    def materials_used(self) -> tuple:
        return (self.material,)


@dataclass(frozen=True)
class MixtureParams:
    """Pellets and sinter together (the layered bin): both materials' own pairs, the
    pellet-sinter pair, both densities and the insertion seed."""

    pellet: Friction
    sinter: Friction
    pellet_sinter: Friction
    pellet_density: float | None = None
    sinter_density: float | None = None
    seed: int = 1

    def __post_init__(self):
        for name in ("pellet", "sinter", "pellet_sinter"):
            v = getattr(self, name)
            if isinstance(v, dict):
                object.__setattr__(self, name, Friction(**v))
            elif not isinstance(v, Friction):
                raise ConfigError(f"{name} = {v!r} is not allowed; a Friction(sliding, rolling) is required")
        object.__setattr__(self, "pellet_density", _density("pellet density", self.pellet_density))
        object.__setattr__(self, "sinter_density", _density("sinter density", self.sinter_density))
        _seed(self.seed)

    def as_dict(self) -> dict:
        return asdict(self)

    def apply(self, materials: MaterialSet) -> MaterialSet:
        m = materials
        for (a, b), f in ((("pellet", "pellet"), self.pellet), (("sinter", "sinter"), self.sinter),
                          (("pellet", "sinter"), self.pellet_sinter)):
            m = m.with_interaction(a, b, sliding=f.sliding, rolling=f.rolling)
        m = with_density(m, "pellet", self.pellet_density)
        return with_density(m, "sinter", self.sinter_density)

    @property
    def materials_used(self) -> tuple:
        return ("pellet", "sinter")


def with_density(materials: MaterialSet, name: str, density: float | None) -> MaterialSet:
    """A copy of ``materials`` with ``name``'s particle density replaced (None: unchanged)."""
    if density is None:
        return materials
    mats = dict(materials.materials)
    mats[name] = replace(mats[name], density=float(density))
    out = MaterialSet(mats, materials.interactions, materials.source)
    object.__setattr__(out, "_raw", materials._raw)
    return out

