"""Runs a stage's wanted runs through an executor, with the ledger as the truth.

:func:`execute` adds the wanted runs to the ledger, claims batches of claimable rows
(pending, or abandoned by a dead process), hands them to the executor, and records every
result as it comes; runs already done or failed are not run again, runs that another live
process holds are waited for. It returns the rows, finished.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

from .executors import BatchWork
from .ledger import Ledger, batch_group
from .provenance import code_version

log = logging.getLogger(__name__)


@dataclass
class Settings:
    """How a command executes: executor object, worlds per batch (0: a stage's runs of each
    rig and material split evenly over the executor's slots), device, batch wall limit (s)."""

    executor: object
    batch: int = 1
    device: str = "cpu"
    timeout_s: float = 3600.0
    progress: object = None


class Progress:
    """A rich progress bar of a stage: runs done, failed and the estimated time left."""

    def __init__(self):
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
        from rich.progress import Progress as RichProgress

        self._bar = RichProgress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("failed {task.fields[failed]}"), TimeElapsedColumn(),
                                 TextColumn("left"), TimeRemainingColumn(), transient=False)
        self._bar.start()
        self._task = None
        self._failed = 0

    def begin(self, label: str, total: int, done: int, failed: int):
        """Start a bar for ``total`` runs of which ``done`` (and ``failed``) finished before."""
        self._failed = failed
        self._task = self._bar.add_task(label, total=total, completed=done + failed, failed=failed)

    def advance(self, failed: bool):
        """One run finished."""
        self._failed += int(failed)
        self._bar.update(self._task, advance=1, failed=self._failed)

    def close(self):
        """Stop drawing."""
        self._bar.stop()


def execute(ledger: Ledger, specs, settings: Settings, label: str = "runs", poll_s: float = 0.5) -> list:
    """Run ``specs`` (:class:`RunSpec`) to completion; returns their ledger rows, in order."""
    rows = ledger.ensure(specs)
    keys = [r.key for r in rows]
    finished = {r.key for r in rows if r.status in ("done", "failed")}
    progress = settings.progress
    if progress is not None:
        progress.begin(label, len(rows), sum(r.status == "done" for r in rows), sum(r.status == "failed" for r in rows))
    executor = settings.executor
    in_flight = {}
    counter = 0
    version = code_version()
    # batches hold one rig and one material (the ledger's claim); with batch = 0 each such
    # group's runs are split evenly over the executor's slots, so that every slot works on
    # every group and none is left with the costliest group alone at the end
    groups: dict = {}
    for r in rows:
        groups.setdefault(batch_group(r.rig, r.params), []).append(r)
    plan = [([r.key for r in g], settings.batch or max(1, math.ceil(sum(r.key not in finished for r in g) / executor.slots)))
            for g in groups.values()]
    ledger.start_heartbeat()
    try:
        while True:
            while len(in_flight) < executor.slots:
                claimed = []
                for group_keys, batch in plan:
                    claimed = ledger.claim(group_keys, batch)
                    if claimed:
                        break
                if not claimed:
                    break
                counter += 1
                first = claimed[0]
                work = BatchWork(
                    label=f"{ledger.owner.split(':')[1]}-{first.id}-{counter}", rig=first.rig,
                    runs=tuple((r.id, dict(r.params, seed=r.seed)) for r in claimed), coarse=first.coarse,
                    scene=first.scene, device=settings.device, timeout_s=settings.timeout_s)
                log.info("batch %s: %d run(s) of %s (%s)", work.label, len(claimed), first.rig, label)
                executor.submit(work)
                in_flight[work.label] = work
            if not in_flight:
                waiting = [r for r in ledger.runs_by_key(keys) if r.status not in ("done", "failed")]
                if not waiting:
                    break
                time.sleep(poll_s)  # another live process holds them
                continue
            for work, results in executor.poll(poll_s):
                in_flight.pop(work.label, None)
                for res in results:
                    status = "done" if res["status"] == "ok" else "failed"
                    ledger.complete(res["run_id"], status=status, kpis=res["kpis"], error=res["error"],
                                    wall_s=res["wall_s"], sim_time=res["sim_time"], steps=res["steps"],
                                    n_particles=res["n_particles"], device=res["device"], batch=work.label,
                                    code_version=version, rig_status=res["rig_status"], warnings=res["warnings"])
                    if status == "failed":
                        log.warning("run %d (%s) failed: %s", res["run_id"], work.rig, (res["error"] or "").splitlines()[0:1])
                    elif res["rig_status"] == "suspect":
                        log.info("run %d (%s) suspect: %s", res["run_id"], work.rig, "; ".join(res["warnings"] or []))
                    if progress is not None:
                        progress.advance(status == "failed")
    finally:
        if in_flight:
            # interrupted: hand the unfinished rows back
            ledger.release([run_id for w in in_flight.values() for run_id, _ in w.runs])
        ledger.stop_heartbeat()
    rows = ledger.runs_by_key(keys)
    log.info("%s: %d done, %d failed (%d new)", label, sum(r.status == "done" for r in rows),
             sum(r.status == "failed" for r in rows), len([r for r in rows if r.key not in finished]))
    return rows


def kpi_values(rows, kpi: str) -> list:
    """The values of ``kpi`` of the finished rows (NaN where missing)."""
    return [float(r.kpis.get(kpi, float("nan"))) for r in rows if r.ok and r.kpis is not None]
