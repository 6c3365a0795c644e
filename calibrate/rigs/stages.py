"""Stages of a rig, per world: pour, settle, run for a time, act; and the driver that moves
every world of a batch through its own stages in the same simulation.

A rig's run is a list of stage descriptions (:class:`Pour`, :class:`Settle`,
:class:`RunFor`, :class:`Act`). Each world keeps its own place in that list in a
:class:`WorldRun`: its current stage, when it started (a step number), when it next
needs looking at, the records of the stages it has finished. :class:`BatchDriver`
advances the simulation to the earliest step any running world waits for, lets the
worlds due at that step look at their own state (their own kinetic energy, their own
pourer), and freezes a world whose stages are done, so that it costs next to nothing
while the others go on. A diverged world (non-finite state) is frozen and recorded as
failed; the others carry on.

The Settle stages are decided on the device by default (:class:`dem.settling.SettleChecks`,
armed when a world enters one): the checks run inside the captured runs of steps, and a
run returns to the host only when a check ends a stage. The host then wakes for what needs
it (a stage's end, a pour, a RunFor's end, a snapshot, or a launch's worth of steps, for
``stop`` and the wall limit), reads what the checks did since the last wake into the
worlds' records (:meth:`WorldRun.take_checks`) and goes on as it would after its own
checks: the same decisions at the same steps, the same records and snapshots.

Every world's progress is plain data (:meth:`WorldRun.to_dict`), written with every
snapshot, so a run interrupted in any stage of any world restarts exactly.

The kinetic energy is measured per unit of active mass (J/kg: half the mass-weighted
mean square speed plus the rotational part), so one threshold suits every scale.
"""

import json
import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from dem.diagnostics import kinetic_energy_per_kg
from dem.settling import SETTLED, SettleChecks, steps_at_least

log = logging.getLogger(__name__)

PROGRESS_ATTR = "rig_progress"  # snapshot attribute holding every world's progress (JSON)


# ------------------------------------------------------------------ stage descriptions
@dataclass(frozen=True)
class Pour:
    """Insert pourer ``pourer``'s particles (until its pool is empty or ``cap`` s have passed)."""

    name: str
    pourer: int
    cap: float


@dataclass(frozen=True)
class Settle:
    """Advance until the world's kinetic energy per mass stays below the threshold for the
    hold time (not before ``min_time`` s into the stage), or ``cap`` s have passed."""

    name: str
    cap: float
    min_time: float = 0.0


@dataclass(frozen=True)
class RunFor:
    """Advance a fixed time (while a wall moves, say)."""

    name: str
    duration: float


@dataclass(frozen=True)
class Act:
    """An instant action of the rig (open a door, strike off, take out spill): the rig's
    method ``act_<action>(sim, setup, cfg)``. Recorded in the world's log, not as a stage."""

    action: str


@dataclass
class StageRecord:
    """One stage of one world: its times (s), steps, how it ended and the last kinetic
    energy (J/kg); ``wall_s`` is the batch's wall time during the stage."""

    name: str
    t_start: float
    t_end: float = 0.0
    steps: int = 0
    ended: str = ""  # "settled", "time cap", "done"
    ke_end: float = float("nan")
    wall_s: float = 0.0
    ke_trace: list = field(default_factory=list)  # (t in stage, ke) per check
    note: str = ""

    def as_dict(self) -> dict:
        d = asdict(self)
        d["ke_trace"] = [list(map(float, p)) for p in self.ke_trace]
        return d


