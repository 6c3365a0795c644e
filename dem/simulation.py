"""Simulation: a model, its solver and two states swapped every step."""

import logging

from .solver import Solver, SolverOptions
from .state import State

log = logging.getLogger(__name__)


class Simulation:
    """Owns the double-buffered states of one model and advances them.

    Examples
    --------
    >>> from dem.builder import ModelBuilder
    >>> from dem.materials import Material, Interaction
    >>> b = ModelBuilder()
    >>> m = b.add_material(Material("glass", 2500.0, 2e10, 0.25))
    >>> b.set_interaction(m, m, Interaction(0.3, 0.0, 0.9))
    >>> w = b.add_world()
    >>> _ = b.add_sphere(w, (0.0, 0.0, 1.0), 0.01, m)
    >>> sim = Simulation(*b.finalize("cpu"))
    >>> sim.advance(10)
    >>> sim.state.step
    10
    """

    def __init__(self, model, state, options: SolverOptions | None = None):
        self.model = model
        self.solver = Solver(model, options)
        self.state = state
        self._spare = State(model)

    @property
    def dt(self) -> float:
        return self.solver.dt

    @property
    def time(self) -> float:
        return self.state.time

    def activate(self, body_ids, positions, velocities=None, orientations=None):
        """Insert bodies built with ``active=False`` (see :func:`dem.insertion.activate`)."""
        from .insertion import activate

        activate(self, body_ids, positions, velocities, orientations)

    def deactivate(self, body_ids):
        """Take bodies out of the simulation (see :func:`dem.insertion.deactivate`)."""
        from .insertion import deactivate

        deactivate(self, body_ids)

    def advance(self, steps: int, callback=None):
        """Advance ``steps`` steps; ``callback(state)`` after each step if given."""
        for _ in range(int(steps)):
            self.solver.step(self.state, self._spare)
            self.state, self._spare = self._spare, self.state
            if callback is not None:
                callback(self.state)
