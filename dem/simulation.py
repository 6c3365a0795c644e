"""Simulation: a model, its solver, its control and two states swapped every step."""

import logging

from .control import Control
from .solver import NonFiniteStateError, Solver, SolverOptions  # noqa: F401 (NonFiniteStateError: what advance raises)
from .state import State

log = logging.getLogger(__name__)


class Simulation:
    """Owns the double-buffered states and the control of one model and advances them.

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
        self.control = Control(model)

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

    def start_motion(self, wall_id: int):
        """Start the held motion of wall ``wall_id`` now: its schedules' time 0 is the
        current step (see :class:`dem.motion.Motion`, ``held``)."""
        self.control.start_motion(wall_id, self.state.step)
        self.solver.invalidate()

    def disable_wall(self, wall_id: int):
        """Take wall ``wall_id`` (the builder's id) out of the run now, as LIGGGHTS's ``unfix``:
        no sphere touches it from the next step (its contact history is dropped)."""
        self.control.set_wall_enabled(wall_id, False)
        self.solver.invalidate()

    def enable_wall(self, wall_id: int):
        """Put a wall taken out by :meth:`disable_wall` back into the run."""
        self.control.set_wall_enabled(wall_id, True)
        self.solver.invalidate()

    def freeze(self, worlds):
        """Stop advancing ``worlds``: their bodies keep their state (a finished stage)."""
        self.control.freeze(worlds)
        self.solver.invalidate()

    @property
    def checks(self):
        """The attached :class:`dem.settling.SettleChecks` (None: none)."""
        return self.solver.checks

    def attach_checks(self, checks):
        """Carry the per-world settling checks ``checks`` (a :class:`dem.settling.SettleChecks`
        of this model; None: none) in every run from now on: :meth:`advance` then returns
        early, right after the step of a check that ended a world's settling."""
        if checks is not None and checks.model is not self.model:
            raise ValueError("these settle checks belong to another model")
        self.solver.attach(checks)

    def advance(self, steps: int, callback=None, on_diverged=None):
        """Advance ``steps`` steps; ``callback(state)`` after each step if given. With
        settle checks attached (:meth:`attach_checks`), stops early, right after the step
        of a check that ended a world's settling (``state.step`` says where).

        The steps run as captured graphs where the launch policy allows it
        (:class:`dem.launch.StepPolicy`, ``SolverOptions.graph_steps``), many steps per
        launch without the host; a ``callback`` needs the host after every step, so it
        makes the steps eager. The trajectory is the same either way.

        A step that makes a body's state non-finite raises
        :class:`~dem.solver.NonFiniteStateError` with the last finite state kept. With
        ``on_diverged(error)`` given, the body's world is frozen instead, the handler is
        told, and the step is taken again for the other worlds (a batch goes on without the
        diverged world); if every world is frozen the remaining steps still count.
        """
        remaining = int(steps)
        captured = callback is None and self.solver.policy.captured
        while remaining > 0:
            res = self.solver.run(self.state, self._spare, self.control, remaining if callback is None else 1,
                                  captured=captured)
            self.state, self._spare = res.state, res.spare
            remaining -= res.done
            e = res.error
            if res.host_stop:
                if callback is not None:
                    callback(self.state)
                return  # an attached check ended: the caller takes over
            if e is not None:
                if on_diverged is None or e.world < 0:
                    raise e
                self.freeze([e.world])
                on_diverged(e)
                continue
            if callback is not None:
                callback(self.state)