# ------------------------------------------------------------------ one world
class WorldRun:
    """One world's way through its stages.

    Parameters
    ----------
    world : int
    rig : calibrate.rigs.base.Rig
    setup : calibrate.rigs.base.WorldSetup
    cfg : calibrate.rigs.config.RigConfig
    stages : list
        Stage descriptions, in order.
    """

    def __init__(self, world, rig, setup, cfg, stages):
        self.world, self.rig, self.setup, self.cfg, self.stages = world, rig, setup, cfg, list(stages)
        self.index = 0
        self.status = "running"  # "running", "done", "failed"
        self.error = None
        self.start_step = 0
        self.wake = 0
        self.below_since = None  # step at which the KE went (and stayed) below the threshold
        self.record = None
        self.records: list[StageRecord] = []
        self.snapshot_steps: dict = {}
        self._wall0 = 0.0

    # ---- helpers
    def _n(self, driver, seconds):
        return max(1, int(round(seconds / driver.sim.dt)))

    def t_in(self, driver) -> float:
        return (driver.sim.state.step - self.start_step) * driver.sim.dt

    @property
    def running(self) -> bool:
        return self.status == "running"

    # ---- stage transitions
    def begin(self, driver):
        """Enter the first stage (running any actions before it)."""
        self._enter(driver)

    def _enter(self, driver):
        sim = driver.sim
        while self.index < len(self.stages) and isinstance(self.stages[self.index], Act):
            a = self.stages[self.index]
            getattr(self.rig, f"act_{a.action}")(sim, self.setup, self.cfg)
            log.debug("world %d: %s at t = %.4f s", self.world, a.action, sim.time)
            self.index += 1
        if self.index >= len(self.stages):
            self.status = "done"
            driver.finished(self)
            return
        st = self.stages[self.index]
        self.start_step = sim.state.step
        self.below_since = None
        self.record = StageRecord(st.name, sim.time)
        self._wall0 = time.perf_counter()
        if isinstance(st, Pour):
            pourer = self.setup.pourers[st.pourer]
            pourer.insert_due(sim)
            self.wake = sim.state.step + self._n(driver, pourer.interval)
        elif isinstance(st, Settle):
            self.wake = sim.state.step + self._n(driver, self.cfg.stages.check_interval)
            driver.arm(self)
        elif isinstance(st, RunFor):
            self.wake = sim.state.step + self._n(driver, st.duration)
        else:
            raise TypeError(f"unknown stage {st!r}")

    def _finish(self, driver, ended: str, ke: float, note: str = ""):
        sim = driver.sim
        rec = self.record
        rec.t_end = sim.time
        rec.steps = sim.state.step - self.start_step
        rec.ended = ended
        rec.ke_end = ke
        rec.wall_s = time.perf_counter() - self._wall0
        rec.note = note
        self.records.append(rec)
        driver.stage_ended(self, rec.name)
        level = logging.WARNING if note else logging.INFO
        log.log(level, "world %d stage %s: %.3f -> %.3f s (%d steps, %s, KE %.3g J/kg)%s", self.world, rec.name,
                rec.t_start, rec.t_end, rec.steps, ended, ke, f": {note}" if note else "")
        self.record = None
        self.index += 1
        self._enter(driver)

    def step(self, driver):
        """Look at the world's state at its wake step; end or continue its stage."""
        sim = driver.sim
        st = self.stages[self.index]
        t_in = self.t_in(driver)
        half_dt = 0.5 * sim.dt
        if isinstance(st, Pour):
            pourer = self.setup.pourers[st.pourer]
            if pourer.done:
                return self._finish(driver, "done", driver.ke(self.world))
            if t_in >= st.cap:
                return self._finish(driver, "time cap", driver.ke(self.world),
                                    f"only {pourer.next} of {len(pourer.pool.ids)} particles inserted within the "
                                    f"cap of {st.cap:g} s (pour rate too high for the inlet?)")
            pourer.insert_due(sim)
            self.wake = sim.state.step + self._n(driver, pourer.interval)
        elif isinstance(st, Settle):
            s = self.cfg.stages
            ke = driver.ke(self.world)
            self.record.ke_trace.append((t_in, ke))
            if ke < s.ke_threshold and t_in >= st.min_time - half_dt:
                self.below_since = sim.state.step if self.below_since is None else self.below_since
                if (sim.state.step - self.below_since) * sim.dt >= s.hold - half_dt:
                    return self._finish(driver, "settled", ke)
            else:
                self.below_since = None
            if t_in >= st.cap - half_dt:
                return self._finish(driver, "time cap", ke, self._cap_note(driver, ke))
            self.wake = sim.state.step + self._n(driver, s.check_interval)
        else:  # RunFor
            return self._finish(driver, "done", driver.ke(self.world))

    def _cap_note(self, driver, ke: float) -> str:
        """Why a Settle stage ended on its time cap (now, with the last check's ``ke``)."""
        sim, st, s = driver.sim, self.stages[self.index], self.cfg.stages
        if ke < s.ke_threshold:
            held = 0.0 if self.below_since is None else (sim.state.step - self.below_since) * sim.dt
            return (f"reached its time cap of {st.cap:g} s with KE {ke:.3g} J/kg below the threshold "
                    f"{s.ke_threshold:g} but only for {held:.3g} s of the hold time {s.hold:g} s")
        return (f"reached its time cap of {st.cap:g} s with KE {ke:.3g} J/kg above the threshold "
                f"{s.ke_threshold:g} J/kg: the material was still moving")

    @property
    def settling(self) -> bool:
        """Whether the world runs a Settle stage now."""
        return self.running and isinstance(self.stages[self.index], Settle)

    def settle_limits(self, driver) -> dict:
        """The current Settle stage's criteria in steps, for :meth:`dem.settling.SettleChecks.arm`:
        the host's float tests of :meth:`step` as integer thresholds (the same decisions)."""
        dt = driver.sim.dt
        st, s = self.stages[self.index], self.cfg.stages
        half_dt = 0.5 * dt
        return dict(start=self.start_step, interval=self._n(driver, s.check_interval), threshold=float(s.ke_threshold),
                    min_steps=steps_at_least(st.min_time - half_dt, dt), hold_steps=steps_at_least(s.hold - half_dt, dt),
                    cap_steps=steps_at_least(st.cap - half_dt, dt))

    def take_checks(self, driver, kes, ended: int, below_since: int, next_check: int):
        """Take the checks the device made of this world's Settle stage since the host last
        looked (``kes``: their energies, one per check from :attr:`wake` on, every check
        interval): the same trace, below-since step and next check as :meth:`step` at each
        of them, and the stage's end if the last one ended it (the run stopped right there)."""
        sim = driver.sim
        n = self._n(driver, self.cfg.stages.check_interval)
        at = self.wake
        for ke in kes:
            self.record.ke_trace.append(((at - self.start_step) * sim.dt, ke))
            at += n
        self.below_since = None if below_since < 0 else int(below_since)
        if ended:
            if not kes or at - n != sim.state.step:
                raise RuntimeError(f"world {self.world}: the device ended its stage at a check other than the "
                                   f"current step {sim.state.step}")
            ke = kes[-1]
            self.wake = at - n  # as after the host's own check that ended the stage
            if ended == SETTLED:
                return self._finish(driver, "settled", ke)
            return self._finish(driver, "time cap", ke, self._cap_note(driver, ke))
        if at != next_check:
            raise RuntimeError(f"world {self.world}: {len(kes)} device checks from step {self.wake} on do not lead to "
                               f"its next check at step {next_check}")
        self.wake = at

    def fail(self, driver, message: str, **where):
        self.status = "failed"
        self.error = dict(message=message, stage=self.stages[self.index].name if self.index < len(self.stages) else None,
                          **where)
        log.warning("world %d failed: %s", self.world, message)
        driver.finished(self)

    # ---- progress as data
    def to_dict(self) -> dict:
        """Everything of this world's progress that is not in the simulation's state."""
        su = self.setup
        return dict(
            world=self.world, index=self.index, status=self.status, error=self.error, start_step=self.start_step,
            wake=self.wake, below_since=self.below_since,
            record=None if self.record is None else self.record.as_dict(),
            records=[r.as_dict() for r in self.records], snapshot_steps=self.snapshot_steps,
            pourers=[dict(next=p.next, t0=p.t0, inserted=[a.tolist() for a in p.inserted_ids]) for p in su.pourers],
            rng=su.rng.bit_generator.state, info=su.info, struck=list(su.struck),
        )

    def load(self, d: dict):
        """Continue from :meth:`to_dict`'s data (after the simulation was restored)."""
        if d["world"] != self.world:
            raise ValueError(f"progress of world {d['world']} given to world {self.world}")
        self.index, self.status, self.error = d["index"], d["status"], d["error"]
        self.start_step, self.wake, self.below_since = d["start_step"], d["wake"], d["below_since"]
        self.record = None if d["record"] is None else _record(d["record"])
        self.records = [_record(r) for r in d["records"]]
        self.snapshot_steps = dict(d["snapshot_steps"])
        su = self.setup
        for p, pd in zip(su.pourers, d["pourers"], strict=True):
            p.next, p.t0 = pd["next"], pd["t0"]
            p.inserted_ids = [np.asarray(a, np.int64) for a in pd["inserted"]]
        su.rng.bit_generator.state = d["rng"]
        su.info.clear()
        su.info.update(d["info"])
        su.struck[:] = d["struck"]
        self._wall0 = time.perf_counter()


