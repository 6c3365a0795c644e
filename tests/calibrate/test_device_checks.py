"""The batch driver with its Settle stages decided on the device (BatchDriver's default,
dem.settling) against the host deciding at every check (device_checks=False): the same stage
records, snapshots and final state to the last bit, far fewer host wakes; the decisions
recomputed from the records' own energies; finished worlds stay frozen; a run stopped
mid-settle and restored finishes as the uninterrupted one."""

import dataclasses
import json

import numpy as np
import pytest

from calibrate.rigs import SingleParams, get_rig
from calibrate.rigs.batch import base_config, build_batch, results_of
from calibrate.rigs.output import BatchOutput
from calibrate.rigs.stages import PROGRESS_ATTR, BatchDriver, Settle
from dem.snapshots import list_snapshots, restore, snapshot_attrs

COARSE = 4.0
POINTS = [SingleParams("pellet", 0.5, 0.3, seed=1), SingleParams("pellet", 0.3, 0.1, density=3500.0, seed=2),
          SingleParams("pellet", 0.8, 0.45, seed=3)]


def _cfg():
    rig = get_rig("ledge")
    cfg = base_config(rig, coarse=COARSE)
    return rig, dataclasses.replace(cfg, stages=dataclasses.replace(cfg.stages, settle_cap=0.6, drain_cap=1.0,
                                                                    hold=0.05))


def _run(tmp, device_checks, stop_at=None):
    """The three points as one batch with snapshots in ``tmp``; the positions of each world's
    bodies when it was first seen done (step, positions)."""
    rig, cfg = _cfg()
    batch = build_batch(rig, POINTS, cfg)
    out = BatchOutput(tmp, batch)
    runs = batch.world_runs()
    sim = batch.sim
    done_at = {}

    def watch(driver):
        for w in driver.worlds:
            if w.status == "done" and w.world not in done_at:
                done_at[w.world] = (sim.state.step, sim.state.positions()[sim.model.host["body_world"] == w.world])

    d = BatchDriver(sim, runs, out.writer, cfg.output_interval, progress=watch, device_checks=device_checks,
                    stop=None if stop_at is None else lambda: stop_at(d))
    d.start()
    d.run()
    if not d.interrupted:
        d.write()
    out.close()
    return dict(batch=batch, runs=runs, driver=d, done_at=done_at, h5=tmp / "snapshots.h5",
                results=results_of(batch, runs, 0.0, render=False))


@pytest.fixture(scope="module")
def host_and_device(tmp_path_factory):
    return {mode: _run(tmp_path_factory.mktemp(f"checks_{mode}"), mode == "device") for mode in ("host", "device")}


def _records(run):
    return [[{k: v for k, v in r.as_dict().items() if k != "wall_s"} for r in w.records] for w in run["runs"]]


def test_the_same_records_and_state_as_the_host_checks(host_and_device):
    """Every stage record (steps, times, how it ended, KE, the whole ke_trace, notes) and the
    final state are those of the host checking every world at every check."""
    h, d = host_and_device["host"], host_and_device["device"]
    assert _records(h) == _records(d)
    sh, sd = h["batch"].sim.state, d["batch"].sim.state
    assert sh.step == sd.step
    for f in ("positions", "velocities", "angular_velocities", "orientations", "active"):
        assert np.array_equal(getattr(sh, f)(), getattr(sd, f)())
    assert [r.kpis for r in h["results"]] == [r.kpis for r in d["results"]]


def test_the_same_snapshots_with_the_same_progress(host_and_device):
    """Snapshots at the same steps, each with the same stage progress of every world (the
    device's checks read into it: trace, below-since step, next check), wall times apart."""
    h, d = host_and_device["host"], host_and_device["device"]
    steps = list_snapshots(h["h5"])
    assert steps == list_snapshots(d["h5"]) and len(steps) > 5

    def progress(path, step):
        p = json.loads(snapshot_attrs(path, step)[PROGRESS_ATTR])
        for w in p:
            for r in w["records"] + ([w["record"]] if w["record"] else []):
                r.pop("wall_s")
        return p

    for s in steps:
        ph, pd = progress(h["h5"], s), progress(d["h5"], s)
        for wh, wd in zip(ph, pd, strict=True):
            assert wh == wd, (s, {k: (wh[k], wd[k]) for k in wh if wh[k] != wd[k] and k != "records"})


