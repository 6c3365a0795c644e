"""Stop on nonsense: a speed bound a scene cannot exceed, and bodies lost from the domain.

:class:`SpeedGuard` is checked once per chunk (a small reduction kernel over the bodies,
never inside the per-step kernels; a body that left the domain keeps its last velocity,
so one that flew out between two checks is caught too). The bound of each world is

    v_max = margin * (sqrt(2 |g| H) + v_walls + v_0) + floor

with H the world's height along gravity (its domain where finite, else the extent of
its bodies and walls), v_walls the fastest point of a prescribed wall motion, v_0 the
fastest initial body; ``margin`` = 2 and ``floor`` = 1 m/s by default. A body above it
raises :class:`UnstableRunError` naming the step, world, body, speed and the likely
cause (a time step above 0.4 T_R, or initial overlaps).

:func:`removed_fraction` is the share of each world's inserted bodies that left its
domain; callers compare it with a stated limit (a warning, an error with ``--strict``).
"""

import math

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: no adjoint code

from .layout import Bodies, Kinematics
from .precision import real


class UnstableRunError(RuntimeError):
    """A body moves faster than anything the scene can produce."""


class LostParticlesError(RuntimeError):
    """More than the allowed fraction of a world's bodies left its domain."""


@wp.kernel
def _max_speed(kin: Kinematics, bo: Bodies, out: wp.array(dtype=real)):
    # every body: an inactive one keeps the velocity it had when it left the domain (or was
    # removed), so a body that flew out between two checks is still seen
    b = wp.tid()
    wp.atomic_max(out, bo.world[b], wp.length(kin.body_v[b]))


def _wall_speed(w) -> float:
    """Largest speed of a point of wall ``w`` under its prescribed motion (m/s)."""
    mo = w.motion
    v = max((float(np.linalg.norm(e[1])) for e in mo.translation), default=0.0)
    om = max((abs(float(e[1])) for e in mo.rotation), default=0.0)
    if om == 0.0:
        return v
    c = np.asarray(w.center, float) - np.asarray(mo.pivot, float)
    if w.kind == "mesh":
        arm = float(np.max(np.linalg.norm(np.asarray(w.vertices, float) - np.asarray(mo.pivot, float), axis=1)))
    else:
        arm = float(np.linalg.norm(c) + np.linalg.norm(np.asarray(w.size, float)))
    return v + om * arm


class SpeedGuard:
    """Per-world speed bound of a model, checked against a state once per chunk.

    Parameters
    ----------
    model : dem.model.Model
    state : dem.state.State
        The initial state (its body speeds count in v_0).
    dt : float
        The run's time step (for the likely cause).
    margin : float
        Factor on the physical bound (default 2).
    floor : float
        Added speed (m/s, default 1), so that a scene at rest is not held to zero.
    """

    def __init__(self, model, state, dt: float, margin: float = 2.0, floor: float = 1.0):
        self.model = model
        self.dt = float(dt)
        W = model.n_worlds
        g = float(np.linalg.norm(model.gravity))
        gdir = np.asarray(model.gravity, float) / g if g > 0 else np.array([0.0, 0.0, -1.0])
        bw = model.host["body_world"]
        x = state.positions()
        v = np.linalg.norm(state.velocities(), axis=1)
        lo = model.domain_lo.numpy().astype(float)
        hi = model.domain_hi.numpy().astype(float)
        self.height = np.zeros(W)
        self.v_walls = np.zeros(W)
        self.v0 = np.zeros(W)
        for w in range(W):
            pts = [x[bw == w]]
            for spec in model.wall_specs:
                if spec.world == w:
                    self.v_walls[w] = max(self.v_walls[w], _wall_speed(spec))
                    if spec.kind != "plane":
                        pts.append(np.atleast_2d(np.asarray(spec.vertices if spec.kind == "mesh" else spec.center, float)))
            span = float(abs((hi[w] - lo[w]) @ gdir))
            if not math.isfinite(span) or span > 1e20:  # no finite domain: the extent of bodies and walls
                p = np.concatenate([q.reshape(-1, 3) for q in pts]) if any(len(q) for q in pts) else np.zeros((1, 3))
                span = float(np.ptp(p @ gdir)) + 2.0 * (model.host["sphere_radius"].max() if model.n_spheres else 0.0)
            self.height[w] = span
            sel = bw == w  # waiting bodies too: they keep their given velocity until inserted
            self.v0[w] = float(v[sel].max()) if sel.any() else 0.0
        self.v_fall = np.sqrt(2.0 * g * self.height)
        self.limit = margin * (self.v_fall + self.v_walls + self.v0) + floor
        self.margin = margin
        self._out = wp.zeros(W, dtype=real, device=model.device)
        self.t_r = model.rayleigh_time() if model.n_spheres else math.inf
        self.initial_overlap = None  # set by the caller: largest initial overlap / radius

    def world_max_speed(self, state) -> np.ndarray:
        """Largest body speed per world (m/s); inactive bodies count with their last velocity."""
        m = self.model
        self._out.zero_()
        if m.n_bodies:
            wp.launch(_max_speed, m.n_bodies, inputs=[state.kin, m.bodies, self._out], device=m.device)
        return self._out.numpy().astype(float)

    def check(self, state) -> None:
        """Raise :class:`UnstableRunError` if a body of ``state`` exceeds its world's bound."""
        vmax = self.world_max_speed(state)
        bad = np.nonzero(vmax > self.limit)[0]
        if len(bad) == 0:
            return
        w = int(bad[0])
        v = np.linalg.norm(state.velocities(), axis=1)
        v = np.where(self.model.host["body_world"] == w, v, -1.0)
        b = int(np.argmax(v))
        how = "moves at" if state.active()[b] else "left the domain (or was removed) at"
        raise UnstableRunError(
            f"unstable: body {b} of world {w} {how} {v[b]:.4g} m/s by step {state.step} (t = {state.time:.6g} s), "
            f"above the {self.limit[w]:.3g} m/s bound of what this scene can produce ({self.margin:g} x (free fall from "
            f"{self.height[w]:.3g} m: {self.v_fall[w]:.3g} m/s + wall speeds {self.v_walls[w]:.3g} m/s + initial speeds {self.v0[w]:.3g} m/s) + "
            f"1 m/s); likely cause: {self.likely_cause()}")

    def likely_cause(self) -> str:
        """The most likely reason for an instability of this run."""
        ratio = self.dt / self.t_r
        if ratio > 0.4:
            return (f"the time step dt = {self.dt:.3g} s is {ratio:.2f} T_R (Rayleigh time {self.t_r:.3g} s), above "
                    f"the stable 0.4 T_R; remove force_dt or choose dt <= {0.4 * self.t_r:.3g} s")
        if self.initial_overlap is not None and self.initial_overlap > 0.05:
            return (f"initial overlaps of up to {100 * self.initial_overlap:.0f} % of a radius release their elastic "
                    f"energy; insert the particles apart (or --separate-overlaps)")
        return (f"the time step dt = {self.dt:.3g} s ({ratio:.2f} T_R) is too large for the contacts' stiffness, or "
                f"particles were inserted overlapping; try a smaller dt")


def removed_fraction(model, state) -> np.ndarray:
    """Per world: the bodies removed (left the domain) over the bodies built in it."""
    n = np.bincount(model.host["body_world"], minlength=model.n_worlds).astype(float)
    return state.removed_counts() / np.maximum(n, 1.0)
