"""Solver: advances a State by one time step into another (double buffering).

One step (symplectic Euler): wall poses at t -> pair contacts -> wall contacts ->
integration into the output state -> neighbour-list validity check. Velocity
Verlet is available as an option (half kick, drift, contacts at the new
positions, half kick).
"""

import logging
from dataclasses import dataclass

import warp as wp

from . import contacts, integrate
from .contact_laws import ContactOptions
from .collision import PairList
from .launch import LaunchCache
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
        Grid cell edge (m); default median diameter + skin.
    pair_capacity : int, optional
        Initial capacity of the neighbour list (partner slots); default one per sphere. The
        list grows by itself when a rebuild does not fit; a capacity large enough from the
        start saves those regrowths (and, on a GPU, the graph captures they cost).
    block_dim : int
        CUDA threads per block of the contact and integration kernels (a multiple of 32
        from 32 to 1024; default 256). A tuning knob for the GPU: results do not depend on
        it, and the CPU ignores it.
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
        self.pairs = PairList(model, skin, opt.cell_size, opt.pair_capacity, launcher=self._cache)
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
        self._flags = wp.zeros(4, dtype=wp.int32, device=dev)
        self._rebuild = True
        self._forces_valid = False

    # ---------------------------------------------------------------- stages
    def update_walls(self, control, step: int):
        """Wall poses at ``step`` (motions timed by ``control``, a :class:`dem.control.Control`)."""
        m = self.model
        if m.n_walls and m.has_moving_walls:
            self._cache.launch(contacts.wall_poses, m.n_walls, [m.walls, control.arrays, int(step), self.dt], vary=2)

    def rebuild_lists(self, state, spare, control, check: bool = True):
        """Rebuild the neighbour list and the list of spheres near walls from ``state``
        (``spare`` is the other buffer, whose wall-contact counts are cleared too).

        Nothing is allocated and nothing read back unless the neighbour list overflows: with
        ``check`` (eager stepping) the overflow flag is read and handled here; without (a
        captured graph), the caller reads ``self.pairs.status`` and calls
        ``self.pairs.recover(state)`` (see :class:`dem.collision.PairList`)."""
        m = self.model
        self.pairs.rebuild(state, check=check)
        spare.ensure_pair_capacity(self.pairs.capacity)
        if m.n_walls and m.n_spheres:
            self.update_walls(control, state.step)
            if m.has_moving_walls:
                wp.copy(m.walls.path_ref, m.walls.path)
            L = self._cache
            ns = m.n_spheres
            L.launch(contacts.wall_candidates, ns,
                     [state.kin, m.spheres, m.bodies, m.pairs, m.walls, state.wall_hist, self.pairs.skin, self.dt,
                      self.contact_options, state.loads, self.wall_cand, self.wall_ncand])
            L.launch(contacts.near_wall_flags, ns, [self.wall_ncand, self._near_flag, state.wall_hist, spare.wall_hist])
            wp.utils.array_scan(self._near_flag, self._near_pos, inclusive=False)
            L.launch(contacts.near_wall_scatter, ns, [self._near_flag, self._near_pos, self.near, self.near_count])

    @property
    def n_near(self) -> int:
        """Spheres in the near-wall list (a read from the device)."""
        return int(self.near_count.numpy()[0])

    def compute_loads(self, kin_state, hist_in, hist_out, loads_state, control):
        """Contact loads at ``kin_state``'s configuration into ``loads_state.loads``; history in -> out."""
        m = self.model
        loads_state.loads.f.zero_()
        loads_state.loads.t.zero_()
        if m.n_walls:
            m.walls.force.zero_()
        hist_out.ensure_pair_capacity(self.pairs.capacity)
        if m.n_spheres == 0:
            return
        p = self.pairs
        self._cache.chunked(contacts.pair_forces, m.n_spheres,
                       [kin_state.kin, m.spheres, m.bodies, m.pairs, p.offsets, p.counts, p.nbr, hist_in.pair_xi,
                        hist_in.pair_mr, hist_out.pair_xi, hist_out.pair_mr, self.dt, self.contact_options,
                        loads_state.loads, control.arrays.world_frozen])
        if m.n_walls:
            # over the list's capacity: the kernel stops at the device count, no host value needed
            self._cache.chunked(contacts.wall_forces, m.n_spheres,
                           [kin_state.kin, m.spheres, m.bodies, m.pairs, m.walls, hist_in.wall_hist, hist_out.wall_hist,
                            self.dt, self.contact_options, loads_state.loads, self.near, self.near_count,
                            self.wall_cand, self.wall_ncand, control.arrays.world_frozen])

    def step(self, state_in, state_out, control):
        """Advance ``state_in`` by ``self.dt`` into ``state_out`` under ``control`` (a
        :class:`dem.control.Control`: wall motion starts, frozen worlds)."""
        m = self.model
        dt = self.dt
        frozen = control.arrays.world_frozen
        if self._rebuild or not self.pairs.valid:
            self._cache.clear()
            self.rebuild_lists(state_in, state_out, control)
            self._rebuild = False
            self._forces_valid = False
        self._cache.launch(integrate.begin_step, max(self._flags.shape[0], m.n_worlds),
                           [self._flags, state_in.removed, state_out.removed])
        integ = [m.domain_lo, m.domain_hi, state_out.removed, self._flags, frozen]
        if self.options.integrator == "euler":
            self.update_walls(control, state_in.step)
            self.compute_loads(state_in, state_in, state_out, state_in, control)
            self._cache.chunked(integrate.advance_bodies, m.n_bodies,
                                [m.bodies, m.spheres, state_in.kin, state_in.loads, self.gravity, dt, dt,
                                 state_out.kin] + integ)
        else:
            if not self._forces_valid:
                # loads of the initial configuration; the history written here is discarded
                self.update_walls(control, state_in.step)
                self.compute_loads(state_in, state_in, state_out, state_in, control)
            self._cache.chunked(integrate.advance_bodies, m.n_bodies,
                           [m.bodies, m.spheres, state_in.kin, state_in.loads, self.gravity, dt, 0.5 * dt,
                            state_out.kin] + integ)
            self.update_walls(control, state_in.step + 1)
            self.compute_loads(state_out, state_in, state_out, state_out, control)
            self._cache.chunked(integrate.verlet_kick, m.n_bodies,
                                [m.bodies, state_out.loads, self.gravity, dt, state_out.kin, frozen])
            self._forces_valid = True
        self.pairs.needs_rebuild(state_out, self._flags, self._cache)
        if m.n_walls and m.has_moving_walls:
            # the next step evaluates wall contacts at t_out (euler) or t_out + dt (verlet)
            self._cache.launch(contacts.wall_drift_flag, m.n_walls,
                               [m.walls, control.arrays, state_in.step + 2, dt, 0.5 * self.pairs.skin, self._flags],
                               vary=2)
        state_out.time = state_in.time + dt
        state_out.step = state_in.step + 1
        flags = self._flags.numpy()
        if flags[integrate.FLAG_BAD_BODY] != integrate.NO_BAD_BODY:
            b = int(flags[integrate.FLAG_BAD_BODY])
            world = int(m.host["body_world"][b])
            raise NonFiniteStateError(
                f"non-finite position or velocity at step {state_out.step} (t = {state_out.time:.6g} s): "
                f"world {world}, body {b}; the last finite state is kept (time step too large or overlapping input?)",
                world, b, state_out.step,
            )
        if flags[integrate.FLAG_REMOVED]:
            log.debug("step %d: bodies left the domain; removed so far per world: %s", state_out.step,
                     state_out.removed.numpy().tolist())
        self._rebuild = bool(flags[integrate.FLAG_REBUILD])

    def refresh_loads(self):
        """Recompute the loads at the next step without rebuilding any list (after bodies
        were deactivated in place: the contact kernels skip them)."""
        self._forces_valid = False

    def invalidate(self):
        """Force a neighbour-list rebuild and fresh loads at the next step (after editing a state)."""
        self._rebuild = True
        self._forces_valid = False
