"""Settling checks per world on the device, inside the captured runs of steps.

A batch of worlds often waits for each world to come to rest: every ``interval`` steps
its kinetic energy per kg is measured, and the world has settled once it stayed below a
threshold for a hold time (not before a minimum time), or it reaches a time cap.
:class:`SettleChecks` holds that decision per world as device arrays (whether the world is
checked, its next check step, the interval, threshold, minimum, hold and cap in steps,
the step since which it is below the threshold, how it ended, and the energies of the
checks since the host last read them) and evaluates it in the run itself, so that the
host is needed only when a world's check ends (settled or time cap), not at every check.

How a run carries the checks. Attached to the engine's solver
(:meth:`dem.solver.Solver.attach`), they change one thing: the graph of a launch (:meth:`dem.solver.Solver.run`) is
a loop of *segments* around the solver's own loop of two steps. Each segment runs the
steps up to the next check due (or the launch's end), then, if a check is due, launches the
checks: one energy per body, one thread per world for the energy sum and the decision, one
to close (the next check due, or a stop). A world that ended stops the run there, right
after its check step, as the host's own check would: the solver's run record then says
``STOP_HOST``, the solver's result ``host_stop``, which
:meth:`dem.simulation.Simulation.advance` takes as "return to the caller" (the steps are
those of a run without checks: the same launches in the same order; the segments only
change where the device loop pauses, never what a step does). Nothing is added per step.
Eager stepping (``graph_steps=0``) issues the same segments from Python.

Decisions in integers. The host's criteria are float comparisons of times,
``k * dt >= x - dt / 2`` with ``k`` a number of steps; ``k * dt`` grows with ``k``, so each
is the integer comparison ``k >= K`` with ``K`` the least such ``k`` (:func:`steps_at_least`),
which the device evaluates exactly. The energies are those of
:func:`dem.diagnostics.kinetic_energy_per_kg` (the same kernels and summation order), so a
check on the device and one on the host give the same float.
"""

import logging

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .diagnostics import _body_energy_mass, world_bodies, world_ke
from .integrate import CLOCK, RUN, STOP, STOP_DONE, STOP_HOST, TARGET

log = logging.getLogger(__name__)

RUNNING = 0  # how a world's check ended (``SettleChecks.ended``)
SETTLED = 1
TIME_CAP = 2
NO_CHECK = 2**31 - 1

# slots of the segment record (int32)
_DUE = 0  # the earliest next check of a checked world (NO_CHECK: none)
_FINAL = 1  # the launch's target step
_START = 2  # the step at the launch's start (which buffer holds the state: its parity)


def steps_at_least(x: float, dt: float) -> int:
    """The least ``k >= 0`` with ``k * dt >= x`` in float arithmetic: the host's test
    ``(step - start) * dt >= x`` of a time is ``step - start >= steps_at_least(x, dt)``.

    Examples
    --------
    >>> steps_at_least(0.1 - 0.5e-3, 1e-3), steps_at_least(-0.5e-3, 1e-3)
    (100, 0)
    """
    if not x > 0:
        return 0
    k = max(0, int(x / dt) - 2)
    while k > 0 and (k - 1) * dt >= x:
        k -= 1
    while k * dt < x:
        k += 1
    return k


@wp.kernel
def _seg_begin(run: wp.array(dtype=wp.int32), seg: wp.array(dtype=wp.int32), outer: wp.array(dtype=wp.int32)):
    seg[_FINAL] = run[TARGET]
    seg[_START] = run[CLOCK]
    outer[0] = run[RUN]


@wp.kernel
def _seg_next(run: wp.array(dtype=wp.int32), seg: wp.array(dtype=wp.int32), even: wp.array(dtype=wp.int32),
              odd: wp.array(dtype=wp.int32)):
    """Before a segment: run to the next check due or the launch's target; the steps start
    from the first buffer if an even number of steps was taken since the launch began."""
    c = run[CLOCK]
    t = seg[_FINAL]
    d = wp.max(seg[_DUE], c + 1)
    if d < t:
        t = d
    run[TARGET] = t
    run[RUN] = 1
    run[STOP] = 0
    p = (c - seg[_START]) % 2
    even[0] = 1 - p
    odd[0] = p


