"""The SQLite ledger: claims, results, dead owners, several processes on one file."""

import json
import multiprocessing
import os
import sqlite3
import subprocess
import sys
import time

from calibrate.ledger import Ledger, RunSpec


def _specs(n, stage="single"):
    return [RunSpec(stage, "pellet", "ledge", {"material": "pellet", "sliding": 0.3 + 0.1 * i, "rolling": 0.2,
                                               "density": 3985.0}, seed=1, coarse=3.0) for i in range(n)]


def test_runs_are_added_once_and_claimed_once(tmp_path):
    with Ledger(tmp_path) as a, Ledger(tmp_path) as b:
        rows = a.ensure(_specs(5))
        assert [r.status for r in rows] == ["pending"] * 5
        assert len(b.ensure(_specs(5))) == 5 and len(a.runs()) == 5
        keys = [r.key for r in rows]
        first = a.claim(keys, 3)
        second = b.claim(keys, 10)
        assert len(first) == 3 and len(second) == 2 and not {r.id for r in first} & {r.id for r in second}
        assert a.claim(keys, 10) == [] and b.claim(keys, 10) == []
        assert a.counts() == dict(done=0, failed=0, running=5, left=0, completions=0)


def test_a_batch_holds_one_rig_and_one_material(tmp_path):
    # interleaved: ledge pellet, ledge sinter, bin pellet, ... (the time step follows the material)
    specs = [RunSpec("single", m, rig, {"material": m, "sliding": 0.3 + 0.1 * i, "rolling": 0.2}, seed=1, coarse=3.0)
             for i in range(3) for rig in ("ledge", "bin") for m in ("pellet", "sinter")]
    with Ledger(tmp_path) as a:
        keys = [r.key for r in a.ensure(specs)]
        groups = []
        while claimed := a.claim(keys, 10):
            groups.append(sorted({(r.rig, r.params["material"]) for r in claimed}) + [len(claimed)])
        assert groups == [[("ledge", "pellet"), 3], [("ledge", "sinter"), 3], [("bin", "pellet"), 3],
                          [("bin", "sinter"), 3]]


def test_results_are_written_by_the_owner_only(tmp_path):
    with Ledger(tmp_path) as a, Ledger(tmp_path) as b:
        keys = [r.key for r in a.ensure(_specs(2))]
        run, other = a.claim(keys, 2)
        assert a.complete(run.id, status="done", kpis={"aor": 41.2}, wall_s=3.0, device="cpu", batch="x")
        assert not b.complete(run.id, status="done", kpis={"aor": 0.0})    # not b's run: counted, not written
        assert a.complete(other.id, status="failed", error="diverged: world 0")
        done, failed = a.runs_by_key(keys)
        assert done.status == "done" and done.kpis == {"aor": 41.2} and done.completions == 2
        assert failed.status == "failed" and failed.error == "diverged: world 0"
        assert failed.completions == 0
        assert a.counts() == dict(done=1, failed=1, running=0, left=0, completions=2)


def test_rows_of_a_killed_owner_are_reclaimed(tmp_path):
    with Ledger(tmp_path) as a:
        keys = [r.key for r in a.ensure(_specs(3))]
    code = ("import os, sys; from calibrate.ledger import Ledger; l = Ledger(sys.argv[1]); "
            "import json; l.claim(json.loads(sys.argv[2]), 2); os._exit(0)")
    subprocess.run([sys.executable, "-c", code, str(tmp_path), json.dumps(keys)], check=True, cwd=os.getcwd())
    with Ledger(tmp_path) as a:
        assert a.counts()["left"] == 3 and a.counts()["running"] == 0
        claimed = a.claim(keys, 5)
        assert len(claimed) == 3 and sorted(r.attempts for r in claimed) == [1, 2, 2]


def test_an_expired_lease_is_reclaimed_and_a_heartbeat_keeps_it(tmp_path):
    with Ledger(tmp_path, lease_s=0.3) as a, Ledger(tmp_path, lease_s=0.3) as b:
        keys = [r.key for r in a.ensure(_specs(2))]
        a.claim(keys[:1], 1)
        a.start_heartbeat()
        b.claim(keys[1:], 1)                 # b holds its row without a heartbeat
        time.sleep(0.6)
        assert [r.key for r in a.claim(keys, 2)] == [keys[1]]   # a takes b's expired row, not its own
        a.stop_heartbeat()


def _worker(path, keys, queue):
    led = Ledger(path)
    mine = []
    while True:
        rows = led.claim(keys, 1)
        if not rows:
            break
        led.complete(rows[0].id, status="done", kpis={"pid": os.getpid()})
        mine.append(rows[0].id)
    queue.put(mine)


def test_four_processes_share_one_ledger(tmp_path):
    with Ledger(tmp_path) as a:
        keys = [r.key for r in a.ensure(_specs(60))]
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(tmp_path, keys, queue)) for _ in range(4)]
    for p in procs:
        p.start()
    taken = [queue.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=30)
    ids = [i for t in taken for i in t]
    assert sorted(ids) == sorted(set(ids)) and len(ids) == 60
    with Ledger(tmp_path) as a:
        assert a.counts() == dict(done=60, failed=0, running=0, left=0, completions=60)
    assert sqlite3.connect(tmp_path / "ledger.sqlite").execute("PRAGMA integrity_check").fetchone() == ("ok",)


def test_decisions_round_trip(tmp_path):
    with Ledger(tmp_path) as a:
        a.decide("bulk_density", "pellet", {"density": 4012.5, "iterations": [1, 2]})
        a.decide("bulk_density", "pellet", {"density": 4000.0, "iterations": [1, 2, 3]})
        assert a.decision("bulk_density", "pellet")["density"] == 4000.0
        assert a.decision("single", "pellet") is None
        assert list(a.decisions()) == [("bulk_density", "pellet")]


def test_a_run_asked_for_twice_is_one_row_claimed_once(tmp_path):
    specs = _specs(3)
    with Ledger(tmp_path) as a:
        rows = a.ensure(specs + specs[:2])          # two coinciding picks ask for the same runs again
        assert len(rows) == 3
        keys = [r.key for r in specs + specs[:2]]
        claimed = a.claim(keys, 10)
        assert sorted(r.id for r in claimed) == sorted(r.id for r in rows)
