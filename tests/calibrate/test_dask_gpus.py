"""One Dask worker per GPU: the --gpus values a host allows, batches sized to a card, and a
worker killed mid-batch on a local cluster of pinned worker processes (on the CPU: the
pinning is CUDA_VISIBLE_DEVICES, which a CPU run ignores) losing no run and repeating none."""

import importlib.util
import math
import os
import signal
import threading
import time

import pytest
from click.testing import CliRunner

from calibrate.campaign import CampaignError, campaign_from_text
from calibrate.cli import main
from calibrate.executors import (PACKED_GROWTH, BatchWork, DaskExecutor, GpuError, cuda_cards, gpu_batch_size,
                                 select_gpus, split_runs, world_footprint)
from calibrate.ledger import Ledger
from calibrate.provenance import open_directory
from calibrate.runner import Settings
from calibrate.stages import Context, bulk_density
from campaign_files import tiny_campaign

GiB = 2**30
# dask is declared (the `dask` extra) and installed by .ci/setup; a GPU host without it skips these
needs_dask = pytest.mark.skipif(importlib.util.find_spec("dask") is None, reason="dask is not installed")


# ------------------------------------------------------------------ --gpus values
@pytest.mark.skipif(bool(cuda_cards()), reason="this host has CUDA GPUs")
@pytest.mark.parametrize("value", ["2", "all"])
def test_gpus_on_a_host_without_gpus_is_a_clear_error(tmp_path, value):
    campaign = tiny_campaign(tmp_path, executor="dask")
    result = CliRunner().invoke(main, ["bulk-density", str(tmp_path / "dir"), "--campaign", str(campaign),
                                       "--gpus", value, "--no-progress"])
    assert result.exit_code == 1
    assert f"--gpus {value} is not allowed: this host has no CUDA GPU" in result.output
    assert "leave --gpus out to run on the CPU" in result.output
    assert not (tmp_path / "dir").exists()          # refused before the campaign directory is made


@pytest.mark.skipif(bool(cuda_cards()), reason="this host has CUDA GPUs")
def test_gpus_with_another_executor_or_dask_cuda_on_a_host_without_gpus(tmp_path):
    campaign = tiny_campaign(tmp_path, executor="dask")
    other = CliRunner().invoke(main, ["bulk-density", str(tmp_path / "a"), "--campaign", str(campaign),
                                      "--gpus", "all", "--executor", "processes", "--no-progress"])
    assert other.exit_code == 1 and not (tmp_path / "a").exists()
    assert "--gpus all needs --executor dask (one Dask worker per GPU), not 'processes'" in other.output
    cuda = CliRunner().invoke(main, ["bulk-density", str(tmp_path / "b"), "--campaign", str(campaign),
                                     "--device", "cuda", "--no-progress"])
    assert cuda.exit_code == 1
    assert ("--device cuda with --executor dask and no --scheduler starts one worker per GPU, as --gpus all: "
            "this host has no CUDA GPU (no driver or no card found); give --device cpu to run on the CPU") in cuda.output


def test_gpus_values_against_a_list_of_cards():
    cards = ["0", "1", "2", "3"]
    assert select_gpus("all", cards) == cards
    assert select_gpus("3", cards) == ["0", "1", "2"]
    assert select_gpus(" ALL ", ["GPU-a1", "GPU-b2"]) == ["GPU-a1", "GPU-b2"]   # CUDA_VISIBLE_DEVICES entries kept
    for bad in ("0", "5", "-1", "two", "1.5"):
        with pytest.raises(GpuError, match=rf"--gpus {bad} is not allowed: this host has 4 CUDA GPU\(s\); "
                                           r"allowed: 'all' or a count 1\.\.4"):
            select_gpus(bad, cards)


def test_execution_gpus_key(tmp_path):
    text = tiny_campaign(tmp_path).read_text()
    assert campaign_from_text(text, tmp_path / "c.toml").execution.gpus is None
    assert campaign_from_text(text + 'gpus = "all"\n', tmp_path / "c.toml").execution.gpus == "all"
    assert campaign_from_text(text + "gpus = 4\n", tmp_path / "c.toml").execution.gpus == "4"
    for bad in ("0", '"some"', "true"):
        with pytest.raises(CampaignError, match=r"execution\.gpus = .* is not allowed; 'all' or a count 1\.\.4096"):
            campaign_from_text(text + f"gpus = {bad}\n", tmp_path / "c.toml")


