"""Stages of a rig run and their end: kinetic energy below a threshold for a while, or a
time cap. Every stage is recorded (:class:`StageRecord`).

The kinetic energy is measured per unit of active mass (J/kg, i.e. half the mass-weighted
mean square speed plus the rotational part), so one threshold suits every scale.
"""

import logging
import time
from dataclasses import asdict, dataclass, field


from ..diagnostics import kinetic_energy

log = logging.getLogger(__name__)


def ke_per_mass(sim, world: int = 0) -> float:
    """Kinetic energy per kg of the active bodies of ``world`` (0 if none is active)."""
    m = sim.model
    act = sim.state.active() & (m.host["body_world"] == world)
    mass = float(m.host["body_mass"][act].sum())
    if mass == 0.0:
        return 0.0
    return float(kinetic_energy(m, sim.state, per_world=True)[world]) / mass


@dataclass
class StageRecord:
    """One stage: its times (s), steps, how it ended and the last kinetic energy (J/kg)."""

    name: str
    t_start: float
    t_end: float = 0.0
    steps: int = 0
    ended: str = ""  # "settled", "time cap", "done"
    ke_end: float = float("nan")
    wall_s: float = 0.0
    ke_trace: list = field(default_factory=list)  # (t, ke) per check

    def as_dict(self) -> dict:
        d = asdict(self)
        d["ke_trace"] = [list(map(float, p)) for p in self.ke_trace]
        return d


class StageRunner:
    """Advances a simulation through named stages, writing snapshots and reporting progress.

    Parameters
    ----------
    sim : dem.simulation.Simulation
    settings : dem.rigs.config.StageSettings
    writer : dem.snapshots.SnapshotWriter, optional
        Receives a snapshot every ``output_interval`` s and at every stage end.
    output_interval : float
    progress : callable, optional
        ``progress(stage_name, t_in_stage, cap)`` after every chunk.
    """

    def __init__(self, sim, settings, writer=None, output_interval: float = 0.1, progress=None):
        self.sim, self.settings, self.writer, self.progress = sim, settings, writer, progress
        self.output_interval = output_interval
        self._next_out = sim.time + output_interval
        self.stages: list[StageRecord] = []
        self.snapshot_steps: dict[str, int] = {}

    def _advance(self, n: int):
        self.sim.advance(n)
        if self.writer is not None and self.sim.time >= self._next_out - 0.5 * self.sim.dt:
            self.writer.write()
            while self._next_out <= self.sim.time + 0.5 * self.sim.dt:
                self._next_out += self.output_interval

    def _steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.sim.dt)))

    def _finish(self, rec: StageRecord, ended: str, t_wall0: float):
        rec.t_end = self.sim.time
        rec.ended = ended
        rec.ke_end = ke_per_mass(self.sim)
        rec.wall_s = time.perf_counter() - t_wall0
        self.stages.append(rec)
        if self.writer is not None:
            self.writer.write()
            self.snapshot_steps[rec.name] = self.sim.state.step
        log.info("stage %s: %.3f -> %.3f s (%d steps, %s, KE %.3g J/kg, %.1f s wall)", rec.name, rec.t_start, rec.t_end,
                 rec.steps, ended, rec.ke_end, rec.wall_s)
        return rec

    def settle(self, name: str, cap: float, min_time: float = 0.0, before_check=None) -> StageRecord:
        """Advance until the kinetic energy per mass stays below the threshold for
        ``hold`` seconds (not before ``min_time``), or ``cap`` seconds have passed.
        ``before_check(sim)`` runs before every check (e.g. to remove bodies)."""
        s = self.settings
        rec = StageRecord(name, self.sim.time)
        t0w = time.perf_counter()
        n = self._steps(s.check_interval)
        below_since = None
        while True:
            self._advance(n)
            rec.steps += n
            if before_check is not None:
                before_check(self.sim)
            t_in = self.sim.time - rec.t_start
            ke = ke_per_mass(self.sim)
            rec.ke_trace.append((t_in, ke))
            if self.progress:
                self.progress(name, t_in, cap)
            if ke < s.ke_threshold and t_in >= min_time:
                below_since = self.sim.time if below_since is None else below_since
                if self.sim.time - below_since >= s.hold - 0.5 * self.sim.dt:
                    return self._finish(rec, "settled", t0w)
            else:
                below_since = None
            if t_in >= cap - 0.5 * self.sim.dt:
                log.warning("stage %s reached its time cap of %.3g s (KE %.3g J/kg, threshold %.3g)", name, cap, ke,
                            s.ke_threshold)
                return self._finish(rec, "time cap", t0w)

    def pour(self, name: str, pourer, cap: float) -> StageRecord:
        """Insert the pourer's pool (until it is empty or ``cap`` seconds have passed)."""
        rec = StageRecord(name, self.sim.time)
        t0w = time.perf_counter()
        n = self._steps(pourer.interval)
        while not pourer.done:
            pourer.insert_due(self.sim)
            self._advance(n)
            rec.steps += n
            t_in = self.sim.time - rec.t_start
            if self.progress:
                self.progress(name, t_in, cap)
            if t_in >= cap and not pourer.done:
                log.warning("stage %s reached its time cap of %.3g s with %d of %d particles inserted", name, cap,
                            pourer.next, len(pourer.pool.ids))
                return self._finish(rec, "time cap", t0w)
        return self._finish(rec, "done", t0w)

    def run_for(self, name: str, duration: float) -> StageRecord:
        """Advance a fixed time (e.g. while a wall moves)."""
        rec = StageRecord(name, self.sim.time)
        t0w = time.perf_counter()
        total = self._steps(duration)
        chunk = self._steps(self.settings.check_interval)
        while rec.steps < total:
            k = min(chunk, total - rec.steps)
            self._advance(k)
            rec.steps += k
            if self.progress:
                self.progress(name, self.sim.time - rec.t_start, duration)
        return self._finish(rec, "done", t0w)


def start_motion(sim, wall_id: int, t_start: float):
    """Shift the motion schedules of wall ``wall_id`` (a builder id) so that the schedule's
    time 0 is ``t_start``: rigs build moving walls with schedules relative to the start
    of their stage, parked at :data:`PARKED` until this call."""
    sim.model.shift_motion(wall_id, t_start - PARKED)
    sim.solver.invalidate()


PARKED = 1.0e6  # s: schedules of walls whose motion starts at a stage end begin here until start_motion
