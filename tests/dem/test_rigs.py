"""The paper's rigs at coarse scale (each within about two minutes on one CPU core):
mass balance, strike-off volume, the ledge door, the heap in the bin, the layered bucket,
AoR by image and by positions, and `dem run` / `dem render` / `dem measure`."""

import dataclasses
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from dem.cli import main
from dem.rigs.config import load_rig_scene
from dem.rigs.run import run_rig
from dem.snapshots import read_snapshot

SCENES = "assets/scenes"


def _cfg(name, **changes):
    cfg = load_rig_scene(f"{SCENES}/{name}.toml")
    return dataclasses.replace(cfg, **changes) if changes else cfg


def _check_mass_balance(res):
    mb = res["mass_balance"]
    assert mb["balanced"]
    assert mb["waiting"] == 0
    assert mb["inserted"] == mb["inside"] + mb["removed"] + mb["struck"]
    assert mb["inserted_mass"] == pytest.approx(mb["inside_mass"] + mb["removed_mass"] + mb["struck_mass"], rel=1e-12)
    assert mb["inserted_mass"] >= sum(np.atleast_1d(res["info"]["poured_mass_target"]))


def _stages_recorded(res, names):
    got = [s["name"] for s in res["stages"]]
    assert got == names
    for s in res["stages"]:
        assert s["ended"] in ("settled", "time cap", "done") and s["t_end"] > s["t_start"]


def test_ledge_pellets_aor_image_and_positions(device, tmp_path):
    """Pellets, sliding 0.5, rolling 0.3, coarse x2: the door opens, material leaves,
    the slope stands between 25 and 55 deg, image and positions within 2 deg."""
    cfg = _cfg("ledge", coarse=2.0)
    pp = cfg.materials.interaction("pellet", "pellet")
    assert (pp.sliding, pp.rolling) == (0.5, 0.3)
    res = run_rig(cfg, device, out_dir=tmp_path)
    _check_mass_balance(res)
    _stages_recorded(res, ["fill", "settle", "drain"])
    mb = res["mass_balance"]
    assert mb["removed"] > 0.2 * mb["inserted"] and mb["inside"] > 0.2 * mb["inserted"]  # drained, a slope is left
    assert res["stages"][2]["t_end"] - res["stages"][2]["t_start"] >= res["info"]["door_lift_time"]
    # before the door opened nothing had left the box
    snap = read_snapshot(tmp_path / "snapshots.h5", res["snapshot_steps"]["settle"])
    assert int(snap["removed"][0]) <= 0.02 * mb["inserted"]
    a_img, a_pos = res["kpis"]["aor_image"]["aor_deg"], res["kpis"]["aor_positions"]["aor_deg"]
    assert 25.0 < a_img < 55.0
    assert abs(a_img - a_pos) < 2.0
    assert (tmp_path / "screenshot.png").exists() and json.loads((tmp_path / "result.json").read_text())["rig"] == "ledge"


def test_bulk_density_strike_off(device):
    """Coarse x3: kept = centre below the rim and inside; bulk density = kept mass / (pi R^2 H)."""
    cfg = _cfg("bulk_density", coarse=3.0)
    res = run_rig(cfg, device)
    _check_mass_balance(res)
    _stages_recorded(res, ["fill", "settle"])
    info = res["info"]
    R, H = 0.5 * cfg.geometry.inner_diameter, cfg.geometry.height
    assert info["container_volume"] == math.pi * R * R * H
    assert res["kpis"]["bulk_density"] == info["kept_mass"] / (math.pi * R * R * H)
    assert res["mass_balance"]["inside"] == info["kept"] and res["mass_balance"]["inside_mass"] == info["kept_mass"]
    assert info["struck"] > 0  # overfilled, so something was struck off
    assert 1200.0 < res["kpis"]["bulk_density"] < 0.74 * cfg.materials.materials["pellet"].density


