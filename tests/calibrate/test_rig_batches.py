"""Batches of rig runs: a world in a batch gives the same trajectory as the same parameters
run alone (exactly, on the CPU); a diverged world fails alone; a run interrupted mid-stage
(with a wall moving) restarts exactly; the layering of the packages."""

import ast
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibrate.rigs import Friction, MixtureParams, SingleParams, get_rig, run_batch
from calibrate.rigs.batch import base_config, build_batch, results_of
from calibrate.rigs.output import BatchOutput
from calibrate.rigs.stages import PROGRESS_ATTR, BatchDriver
from dem.snapshots import restore, snapshot_attrs

ROOT = Path(__file__).resolve().parents[2]
COARSE = 4.0


def _short(rig):
    """The rig's scene at coarse x4 with short stage caps (a test, not a calibration)."""
    cfg = base_config(rig, coarse=COARSE)
    return dict(stages=dataclasses.replace(cfg.stages, settle_cap=0.6, drain_cap=1.0, hold=0.05))


POINTS = [SingleParams("pellet", 0.5, 0.3, seed=1), SingleParams("pellet", 0.3, 0.1, density=3500.0, seed=2),
          SingleParams("pellet", 0.8, 0.45, seed=3)]


@pytest.fixture(scope="module", params=["ledge", "bin"])
def alone_and_batch(request):
    rig = get_rig(request.param)
    alone = [run_batch(rig, [p], coarse=COARSE, **_short(rig))[0] for p in POINTS]
    batch = run_batch(rig, POINTS, coarse=COARSE, **_short(rig))
    return rig, alone, batch


def test_a_world_in_a_batch_runs_as_it_runs_alone(alone_and_batch):
    """Three different parameter sets (friction, density, seed) as three worlds: each world's
    KPIs, stage ends and step counts equal those of its run alone, to the last bit."""
    rig, alone, batch = alone_and_batch
    assert all("aor" in a.kpis for a in alone)  # a slope was measured on every screenshot
    assert len({a.kpis["aor"] for a in alone}) == 3  # the points differ
    for a, b in zip(alone, batch):
        assert a.status == b.status and a.error == b.error
        assert a.kpis == b.kpis
        assert [(s["name"], s["steps"], s["ended"], s["ke_end"]) for s in a.stages] == \
               [(s["name"], s["steps"], s["ended"], s["ke_end"]) for s in b.stages]
        assert np.array_equal(a.image, b.image)


def test_a_diverged_world_fails_alone(alone_and_batch):
    """A non-finite velocity given to one body of world 1 in the middle of the fill: world 1
    is reported failed with its step and body; worlds 0 and 2 finish as they do alone."""
    import warp as wp

    rig, alone, _ = alone_and_batch
    batch = build_batch(rig, POINTS, dataclasses.replace(base_config(rig, coarse=COARSE), **_short(rig)))
    sim = batch.sim
    state = {"done": False}

    def poison(driver):
        if state["done"] or sim.state.step < 2000:
            return
        act = np.flatnonzero(sim.state.active() & (sim.model.host["body_world"] == 1))
        v = sim.state.kin.body_v.numpy()
        v[act[0]] = np.nan
        sim.state.kin.body_v.assign(wp.array(v, dtype=sim.state.kin.body_v.dtype, device=sim.model.device))
        state.update(done=True, body=int(act[0]), step=sim.state.step)

    runs = batch.world_runs()
    driver = BatchDriver(sim, runs, progress=poison)
    driver.start()
    driver.run()
    res = results_of(batch, runs, 0.0)
    assert res[1].status == "failed" and "non-finite" in res[1].error
    f = res[1].details["failure"]
    assert (f["world"], f["body"], f["step"]) == (1, state["body"], state["step"] + 1)
    for k in (0, 2):
        assert res[k].status == alone[k].status and res[k].kpis == alone[k].kpis


def _interrupted_then_restored(rig, params, cfg, stop_at, tmp_path):
    """Run to the end; run again, stop when ``stop_at(driver)`` says so, build afresh,
    restore the last snapshot and finish. Returns (uninterrupted, restarted) results."""
    full = build_batch(rig, params, cfg)
    full_res = results_of(full, _drive(full), 0.0)
    first = build_batch(rig, params, cfg)
    out = BatchOutput(tmp_path, first)
    runs = first.world_runs()
    d = BatchDriver(first.sim, runs, out.writer, cfg.output_interval, stop=lambda: stop_at(d))
    d.start()
    d.run()
    out.close()
    assert d.interrupted
    second = build_batch(rig, params, cfg)
    restore(second.sim, tmp_path / "snapshots.h5")
    runs2 = second.world_runs()
    d2 = BatchDriver(second.sim, runs2, None, cfg.output_interval)
    d2.load(json.loads(snapshot_attrs(tmp_path / "snapshots.h5")[PROGRESS_ATTR]))
    assert second.sim.state.step == first.sim.state.step
    d2.run()
    return full, full_res, second, results_of(second, runs2, 0.0)


