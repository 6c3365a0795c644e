"""Every rig through the registry at coarse scale (each well under a minute on one CPU
core): mass balance, strike-off volume, the ledge door, the heap in the bin, the layered
bucket, AoR by image and by positions, and `calibrate rig` / `render` / `measure`."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from calibrate.cli import main
from calibrate.rigs import get_rig, rig_names, run_batch
from calibrate.rigs.batch import AOR_AGREEMENT_DEG, base_config, build_batch
from calibrate.rigs.config import load_rig_scene
from dem.snapshots import read_snapshot

SCENES = "assets/scenes"


def _check_mass_balance(res):
    mb = res.details["mass_balance"]
    assert mb["balanced"]
    assert mb["waiting"] == 0
    assert mb["inserted"] == mb["inside"] + mb["removed"] + mb["struck"]
    assert mb["inserted_mass"] == pytest.approx(mb["inside_mass"] + mb["removed_mass"] + mb["struck_mass"], rel=1e-12)
    assert mb["inserted_mass"] >= sum(np.atleast_1d(res.details["info"]["poured_mass_target"]))


def _stages_recorded(res, names):
    assert [s["name"] for s in res.stages] == names
    for s in res.stages:
        assert s["ended"] in ("settled", "time cap", "done") and s["t_end"] > s["t_start"]


def test_registry_names_every_rig_and_refuses_others():
    assert rig_names() == ("bulk_density", "ledge", "bin", "bin_mixture")
    for name in rig_names():
        rig = get_rig(name)
        assert rig.name == name and rig.kpi_names and rig.Params is not None
        assert load_rig_scene(f"{SCENES}/{name}.toml").kind == rig.config_kind
    with pytest.raises(ValueError, match="'heap' is not known; choose one of"):
        get_rig("heap")


def test_ledge_pellets_aor_image_and_positions(device, tmp_path):
    """Pellets, sliding 0.5, rolling 0.3, coarse x3: the door opens, material leaves, the
    slope stands between 25 and 60 deg, image and positions within 3 deg (on a GPU, whose
    trajectory is another, a slope whose two angles disagree is at least never "ok")."""
    rig = get_rig("ledge")
    (res,) = run_batch(rig, [rig.default_params()], device=device, coarse=3.0, out_dir=tmp_path, snapshots=True)
    apart = abs(res.kpis["aor"] - res.kpis["aor_positions"])
    if device != "cpu" and apart > AOR_AGREEMENT_DEG:
        # a GPU's trajectory is another (atomic sums in any order): at coarse x3 some 160 pellets
        # may leave a slope too ragged to measure (one H200 run: 34.7 and 45.7 deg); never "ok" then
        assert res.status == "suspect" and any("deg apart" in w for w in res.warnings), (res.status, res.warnings)
        return
    assert res.status == "ok", (res.error, res.warnings)
    _check_mass_balance(res)
    _stages_recorded(res, ["fill", "settle", "drain"])
    mb, info = res.details["mass_balance"], res.details["info"]
    assert mb["removed"] > 0.2 * mb["inserted"] and mb["inside"] > 0.2 * mb["inserted"]  # drained, a slope is left
    assert res.stages[2]["t_end"] - res.stages[2]["t_start"] >= info["door_lift_time"]
    assert info["door_opened_at"] == pytest.approx(res.stages[1]["t_end"], abs=1e-12)
    # before the door opened nothing had left the box
    snap = read_snapshot(tmp_path / "snapshots.h5", res.details["snapshot_steps"]["settle"])
    # a few bounce out while pouring at coarse x3: seeds 1-16 as one batch on the CPU lost 3 to 12 of
    # 144-175 (mean 4.0 %, max 7.9 %; bench/ledge_door_losses.py); seed 1 on an H100 14 of 163
    assert int(snap["removed"][0]) <= 0.10 * mb["inserted"]
    assert 25.0 < res.kpis["aor"] < 60.0
    # image (silhouette) and positions (centres) within 3 deg: at coarse x3 the slope is some
    # seven 40 mm grains long, and the two fits differ by its raggedness (2.06 deg for seed 1 once
    # the held door no longer dragged the pellets; paper scale: 0.1-1.2 deg, bench/NOTES.md)
    assert abs(res.kpis["aor"] - res.kpis["aor_positions"]) < 3.0
    # what left through the door was taken out within one largest grain past its edge or half of
    # one below the floor (where it rests, frozen): not after a fall
    last = read_snapshot(tmp_path / "snapshots.h5")
    g, cfg = res.details["geometry"], base_config(rig, coarse=3.0)
    d_max = cfg.materials.materials["pellet"].sieve.scaled(3.0).d_max
    x = last["body_x"][(last["body_active"] == 0) & (last["body_x"][:, 0] > g["length"] / 2)]
    assert len(x) > 0.2 * mb["inserted"]
    step = 2.0 * res.details["dt"]  # 2 m/s for one step
    assert x[:, 0].max() < g["length"] / 2 + d_max + step and x[:, 2].min() > -0.5 * d_max - step
    assert ((x[:, 0] > g["length"] / 2 + d_max) | (x[:, 2] < -0.5 * d_max)).all()
    doc = json.loads((tmp_path / "world_000" / "result.json").read_text())
    assert doc["rig"] == "ledge" and doc["kpis"] == pytest.approx(res.kpis, abs=1e-12)
    assert (tmp_path / "world_000" / "screenshot.png").exists()


def test_bulk_density_strike_off(device):
    """Coarse x3: kept = centre below the rim and inside; bulk density = kept mass / (pi R^2 H)."""
    rig = get_rig("bulk_density")
    (res,) = run_batch(rig, [rig.default_params()], device=device, coarse=3.0)
    assert res.status == "ok"
    _check_mass_balance(res)
    _stages_recorded(res, ["fill", "settle"])
    info = res.details["info"]
    g = base_config(rig).geometry
    R, H = 0.5 * g.inner_diameter, g.height
    assert info["container_volume"] == math.pi * R * R * H
    assert res.kpis["bulk_density"] == info["kept_mass"] / (math.pi * R * R * H)
    mb = res.details["mass_balance"]
    assert mb["inside"] == info["kept"] and mb["inside_mass"] == info["kept_mass"]
    assert info["struck"] > 0  # overfilled, so something was struck off
    assert 1200.0 < res.kpis["bulk_density"] < 0.74 * 3985.0


def test_bulk_density_kept_criterion(device):
    from calibrate.rigs.bulk_density import strike_off

    rig = get_rig("bulk_density")
    batch = build_batch(rig, [rig.default_params(), rig.default_params(seed=2)], base_config(rig, coarse=3.0), device)
    sim = batch.sim
    ids = batch.setups[0].pourers[0].pool.ids[:4]
    other = batch.setups[1].pourers[0].pool.ids[:1]
    pos = [[0.0, 0.0, 0.05], [0.0, 0.0, 0.21], [0.0, 0.0, 0.199], [0.095, 0.06, 0.1]]
    sim.activate(ids, pos)
    sim.activate(other, [[0.0, 0.0, 0.3]])  # world 1: above the rim, but not world 0's to strike
    kept, struck = strike_off(sim, 0, 0.1, 0.2)
    assert kept.tolist() == [ids[0], ids[2]] and struck.tolist() == [ids[1], ids[3]]
    assert sim.state.active()[ids].tolist() == [True, False, True, False]
    assert sim.state.active()[other].tolist() == [True]


def test_bin_heap_forms_inside_the_bin(device):
    """Pellets, coarse x3: the bucket empties and the heap stands inside the bin."""
    rig = get_rig("bin")
    (res,) = run_batch(rig, [rig.default_params()], device=device, coarse=3.0)
    assert res.status in ("ok", "suspect"), res.error
    _check_mass_balance(res)
    _stages_recorded(res, ["fill", "settle", "tilt", "heap"])
    mb = res.details["mass_balance"]
    assert res.details["info"]["left_in_bucket"] == 0
    assert mb["inside"] > 0.8 * mb["inserted"]
    k = res.kpis
    assert 8.0 < k["aor"] < 45.0
    # silhouette and centres within 3.5 deg at coarse x3 (40 mm grains, some 12 to a flank; seed 1:
    # 2.79 deg once the held bucket no longer spun its contents, bench/NOTES.md)
    assert abs(k["aor"] - k["aor_positions"]) < 3.5
    assert k["aor_left"] > 5 and k["aor_right"] > 5
    assert k["aor"] == pytest.approx(0.5 * (k["aor_left"] + k["aor_right"]), abs=1e-9)


def test_bin_mixture_layers_and_rsd(device):
    """Sinter / pellet / sinter in the bucket (coarse x4, heap stage capped at 1.5 s): the
    layers poured one after the other, each settling before the next (at coarse x4 a layer
    is a dozen clumps as large as a third of the bucket, so their heights are not ordered),
    heap, RSD measured."""
    rig = get_rig("bin_mixture")
    cfg = base_config(rig, coarse=4.0)
    (res,) = run_batch(rig, [rig.default_params()], device=device, coarse=4.0,
                       stages=dataclasses.replace(cfg.stages, drain_cap=1.5))
    assert res.status in ("ok", "suspect"), res.error
    _check_mass_balance(res)
    info = res.details["info"]
    assert info["layers"] == ["sinter", "pellet", "sinter"] and len(info["layer_mean_z"]) == 3
    names = [s["name"] for s in res.stages]
    assert names[:5] == ["fill layer 1 (sinter)", "settle layer 1 (sinter)", "fill layer 2 (pellet)",
                         "settle layer 2 (pellet)", "fill layer 3 (sinter)"]
    assert all(a["t_end"] == pytest.approx(b["t_start"], abs=1e-12) for a, b in zip(res.stages, res.stages[1:]))
    assert 0.0 <= res.kpis["rsd_pellet"] < 2.0 and 0.0 <= res.kpis["rsd_sinter"] < 2.0
    assert 5.0 < res.kpis["aor"] < 50.0


def test_cli_rig_render_measure_saved_output(device, tmp_path):
    """`calibrate rig` of a rig scene prints its AoR; `calibrate measure` on the saved file
    gives the same numbers without re-simulating; `calibrate render` draws the screenshot
    again; `dem run` on a rig scene names the command to use."""
    from dem.cli import main as dem_main
    from imaging import read_image

    out = tmp_path / "ledge"
    r = CliRunner().invoke(main, ["rig", f"{SCENES}/ledge.toml", "--device", device, "--out", str(out), "--coarse",
                                  "4", "--no-vtk"])
    assert r.exit_code == 0, r.output
    assert "AoR: image" in r.output and "mass balance" in r.output and ": ok" in r.output
    res = json.loads((out / "result.json").read_text())
    m = CliRunner().invoke(main, ["measure", str(out), "--json", "--device", device])
    assert m.exit_code == 0, m.output
    k = json.loads(m.output)["kpis"]
    assert k["aor"] == pytest.approx(res["kpis"]["aor"], abs=1e-9)
    assert k["aor_positions"] == pytest.approx(res["kpis"]["aor_positions"], abs=1e-9)
    png = tmp_path / "again.png"
    g = CliRunner().invoke(main, ["render", str(out / "snapshots.h5"), "--out", str(png), "--device", device])
    assert g.exit_code == 0, g.output
    assert np.array_equal(read_image(png), read_image(out / "screenshot.png"))
    step = res["snapshot_steps"]["settle"]  # an earlier snapshot (the filled box) renders too
    g = CliRunner().invoke(main, ["render", str(out), "--step", str(step), "--device", device])
    assert g.exit_code == 0 and (out / f"render_{step:08d}.png").exists()
    d = CliRunner().invoke(dem_main, ["run", f"{SCENES}/ledge.toml", "--out", str(tmp_path / "x")])
    assert d.exit_code != 0 and "calibrate rig" in d.output
    # the printed imaging command measures the saved screenshot to the same angle
    import shlex

    from imaging.cli import main as imaging_main

    cmd = res["measurement"]["image"]["command"]
    assert f"reproduce: {cmd}" in r.output
    args = shlex.split(cmd)[1:] + ["--out", str(tmp_path / "again-aor")]
    i = CliRunner().invoke(imaging_main, args)
    # the same status and angle as the rig's own measurement (a coarse x4 pile's slope may be
    # "suspect", as one GPU trajectory's was: the folder then has no "ok" image and exits 1)
    meas = res["measurement"]["image"]
    (row,) = list(csv.DictReader((tmp_path / "again-aor" / "aor.csv").open()))
    assert row["status"].split(":")[0] == meas["status"], (i.output, meas)  # "suspect: <reason>"
    if meas["aor_deg"] is None:
        assert row["aor_deg"] == ""
    else:
        assert float(row["aor_deg"]) == pytest.approx(meas["aor_deg"], abs=1e-5)
    assert (i.exit_code == 0) == (meas["status"] == "ok"), i.output
    if meas["status"] == "ok":
        summary = json.loads((tmp_path / "again-aor" / "summary.json").read_text())
        assert summary["metrics"]["aor_deg"]["mean"] == pytest.approx(res["kpis"]["aor"], abs=1e-9)
