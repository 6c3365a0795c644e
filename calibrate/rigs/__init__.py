"""The paper's rigs as batches: K parameter sets of one rig as K worlds of one model.

Rigs (one module each, :class:`~calibrate.rigs.base.Rig` subclasses): ``bulk_density``
(:mod:`~calibrate.rigs.bulk_density`), ``ledge`` (:mod:`~calibrate.rigs.ledge`), ``bin``
and ``bin_mixture`` (:mod:`~calibrate.rigs.bin`). :func:`get_rig` finds one by name;
:func:`run_batch` runs a list of parameter sets (:class:`SingleParams`,
:class:`MixtureParams`) as worlds of one model and returns a :class:`WorldResult` each.
Adding a rig is one module, one scene file in ``assets/scenes/`` and one test.

Examples
--------
>>> from calibrate.rigs import get_rig, rig_names
>>> rig_names()
('bulk_density', 'ledge', 'bin', 'bin_mixture')
>>> get_rig("ledge").kpi_names
('aor', 'aor_positions')
"""

from .base import Rig, WorldSetup
from .batch import WorldResult, run_batch
from .bin import BinMixtureRig, BinRig
from .bulk_density import BulkDensityRig
from .ledge import LedgeRig
from .params import Friction, MixtureParams, SingleParams

_RIGS = {r.name: r for r in (BulkDensityRig(), LedgeRig(), BinRig(), BinMixtureRig())}


def rig_names() -> tuple:
    """Names of the registered rigs."""
    return tuple(_RIGS)


def rig_for_kind(kind: str) -> Rig:
    """The rig of a scene file's ``[rig] type``."""
    for r in _RIGS.values():
        if r.config_kind == kind:
            return r
    raise ValueError(f"rig type {kind!r} is not known; choose one of {[r.config_kind for r in _RIGS.values()]}")


def get_rig(name: str) -> Rig:
    """The rig registered as ``name``."""
    if name not in _RIGS:
        raise ValueError(f"rig {name!r} is not known; choose one of {list(_RIGS)}")
    return _RIGS[name]


__all__ = ["Friction", "MixtureParams", "Rig", "SingleParams", "WorldResult", "WorldSetup", "get_rig", "rig_for_kind", "rig_names",
           "run_batch"]
