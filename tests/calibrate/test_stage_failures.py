"""A run that fails is recorded with its reason and the stage completes, saying so."""

from calibrate.executors import ProcessExecutor
from calibrate.ledger import Ledger
from calibrate.provenance import open_directory
from calibrate.runner import Settings
from calibrate.stages import Context, bulk_density
from campaign_files import tiny_campaign


def test_batches_past_their_wall_limit_fail_and_the_stage_decides(tmp_path):
    campaign = open_directory(tmp_path / "dir", tiny_campaign(tmp_path, replicates=2))
    executor = ProcessExecutor(workers=2)
    with Ledger(tmp_path / "dir") as ledger:
        try:
            # a wall limit no batch can meet: each batch fails its worlds at the limit
            decision = bulk_density(Context(campaign, tmp_path / "dir", ledger, Settings(executor, timeout_s=0.05)))
        finally:
            executor.close()
        runs = ledger.runs()
        counts = ledger.counts()
    assert len(runs) == 4 and all(r.status == "failed" for r in runs)
    assert all(r.error == "timed out after 0.05 s" for r in runs)
    assert counts == dict(done=0, failed=4, running=0, left=0, completions=0)
    d = decision["pellet"]
    # the bracket's runs all failed: no further density is tried, the starting value is kept
    assert d["status"] == "failed" and d["density"] == 3985.0 and "starting value is kept" in d["reason"]
    assert [it["failed"] for it in d["iterations"]] == [2, 2] and [it["n"] for it in d["iterations"]] == [0, 0]
    assert d["iterations"][0]["errors"] == ["timed out after 0.05 s"]


def test_an_in_process_batch_past_its_wall_limit_fails_its_worlds_where_they_stood(tmp_path):
    from calibrate.executors import BatchWork, execute_batch

    runs = tuple((i, {"material": "pellet", "sliding": 0.5, "rolling": 0.3, "density": 4000.0, "seed": i})
                 for i in (1, 2))
    out = execute_batch(BatchWork("t", "bulk_density", runs, coarse=4.0, scene=None, device="cpu", timeout_s=0.05))
    assert [r["run_id"] for r in out] == [1, 2]
    assert all(r["status"] == "failed" and r["error"] == "timed out after 0.05 s" for r in out)
    # stopped where it stood: simulated some steps, far from a finished fill
    assert all(0.0 < r["sim_time"] < 1.0 for r in out)
    from dem.precision import PRECISION

    assert all(r["device"] == f"cpu {PRECISION}" for r in out)      # where and in which precision, for the ledger


def test_the_same_run_asked_for_twice_is_executed_once(tmp_path):
    from calibrate.ledger import RunSpec
    from calibrate.runner import execute

    spec = RunSpec("screen", "P1S1", "bulk_density", {"material": "pellet", "sliding": 0.5, "rolling": 0.3,
                                                       "density": 4000.0}, seed=1, coarse=4.0)
    executor = ProcessExecutor(workers=1)
    with Ledger(tmp_path) as ledger:
        try:
            rows = execute(ledger, [spec, spec], Settings(executor, batch=4, timeout_s=0.05))
        finally:
            executor.close()
        assert [(r.status, r.attempts) for r in rows] == [("failed", 1)] and len(ledger.runs()) == 1


def test_batch_zero_splits_each_rig_and_material_evenly_over_the_slots(tmp_path):
    from calibrate.executors import SerialExecutor
    from calibrate.ledger import RunSpec
    from calibrate.runner import execute

    specs = [RunSpec("bulk_density", m, "bulk_density", {"material": m, "sliding": 0.5, "rolling": 0.3,
                                                         "density": 3900.0 + i}, seed=1, coarse=4.0)
             for m in ("pellet", "sinter") for i in range(3)]
    executor = SerialExecutor()
    executor.slots = 2                    # two batches in flight, run one after the other
    with Ledger(tmp_path) as ledger:
        rows = execute(ledger, specs, Settings(executor, batch=0, timeout_s=0.05))   # every batch times out at once
        by_batch = {}
        for r in rows:
            by_batch.setdefault(r.batch, set()).add(r.params["material"])
            assert r.status == "failed" and r.error == "timed out after 0.05 s"
        sizes = sorted((next(iter(m)), sum(r.batch == b for r in rows)) for b, m in by_batch.items())
    # 3 runs per material over 2 slots: batches of 2 and 1, never a mixed one
    assert all(len(m) == 1 for m in by_batch.values())
    assert sizes == [("pellet", 1), ("pellet", 2), ("sinter", 1), ("sinter", 2)]
