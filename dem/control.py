"""Control: the prescribed inputs of a run that change in time, apart from the State.

The model is static; the state holds what the solver integrates. What a script or a
stage decides during a run lives here: the step at which each wall's motion schedule
starts (a door lifted when the fill has settled), whether a held motion is still
waiting, which walls are still in the run (LIGGGHTS's ``unfix``), and which worlds are frozen (a world whose stages are done keeps its state and
costs next to nothing while the others go on). Snapshots save it with the state, so a
restart is exact whatever moved.

Times are kept as step numbers (integers): the wall kernels compute a schedule's local
time as ``(step - start) * dt``, which loses nothing in float32, where a start time of,
say, 1.05 s stored as a float would be rounded.
"""

import numpy as np
import warp as wp

from .layout import Prescribed


class Control:
    """Per-wall motion starts and per-world freeze flags of one simulation.

    Parameters
    ----------
    model : dem.model.Model

    Examples
    --------
    >>> from dem.builder import ModelBuilder
    >>> from dem.materials import Material, Interaction
    >>> b = ModelBuilder()
    >>> m = b.add_material(Material("glass", 2500.0, 2e10, 0.25))
    >>> b.set_interaction(m, m, Interaction(0.3, 0.0, 0.9))
    >>> for _ in range(3):
    ...     _ = b.add_sphere(b.add_world(), (0.0, 0.0, 1.0), 0.01, m)
    >>> from dem.simulation import Simulation
    >>> sim = Simulation(*b.finalize("cpu"))
    >>> sim.control.freeze([1])
    >>> sim.control.frozen().tolist()
    [False, True, False]
    """

    def __init__(self, model):
        self.model = model
        dev = model.device
        held = np.array([1 if w.motion.held else 0 for w in model.wall_specs], np.int32)
        p = Prescribed()
        p.wall_start = wp.zeros(max(model.n_walls, 1), dtype=wp.int32, device=dev)
        p.wall_held = wp.array(np.concatenate([held, np.zeros(1, np.int32)])[:max(model.n_walls, 1)], dtype=wp.int32,
                               device=dev)
        p.world_frozen = wp.zeros(max(model.n_worlds, 1), dtype=wp.int32, device=dev)
        p.any_frozen = wp.zeros(1, dtype=wp.int32, device=dev)
        p.wall_enabled = wp.ones(max(model.n_walls, 1), dtype=wp.int32, device=dev)
        self.arrays = p

    def _wall_index(self, wall_id: int) -> int:
        m = self.model
        if isinstance(wall_id, bool) or not isinstance(wall_id, (int, np.integer)) or not 0 <= wall_id < m.n_walls:
            raise ValueError(f"wall_id = {wall_id!r} is not a wall id; allowed ids are 0..{m.n_walls - 1}")
        return int(np.nonzero(m.wall_order == int(wall_id))[0][0])

    def start_motion(self, wall_id: int, step: int):
        """Start the held motion of wall ``wall_id`` (the builder's id): its schedules' time
        0 becomes ``step``."""
        k = self._wall_index(wall_id)
        if not self.model.wall_specs[k].motion.held:
            raise ValueError(f"wall {wall_id} ({self.model.wall_specs[k].name or 'unnamed'}) has no held motion; "
                             "build it with Motion(..., held=True) to start it during the run")
        self._set(self.arrays.wall_start, k, int(step))
        self._set(self.arrays.wall_held, k, 0)

    def set_wall_enabled(self, wall_id: int, enabled: bool):
        """Take wall ``wall_id`` (the builder's id) out of the run, or put it back."""
        self._set(self.arrays.wall_enabled, self._wall_index(wall_id), 1 if enabled else 0)

    def wall_enabled(self, wall_id: int) -> bool:
        return int(self.arrays.wall_enabled.numpy()[self._wall_index(wall_id)]) != 0

    def freeze(self, worlds):
        """Freeze ``worlds`` (ids): their bodies keep their state and are no longer advanced."""
        w = np.asarray(worlds, dtype=np.int64).reshape(-1)
        if len(w) == 0:
            return
        if w.min() < 0 or w.max() >= self.model.n_worlds:
            bad = int(w.max() if w.max() >= self.model.n_worlds else w.min())
            raise ValueError(f"world {bad} is not a world id; allowed ids are 0..{self.model.n_worlds - 1}")
        f = self.arrays.world_frozen.numpy()
        f[w] = 1
        self.arrays.world_frozen.assign(wp.array(f, dtype=wp.int32, device=self.model.device))
        self._note_frozen()

    def _note_frozen(self):
        """Keep ``any_frozen`` as ``world_frozen`` says (after every change of it)."""
        some = bool(self.arrays.world_frozen.numpy()[: self.model.n_worlds].any())
        self.arrays.any_frozen.assign(np.array([1 if some else 0], dtype=np.int32))

    def frozen(self) -> np.ndarray:
        """Per world: True if frozen."""
        return self.arrays.world_frozen.numpy()[: self.model.n_worlds].astype(bool)

    def _set(self, arr, k, value):
        a = arr.numpy()
        a[k] = value
        arr.assign(wp.array(a, dtype=wp.int32, device=self.model.device))

    # ---------------------------------------------------------------- snapshots
    def to_host(self) -> dict:
        p = self.arrays
        return dict(wall_start=p.wall_start.numpy(), wall_held=p.wall_held.numpy(), world_frozen=p.world_frozen.numpy(),
                    wall_enabled=p.wall_enabled.numpy())

    def from_host(self, data: dict):
        p = self.arrays
        for key in ("wall_start", "wall_held", "world_frozen", "wall_enabled"):
            if key not in data and key == "wall_enabled":
                continue  # written before walls could be taken out: all in
            dst = getattr(p, key)
            src = np.asarray(data[key], np.int32)
            if src.shape != tuple(dst.shape):
                raise ValueError(f"control {key} has shape {src.shape}, the model needs {tuple(dst.shape)}")
            dst.assign(wp.array(src, dtype=wp.int32, device=self.model.device))
        self._note_frozen()
