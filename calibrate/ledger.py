"""The results ledger: one SQLite database per campaign directory, the truth of a campaign.

Every run a stage asks for is a row of ``runs``, identified by a key made of what defines
it (stage, rig, parameter values, replicate seed, scale, scene); its life is
``pending -> running -> done | failed``. A process claims pending rows in one
``BEGIN IMMEDIATE`` transaction, writing its owner (``host:pid:token``) and a lease that a
heartbeat keeps renewing; a ``running`` row whose lease ran out, or whose owner on this host
is no longer alive, is claimable again. A result is written only by the row's owner while
it holds the row, so a finished run is never overwritten, and ``completions`` counts every
time a run finished successfully (written or not): ``sum(completions) == done`` unless a
finished run was ever repeated. WAL mode and a busy timeout let several processes share the file.

``decisions`` holds what each stage decided (JSON), keyed by stage and subject.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import socket
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

FILE_NAME = "ledger.sqlite"
STATUSES = ("pending", "running", "done", "failed")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY,
    key TEXT NOT NULL UNIQUE,
    stage TEXT NOT NULL,
    subject TEXT NOT NULL,
    rig TEXT NOT NULL,
    params TEXT NOT NULL,
    seed INTEGER NOT NULL,
    coarse REAL NOT NULL,
    scene TEXT,
    status TEXT NOT NULL CHECK (status IN ('pending', 'running', 'done', 'failed')),
    rig_status TEXT,
    warnings TEXT,
    owner TEXT,
    lease_until REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    completions INTEGER NOT NULL DEFAULT 0,
    code_version TEXT,
    device TEXT,
    batch TEXT,
    kpis TEXT,
    wall_s REAL,
    sim_time REAL,
    steps INTEGER,
    n_particles INTEGER,
    error TEXT,
    created REAL NOT NULL,
    started REAL,
    finished REAL
);
CREATE INDEX IF NOT EXISTS runs_stage ON runs (stage, status);
CREATE TABLE IF NOT EXISTS decisions (
    stage TEXT NOT NULL,
    subject TEXT NOT NULL,
    data TEXT NOT NULL,
    code_version TEXT,
    created REAL NOT NULL,
    PRIMARY KEY (stage, subject)
);
"""


@dataclass(frozen=True)
class RunSpec:
    """A run a stage wants: its stage and subject (e.g. ``"pellet"``, ``"P1S2"``), rig,
    parameter values (a JSON-able dict of the rig's ``Params`` fields, seed excluded),
    replicate seed, scale and scene file."""

    stage: str
    subject: str
    rig: str
    params: dict
    seed: int
    coarse: float
    scene: str | None = None

    @property
    def key(self) -> str:
        """The run's identity: a hash of everything that defines its result."""
        text = json.dumps([self.stage, self.rig, self.params, self.seed, self.coarse, self.scene], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:24]


def batch_group(rig: str, params: dict) -> tuple:
    """The group a run is batched in: its rig and its material (``None`` for a mixture's
    runs, which use both). A rig's time step follows the materials it holds, so runs of one
    group share it and a batch of them gives the results of the same runs alone."""
    return rig, params.get("material")


@dataclass(frozen=True)
class Run:
    """A row of the ledger."""

    id: int
    key: str
    stage: str
    subject: str
    rig: str
    params: dict
    seed: int
    coarse: float
    scene: str | None
    status: str
    rig_status: str | None
    warnings: list | None
    owner: str | None
    attempts: int
    completions: int
    code_version: str | None
    device: str | None
    batch: str | None
    kpis: dict | None
    wall_s: float | None
    sim_time: float | None
    steps: int | None
    n_particles: int | None
    error: str | None

    @property
    def ok(self) -> bool:
        """Whether the run finished and has its KPIs."""
        return self.status == "done"


def _row_to_run(row: sqlite3.Row) -> Run:
    d = dict(row)
    return Run(
        id=d["id"], key=d["key"], stage=d["stage"], subject=d["subject"], rig=d["rig"], params=json.loads(d["params"]),
        seed=d["seed"], coarse=d["coarse"], scene=d["scene"], status=d["status"], rig_status=d["rig_status"],
        warnings=None if d["warnings"] is None else json.loads(d["warnings"]), owner=d["owner"],
        attempts=d["attempts"], completions=d["completions"], code_version=d["code_version"], device=d["device"],
        batch=d["batch"], kpis=None if d["kpis"] is None else json.loads(d["kpis"]), wall_s=d["wall_s"],
        sim_time=d["sim_time"], steps=d["steps"], n_particles=d["n_particles"], error=d["error"],
    )


