"""The same small stage through the serial, process, batch and Dask executors gives the same KPIs."""

import pytest

from calibrate.executors import DaskExecutor, ProcessExecutor, SerialExecutor
from calibrate.ledger import Ledger
from calibrate.provenance import open_directory
from calibrate.runner import Settings
from calibrate.stages import Context, bulk_density


def _stage(directory, campaign_file, executor, batch=1):
    campaign = open_directory(directory, campaign_file)
    with Ledger(directory) as ledger:
        try:
            decision = bulk_density(Context(campaign, directory, ledger, Settings(executor, batch=batch)))
        finally:
            executor.close()
        runs = {(r.params["density"], r.seed): (r.status, r.kpis["bulk_density"]) for r in ledger.runs()}
        batches = {r.batch for r in ledger.runs()}
    return decision, runs, batches


@pytest.mark.parametrize("kind", ["processes", "batch", "dask", "scheduler"])
def test_executors_give_the_serial_kpis(serial_reference, tmp_path, kind):
    if kind in ("dask", "scheduler"):
        pytest.importorskip("dask.distributed", reason="dask is not installed (declared, and installed by .ci/setup)")
    campaign_file, reference, _ = serial_reference
    ref_decision, ref_runs, ref_batches = _stage(reference, None, SerialExecutor())
    assert len(ref_runs) == 2 and len(ref_batches) == 2
    if kind == "processes":
        executor, batch = ProcessExecutor(workers=2), 1
    elif kind == "batch":
        executor, batch = SerialExecutor(), 2
    elif kind == "dask":
        executor, batch = DaskExecutor(workers=2, processes=True), 1
    else:  # an existing scheduler (the user's cluster): the executor connects and leaves it running
        from dask.distributed import LocalCluster

        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
        executor, batch = DaskExecutor(scheduler=cluster.scheduler_address), 1
        assert executor.slots == 2
    try:
        decision, runs, batches = _stage(tmp_path / kind, campaign_file, executor, batch)
        if kind == "scheduler":
            assert cluster.status.name == "running" and len(cluster.scheduler_info["workers"]) == 2
    finally:
        if kind == "scheduler":
            cluster.close()
    assert runs == ref_runs                                   # every run's bulk density, exactly
    assert decision["pellet"]["iterations"] == ref_decision["pellet"]["iterations"]
    assert len(batches) == (1 if kind == "batch" else 2)      # the bracket's two runs as one batch of 2 worlds
