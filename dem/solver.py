"""Solver: advances a State by one time step into another (double buffering).

One step (symplectic Euler): wall poses at t -> pair contacts -> wall contacts ->
integration into the output state (which also checks the neighbour list's validity: a
sphere that moved more than half the skin asks for a rebuild). Velocity
Verlet is available as an option (half kick, drift, contacts at the new
positions, half kick).

Steps are taken in *runs* (:meth:`Solver.run`): everything that changes from step to step
lives on the device (the step number, the rebuild flag, whether the loads are fresh, the
record of a non-finite body), and every decision within a step is a device condition
(``wp.capture_if``), so that a run of steps is captured once as a graph (two steps, A -> B
-> A, looped with ``wp.capture_while``) and replayed without the host; the host writes the
run's record before and reads it after (:mod:`dem.integrate`, ``RUN`` ...). Eager stepping
issues the same launches one by one. The policy (which of the two, how many steps per
launch) is :class:`dem.launch.StepPolicy`.
"""

import logging
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import contacts, integrate
from .contact_laws import ContactOptions
from .collision import PairList
from .integrate import BAD_BODY, BAD_STEP, BAD_WORLD, CLOCK, REMOVED_ANY, RUN, STOP, STOP_BAD, STOP_HOST, STOP_OVERFLOW, TARGET
from .launch import PAIR_THREADS, LaunchCache, StepPolicy, clears_in_begin_step, default_pair_threads
from .precision import vec3
from .validation import check_choice, check_nonnegative, check_positive

log = logging.getLogger(__name__)

INTEGRATORS = ("euler", "verlet")


class NonFiniteStateError(RuntimeError):
    """The state of a body became NaN or infinite; ``world``, ``body`` and ``step`` say
    where and when (the step that would have produced it)."""

    def __init__(self, message: str, world: int = -1, body: int = -1, step: int = -1):
        super().__init__(message)
        self.world, self.body, self.step = world, body, step


