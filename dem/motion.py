"""Prescribed rigid motion of a wall: translation and rotation about an axis, each
with a piecewise-constant velocity schedule.

A schedule is a list of ``(t_start, value)`` pairs sorted by time: from ``t_start``
until the next entry's start the velocity is ``value``; before the first entry it is
zero, after the last it stays at the last value. Translation velocities are vectors
in m/s; angular velocities are scalars in rad/s about ``axis`` through ``pivot``
(right-hand rule). The pivot moves with the translation.

A point with position ``X0`` at t = 0 is at ``pivot + d(t) + R(t) (X0 - pivot)``,
where ``d(t)`` is the integrated translation and ``R(t)`` the rotation by the
integrated angle about ``axis``.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .validation import check_finite, check_unit_vector, check_vector


def _check_schedule(name: str, schedule, vector: bool) -> tuple:
    out = []
    last = -math.inf
    for k, entry in enumerate(schedule):
        if not isinstance(entry, (tuple, list)) or len(entry) != 2:
            raise ValueError(f"{name}[{k}] = {entry!r} is not allowed; each entry must be (t_start, velocity)")
        t = check_finite(f"{name}[{k}] t_start", entry[0])
        if t < last:
            raise ValueError(f"{name}[{k}] t_start = {t:g} is earlier than the previous entry ({last:g}); entries must be sorted by time")
        last = t
        val = check_vector(f"{name}[{k}] velocity", entry[1], 3) if vector else check_finite(f"{name}[{k}] angular velocity", entry[1])
        out.append((t, val))
    return tuple(out)


@dataclass(frozen=True)
class Motion:
    """Prescribed motion of one wall.

    Parameters
    ----------
    translation : sequence of (t_start, (vx, vy, vz))
        Translational velocity schedule, m/s.
    rotation : sequence of (t_start, omega)
        Angular velocity schedule about ``axis`` through ``pivot``, rad/s.
    pivot : (3,) float
        A point of the rotation axis at t = 0, m.
    axis : (3,) float
        Direction of the rotation axis (normalised on entry).
    held : bool
        If True, the schedules' time 0 is the step at which
        :meth:`dem.simulation.Simulation.start_motion` is called (a door that opens when a
        stage ends); until then the wall rests at its pose of time 0. If False (default),
        time 0 is the start of the run.

    Examples
    --------
    A door that slides up at 0.2 m/s from t = 0.5 s for 1 s:

    >>> door = Motion(translation=[(0.5, (0, 0, 0.2)), (1.5, (0, 0, 0))])
    >>> d, R, v, w = door.pose(1.0)
    >>> [round(float(c), 6) for c in d]
    [0.0, 0.0, 0.1]
    """

    translation: tuple = field(default=())
    rotation: tuple = field(default=())
    pivot: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (0.0, 0.0, 1.0)
    held: bool = False

    def __post_init__(self):
        if not isinstance(self.held, bool):
            raise ValueError(f"motion held = {self.held!r} is not allowed; use true or false")
        object.__setattr__(self, "translation", _check_schedule("motion translation", self.translation, True))
        object.__setattr__(self, "rotation", _check_schedule("motion rotation", self.rotation, False))
        object.__setattr__(self, "pivot", check_vector("motion pivot", self.pivot))
        object.__setattr__(self, "axis", check_unit_vector("motion axis", self.axis))

    @property
    def is_static(self) -> bool:
        """True if every velocity of both schedules is zero."""
        return all(all(c == 0.0 for c in v) for _, v in self.translation) and all(w == 0.0 for _, w in self.rotation)

    def pose(self, t: float):
        """Displacement d (3,), rotation matrix R (3,3), translational velocity v (3,)
        and angular velocity vector w (3,) at time ``t``."""
        d = np.zeros(3)
        v = np.zeros(3)
        for k, (t0, vel) in enumerate(self.translation):
            t1 = self.translation[k + 1][0] if k + 1 < len(self.translation) else math.inf
            span = min(t, t1) - t0
            if span > 0.0:
                d += np.asarray(vel) * span
            if t0 <= t < t1:
                v = np.asarray(vel, dtype=float)
        angle = 0.0
        omega = 0.0
        for k, (t0, w) in enumerate(self.rotation):
            t1 = self.rotation[k + 1][0] if k + 1 < len(self.rotation) else math.inf
            span = min(t, t1) - t0
            if span > 0.0:
                angle += w * span
            if t0 <= t < t1:
                omega = w
        return d, rotation_matrix(self.axis, angle), v, np.asarray(self.axis) * omega

    def transform(self, points, t: float):
        """Positions at time ``t`` of points given at t = 0, shape (n, 3)."""
        d, R, _, _ = self.pose(t)
        p = np.asarray(self.pivot)
        return p + d + (np.asarray(points, dtype=float) - p) @ R.T


STATIC = Motion()


def rotation_matrix(axis, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)