def _record(d) -> StageRecord:
    r = StageRecord(**{k: v for k, v in d.items() if k != "ke_trace"})
    r.ke_trace = [tuple(p) for p in d["ke_trace"]]
    return r


# ------------------------------------------------------------------ the batch
class BatchDriver:
    """Moves every world of a simulation through its own stages.

    Parameters
    ----------
    sim : dem.simulation.Simulation
    worlds : list of WorldRun
        One per world of the model, in world order.
    writer : dem.snapshots.SnapshotWriter, optional
        Receives a snapshot every ``output_interval`` s of simulated time and whenever a
        world ends a stage, each with every world's progress.
    output_interval : float
    progress : callable, optional
        ``progress(driver)`` after every advance.
    stop : callable, optional
        ``stop() -> bool`` asked after every advance: True ends the run early with a
        snapshot (an interrupt); the run can be continued from it.
    wall_limit_s : float, optional
        Wall seconds from :meth:`run`'s start after which every world still running fails
        ("timed out", with the simulated time reached); the others keep their results.
    device_checks : bool
        Decide the Settle stages on the device, inside the captured runs
        (:class:`dem.settling.SettleChecks`; default): the host wakes only when a stage
        ends, a pour or a RunFor's end is due, a snapshot is due, or after a launch's
        steps (:attr:`dem.launch.StepPolicy.host_steps`, for ``stop`` and the wall
        limit). False: the host looks at every world at each of its checks. The decisions,
        records and trajectories are the same either way.

    Attributes
    ----------
    wakes : int
        Times the host took over from the device so far (one per advance).
    """

    def __init__(self, sim, worlds, writer=None, output_interval: float = 0.1, progress=None, stop=None,
                 wall_limit_s: float | None = None, device_checks: bool = True):
        if len(worlds) != sim.model.n_worlds:
            raise ValueError(f"{len(worlds)} world runs for a model of {sim.model.n_worlds} worlds")
        if wall_limit_s is not None and not wall_limit_s > 0:
            raise ValueError(f"wall_limit_s = {wall_limit_s!r} is not allowed; a positive number of seconds or None")
        self.sim, self.worlds, self.writer, self.progress, self.stop = sim, list(worlds), writer, progress, stop
        self.wall_limit_s = wall_limit_s
        self.n_out = max(1, int(round(output_interval / sim.dt)))
        self._ke = None
        self._ended_now = []
        self.interrupted = False
        self.wakes = 0
        self.checks = None
        if device_checks:
            self.checks = sim.checks if sim.checks is not None else SettleChecks(sim.model)
            sim.attach_checks(self.checks)
            self.checks.reset()
        elif sim.checks is not None:
            sim.attach_checks(None)  # the host checks: runs without device checks (as before them)

    # ---- what worlds ask
    def ke(self, world: int) -> float:
        """Kinetic energy per kg of the active bodies of ``world`` now (0 if none)."""
        if self._ke is None:
            self._ke = kinetic_energy_per_kg(self.sim.model, self.sim.state)  # on the device, one read per wake
        return float(self._ke[world])

    def stage_ended(self, w: WorldRun, name: str):
        self._ended_now.append((w, name))

    def finished(self, w: WorldRun):
        self.sim.freeze([w.world])
        if self.checks is not None:
            self.checks.disarm(w.world)

    def arm(self, w: WorldRun):
        """Hand ``w``'s Settle stage, from its next check on, to the device checks (if any)."""
        if self.checks is None:
            return
        lim = w.settle_limits(self)
        self.checks.ensure_capacity(self.sim.solver.policy.host_steps // lim["interval"] + 2)
        self.checks.arm(w.world, step=w.wake, below_since=w.below_since, **lim)

    def _diverged(self, err):
        w = self.worlds[err.world]
        w.fail(self, str(err), step=err.step, body=err.body, world=err.world)

    # ---- the loop
    def start(self):
        """Enter every world's first stage."""
        for w in self.worlds:
            if w.running:
                w.begin(self)
        self._snapshot_if_ended()

    def run(self):
        """Advance until every world is done or failed (or ``stop()`` says so, or the wall
        limit is reached)."""
        wakes, t0 = self.wakes, self.sim.time
        try:
            self._run()
        finally:
            log.info("%d host wakes over %.4g simulated s (Settle stages decided on the %s)", self.wakes - wakes,
                     self.sim.time - t0, "host" if self.checks is None else "device")

    def _run(self):
        sim = self.sim
        deadline = None if self.wall_limit_s is None else time.monotonic() + self.wall_limit_s
        budget = sim.solver.policy.host_steps
        while any(w.running for w in self.worlds):
            step = sim.state.step
            next_out = (step // self.n_out + 1) * self.n_out
            if self.checks is None:
                target = min(min(w.wake for w in self.worlds if w.running), next_out)
            else:  # the device decides the Settle stages; snapshots and the launch's steps wake the host
                due = [w.wake for w in self.worlds if w.running and not w.settling]
                target = min(due + [step + budget] + ([next_out] if self.writer is not None else []))
            if target > step:
                sim.advance(target - step, on_diverged=self._diverged)
            self.wakes += 1
            self._ke = None
            now = sim.state.step
            took = self.checks.read() if self.checks is not None else None
            for w in self.worlds:
                if not w.running:
                    continue
                if took is not None and w.settling:
                    k = w.world
                    w.take_checks(self, took["trace"][k], int(took["ended"][k]), int(took["below_since"][k]),
                                  int(took["next_check"][k]))
                elif w.wake <= now:
                    w.step(self)
            self._ke = None
            wrote = self._snapshot_if_ended()
            if self.writer is not None and now % self.n_out == 0 and not wrote:
                self.write()
            if self.progress is not None:
                self.progress(self)
            if deadline is not None and time.monotonic() > deadline and any(w.running for w in self.worlds):
                for w in self.worlds:
                    if w.running:
                        w.fail(self, f"timed out after {self.wall_limit_s:g} s", step=now, time=sim.time)
                self._snapshot_if_ended()
                return
            if self.stop is not None and any(w.running for w in self.worlds) and self.stop():
                self.interrupted = True
                if self.writer is not None and not wrote and now % self.n_out != 0:
                    self.write()
                log.warning("run interrupted at step %d (t = %.4f s)", now, sim.time)
                return

    def _snapshot_if_ended(self) -> bool:
        ended, self._ended_now = self._ended_now, []
        if not ended or self.writer is None:
            return False
        for w, name in ended:
            w.snapshot_steps[name] = self.sim.state.step
        self.write()
        return True

    def write(self):
        """A snapshot of the simulation with every world's progress."""
        name = self.writer.write()
        self.writer.set_attrs(name, {PROGRESS_ATTR: json.dumps([w.to_dict() for w in self.worlds])})

    def load(self, progress: list):
        """Continue from the progress stored with a snapshot (after :func:`dem.snapshots.restore`)."""
        for w, d in zip(self.worlds, progress, strict=True):
            w.load(d)
        for w in self.worlds:
            if w.settling:
                self.arm(w)