@wp.kernel
def _seg_end(run: wp.array(dtype=wp.int32), seg: wp.array(dtype=wp.int32), outer: wp.array(dtype=wp.int32),
             check_a: wp.array(dtype=wp.int32), check_b: wp.array(dtype=wp.int32)):
    """After a segment: leave the loop on a stop of the solver's own (a non-finite body, a
    neighbour list to grow) or at the launch's target; checks due now run on the buffer
    that holds the state."""
    c = run[CLOCK]
    check_a[0] = 0
    check_b[0] = 0
    if run[STOP] != STOP_DONE:
        outer[0] = 0
        return
    if c >= seg[_DUE]:
        if (c - seg[_START]) % 2 == 0:
            check_a[0] = 1
        else:
            check_b[0] = 1
    if c >= seg[_FINAL]:
        outer[0] = 0
        run[TARGET] = seg[_FINAL]


@wp.kernel
def _check_worlds(run: wp.array(dtype=wp.int32), checked: wp.array(dtype=wp.int32),
                  next_check: wp.array(dtype=wp.int32), interval: wp.array(dtype=wp.int32),
                  start: wp.array(dtype=wp.int32), min_steps: wp.array(dtype=wp.int32),
                  hold_steps: wp.array(dtype=wp.int32), cap_steps: wp.array(dtype=wp.int32),
                  threshold: wp.array(dtype=wp.float64), below_since: wp.array(dtype=wp.int32),
                  ended: wp.array(dtype=wp.int32), trace: wp.array(dtype=wp.float64),
                  trace_n: wp.array(dtype=wp.int32), capacity: int, wstart: wp.array(dtype=wp.int32),
                  wids: wp.array(dtype=wp.int32), e: wp.array(dtype=wp.float64), m: wp.array(dtype=wp.float64),
                  stop: wp.array(dtype=wp.int32)):
    """One world's check at the current step: its energy into the trace, then the host's
    decision (calibrate.rigs.stages.WorldRun.step, Settle) in steps."""
    w = wp.tid()
    c = run[CLOCK]
    if checked[w] == 0 or next_check[w] > c:
        return
    ke = world_ke(w, wstart, wids, e, m)
    n = trace_n[w]
    if n < capacity:
        trace[w * capacity + n] = ke
    trace_n[w] = n + 1
    t_in = c - start[w]
    if ke < threshold[w] and t_in >= min_steps[w]:
        if below_since[w] < 0:
            below_since[w] = c
        if c - below_since[w] >= hold_steps[w]:
            ended[w] = SETTLED
            checked[w] = 0
            stop[0] = 1
            return
    else:
        below_since[w] = -1
    if t_in >= cap_steps[w]:
        ended[w] = TIME_CAP
        checked[w] = 0
        stop[0] = 1
        return
    next_check[w] = c + interval[w]


@wp.kernel
def _close_checks(run: wp.array(dtype=wp.int32), seg: wp.array(dtype=wp.int32), outer: wp.array(dtype=wp.int32),
                  checked: wp.array(dtype=wp.int32), next_check: wp.array(dtype=wp.int32),
                  stop: wp.array(dtype=wp.int32), n_worlds: int):
    """After the checks: the next check due; a world that ended stops the run for the host."""
    d = int(NO_CHECK)
    for w in range(n_worlds):
        if checked[w] != 0:
            d = wp.min(d, next_check[w])
    seg[_DUE] = d
    if stop[0] != 0:
        stop[0] = 0
        outer[0] = 0
        c = run[CLOCK]
        run[RUN] = 0
        run[TARGET] = c
        run[STOP] = STOP_HOST


