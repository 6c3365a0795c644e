"""Particle size distributions from mass-based sieve data.

A sieve class ``[lower, upper)`` holds a mass fraction ``w``. Within a class the mass is
assumed uniformly spread over the diameter, so the number density is proportional to
``d**-3`` there (a particle's volume is ``pi d^3 / 6`` for spheres and, by construction,
for the scaled sinter clumps). The number of particles per unit mass of a class is then

    N_c / M = w / (upper - lower) * 6 / (rho pi) * (lower**-2 - upper**-2) / 2

and diameters inside a class are drawn by inverting ``F(d) = (l^-2 - d^-2) / (l^-2 - u^-2)``.
"""

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SieveClasses:
    """Mass-based sieve classes.

    Parameters
    ----------
    lower, upper : tuple of float
        Class bounds (sieve sizes), m; ``0 < lower < upper``, classes sorted.
    mass_fraction : tuple of float
        Mass fraction per class, each >= 0, summing to 1 (within 1e-6; renormalised).
    """

    lower: tuple
    upper: tuple
    mass_fraction: tuple

    def __post_init__(self):
        lo = np.asarray(self.lower, float)
        hi = np.asarray(self.upper, float)
        w = np.asarray(self.mass_fraction, float)
        if lo.ndim != 1 or len(lo) == 0 or lo.shape != hi.shape or lo.shape != w.shape:
            raise ValueError(f"sieve classes: lower ({lo.size}), upper ({hi.size}) and mass_fraction ({w.size}) "
                             "must be equally long, non-empty lists")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo > 0) and np.all(hi > lo)):
            raise ValueError(f"sieve classes lower = {lo.tolist()}, upper = {hi.tolist()}: every class needs "
                             "0 < lower < upper")
        if np.any(lo[1:] < hi[:-1] - 1e-12):
            raise ValueError(f"sieve classes overlap or are unsorted: lower = {lo.tolist()}, upper = {hi.tolist()}")
        if np.any(w < 0) or not math.isclose(w.sum(), 1.0, abs_tol=1e-6):
            raise ValueError(f"sieve mass_fraction = {w.tolist()}: each must be >= 0 and they must sum to 1 "
                             f"(sum = {w.sum():g})")
        object.__setattr__(self, "lower", tuple(lo.tolist()))
        object.__setattr__(self, "upper", tuple(hi.tolist()))
        object.__setattr__(self, "mass_fraction", tuple((w / w.sum()).tolist()))

    def scaled(self, factor: float) -> "SieveClasses":
        """The same distribution with every size multiplied by ``factor`` (coarse graining)."""
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"size factor = {factor!r} is not allowed; a positive number is required")
        return SieveClasses(tuple(v * factor for v in self.lower), tuple(v * factor for v in self.upper),
                            self.mass_fraction)

    @property
    def d_min(self) -> float:
        return float(self.lower[0])

    @property
    def d_max(self) -> float:
        return float(self.upper[-1])

    def number_per_mass(self, density: float) -> np.ndarray:
        """Particles per kg of material in each class (see the module docstring)."""
        lo, hi, w = (np.asarray(v) for v in (self.lower, self.upper, self.mass_fraction))
        return w / (hi - lo) * 6.0 / (density * math.pi) * (lo**-2 - hi**-2) / 2.0

    def number_fractions(self) -> np.ndarray:
        """Number fraction of each class (independent of the density)."""
        n = self.number_per_mass(1.0)
        return n / n.sum()

    def mean_particle_mass(self, density: float) -> float:
        """Mean mass of one particle, kg."""
        return float(1.0 / self.number_per_mass(density).sum())

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` diameters (m) drawn from the number distribution."""
        if int(n) != n or n < 0:
            raise ValueError(f"n = {n!r} is not allowed; a count >= 0 is required")
        n = int(n)
        cls = rng.choice(len(self.lower), size=n, p=self.number_fractions())
        lo = np.asarray(self.lower)[cls]
        hi = np.asarray(self.upper)[cls]
        u = rng.random(n)
        return (lo**-2 - u * (lo**-2 - hi**-2)) ** -0.5

    def sample_mass(self, target_mass: float, density: float, rng: np.random.Generator) -> np.ndarray:
        """Diameters (m) drawn one by one until their total mass first reaches ``target_mass`` (kg)."""
        if not (math.isfinite(target_mass) and target_mass > 0):
            raise ValueError(f"target_mass = {target_mass!r} kg is not allowed; a positive mass is required")
        m_mean = self.mean_particle_mass(density)
        out = []
        total = 0.0
        while total < target_mass:
            d = self.sample(max(16, int(1.2 * (target_mass - total) / m_mean) + 8), rng)
            m = density * math.pi / 6.0 * d**3
            cum = total + np.cumsum(m)
            k = int(np.searchsorted(cum, target_mass)) + 1  # first index reaching the target, inclusive
            out.append(d[:k])
            total = float(cum[min(k, len(cum)) - 1])
        return np.concatenate(out)


def particle_mass(diameters, density: float) -> np.ndarray:
    """Mass of particles of volume-equivalent ``diameters`` (m), kg."""
    return density * math.pi / 6.0 * np.asarray(diameters, float) ** 3


def mass_fractions(diameters, sieve: SieveClasses, density: float = 1.0) -> np.ndarray:
    """Mass fraction of ``diameters`` falling in each sieve class (for checking a sample)."""
    d = np.asarray(diameters, float)
    m = particle_mass(d, density)
    out = np.array([m[(d >= lo) & (d < hi)].sum() for lo, hi in zip(sieve.lower, sieve.upper)])
    return out / m.sum()