def _alive(owner: str | None) -> bool:
    """Whether ``owner`` (``host:pid:token``) may still be running: True unless it is a
    process of this host that no longer exists."""
    if not owner:
        return False
    host, _, rest = owner.partition(":")
    pid_text = rest.split(":")[0]
    if host != socket.gethostname() or not pid_text.isdigit():
        return True
    try:
        os.kill(int(pid_text), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a killed process nobody reaped yet (a zombie) is dead too
        with open(f"/proc/{pid_text}/stat", encoding="ascii") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


class Ledger:
    """The SQLite ledger of one campaign directory.

    Parameters
    ----------
    directory : Path
        The campaign directory; the database is ``directory / "ledger.sqlite"``.
    lease_s : float
        How long a claim holds without a heartbeat.
    """

    def __init__(self, directory, lease_s: float = 60.0):
        self.path = Path(directory) / FILE_NAME
        self.lease_s = float(lease_s)
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, timeout=60.0, isolation_level=None, check_same_thread=False)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA busy_timeout = 60000")
        self._db.execute("PRAGMA journal_mode = WAL")
        self._db.execute("PRAGMA synchronous = NORMAL")
        with self._transaction():
            for statement in _SCHEMA.strip().split(";"):
                if statement.strip():
                    self._db.execute(statement)
        self._heartbeat = None
        self._stop = threading.Event()

    # ---------------------------------------------------------- plumbing
    def _transaction(self):
        ledger = self

        class _Tx:
            def __enter__(self):
                ledger._lock.acquire()
                ledger._db.execute("BEGIN IMMEDIATE")
                return ledger._db

            def __exit__(self, exc_type, exc, tb):
                try:
                    ledger._db.execute("ROLLBACK" if exc_type else "COMMIT")
                finally:
                    ledger._lock.release()

        return _Tx()

    def _query(self, sql, args=()):
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    def close(self):
        """Stop the heartbeat and close the database."""
        self.stop_heartbeat()
        self._db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------- heartbeat
    def start_heartbeat(self):
        """Renew this owner's leases every third of the lease in a daemon thread."""
        if self._heartbeat is not None:
            return
        self._stop.clear()

        def beat():
            while not self._stop.wait(self.lease_s / 3.0):
                try:
                    self.renew()
                except sqlite3.Error as exc:  # the next beat tries again
                    log.warning("lease renewal failed: %s", exc)

        self._heartbeat = threading.Thread(target=beat, name="ledger-heartbeat", daemon=True)
        self._heartbeat.start()

    def stop_heartbeat(self):
        """Stop renewing leases."""
        if self._heartbeat is not None:
            self._stop.set()
            self._heartbeat.join()
            self._heartbeat = None

    def renew(self):
        """Extend the lease of every row this owner is running."""
        with self._transaction() as db:
            db.execute("UPDATE runs SET lease_until = ? WHERE status = 'running' AND owner = ?",
                       (time.time() + self.lease_s, self.owner))

    # ---------------------------------------------------------- runs
    def ensure(self, specs) -> list[Run]:
        """Add the runs not yet in the ledger (as pending) and return them, in order, each once
        (the same run asked for twice, e.g. by two coinciding picks, is one row)."""
        specs = list({s.key: s for s in specs}.values())
        now = time.time()
        with self._transaction() as db:
            for s in specs:
                db.execute(
                    "INSERT OR IGNORE INTO runs (key, stage, subject, rig, params, seed, coarse, scene, status, created) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'pending', ?)",
                    (s.key, s.stage, s.subject, s.rig, json.dumps(s.params, sort_keys=True), s.seed, s.coarse,
                     s.scene, now),
                )
        return self.runs_by_key([s.key for s in specs])

    def runs_by_key(self, keys) -> list[Run]:
        """The rows of ``keys``, in that order (missing keys are skipped)."""
        keys = list(keys)
        found = {}
        for i in range(0, len(keys), 500):
            chunk = keys[i:i + 500]
            rows = self._query(f"SELECT * FROM runs WHERE key IN ({','.join('?' * len(chunk))})", chunk)
            found.update({r["key"]: _row_to_run(r) for r in rows})
        return [found[k] for k in keys if k in found]

    def runs(self, stage: str | None = None) -> list[Run]:
        """All rows (of ``stage``), in the order they were added."""
        if stage is None:
            rows = self._query("SELECT * FROM runs ORDER BY id")
        else:
            rows = self._query("SELECT * FROM runs WHERE stage = ? ORDER BY id", (stage,))
        return [_row_to_run(r) for r in rows]

    def _claimable(self, row) -> bool:
        if row["status"] == "pending":
            return True
        if row["status"] != "running" or row["owner"] == self.owner:
            return False
        return (row["lease_until"] or 0.0) < time.time() or not _alive(row["owner"])

    def claim(self, keys, limit: int, *, rig: str | None = None) -> list[Run]:
        """Claim up to ``limit`` claimable rows among ``keys`` (pending, or running under a
        dead owner or an expired lease), all of one rig (the first claimable one's, or
        ``rig``) and of one :func:`batch_group` (the first claimable one's): a batch that mixed
        materials would step every world at the smallest time step and its runs would differ
        from the same runs alone. Returns them, now running under this owner."""
        keys = list(dict.fromkeys(keys))
        with self._transaction() as db:
            rows = []
            for i in range(0, len(keys), 500):
                chunk = keys[i:i + 500]
                rows += db.execute(
                    f"SELECT * FROM runs WHERE key IN ({','.join('?' * len(chunk))}) AND status IN ('pending', 'running') "
                    "ORDER BY id", chunk).fetchall()
            chosen = []
            group = None
            for row in rows:
                if len(chosen) >= limit or not self._claimable(row):
                    continue
                if rig is None:
                    rig = row["rig"]
                row_group = batch_group(row["rig"], json.loads(row["params"]))
                if group is None and row["rig"] == rig:
                    group = row_group
                if row_group != group:
                    continue
                if row["status"] == "running":
                    log.info("reclaiming run %d of %s (owner %s gone or lease expired)", row["id"], row["stage"],
                             row["owner"])
                chosen.append(row["id"])
            now = time.time()
            for run_id in chosen:
                db.execute("UPDATE runs SET status = 'running', owner = ?, lease_until = ?, attempts = attempts + 1, "
                           "started = ? WHERE id = ?", (self.owner, now + self.lease_s, now, run_id))
        return [r for r in self.runs_by_key(keys) if r.id in set(chosen)]

    def complete(self, run_id: int, *, status: str, kpis=None, error=None, wall_s=None, sim_time=None, steps=None,
                 n_particles=None, device=None, batch=None, code_version=None, rig_status=None, warnings=None) -> bool:
        """Record the end of a run this owner claimed; returns whether it was written.

        ``status`` is ``"done"`` (KPIs measured) or ``"failed"``; ``rig_status`` the rig's own
        (``"ok"``, ``"suspect"``: measured but a stage hit its time cap, ``"failed"``) and
        ``warnings`` its reasons.

        ``completions`` counts every successful finish, written or not; the result is written
        only while this owner still holds the row (a row reclaimed by another process keeps
        that one's result).
        """
        if status not in ("done", "failed"):
            raise ValueError(f"status {status!r} is not allowed; 'done' or 'failed'")
        with self._transaction() as db:
            if status == "done":
                db.execute("UPDATE runs SET completions = completions + 1 WHERE id = ?", (run_id,))
            cur = db.execute(
                "UPDATE runs SET status = ?, rig_status = ?, warnings = ?, kpis = ?, error = ?, wall_s = ?, sim_time = ?, "
                "steps = ?, n_particles = ?, device = ?, batch = ?, code_version = ?, finished = ?, owner = NULL, "
                "lease_until = NULL WHERE id = ? AND status = 'running' AND owner = ?",
                (status, rig_status, None if warnings is None else json.dumps(list(warnings)),
                 None if kpis is None else json.dumps(kpis, sort_keys=True), error, wall_s, sim_time, steps,
                 n_particles, device, batch, code_version, time.time(), run_id, self.owner),
            )
            written = cur.rowcount == 1
        if not written:
            log.warning("run %d finished here but another process holds it now; its result is kept", run_id)
        return written

    def release(self, run_ids):
        """Hand claimed rows back (pending) without a result, e.g. when a batch is cancelled."""
        with self._transaction() as db:
            for run_id in run_ids:
                db.execute("UPDATE runs SET status = 'pending', owner = NULL, lease_until = NULL "
                           "WHERE id = ? AND status = 'running' AND owner = ?", (run_id, self.owner))

    # ---------------------------------------------------------- decisions
    def decide(self, stage: str, subject: str, data: dict, code_version: str | None = None):
        """Store (or replace) what ``stage`` decided for ``subject``."""
        with self._transaction() as db:
            db.execute("INSERT OR REPLACE INTO decisions (stage, subject, data, code_version, created) VALUES (?, ?, ?, ?, ?)",
                       (stage, subject, json.dumps(data, sort_keys=True), code_version, time.time()))

    def decision(self, stage: str, subject: str) -> dict | None:
        """What ``stage`` decided for ``subject``, or None."""
        rows = self._query("SELECT data FROM decisions WHERE stage = ? AND subject = ?", (stage, subject))
        return json.loads(rows[0]["data"]) if rows else None

    def decisions(self, stage: str | None = None) -> dict:
        """``{(stage, subject): data}`` of all decisions (of ``stage``)."""
        if stage is None:
            rows = self._query("SELECT * FROM decisions ORDER BY stage, subject")
        else:
            rows = self._query("SELECT * FROM decisions WHERE stage = ? ORDER BY subject", (stage,))
        return {(r["stage"], r["subject"]): json.loads(r["data"]) for r in rows}

    # ---------------------------------------------------------- summary
    def counts(self) -> dict:
        """Runs per state: ``done``, ``failed``, ``running`` (held by a live owner), ``left``
        (pending, or running under a dead owner or expired lease), ``completions``."""
        out = dict(done=0, failed=0, running=0, left=0, completions=0)
        for row in self._query("SELECT status, owner, lease_until, completions FROM runs"):
            out["completions"] += row["completions"]
            if row["status"] in ("done", "failed"):
                out[row["status"]] += 1
            elif self._claimable(row):
                out["left"] += 1
            else:
                out["running"] += 1
        return out