@dataclass(frozen=True)
class SolverOptions:
    """Numerical and contact-model options.

    Parameters
    ----------
    dt : float, optional
        Time step (s); default 0.2 of the Rayleigh time of the smallest sphere.
    force_dt : bool
        Accept a dt above 0.4 T_R (otherwise an error).
    integrator : {"euler", "verlet"}
        Symplectic Euler (default) or velocity Verlet.
    clip_attractive : bool
        Clip the total normal force at zero (default False: attraction allowed at
        the end of a contact, so that the rebound speed ratio equals e).
    coulomb_spring_only : bool
        Test the tangential spring force alone against mu_s |F_n| (default True, as
        docs/contact-model.md and LIGGGHTS; the damping then acts in full below the
        cap); False tests spring + damping, so that |F_t| <= mu_s |F_n| always.
    rolling_cap_total : bool
        Cap the total rolling torque (spring + damping) at mu_r R* |F_n| (default False:
        type C as in contact-model.md, which caps the spring and lets the damping act
        in full below the cap).
    eta_r, f_r, kr_factor : float
        Rolling friction type C: viscous damping ratio (0.3), damping factor at the
        cap (0), stiffness prefactor (2.25).
    skin : float, optional
        Neighbour-list skin (m); default 0.4 of the smallest sphere radius.
    cell_size : float, optional
        Grid cell edge (m); default median diameter + skin, twice that on the CPU
        (:func:`dem.collision.default_cell_size`).
    pair_capacity : int, optional
        Initial capacity of the neighbour list (partner slots); default one per sphere. The
        list grows by itself when a rebuild does not fit; a capacity large enough from the
        start saves those regrowths (and, on a GPU, the graph captures they cost).
    block_dim : int
        CUDA threads per block of the contact and integration kernels (a multiple of 32
        from 32 to 1024; default 256). A tuning knob for the GPU: results do not depend on
        it, and the CPU ignores it.
    pair_threads : {"owner", "slot", "gather"}, optional
        How the pair-force kernel's threads take the neighbour list: a chunk of owner
        spheres per thread; one thread per list slot, adding to both bodies' loads; or one
        thread per list slot writing the slot's contact, summed per sphere by a second
        kernel (no atomics per contact; a model of single spheres then gets the same loads
        on every GPU run). Default by device (:func:`dem.launch.default_pair_threads`). The
        loads agree to round-off (the sums are added in another order).
    graph_steps : int, optional
        Launch policy of :meth:`dem.simulation.Simulation.advance` (see
        :class:`dem.launch.StepPolicy`): None (default) runs the steps as captured graphs
        (two steps A -> B -> A replayed in a loop on the device, on the CPU and on CUDA
        12.4+), up to :data:`dem.launch.GRAPH_STEPS` steps per graph launch (2000 on the CPU,
        10000 on CUDA); a positive number sets that cap; 0 steps eagerly (one launch per
        kernel, the step's flags read back every step). The trajectory is the same, bit for
        bit on the CPU.
    """

    dt: float | None = None
    force_dt: bool = False
    integrator: str = "euler"
    clip_attractive: bool = False
    coulomb_spring_only: bool = True
    rolling_cap_total: bool = False
    eta_r: float = 0.3
    f_r: float = 0.0
    kr_factor: float = 2.25
    skin: float | None = None
    cell_size: float | None = None
    pair_capacity: int | None = None
    block_dim: int = 256
    pair_threads: str | None = None
    graph_steps: int | None = None

    def __post_init__(self):
        if self.dt is not None:
            check_positive("dt", self.dt)
        check_choice("integrator", self.integrator, INTEGRATORS)
        check_nonnegative("eta_r", self.eta_r)
        check_nonnegative("f_r", self.f_r)
        check_positive("kr_factor", self.kr_factor)
        if self.skin is not None:
            check_positive("skin", self.skin)
        if self.cell_size is not None:
            check_positive("cell_size", self.cell_size)
        if self.pair_capacity is not None:
            check_positive("pair_capacity", self.pair_capacity)
        if not isinstance(self.block_dim, int) or self.block_dim % 32 or not 32 <= self.block_dim <= 1024:
            raise ValueError(f"block_dim = {self.block_dim!r} is not allowed; use a multiple of 32 from 32 to 1024")
        if self.pair_threads is not None:
            check_choice("pair_threads", self.pair_threads, PAIR_THREADS)
        if self.graph_steps is not None and (isinstance(self.graph_steps, bool) or not isinstance(self.graph_steps, int)
                                             or self.graph_steps < 0):
            raise ValueError(f"graph_steps = {self.graph_steps!r} is not allowed; use None (default), 0 (eager) "
                             "or a positive number of steps per graph launch")


class RunResult:
    """What :meth:`Solver.run` did: ``state`` is the current state (the last finite one after
    a non-finite step), ``spare`` the other buffer, ``done`` the steps taken, ``error`` the
    :class:`NonFiniteStateError` that stopped the run (None if it ran to the end),
    ``host_stop`` whether a device check ended the run early for the host (``STOP_HOST``)."""

    __slots__ = ("state", "spare", "done", "error", "host_stop")

    def __init__(self, state, spare, done, error, host_stop=False):
        self.state, self.spare, self.done, self.error, self.host_stop = state, spare, done, error, host_stop


