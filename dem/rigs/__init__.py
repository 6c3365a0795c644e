"""The paper's test rigs as simulations: bulk density, ledge test, filling the bin.

Modules: :mod:`~dem.rigs.config` (assets TOML -> validated dataclasses, mm -> m),
:mod:`~dem.rigs.psd` (sieve classes -> number distribution), :mod:`~dem.rigs.pouring`
(inlet, mass rate, layers), :mod:`~dem.rigs.settle` (stage end by kinetic energy),
:mod:`~dem.rigs.bulk_density`, :mod:`~dem.rigs.ledge`, :mod:`~dem.rigs.bin_test` (the
rigs), :mod:`~dem.rigs.kpis` (screenshot and position KPIs), :mod:`~dem.rigs.run` (the
runner behind ``dem run`` for scene files with a ``[rig]`` table).
"""