def test_host_wakes_drop(host_and_device):
    """The host wakes for the pours, the snapshots, the ends and the launches' steps, not at
    every check: many times less often, and the graph launches drop with it."""
    h, d = host_and_device["host"], host_and_device["device"]
    n_checks = sum(len(r.ke_trace) for w in d["runs"] for r in w.records)
    assert d["driver"].wakes * 3 < h["driver"].wakes
    assert d["driver"].wakes * 2 < n_checks
    assert d["batch"].sim.solver._cache.replays * 3 < h["batch"].sim.solver._cache.replays


def test_decisions_recomputed_from_the_trace(host_and_device):
    """Each Settle stage ends at the first check where the host's rule, applied to the
    record's own ke_trace, ends it, in the way recorded; the worlds end at different times."""
    rig, cfg = _cfg()
    d = host_and_device["device"]
    sim = d["batch"].sim
    dt, half_dt = sim.dt, 0.5 * sim.dt
    s = cfg.stages
    ends = []
    for w in d["runs"]:
        settles = {st.name: st for st in w.stages if isinstance(st, Settle)}
        for r in w.records:
            if r.name not in settles:
                continue
            st = settles[r.name]
            below, end = None, None
            for i, (t_in, ke) in enumerate(r.ke_trace):
                k = round(t_in / dt)  # the check's step in the stage (t_in is k * dt)
                assert k * dt == t_in
                if ke < s.ke_threshold and k * dt >= st.min_time - half_dt:
                    below = k if below is None else below
                    if (k - below) * dt >= s.hold - half_dt:
                        end = (i, "settled")
                        break
                else:
                    below = None
                if k * dt >= st.cap - half_dt:
                    end = (i, "time cap")
                    break
            assert end == (len(r.ke_trace) - 1, r.ended)
            assert r.ke_end == r.ke_trace[-1][1]
            assert r.steps == round(r.ke_trace[-1][0] / dt)
            ends.append(r.t_end)
        assert w.status == "done"
    assert len(set(ends)) == len(ends)


def test_finished_worlds_stay_frozen(host_and_device):
    """A world done before the others keeps its bodies where they were when it finished."""
    d = host_and_device["device"]
    sim = d["batch"].sim
    last = max(step for step, _ in d["done_at"].values())
    early = [w for w, (step, _) in d["done_at"].items() if step < last]
    assert early  # the worlds finish at different steps
    for w in early:
        assert np.array_equal(d["done_at"][w][1], sim.state.positions()[sim.model.host["body_world"] == w])


def test_restart_mid_settle_is_exact(host_and_device, tmp_path):
    """Stopped while world 0 settles (eight checks or more into its stage), then built
    afresh, restored from the snapshot and finished: the same records and final state as
    the uninterrupted run."""
    full = host_and_device["device"]

    def mid_settle(driver):
        w = driver.worlds[0]
        return w.running and w.stages[w.index].name == "settle" and len(w.record.ke_trace) >= 8

    first = _run(tmp_path / "first", True, stop_at=mid_settle)
    assert first["driver"].interrupted
    rig, cfg = _cfg()
    second = build_batch(rig, POINTS, cfg)
    restore(second.sim, first["h5"])
    runs = second.world_runs()
    d2 = BatchDriver(second.sim, runs, None, cfg.output_interval)
    d2.load(json.loads(snapshot_attrs(first["h5"])[PROGRESS_ATTR]))
    assert runs[0].stages[runs[0].index].name == "settle" and len(runs[0].record.ke_trace) >= 8
    d2.run()
    assert _records(dict(runs=runs)) == _records(full)
    assert np.array_equal(second.sim.state.positions(), full["batch"].sim.state.positions())
    assert np.array_equal(second.sim.state.velocities(), full["batch"].sim.state.velocities())