# ------------------------------------------------------------------ batch sizing
def test_gpu_batch_size_from_free_memory():
    # 4 GiB a world: 0.8 * 40 GiB holds 8 worlds a card
    assert gpu_batch_size(64, 8, 40 * GiB, 1_000_000, 4 * 2**10) == 8         # one round, exactly full
    assert gpu_batch_size(65, 8, 40 * GiB, 1_000_000, 4 * 2**10) == 5         # two rounds: 13 batches of 5
    assert gpu_batch_size(147, 4, 40 * GiB, 1_000_000, 4 * 2**10) == 8        # 5 rounds of 4 cards: 19 batches
    assert gpu_batch_size(147, 4, 80 * GiB, 1_000_000, 4 * 2**10) == 13       # 16 fit: 3 rounds, 12 batches
    assert gpu_batch_size(147, 4, 80 * GiB, 1_000_000, 4 * 2**10, headroom=0.5) == 10   # 10 fit: 4 rounds
    assert gpu_batch_size(3, 8, 40 * GiB, 1_000_000, 4 * 2**10) == 1          # fewer runs than cards
    with pytest.raises(GpuError, match=r"one world of 1000000 bodies x 50000 B = 46\.57 GiB does not fit 0\.8 "
                                       r"of a card's 40\.00 GiB free"):
        gpu_batch_size(10, 2, 40 * GiB, 1_000_000, 50_000)
    # every case: a batch fits a card, and the batches fill as few rounds of one per card as the memory allows
    for runs in (1, 7, 8, 9, 63, 147, 1000):
        for gpus in (1, 2, 4, 8):
            for free in (5 * GiB, 17 * GiB, 70 * GiB):
                size = gpu_batch_size(runs, gpus, free, 150_000, 3000)
                fits = int(0.8 * free // (150_000 * 3000))
                batches = math.ceil(runs / size)
                assert 1 <= size <= fits
                assert math.ceil(batches / gpus) == math.ceil(runs / (gpus * fits))   # the fewest rounds
                assert batches > (math.ceil(batches / gpus) - 1) * gpus               # the last round not empty


def test_split_runs_evenly():
    runs = tuple((i, {}) for i in range(23))
    assert [len(p) for p in split_runs(runs, 8)] == [8, 8, 7]
    assert [len(p) for p in split_runs(runs, 23)] == [23]
    assert [len(p) for p in split_runs(runs, 5)] == [5, 5, 5, 4, 4]
    assert sum(split_runs(runs, 5), ()) == runs


def test_world_footprint_of_the_bulk_density_rig():
    params = dict(material="pellet", sliding=0.5, rolling=0.3, density=3985.0, seed=1)
    fp = world_footprint("bulk_density", params, 4.0, None)
    assert fp["bodies"] == 96 and fp["spheres"] == 96               # the coarse x4 world of 96 pellets
    assert 50 * 96 < fp["bytes"] < 5000 * 96
    assert fp["bytes_per_body"] == pytest.approx(PACKED_GROWTH * fp["bytes"] / 96)
    fine = world_footprint("bulk_density", params, 2.0, None)       # 8x the pellets at half the size
    assert fine["bodies"] > 7 * fp["bodies"]
    assert fine["bytes_per_body"] == pytest.approx(fp["bytes_per_body"], rel=0.1)


# ------------------------------------------------------------------ a worker killed mid-batch
def _kill_when_busy(executor, killed, delay_s=0.3, limit_s=120.0):
    """Kill the first worker (SIGKILL) that has run a batch for ``delay_s`` (which worker the
    scheduler gives a batch to is its choice); ``killed`` gets its name, pid and task."""
    t_end = time.monotonic() + limit_s
    seen = {}
    while time.monotonic() < t_end:
        try:
            info = executor.client.scheduler_info()["workers"]
            processing = executor.client.processing(list(info))
        except Exception:  # the client closes when the stage ended first: the test then says no kill was seen
            return
        for address, w in info.items():
            busy = [k for k in processing.get(address, ()) if "batch-" in str(k)]
            if not busy:
                seen.pop(address, None)
                continue
            seen.setdefault(address, time.monotonic())
            if time.monotonic() - seen[address] >= delay_s:
                pid = executor.client.run(os.getpid, workers=[address])[address]
                killed.update(pid=pid, key=str(busy[0]), address=address, name=w.get("name"), time=time.time())
                os.kill(pid, signal.SIGKILL)
                return
        time.sleep(0.2)


@needs_dask
@pytest.mark.parametrize("cluster", ["pinned", "local"])
def test_a_worker_killed_mid_batch_loses_no_run(serial_reference, tmp_path, cluster):
    """Two worker processes run the tiny bulk-density stage (2 runs): ``pinned``, one per
    "card" (CUDA_VISIBLE_DEVICES 0 and 1, the --gpus cluster; device cpu), the stage's one batch
    in two parts; ``local``, a CPU LocalCluster, two batches. The first worker seen running a
    batch is SIGKILLed 0.3 s into it: Dask runs that batch again in another process, the
    worker's Nanny restarts it (pinned: on its card), and the ledger has every run once, with
    the serial run's KPIs."""
    campaign_file, reference, _ = serial_reference
    with Ledger(reference) as ledger:
        ref_runs = {(r.params["density"], r.seed): r.kpis["bulk_density"] for r in ledger.runs()}
    if cluster == "pinned":
        executor, batch = DaskExecutor(cards=["0", "1"]), 2
        # as if a card held one world of 96 bodies of 1000 B: the stage's batch of 2 goes as 2 tasks
        executor.bytes_per_body, executor.free_bytes = 1000.0, 1.5 * 96 * 1000 / 0.8
    else:
        executor, batch = DaskExecutor(workers=2), 1
    directory = tmp_path / "dir"
    campaign = open_directory(directory, campaign_file)
    killed = {}
    killer = threading.Thread(target=_kill_when_busy, args=(executor, killed), daemon=True)
    try:
        pids = executor.client.run(os.getpid)
        first = {w["name"]: pids[a] for a, w in executor.client.scheduler_info()["workers"].items()}
        assert executor.slots == 2 and len(first) == 2
        visible = executor.client.run(lambda: os.environ.get("CUDA_VISIBLE_DEVICES"))
        card = {w["name"]: visible[a] for a, w in executor.client.scheduler_info()["workers"].items()}
        if cluster == "pinned":
            assert sorted(card.values()) == ["0", "1"]
        killer.start()
        with Ledger(directory) as ledger:
            decision = bulk_density(Context(campaign, directory, ledger, Settings(executor, batch=batch)))
            runs = ledger.runs()
            counts = ledger.counts()
        killer.join(timeout=1)
        assert killed, "no batch was seen running on any worker"
        victim = killed["name"]
        assert killed["pid"] == first[victim]
        # the killed worker's batch ran again in another process, after the kill
        label = killed["key"].removeprefix("batch-")
        assert executor.ran_on[label]["pid"] != killed["pid"]
        assert executor.ran_on[label]["start"] > killed["time"]
        # the worker restarted by its Nanny (pinned: on its card again)
        executor.client.wait_for_workers(2, timeout=60)
        workers = executor.client.scheduler_info()["workers"]
        address = next(a for a, w in workers.items() if w["name"] == victim)
        assert executor.client.run(os.getpid, workers=[address])[address] != killed["pid"]
        if cluster == "pinned":
            assert executor.client.run(lambda: os.environ.get("CUDA_VISIBLE_DEVICES"), workers=[address]) == \
                {address: card[victim]}
    finally:
        executor.close()
    # the ledger: every run recorded once, none lost, KPIs those of the serial run
    assert counts == dict(done=2, failed=0, running=0, left=0, completions=2)
    assert [(r.status, r.attempts, r.completions) for r in runs] == [("done", 1, 1)] * 2
    batches = sorted({r.batch for r in runs})
    if cluster == "pinned":                                    # one batch, its 2 parts joined
        assert len(batches) == 1 and sorted(executor.ran_on) == [f"{batches[0]}.0", f"{batches[0]}.1"]
    else:
        assert len(batches) == 2 and sorted(executor.ran_on) == batches
    assert {(r.params["density"], r.seed): r.kpis["bulk_density"] for r in runs} == ref_runs
    assert len(decision["pellet"]["iterations"]) == 2


@needs_dask
def test_a_batch_too_big_for_a_card_goes_in_parts(tmp_path):
    executor = DaskExecutor(workers=1)
    try:
        params = dict(material="pellet", sliding=0.5, rolling=0.3, density=3985.0)
        work = BatchWork("b-1", "bulk_density", tuple((i, dict(params, seed=i)) for i in range(1, 6)), 4.0, None, "cuda")
        assert executor.parts(work) == [work]                       # no card measured: the batch goes whole
        fp = executor.footprint(work)                               # built on the worker
        assert fp["bodies"] == 96
        executor.free_bytes = 2.5 * fp["bodies"] * fp["bytes_per_body"] / 0.8   # room for 2 worlds
        parts = executor.parts(work)
        assert [len(p.runs) for p in parts] == [2, 2, 1]
        assert [p.label for p in parts] == ["b-1.0", "b-1.1", "b-1.2"]
        assert sum((p.runs for p in parts), ()) == work.runs
    finally:
        executor.close()