def _drive(batch):
    runs = batch.world_runs()
    d = BatchDriver(batch.sim, runs)
    d.start()
    d.run()
    return runs


def _in_stage(driver, world, name, after_s):
    w = driver.worlds[world]
    return w.running and w.stages[w.index].name == name and w.t_in(driver) > after_s


@pytest.mark.parametrize("rig_name, stage, after", [("ledge", "drain", 0.3), ("bin", "tilt", 0.5)])
def test_restart_mid_stage_with_a_moving_wall_is_exact(rig_name, stage, after, tmp_path):
    """Two worlds; the run stops while world 0's door lifts (ledge) or its bucket turns
    (bin), world 1 elsewhere in its stages; a fresh build restored from the snapshot
    finishes both worlds with the same final state and KPIs as the uninterrupted run."""
    rig = get_rig(rig_name)
    cfg = dataclasses.replace(base_config(rig, coarse=COARSE), **_short(rig))
    params = [POINTS[0], POINTS[1]]
    full, full_res, second, res = _interrupted_then_restored(
        rig, params, cfg, lambda d: _in_stage(d, 0, stage, after), tmp_path)
    assert np.array_equal(full.sim.state.positions(), second.sim.state.positions())
    assert np.array_equal(full.sim.state.velocities(), second.sim.state.velocities())
    for a, b in zip(full_res, res):
        assert a.kpis == b.kpis and a.status == b.status
        assert [s["steps"] for s in a.stages] == [s["steps"] for s in b.stages]


def test_restart_in_float32_is_exact(tmp_path):
    """The same restart mid-drain of the ledge with the engine in float32 (a fresh process:
    the precision is read at import)."""
    code = (
        "import sys, pathlib; sys.path.insert(0, 'tests/calibrate'); import test_rig_batches as t; "
        "import dem.precision as p; assert p.PRECISION == 'float32'; "
        "t.test_restart_mid_stage_with_a_moving_wall_is_exact('ledge', 'drain', 0.3, pathlib.Path(sys.argv[1]))"
    )
    env = dict(os.environ, SEGCAL_DEM_PRECISION="float32")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]


def test_mixture_params_set_every_pair_of_the_world():
    """The bin_mixture's parameters reach the world's interaction table and densities."""
    rig = get_rig("bin_mixture")
    p = [MixtureParams(Friction(0.5, 0.3), Friction(0.6, 0.1), Friction(0.55, 0.2), pellet_density=4000.0, seed=1),
         MixtureParams(Friction(0.7, 0.2), Friction(0.4, 0.05), Friction(0.65, 0.15), sinter_density=3000.0, seed=2)]
    batch = build_batch(rig, p, base_config(rig, coarse=COARSE))
    m = batch.sim.model
    host = m.host
    names = [mat.name for mat in m.materials]
    ip, isn = names.index("pellet"), names.index("sinter")
    mu = m.pairs.mu_s.numpy().reshape(m.n_worlds, len(names), len(names))
    mr = m.pairs.mu_r.numpy().reshape(m.n_worlds, len(names), len(names))
    for w, q in enumerate(p):
        assert mu[w, ip, ip] == pytest.approx(q.pellet.sliding) and mr[w, isn, isn] == pytest.approx(q.sinter.rolling)
        assert mu[w, ip, isn] == mu[w, isn, ip] == pytest.approx(q.pellet_sinter.sliding)
    vol = 4.0 / 3.0 * np.pi * host["sphere_radius"] ** 3
    free = host["body_template"] < 0  # pellets are free spheres
    sb = host["body_sphere_start"]
    rho = host["body_mass"][free] / vol[sb[free]]
    worlds = host["body_world"][free]
    assert np.allclose(rho[worlds == 0], 4000.0) and np.allclose(rho[worlds == 1], 3985.0)
    with pytest.raises(ValueError, match="takes MixtureParams"):
        build_batch(rig, [SingleParams("pellet", 0.5, 0.3)], base_config(rig, coarse=COARSE))


def _imports(package: str) -> set:
    out = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out |= {(path.name, a.name.split(".")[0]) for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add((path.name, node.module.split(".")[0]))
    return out


def test_layering_dem_and_imaging_import_neither_each_other_nor_calibrate():
    """dem is the engine, imaging the image pipeline: neither imports the other or calibrate."""
    bad = [(f, m) for f, m in _imports("dem") if m in ("imaging", "calibrate")]
    bad += [(f, m) for f, m in _imports("imaging") if m in ("dem", "calibrate")]
    assert not bad, bad
    assert ("bin.py", "dem") in _imports("calibrate/rigs")  # the check sees imports at all