class SettleChecks:
    """Per-world settling checks of one simulation, evaluated on the device in its runs.

    Parameters
    ----------
    model : dem.model.Model
    capacity : int
        Checks per world the trace holds between two reads by the host (:meth:`read`); a
        check beyond it is still decided, its energy lost (:meth:`read` raises then).

    Attach it with :meth:`dem.simulation.Simulation.attach_checks`; :meth:`arm` starts a
    world's check, :meth:`read` returns what the runs did, :meth:`disarm` stops it.

    Examples
    --------
    Two worlds without gravity, a sphere at rest and one moving: checked every 7 steps, the
    first settles after a hold of 20 steps, the second ends on its cap of 50 steps; each
    end stops the run at its check.

    >>> from dem.builder import ModelBuilder
    >>> from dem.materials import Material, Interaction
    >>> from dem.simulation import Simulation
    >>> from dem.solver import SolverOptions
    >>> b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    >>> g = b.add_material(Material("glass", 2500.0, 2e10, 0.25))
    >>> b.set_interaction(g, g, Interaction(0.3, 0.0, 0.9))
    >>> for v in (0.0, 1.0):
    ...     _ = b.add_sphere(b.add_world(), (0.0, 0.0, 0.0), 0.01, g, velocity=(v, 0.0, 0.0))
    >>> sim = Simulation(*b.finalize("cpu"), SolverOptions(dt=1e-6))
    >>> checks = SettleChecks(sim.model)
    >>> sim.attach_checks(checks)
    >>> for w in (0, 1):
    ...     checks.arm(w, step=7, start=0, interval=7, threshold=1e-3, min_steps=0, hold_steps=20, cap_steps=50)
    >>> sim.advance(1000)
    >>> sim.state.step
    28
    >>> r = checks.read()
    >>> r["ended"].tolist(), r["trace"][0], r["trace"][1]
    ([1, 0], [0.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.5, 0.5])
    >>> sim.advance(1000)
    >>> sim.state.step, checks.read()["ended"].tolist()
    (56, [0, 2])
    >>> sim.advance(1000)                                   # nothing checked: to the end
    >>> sim.state.step
    1056
    """

    def __init__(self, model, capacity: int = 64):
        self.model = model
        self.device = model.device
        self.n_worlds = W = model.n_worlds
        dev = self.device
        z = lambda dtype=wp.int32: wp.zeros(max(W, 1), dtype=dtype, device=dev)  # noqa: E731
        self.checked, self.next_check, self.interval, self.start = z(), z(), z(), z()
        self.min_steps, self.hold_steps, self.cap_steps = z(), z(), z()
        self.threshold = z(wp.float64)
        self.below_since = wp.full(max(W, 1), -1, dtype=wp.int32, device=dev)
        self.ended, self.trace_n = z(), z()
        self.capacity = int(capacity)
        self.trace = wp.zeros(max(W, 1) * self.capacity, dtype=wp.float64, device=dev)
        self.seg = wp.array([NO_CHECK, 0, 0], dtype=wp.int32, device=dev)
        self._stop = wp.zeros(1, dtype=wp.int32, device=dev)
        self._outer = wp.zeros(1, dtype=wp.int32, device=dev)
        self._even = wp.zeros(1, dtype=wp.int32, device=dev)
        self._odd = wp.zeros(1, dtype=wp.int32, device=dev)
        self._check_a = wp.zeros(1, dtype=wp.int32, device=dev)
        self._check_b = wp.zeros(1, dtype=wp.int32, device=dev)
        n = max(model.n_bodies, 1)
        self._e = wp.zeros(n, dtype=wp.float64, device=dev)
        self._m = wp.zeros(n, dtype=wp.float64, device=dev)
        self._wb = world_bodies(model)
        self.solver = None  # the solver it is attached to
        self.reads = 0  # host reads (read()) so far

    # ---------------------------------------------------------------- host side
    def _put(self, arr, w: int, value):
        a = arr.numpy()
        a[w] = value
        arr.assign(a)

    def _update_due(self):
        c = self.checked.numpy()[: self.n_worlds]
        nc = self.next_check.numpy()[: self.n_worlds]
        due = int(nc[c != 0].min()) if c.any() else NO_CHECK
        s = self.seg.numpy()
        s[_DUE] = due
        self.seg.assign(s)

    def ensure_capacity(self, n: int):
        """Room for ``n`` checks per world between two reads (the trace is replaced, the
        attached solver's graphs captured again)."""
        if n <= self.capacity:
            return
        old = self.trace.numpy().reshape(max(self.n_worlds, 1), self.capacity)
        new = np.zeros((max(self.n_worlds, 1), n), np.float64)
        new[:, : self.capacity] = old
        self.capacity = int(n)
        self.trace = wp.array(new.reshape(-1), dtype=wp.float64, device=self.device)
        if self.solver is not None:
            self.solver._cache.clear()

    def arm(self, world: int, step: int, start: int, interval: int, threshold: float, min_steps: int,
            hold_steps: int, cap_steps: int, below_since: int | None = None):
        """Check ``world`` from step ``step`` on, every ``interval`` steps: it has settled at
        a check where its energy per kg stayed below ``threshold`` for ``hold_steps`` steps
        (checks at least ``min_steps`` after ``start``), and ends on its time cap at a check
        ``cap_steps`` or more after ``start``. ``below_since``: the step since which it is
        below already (a resumed check)."""
        if not 0 <= world < self.n_worlds:
            raise ValueError(f"world {world} is not a world id; allowed ids are 0..{self.n_worlds - 1}")
        if interval < 1:
            raise ValueError(f"interval = {interval} steps; at least 1")
        for arr, v in ((self.next_check, step), (self.interval, interval), (self.start, start),
                       (self.min_steps, min_steps), (self.hold_steps, hold_steps), (self.cap_steps, cap_steps),
                       (self.threshold, threshold), (self.below_since, -1 if below_since is None else below_since),
                       (self.ended, RUNNING), (self.trace_n, 0), (self.checked, 1)):
            self._put(arr, world, v)
        self._update_due()

    def reset(self):
        """No world checked, nothing to read."""
        for arr in (self.checked, self.ended, self.trace_n):
            arr.zero_()
        self.below_since.fill_(-1)
        self._update_due()

    def disarm(self, world: int):
        """Stop checking ``world`` (its unread trace is dropped)."""
        self._put(self.checked, world, 0)
        self._put(self.ended, world, RUNNING)
        self._put(self.trace_n, world, 0)
        self._update_due()

    def read(self) -> dict:
        """What the runs did since the last read, per world (numpy arrays): ``trace`` (a list
        of the energies of its checks, oldest first), ``ended`` (RUNNING, SETTLED,
        TIME_CAP), ``below_since`` (-1: none), ``next_check``, ``checked``. The traces and
        the ended flags are cleared on the device."""
        self.reads += 1
        W = self.n_worlds
        n = self.trace_n.numpy()[:W].copy()
        if (n > self.capacity).any():
            raise RuntimeError(f"settle checks: {int(n.max())} checks between two reads, the trace holds "
                               f"{self.capacity} (read more often or ensure_capacity)")
        tr = self.trace.numpy().reshape(max(W, 1), self.capacity)
        out = dict(trace=[tr[w, : n[w]].astype(float).tolist() for w in range(W)],
                   ended=self.ended.numpy()[:W].copy(), below_since=self.below_since.numpy()[:W].copy(),
                   next_check=self.next_check.numpy()[:W].copy(), checked=self.checked.numpy()[:W].copy())
        if n.any():
            self.trace_n.zero_()
        if out["ended"].any():
            self.ended.zero_()
        return out

    # ---------------------------------------------------------------- device side (inside a run)
    def issue(self, solver, a, b, control):
        """The launch's segments from state ``a`` (``b`` the other buffer): the graph's body
        (or, eagerly, the launches themselves)."""
        L = solver._cache
        run = solver._run
        L.launch(_seg_begin, 1, [run, self.seg, self._outer])
        L.loop(self._outer, self._segment, solver=solver, a=a, b=b, control=control)

    def _segment(self, solver, a, b, control):
        L = solver._cache
        run = solver._run
        L.launch(_seg_next, 1, [run, self.seg, self._even, self._odd])
        L.cond(self._even, self._steps, solver=solver, a=a, b=b, control=control)
        L.cond(self._odd, self._steps, solver=solver, a=b, b=a, control=control)
        L.launch(_seg_end, 1, [run, self.seg, self._outer, self._check_a, self._check_b])
        L.cond(self._check_a, self._check, solver=solver, state=a)
        L.cond(self._check_b, self._check, solver=solver, state=b)

    @staticmethod
    def _steps(solver, a, b, control):
        solver._cache.loop(solver._run, solver._two_steps, a=a, b=b, control=control)

    def _check(self, solver, state):
        L = solver._cache
        m = self.model
        if m.n_bodies:
            L.launch(_body_energy_mass, m.n_bodies, [state.kin, m.bodies, self._e, self._m])
        L.launch(_check_worlds, self.n_worlds,
                 [solver._run, self.checked, self.next_check, self.interval, self.start, self.min_steps,
                  self.hold_steps, self.cap_steps, self.threshold, self.below_since, self.ended, self.trace,
                  self.trace_n, self.capacity, self._wb.start, self._wb.ids, self._e, self._m, self._stop])
        L.launch(_close_checks, 1, [solver._run, self.seg, self._outer, self.checked, self.next_check, self._stop,
                                    self.n_worlds])
