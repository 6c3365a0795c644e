"""Checks of user-supplied parameters, applied once where values enter the engine.

Each check raises :class:`ValueError` naming the parameter, the bad value and the
allowed range, so that a scene file or a builder call fails with a message a user
can act on.
"""

import math
from collections.abc import Sequence


def _fmt(value) -> str:
    return repr(value) if not isinstance(value, float) else f"{value:g}"


def check_finite(name: str, value) -> float:
    """Return ``value`` as a float, or raise if it is not a finite number (a string that
    spells a number is not one: a scene file must not hide a typo)."""
    if isinstance(value, (str, bytes, bool)):
        raise ValueError(f"{name} = {value!r} is not a number; a finite real number is required")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number; a finite real number is required") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} = {_fmt(value)} is not finite; a finite real number is required")
    return v


def check_positive(name: str, value) -> float:
    """Return ``value`` if it is finite and > 0."""
    v = check_finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} = {_fmt(value)} is not allowed; it must be > 0")
    return v


def check_nonnegative(name: str, value) -> float:
    """Return ``value`` if it is finite and >= 0."""
    v = check_finite(name, value)
    if v < 0.0:
        raise ValueError(f"{name} = {_fmt(value)} is not allowed; it must be >= 0")
    return v


def check_range(name: str, value, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` if it lies in the interval from ``lo`` to ``hi`` (either may be infinite)."""
    v = check_finite(name, value)
    below = v <= lo if lo_open else v < lo
    above = v >= hi if hi_open else v > hi
    if below or above:
        if math.isinf(hi):
            allowed = f"be {'>' if lo_open else '>='} {lo:g}"
        elif math.isinf(lo):
            allowed = f"be {'<' if hi_open else '<='} {hi:g}"
        else:
            allowed = f"lie in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ValueError(f"{name} = {_fmt(value)} is not allowed; it must {allowed}")
    return v


def check_vector(name: str, value, length: int = 3) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``length`` finite floats."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) and not hasattr(value, "__len__"):
        raise ValueError(f"{name} = {value!r} is not a vector; {length} finite numbers are required")
    if len(value) != length:
        raise ValueError(f"{name} = {list(value)!r} has {len(value)} components; {length} are required")
    return tuple(check_finite(f"{name}[{k}]", c) for k, c in enumerate(value))


def check_unit_vector(name: str, value) -> tuple[float, float, float]:
    """Return ``value`` normalised; raise if it has zero length."""
    v = check_vector(name, value, 3)
    norm = math.sqrt(sum(c * c for c in v))
    if norm < 1e-12:
        raise ValueError(f"{name} = {list(v)!r} has zero length; a direction is required")
    return tuple(c / norm for c in v)


def check_bool(name: str, value) -> bool:
    """Return ``value`` if it is True or False (not 0, 1 or a string: a scene file must not
    hide a typo)."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} = {value!r} is not allowed; use True or False")
    return value


def check_choice(name: str, value, allowed: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name} = {value!r} is not allowed; use one of {list(allowed)}")
    return value