def test_bulk_density_kept_criterion(device):
    from dem.rigs.bulk_density import build_bulk_density, strike_off

    setup = build_bulk_density(_cfg("bulk_density", coarse=3.0), device)
    sim = setup.sim
    ids = setup.pourers[0].pool.ids[:4]
    pos = [[0.0, 0.0, 0.05], [0.0, 0.0, 0.21], [0.0, 0.0, 0.199], [0.095, 0.06, 0.1]]
    sim.activate(ids, pos)
    kept, struck = strike_off(sim, 0.1, 0.2)
    assert kept.tolist() == [ids[0], ids[2]] and struck.tolist() == [ids[1], ids[3]]
    assert sim.state.active()[ids].tolist() == [True, False, True, False]


def test_bin_heap_forms_inside_the_bin(device):
    """Pellets, coarse x3: the bucket empties and the heap stands inside the bin."""
    cfg = _cfg("bin", coarse=3.0)
    res = run_rig(cfg, device)
    _check_mass_balance(res)
    _stages_recorded(res, ["fill", "settle", "tilt", "heap"])
    mb = res["mass_balance"]
    assert res["info"]["left_in_bucket"] == 0
    assert mb["inside"] > 0.8 * mb["inserted"]
    k = res["kpis"]
    assert 8.0 < k["aor_image"]["aor_deg"] < 45.0
    assert abs(k["aor_image"]["aor_deg"] - k["aor_positions"]["aor_deg"]) < 2.0
    assert k["aor_image"]["aor_left_deg"] > 5 and k["aor_image"]["aor_right_deg"] > 5


def test_bin_mixture_layers_and_rsd(device):
    """Sinter / pellet / sinter in the bucket (coarse x4, heap stage capped at 1.5 s): layers
    in order, heap, RSD measured."""
    cfg = _cfg("bin_mixture", coarse=4.0)
    cfg = dataclasses.replace(cfg, stages=dataclasses.replace(cfg.stages, drain_cap=1.5))
    res = run_rig(cfg, device)
    _check_mass_balance(res)
    z = res["info"]["layer_mean_z"]
    assert res["info"]["layers"] == ["sinter", "pellet", "sinter"] and z[0] < z[1] < z[2]
    rsd = res["kpis"]["rsd"]
    assert "error" not in rsd and 0.0 <= rsd["rsd_pellet"] < 2.0 and 0.0 <= rsd["rsd_sinter"] < 2.0
    assert 5.0 < res["kpis"]["aor_image"]["aor_deg"] < 50.0


def test_cli_run_render_measure_saved_output(device, tmp_path):
    """`dem run` of a rig scene prints its AoR; `dem measure` on the saved file gives the
    same numbers without re-simulating; `dem render` writes the screenshot again."""
    out = tmp_path / "ledge"
    r = CliRunner().invoke(main, ["run", f"{SCENES}/ledge.toml", "--device", device, "--out", str(out), "--coarse", "3",
                                  "--no-vtk"])
    assert r.exit_code == 0, r.output
    assert "AoR: image" in r.output and "mass balance" in r.output and ": ok" in r.output
    res = json.loads((out / "result.json").read_text())
    m = CliRunner().invoke(main, ["measure", str(out), "--json", "--device", device])
    assert m.exit_code == 0, m.output
    k = json.loads(m.output)["kpis"]
    assert k["aor_image"]["aor_deg"] == pytest.approx(res["kpis"]["aor_image"]["aor_deg"], abs=1e-9)
    assert k["aor_positions"]["aor_deg"] == pytest.approx(res["kpis"]["aor_positions"]["aor_deg"], abs=1e-9)
    png = tmp_path / "again.png"
    g = CliRunner().invoke(main, ["render", str(out / "snapshots.h5"), "--out", str(png), "--device", device])
    assert g.exit_code == 0, g.output
    from imaging import read_image

    assert np.array_equal(read_image(png), read_image(out / "screenshot.png"))
    # an earlier snapshot (the filled box) renders too
    step = res["snapshot_steps"]["settle"]
    g = CliRunner().invoke(main, ["render", str(out), "--step", str(step), "--device", device])
    assert g.exit_code == 0 and (out / f"render_{step:08d}.png").exists()