class Solver:
    """Steps ``state_in`` to ``state_out`` for a :class:`~dem.model.Model`."""

    def __init__(self, model, options: SolverOptions | None = None):
        self.model = model
        self.options = opt = options or SolverOptions()
        if model.n_spheres:
            t_r = model.rayleigh_time()
            self.dt = opt.dt if opt.dt is not None else 0.2 * t_r
            if self.dt > 0.4 * t_r and not opt.force_dt:
                raise ValueError(
                    f"dt = {self.dt:g} s exceeds 0.4 T_R = {0.4 * t_r:g} s (Rayleigh time of the smallest sphere); "
                    "choose dt <= 0.4 T_R or set force_dt=True"
                )
        else:
            if opt.dt is None:
                raise ValueError("dt must be given for a model without particles")
            self.dt = opt.dt
        skin = opt.skin if opt.skin is not None else 0.4 * (model.min_radius or 1.0)
        self._cache = LaunchCache(model.device, block_dim=opt.block_dim)
        self.policy = StepPolicy(model.device, opt.graph_steps)
        self.checks = None  # per-world checks carried in the runs (attach; dem.settling)
        self.pair_threads = opt.pair_threads or default_pair_threads(model.device)
        self.pairs = PairList(model, skin, opt.cell_size, opt.pair_capacity, launcher=self._cache,
                              by_partner=self.pair_threads == "gather")
        co = ContactOptions()
        co.clip_attractive = 1 if opt.clip_attractive else 0
        co.coulomb_spring_only = 1 if opt.coulomb_spring_only else 0
        co.rolling_cap_total = 1 if opt.rolling_cap_total else 0
        co.eta_r = opt.eta_r
        co.f_r = opt.f_r
        co.kr_factor = opt.kr_factor
        self.contact_options = co
        self.gravity = vec3(*model.gravity)
        dev = model.device
        # wall-candidate lists, of fixed size: up to MAX_WALL_CANDIDATES walls per sphere (more:
        # ncand = -1, every wall of the world is checked), the spheres near walls in ``near``,
        # their number on the device in ``near_count`` (wall_forces runs over the capacity)
        self.wall_cand = wp.zeros(max(model.n_spheres, 1) * contacts.MAX_WALL_CANDIDATES, dtype=wp.int32, device=dev)
        self.wall_ncand = wp.zeros(max(model.n_spheres, 1), dtype=wp.int32, device=dev)
        self._near_flag = wp.zeros(max(model.n_spheres, 1), dtype=wp.int32, device=dev)
        self._near_pos = wp.zeros(max(model.n_spheres, 1), dtype=wp.int32, device=dev)
        self.near = wp.zeros(max(model.n_spheres, 1), dtype=wp.int32, device=dev)
        self.near_count = wp.zeros(1, dtype=wp.int32, device=dev)
        nr = contacts.NearRecords()  # the list's entries as wall_forces reads them (near_wall_records)
        cap = max(model.n_spheres, 1)
        nr.body, nr.world, nr.ncand = (wp.zeros(cap, dtype=wp.int32, device=dev) for _ in range(3))
        nr.radius, nr.mass, nr.i_roll = (wp.zeros(cap, dtype=model.spheres.radius.dtype, device=dev) for _ in range(3))
        nr.material = wp.zeros(cap, dtype=wp.int32, device=dev)
        nr.cand = wp.zeros(cap * contacts.MAX_WALL_CANDIDATES, dtype=wp.int32, device=dev)
        self.near_records = nr
        # per-step flags (FLAG_REBUILD is also the condition of the next step's rebuild), whether
        # the loads of the current state must be computed (velocity Verlet), the run's record
        self._flags = wp.array([1, integrate.NO_BAD_BODY, 0, 0], dtype=wp.int32, device=dev)
        self._need_loads = wp.ones(1, dtype=wp.int32, device=dev)
        self._run = wp.zeros(integrate.RUN_SLOTS, dtype=wp.int32, device=dev)
        self._run_host = np.zeros(integrate.RUN_SLOTS, dtype=np.int32)
        self._clock = self._run[CLOCK:CLOCK + 1]  # the step number, as the wall kernels read it (one view)
        # the host reads and writes the record in place on the CPU (a NumPy view of its memory),
        # through a pinned host copy on a GPU (no allocation per launch)
        if model.device.is_cpu:
            self._run_view = self._run.numpy()
            self._run_pinned = None
        else:
            self._run_pinned = wp.zeros(integrate.RUN_SLOTS, dtype=wp.int32, device="cpu", pinned=True)
            self._run_view = None

    # ---------------------------------------------------------------- host views of device flags
    def _set(self, arr, index: int, value: int):
        wp.launch(integrate.set_flag, 1, inputs=[arr, index, value], device=self.model.device)

    @property
    def _rebuild(self) -> bool:
        """Whether the next step rebuilds the lists (a read of the device flag)."""
        return bool(self._flags.numpy()[integrate.FLAG_REBUILD])

    @_rebuild.setter
    def _rebuild(self, value: bool):
        self._set(self._flags, integrate.FLAG_REBUILD, 1 if value else 0)

    @property
    def _forces_valid(self) -> bool:
        """Whether the loads of the current state are those of its configuration (velocity
        Verlet reuses them; a read of the device flag)."""
        return not bool(self._need_loads.numpy()[0])

    @_forces_valid.setter
    def _forces_valid(self, value: bool):
        self._set(self._need_loads, 0, 0 if value else 1)

    # ---------------------------------------------------------------- stages
    def update_walls(self, control, step: int):
        """Wall poses at ``step`` (motions timed by ``control``, a :class:`dem.control.Control`),
        now (the steps themselves read the step number on the device)."""
        m = self.model
        if m.n_walls and m.has_moving_walls:
            wp.launch(contacts.wall_poses, m.n_walls, inputs=[m.walls, control.arrays,
                                                              wp.array([int(step)], dtype=wp.int32, device=m.device),
                                                              0, self.dt, -1, 0.0, self._flags], device=m.device)

    def _update_walls(self, control, offset: int = 0, drift_offset: int = -1):
        """Wall poses at the device's step number plus ``offset``; with ``drift_offset`` >= 0 the
        lists are renewed at the next rebuild if a wall may have gone half the skin by the step
        number plus ``drift_offset`` (:func:`dem.contacts.wall_poses`)."""
        m = self.model
        if m.n_walls and m.has_moving_walls:
            self._cache.launch(contacts.wall_poses, m.n_walls, [m.walls, control.arrays, self._clock,
                                                               int(offset), self.dt, int(drift_offset),
                                                               0.5 * self.pairs.skin, self._flags])

    def rebuild_lists(self, state, spare, control, check: bool = True):
        """Rebuild the neighbour list and the list of spheres near walls from ``state``
        (``spare`` is the other buffer, whose wall-contact counts are cleared too).

        Nothing is allocated and nothing read back unless the neighbour list overflows: with
        ``check`` the overflow flag is read and handled here; without (a run of steps), the
        run stops on the device and the host calls ``self.pairs.recover(state)`` after it
        (see :class:`dem.collision.PairList`)."""
        m = self.model
        self.pairs.rebuild(state, check=check)
        spare.ensure_pair_capacity(self.pairs.capacity)
        if m.n_walls and m.n_spheres:
            self._update_walls(control, 0)
            if m.has_moving_walls:
                wp.copy(m.walls.path_ref, m.walls.path)
            L = self._cache
            ns = m.n_spheres
            L.launch(contacts.wall_candidates, ns,
                     [state.kin, m.spheres, m.bodies, m.pairs, m.walls, state.wall_hist, self.pairs.skin, self.dt,
                      self.contact_options, state.loads, self.wall_cand, self.wall_ncand, control.arrays])
            L.launch(contacts.near_wall_flags, ns, [self.wall_ncand, self._near_flag, state.wall_hist, spare.wall_hist])
            L.scan(self._near_flag, self._near_pos)
            L.launch(contacts.near_wall_scatter, ns, [self._near_flag, self._near_pos, self.near, self.near_count])
            self.near_wall_records()

    def near_wall_records(self):
        """Renew the near-wall list's records (after the list or the candidates changed: a
        rebuild, a restored snapshot)."""
        m = self.model
        if m.n_walls and m.n_spheres:
            self._cache.launch(contacts.near_wall_records, m.n_spheres,
                               [self.near, self.near_count, m.spheres, m.bodies, self.wall_cand, self.wall_ncand,
                                self.near_records])

    @property
    def n_near(self) -> int:
        """Spheres in the near-wall list (a read from the device)."""
        return int(self.near_count.numpy()[0])

    def compute_loads(self, kin_state, hist_in, hist_out, loads_state, control, cleared: bool = False):
        """Contact loads at ``kin_state``'s configuration into ``loads_state.loads``; history in -> out
        (``cleared``: the loads and the walls' forces were cleared already, by the step's first kernel)."""
        m = self.model
        if not cleared:
            loads_state.loads.f.zero_()
            loads_state.loads.t.zero_()
            if m.n_walls:
                m.walls.force.zero_()
        hist_out.ensure_pair_capacity(self.pairs.capacity)
        if m.n_spheres == 0:
            return
        p = self.pairs
        args = [kin_state.kin, m.spheres, m.pairs, p.offsets, p.counts, p.nbr, p.owner, p.r_star, p.m_star, p.i_star,
                hist_in.pair_xi, hist_in.pair_mr, hist_out.pair_xi, hist_out.pair_mr, self.dt, self.contact_options,
                loads_state.loads, control.arrays.world_frozen, control.arrays.any_frozen]
        if self.pair_threads == "slot":
            # over the list's capacity: threads past the device's length exit (no host value)
            self._cache.launch(contacts.pair_forces_slot, p.capacity, args + [m.n_spheres])
        elif self.pair_threads == "gather":  # per slot into the slots, then per sphere into the loads
            self._cache.launch(contacts.pair_slot_loads, p.capacity, args[:16] + [p.slot_loads] + args[17:]
                               + [m.n_spheres])
            self._cache.chunked(contacts.gather_pair_loads, m.n_spheres,
                                [m.spheres, p.offsets, p.counts, p.nbr, p.by_partner, p.partner_start, p.slot_loads,
                                 loads_state.loads])
        else:
            self._cache.chunked(contacts.pair_forces, m.n_spheres, args)
        if m.n_walls:
            # over the list's capacity: the kernel stops at the device count, no host value needed
            self._cache.chunked(contacts.wall_forces, m.n_spheres,
                           [kin_state.kin, m.spheres, m.bodies, m.pairs, m.walls, hist_in.wall_hist, hist_out.wall_hist,
                            self.dt, self.contact_options, loads_state.loads, self.near, self.near_count,
                            self.near_records, control.arrays])

    # ---------------------------------------------------------------- one step, as device work
    def _step(self, state_in, state_out, control):
        """Issue one step ``state_in`` -> ``state_out`` if the run goes on (a device condition):
        the same launches whether they are captured into a graph or run at once."""
        self._cache.cond(self._run, self._step_body, state_in=state_in, state_out=state_out, control=control)

    def _step_body(self, state_in, state_out, control):
        self._cache.cond(self._flags, self._rebuild_body, state_in=state_in, state_out=state_out, control=control)
        self._advance_body(state_in, state_out, control)

    def _rebuild_body(self, state_in, state_out, control):
        self.rebuild_lists(state_in, state_out, control, check=False)
        self._cache.launch(integrate.set_flag, 1, [self._need_loads, 0, 1])
        # a list that did not fit stops the run (only a rebuild can overflow). The step's kernels
        # still run, with no condition around them (on CUDA a condition is a graph node of some
        # 7 us, bench/graph_nodes.py): on the slots that fit, into the spare state and the loads
        # and wall forces that the retaken step computes anew; end_step, which alone commits a
        # step (the clock), does nothing once the run has stopped
        self._cache.launch(integrate.stop_on_overflow, 1, [self._run, self.pairs.status])

    def _initial_loads(self, state_in, state_out, control):
        # loads of the initial configuration; the history written here is discarded
        self._update_walls(control, 0)
        self.compute_loads(state_in, state_in, state_out, state_in, control)

    def _advance_body(self, state_in, state_out, control):
        m = self.model
        dt = self.dt
        L = self._cache
        frozen = control.arrays.world_frozen
        verlet = self.options.integrator == "verlet"
        begin = [self._flags, state_in.removed, state_out.removed]
        clearing = not verlet and clears_in_begin_step(m.device)  # the loads this step adds to: state_in's
        if clearing:
            L.launch(integrate.begin_step_clearing, max(self._flags.shape[0], m.n_worlds, m.n_bodies, m.n_walls),
                     begin + [state_in.loads.f, state_in.loads.t, m.walls.force])
        else:
            L.launch(integrate.begin_step, max(self._flags.shape[0], m.n_worlds), begin)
        integ = [m.domain_lo, m.domain_hi, state_out.removed, self._flags, frozen, self.pairs.x_ref,
                 0.5 * self.pairs.skin, 1 if m.sphere_orientation else 0, self._run]
        # the step's last wall update asks for new lists if a wall may have gone half the skin by
        # the step after next (the next step evaluates wall contacts at t_out (euler) or t_out + dt
        # (verlet)); the flags it sets were reset by begin_step above
        if not verlet:
            self._update_walls(control, 0, drift_offset=2)
            self.compute_loads(state_in, state_in, state_out, state_in, control, cleared=clearing)
            L.chunked(integrate.advance_bodies, m.n_bodies,
                      [m.bodies, m.spheres, state_in.kin, state_in.loads, self.gravity, dt, dt, state_out.kin] + integ)
        else:
            L.cond(self._need_loads, self._initial_loads, state_in=state_in, state_out=state_out, control=control)
            L.chunked(integrate.advance_bodies, m.n_bodies,
                      [m.bodies, m.spheres, state_in.kin, state_in.loads, self.gravity, dt, 0.5 * dt,
                       state_out.kin] + integ)
            self._update_walls(control, 1, drift_offset=2)
            self.compute_loads(state_out, state_in, state_out, state_out, control)
            L.chunked(integrate.verlet_kick, m.n_bodies, [m.bodies, state_out.loads, self.gravity, dt, state_out.kin,
                                                          frozen])
        L.launch(integrate.end_step, 1, [self._run, self._flags, self._need_loads, m.bodies.world, 1 if verlet else 0])

    def _two_steps(self, a, b, control):
        """The body of a captured loop of steps (:meth:`LaunchCache.loop` over the run's flag):
        the loop tests the flag before its body, so the first step needs no condition of its
        own (on CUDA each condition is a graph node of some 7 us, bench/graph_nodes.py)."""
        self._step_body(a, b, control)
        self._step(b, a, control)

    # ---------------------------------------------------------------- runs of steps
    def _fingerprint(self, a, b, control) -> tuple:
        """The arrays a captured graph holds that the host may replace (a list's growth, a
        restored snapshot, State.copy_from): a graph whose fingerprint changed is captured again."""
        p = self.pairs
        return (p.capacity, p.nbr.ptr, p.owner.ptr, p.r_star.ptr, p.m_star.ptr, p.i_star.ptr, p._old_nbr.ptr,
                p._old_xi.ptr, p._old_mr.ptr, a.pair_xi.ptr, a.pair_mr.ptr, b.pair_xi.ptr, b.pair_mr.ptr,
                id(control.arrays))

    def attach(self, checks):
        """Carry the per-world checks ``checks`` (a :class:`dem.settling.SettleChecks`; None:
        none) in every run from now on; graphs are captured again."""
        if checks is not None:
            checks.solver = self
        self.checks = checks
        self._cache.clear()

    def _issue(self, a, b, control):
        """A launch's steps from ``a``: the loop of two steps a -> b -> a, or with checks
        attached their segments around it (the graph's body, or eagerly the launches)."""
        if self.checks is None:
            self._cache.loop(self._run, self._two_steps, a=a, b=b, control=control)
        else:
            self.checks.issue(self, a, b, control)

    def _graph(self, a, b, control):
        """The captured launch of steps from ``a`` (:meth:`_issue`)."""
        key = (id(a), id(b))
        fp = self._fingerprint(a, b, control) + (None if self.checks is None else id(self.checks.trace),)
        hit = self._cache.graphs.get(key)
        if hit is not None and hit[0] == fp:
            return hit[1]
        if hit is not None:  # arrays were replaced: drop every recording that holds them
            self._cache.clear()
        graph = self._cache.capture(lambda: self._issue(a, b, control))
        self._cache.graphs[key] = (fp, graph, a, b)  # the states stay referenced: their ids stay unique
        return graph

    def _read_run(self) -> np.ndarray:
        if self._run_view is not None:
            return self._run_view
        wp.copy(self._run_pinned, self._run)
        wp.synchronize_device(self.model.device)
        return self._run_pinned.numpy()

    def _write_run(self, r: np.ndarray):
        if self._run_view is not None:
            self._run_view[:] = r
        else:
            self._run_pinned.numpy()[:] = r
            wp.copy(self._run, self._run_pinned)

    def run(self, state, spare, control, steps: int, captured: bool | None = None) -> RunResult:
        """Advance ``state`` (double-buffered with ``spare``) by up to ``steps`` steps under
        ``control``, in launches of the policy's size: a captured graph replayed (``captured``,
        the policy's default) or eager launches. The host writes the run's record and reads
        it once per launch; a neighbour-list overflow is handled in between (the list grows,
        the graph is captured again, the run goes on: the same trajectory). Stops early at a
        step that makes a body non-finite: the result's ``error`` says which, with the last
        finite state as ``state``."""
        steps = int(steps)
        done = 0
        if captured is None:
            captured = self.policy.captured
        while done < steps:
            k = self.policy.steps_per_launch(steps - done)
            if not self.pairs.valid:  # a first build (or one after the list was resized): one eager step
                self._rebuild = True
                k = 1
            for st in (state, spare):  # no array may be replaced inside a launch
                st.ensure_pair_capacity(self.pairs.capacity, keep=True)
            graph = captured and self.pairs.valid and self.policy.captured
            if graph:
                try:
                    g = self._graph(state, spare, control)
                except Exception as e:  # a device that cannot capture this: eager from now on
                    self._cache.clear()
                    self.policy.fall_back(e)
                    graph = False
            r = self._run_host
            r[:] = 0
            r[RUN], r[CLOCK], r[TARGET], r[BAD_BODY] = 1, state.step, state.step + k, integrate.NO_BAD_BODY
            r[integrate.COPY_PARKED] = 1  # the host may have written either buffer since the last run
            self._write_run(r)
            if graph:
                self._cache.replay(g)
            else:
                self._eager(state, spare, control, k)
            r = self._read_run().copy()
            n = int(r[CLOCK]) - state.step
            if n:  # the host's clock: the time summed step by step, as an eager loop would
                t, dt, s0 = state.time, self.dt, state.step
                for _ in range(n - 1):
                    t += dt
                if n % 2:
                    state, spare = spare, state
                spare.time, spare.step = t, s0 + n - 1
                state.time, state.step = t + dt, s0 + n
            done += n
            if r[REMOVED_ANY]:
                log.debug("step %d: bodies left the domain; removed so far per world: %s", state.step,
                          state.removed.numpy().tolist())
            stop = int(r[STOP])
            if stop == STOP_BAD:
                b, world, step = int(r[BAD_BODY]), int(r[BAD_WORLD]), int(r[BAD_STEP])
                err = NonFiniteStateError(
                    f"non-finite position or velocity at step {step} (t = {state.time + self.dt:.6g} s): "
                    f"world {world}, body {b}; the last finite state is kept (time step too large or overlapping "
                    "input?)", world, b, step)
                return RunResult(state, spare, done, err)
            if stop == STOP_HOST:
                return RunResult(state, spare, done, None, host_stop=True)
            if stop == STOP_OVERFLOW:
                self._recover(state, spare)
        return RunResult(state, spare, done, None)

    def _eager(self, a, b, control, k: int):
        """``k`` steps from ``a``, launched one by one (the run's record read after each);
        with checks attached, their segments issued from Python."""
        if self.checks is not None:
            self._issue(a, b, control)
            return
        for _ in range(k):
            self._step(a, b, control)
            if not self._read_run()[RUN]:
                return
            a, b = b, a

    def _recover(self, state, spare):
        """After a run stopped on a neighbour-list overflow (at the rebuild from ``state``):
        grow the list and both states' history, list again, and go on with the step."""
        self.pairs.recover(state)
        spare.ensure_pair_capacity(self.pairs.capacity)
        self._rebuild = False  # the rebuild is done; the step goes on from there

    def step(self, state_in, state_out, control):
        """Advance ``state_in`` by ``self.dt`` into ``state_out`` under ``control`` (a
        :class:`dem.control.Control`: wall motion starts, frozen worlds), eagerly. Raises
        :class:`NonFiniteStateError` if a body's state became non-finite (``state_in`` is then
        the last finite state)."""
        res = self.run(state_in, state_out, control, 1, captured=False)
        if res.error is not None:
            raise res.error

    def refresh_loads(self):
        """Recompute the loads at the next step without rebuilding any list (after bodies
        were deactivated in place: the contact kernels skip them)."""
        self._forces_valid = False

    def invalidate(self):
        """Force a neighbour-list rebuild and fresh loads at the next step (after editing a state)."""
        self._rebuild = True
        self._forces_valid = False
