"""State: the time-dependent arrays of a simulation (double-buffered by the solver).

A State holds body positions, orientations, velocities and angular momenta, the
world positions of all spheres, the force accumulators, and the contact history
(tangential springs and rolling torques) of particle-particle and particle-wall
contacts. Pair-contact history is indexed by the neighbour list
(:class:`dem.collision.PairList`) that produced it.
"""

import numpy as np
import warp as wp

from .layout import Kinematics, Loads, WallHistory, WallSlot
from .precision import quat, vec3

MAX_WALL_CONTACTS = 8  # wall-contact slots per sphere


class State:
    """Arrays of one time level on the model's device."""

    def __init__(self, model):
        dev = model.device
        nb, ns = model.n_bodies, model.n_spheres
        self.n_bodies, self.n_spheres = nb, ns
        self.device = dev
        self.time = 0.0
        self.step = 0
        k = Kinematics()
        k.body_x = wp.zeros(nb, dtype=vec3, device=dev)
        k.body_q = wp.zeros(nb, dtype=quat, device=dev)
        k.body_v = wp.zeros(nb, dtype=vec3, device=dev)
        k.body_w = wp.zeros(nb, dtype=vec3, device=dev)
        k.body_L = wp.zeros(nb, dtype=vec3, device=dev)
        k.body_active = wp.zeros(nb, dtype=wp.int32, device=dev)
        # where every body is one sphere at its centre (Model.spheres_are_bodies), the sphere
        # positions are the body positions: one array, which the integration writes once per
        # body (it stores x to both names, the same address) and the contact kernels read once
        k.sphere_x = k.body_x if model.spheres_are_bodies else wp.zeros(ns, dtype=vec3, device=dev)
        k.body_x_carry = wp.zeros(nb, dtype=vec3, device=dev)
        k.body_q_carry = wp.zeros(nb, dtype=quat, device=dev)
        self.kin = k
        ld = Loads()
        ld.f = wp.zeros(nb, dtype=vec3, device=dev)
        ld.t = wp.zeros(nb, dtype=vec3, device=dev)
        self.loads = ld
        wh = WallHistory()
        wh.count = wp.zeros(ns, dtype=wp.int32, device=dev)
        empty = np.zeros(ns * MAX_WALL_CONTACTS, dtype=np.dtype(WallSlot.numpy_dtype()))
        empty["wall"] = -1
        wh.slot = wp.array(empty, dtype=WallSlot, device=dev)
        self.wall_hist = wh
        self.pair_xi = wp.zeros(0, dtype=vec3, device=dev)
        self.pair_mr = wp.zeros(0, dtype=vec3, device=dev)
        self.removed = wp.zeros(model.n_worlds, dtype=wp.int32, device=dev)

    @classmethod
    def from_host(cls, model, h: dict) -> "State":
        """Initial state from the builder's arrays (omega given, L = R I R^T omega)."""
        from .builder import quat_to_matrix

        st = cls(model)
        dev = model.device
        q = h["body_q"]
        R = quat_to_matrix(q) if len(q) else np.zeros((0, 3, 3))
        I = h["body_inertia"]
        w = h["body_omega"]
        w_body = np.einsum("nji,nj->ni", R, w) if len(q) else w  # R^T w
        L = np.einsum("nij,nj->ni", R, I * w_body) if len(q) else w
        st.kin.body_x.assign(wp.array(h["body_x"], dtype=vec3, device=dev))
        st.kin.body_q.assign(wp.array(q, dtype=quat, device=dev))
        st.kin.body_v.assign(wp.array(h["body_v"], dtype=vec3, device=dev))
        st.kin.body_w.assign(wp.array(w, dtype=vec3, device=dev))
        st.kin.body_L.assign(wp.array(L, dtype=vec3, device=dev))
        st.kin.body_active.assign(wp.array(h["body_active"], dtype=wp.int32, device=dev))
        if model.n_spheres and st.kin.sphere_x is not st.kin.body_x:
            sb = h["sphere_body"]
            xs = h["body_x"][sb] + np.einsum("nij,nj->ni", R[sb], h["sphere_offset"])
            st.kin.sphere_x.assign(wp.array(xs, dtype=vec3, device=dev))
        return st

    def wall_history(self) -> dict:
        """The wall-contact slots on the host, sphere by sphere (entry s * MAX_WALL_CONTACTS + m
        for slot m of sphere s; the device keeps them slot-major, see
        :class:`dem.layout.WallHistory`): ``count`` (S,), ``wall``, ``sub`` (S * slots,), ``xi``,
        ``mr`` (S * slots, 3)."""
        wh, ns = self.wall_hist, self.n_spheres
        out = {"count": wh.count.numpy().copy()}
        rec = wh.slot.numpy()  # structured: one record per slot (dem.layout.WallSlot)
        for name in ("wall", "sub", "xi", "mr"):
            a = np.asarray(rec[name])
            out[name] = np.ascontiguousarray(a.reshape((MAX_WALL_CONTACTS, ns) + a.shape[1:]).swapaxes(0, 1)).reshape(a.shape)
        return out

    def set_wall_history(self, count, wall, sub, xi, mr):
        """Set the wall-contact slots from host arrays laid out as :meth:`wall_history` gives them."""
        wh, ns = self.wall_hist, self.n_spheres
        wh.count.assign(np.asarray(count, dtype=np.int32))
        rec = np.zeros(ns * MAX_WALL_CONTACTS, dtype=np.dtype(WallSlot.numpy_dtype()))
        for name, a in (("wall", wall), ("sub", sub), ("xi", xi), ("mr", mr)):
            a = np.asarray(a)
            rec[name] = np.ascontiguousarray(a.reshape((ns, MAX_WALL_CONTACTS) + a.shape[1:]).swapaxes(0, 1)).reshape(a.shape)
        wh.slot.assign(wp.array(rec, dtype=WallSlot, device=self.device))

    def ensure_pair_capacity(self, n: int, keep: bool = False):
        """Grow the pair-history arrays to hold at least ``n`` entries (the neighbour list's
        capacity); their contents are kept only with ``keep``. Does nothing (allocates
        nothing) when they are large enough, which is every step without a list overflow."""
        have = self.pair_xi.shape[0]
        if have < n:
            cap = max(n, int(1.25 * have) + 16)
            xi = wp.zeros(cap, dtype=vec3, device=self.device)
            mr = wp.zeros(cap, dtype=vec3, device=self.device)
            if keep and have:
                wp.copy(xi, self.pair_xi, count=have)
                wp.copy(mr, self.pair_mr, count=have)
            self.pair_xi, self.pair_mr = xi, mr

    # ---------------------------------------------------------------- host views
    def positions(self) -> np.ndarray:
        """Centres of mass of ALL bodies (n_bodies, 3), m, indexed by body id.

        Bodies that are not active (waiting to be inserted, left the domain, or removed)
        are included with their last position; mask with :meth:`active`, or use
        :meth:`active_positions` for the live bodies only."""
        return self.kin.body_x.numpy().astype(float)

    def active_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """(body ids, centres of mass) of the active bodies only: ((n,), (n, 3)), m."""
        ids = np.nonzero(self.active())[0]
        return ids, self.positions()[ids]

    def velocities(self) -> np.ndarray:
        return self.kin.body_v.numpy().astype(float)

    def angular_velocities(self) -> np.ndarray:
        return self.kin.body_w.numpy().astype(float)

    def orientations(self) -> np.ndarray:
        """Unit quaternions (x, y, z, w), principal frame to world."""
        return self.kin.body_q.numpy().astype(float)

    def sphere_positions(self) -> np.ndarray:
        return self.kin.sphere_x.numpy().astype(float)

    def active(self) -> np.ndarray:
        return self.kin.body_active.numpy().astype(bool)

    def removed_counts(self) -> np.ndarray:
        """Bodies removed so far per world (left their world's domain)."""
        return self.removed.numpy().astype(int)

    def copy_from(self, other: "State"):
        """Make this state an exact copy of ``other`` (same model)."""
        for name in ("body_x", "body_q", "body_v", "body_w", "body_L", "body_active", "sphere_x", "body_x_carry",
                     "body_q_carry"):
            getattr(self.kin, name).assign(getattr(other.kin, name))
        for name in ("f", "t"):
            getattr(self.loads, name).assign(getattr(other.loads, name))
        for name in ("count", "slot"):
            getattr(self.wall_hist, name).assign(getattr(other.wall_hist, name))
        self.pair_xi = wp.clone(other.pair_xi)
        self.pair_mr = wp.clone(other.pair_mr)
        self.removed.assign(other.removed)
        self.time = other.time
        self.step = other.step
