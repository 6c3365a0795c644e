"""A campaign killed with SIGKILL at random points and resumed ends with the same ledger as
an uninterrupted one, and no finished run is executed twice."""

import json
import random
import signal
import sqlite3
import subprocess
import time

from calibrate.ledger import Ledger
from conftest import ROOT, calibrate_command


def _done(directory):
    try:
        with sqlite3.connect(directory / "ledger.sqlite", timeout=5) as db:
            return db.execute("SELECT count(*) FROM runs WHERE status = 'done'").fetchone()[0]
    except sqlite3.Error:
        return 0


def _snapshot(directory):
    with Ledger(directory) as ledger:
        runs = {r.key: (r.stage, r.subject, r.params, r.seed, r.status, r.kpis, r.completions) for r in ledger.runs()}
        return runs, ledger.decisions(), ledger.counts()


def test_sigkill_at_random_points_then_resume(serial_reference, tmp_path):
    campaign, reference, total_s = serial_reference
    rng = random.Random(20261216)
    directory = tmp_path / "killed"
    cmd = calibrate_command("bulk-density", directory, "--campaign", campaign, "--no-progress")
    kills = []
    # kill 1 anywhere in the first half; kill 2 inside the second run, just after the first result
    for after_done, delay in ((0, rng.uniform(0.5, 0.5 * total_s)), (1, rng.uniform(0.0, 0.1 * total_s))):
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while _done(directory) < after_done and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(delay)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills.append(_done(directory))
        proc.wait()
    assert len(kills) >= 2, "the campaign finished before it could be killed"
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    status = subprocess.run(calibrate_command("status", directory, "--json"), cwd=ROOT, capture_output=True,
                            text=True, check=True)
    counts = json.loads(status.stdout)
    runs, decisions, _ = _snapshot(directory)
    ref_runs, ref_decisions, ref_counts = _snapshot(reference)
    assert runs == ref_runs                           # same runs, statuses, KPIs (exactly: CPU), completions
    assert decisions == ref_decisions
    assert {k: counts[k] for k in ("done", "failed", "running", "left", "completions")} == ref_counts
    assert counts["completions"] == counts["done"] == len(runs) and counts["left"] == counts["running"] == 0
    assert all(r[6] == 1 for r in runs.values())      # no finished run executed twice
