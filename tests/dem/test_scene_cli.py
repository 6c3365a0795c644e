"""Feature tests of dem.scene (TOML scene files, SceneError) and the `dem run` CLI."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dem.cli import main
from dem.scene import SceneError, load_scene
from dem.snapshots import list_snapshots, read_snapshot

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------- a tiny TOML writer
def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(e) for e in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(e)}" for k, e in v.items()) + " }"
    raise TypeError(v)


def to_toml(data: dict) -> str:
    lines = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list)) or
             isinstance(v, list) and not all(isinstance(e, dict) for e in v)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and all(isinstance(e, dict) for e in v):
            for e in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {_value(vv)}" for kk, vv in e.items()]
    return "\n".join(lines) + "\n"


def base_scene() -> dict:
    """20 pellets above the floor of an open box; dt fixed so that step counts are exact."""
    return {
        "simulation": {"duration": 0.01, "output_interval": 0.002, "dt": 1e-5, "gravity": [0.0, 0.0, -9.81],
                       "seed": 2},
        "materials": [
            {"name": "pellet", "density": 3985.0, "shear_modulus": 1e8, "poisson": 0.25},
            {"name": "steel", "density": 7800.0, "shear_modulus": 1e8, "poisson": 0.25},
        ],
        "interactions": [
            {"pair": ["pellet", "pellet"], "sliding": 0.5, "rolling": 0.3, "restitution": 0.42},
            {"pair": ["pellet", "steel"], "sliding": 0.36, "rolling": 0.16, "restitution": 0.4},
        ],
        "domain": {"lo": [-0.2, -0.2, -0.1], "hi": [0.2, 0.2, 0.5]},
        "walls": [
            {"type": "box", "material": "steel", "center": [0.0, 0.0, 0.05], "half_extents": [0.03, 0.03, 0.05],
             "open_faces": ["+z"]},
        ],
        "particles": [
            {"material": "pellet", "shape": "sphere", "count": 20, "radius": [0.003, 0.004], "placement": "random",
             "region": {"type": "box", "lo": [-0.025, -0.025, 0.005], "hi": [0.025, 0.025, 0.05]}},
        ],
    }


def write_scene(tmp_path, data, name="scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(to_toml(data))
    return path


def scene_error(tmp_path, data) -> str:
    """The SceneError message of loading and building ``data`` (fails if none is raised)."""
    path = write_scene(tmp_path, data)
    with pytest.raises(SceneError) as exc:
        load_scene(path).builder()
    return str(exc.value)


def load_error(tmp_path, data) -> str:
    """The SceneError message of loading ``data``."""
    path = write_scene(tmp_path, data)
    with pytest.raises(SceneError) as exc:
        load_scene(path)
    return str(exc.value)


def test_base_scene_is_valid(device, tmp_path):
    """The scene the error tests mutate builds: 20 spheres with radii in [3, 4] mm inside the region."""
    model, state = load_scene(write_scene(tmp_path, base_scene())).build(device)
    assert model.n_bodies == 20 and model.n_walls == 1
    r = model.host["sphere_radius"]
    assert r.min() >= 0.003 and r.max() <= 0.004
    x = state.positions()
    assert np.all(x - r[:, None] >= np.array([-0.025, -0.025, 0.005]) - 1e-12)
    assert np.all(x + r[:, None] <= np.array([0.025, 0.025, 0.05]) + 1e-12)


# ---------------------------------------------------------------------------- wrong keys
def test_unknown_top_level_key(tmp_path):
    d = base_scene()
    d["solver"] = {"dt": 1e-5}
    msg = scene_error(tmp_path, d)
    assert msg.startswith("scene:") and "unknown key 'solver'" in msg


def test_unknown_key_in_a_wall(tmp_path):
    d = base_scene()
    d["walls"].append({"type": "plane", "material": "steel", "point": [0, 0, 0], "normal": [0, 0, 1], "centre": 1})
    msg = scene_error(tmp_path, d)
    assert msg.startswith("walls[1]:") and "unknown key 'centre'" in msg


def test_unknown_key_in_particles(tmp_path):
    d = base_scene()
    d["particles"][0]["colour"] = "red"
    msg = scene_error(tmp_path, d)
    assert msg.startswith("particles[0]:") and "unknown key 'colour'" in msg


def test_unknown_key_in_a_region(tmp_path):
    d = base_scene()
    d["particles"][0]["region"]["high"] = [1, 1, 1]
    msg = scene_error(tmp_path, d)
    assert msg.startswith("particles[0].region:") and "unknown key 'high'" in msg


def test_unknown_key_in_simulation(tmp_path):
    d = base_scene()
    d["simulation"]["steps"] = 10
    msg = load_error(tmp_path, d)
    assert msg.startswith("simulation:") and "unknown key 'steps'" in msg


def test_sphere_orientation_key(device, tmp_path):
    """simulation.sphere_orientation reaches the model (default true); a value that is not a
    boolean is rejected by name."""
    model, _ = load_scene(write_scene(tmp_path, base_scene())).build(device)
    assert model.sphere_orientation is True
    d = base_scene()
    d["simulation"]["sphere_orientation"] = False
    model, _ = load_scene(write_scene(tmp_path, d)).build(device)
    assert model.sphere_orientation is False
    d["simulation"]["sphere_orientation"] = 0
    assert load_error(tmp_path, d) == "simulation.sphere_orientation must be true or false, got 0"


# ---------------------------------------------------------------------------- wrong values
def test_negative_restitution(tmp_path):
    d = base_scene()
    d["interactions"][1]["restitution"] = -0.4
    msg = scene_error(tmp_path, d)
    assert msg.startswith("interactions[1]:") and "restitution = -0.4" in msg and "(0, 1]" in msg


def test_unknown_material_name(tmp_path):
    d = base_scene()
    d["walls"][0]["material"] = "unobtainium"
    msg = scene_error(tmp_path, d)
    assert msg.startswith("walls[0].material:") and "'unobtainium'" in msg and "'steel'" in msg


def test_unknown_wall_type(tmp_path):
    d = base_scene()
    d["walls"][0]["type"] = "sphere"
    msg = scene_error(tmp_path, d)
    assert msg.startswith("walls[0].type") and "'sphere'" in msg and "'cylinder'" in msg


def test_bad_wall_value_names_wall_and_parameter(tmp_path):
    d = base_scene()
    d["walls"][0]["half_extents"] = [0.03, -0.03, 0.05]
    msg = scene_error(tmp_path, d)
    assert msg.startswith("walls[0]:") and "half_extents[1]" in msg and "> 0" in msg


def test_missing_file_and_invalid_toml(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation\nduration = 1\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(bad)


# ---------------------------------------------------------------------------- the CLI
def test_dem_run_writes_snapshots_and_vtk(device, tmp_path):
    """duration 0.01 s, output 0.002 s, dt 1e-5 s: 1000 steps, snapshots at 0, 200, ..., 1000
    (duration / output_interval + 1 = 6), each with a .vtp, and the .pvd series."""
    scene = write_scene(tmp_path, base_scene())
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["run", str(scene), "--device", device, "--out", str(out)])
    assert res.exit_code == 0, res.output
    h5 = out / "snapshots.h5"
    assert list_snapshots(h5) == [0, 200, 400, 600, 800, 1000]
    last = read_snapshot(h5)
    assert last["time"] == pytest.approx(0.01, rel=1e-12)
    assert int(last["body_active"].sum()) == 20
    assert "1000 steps" in res.output
    try:
        import pyvista  # noqa: F401  (optional: without it the CLI skips the export with a note)
    except ImportError:
        assert "vtk export skipped" in res.output
        return
    vtk = out / "vtk"
    assert sorted(p.name for p in vtk.glob("spheres_*.vtp")) == [f"spheres_{s:08d}.vtp" for s in range(0, 1001, 200)]
    assert len(list(vtk.glob("walls_*.vtp"))) == 6
    assert (vtk / "spheres.pvd").read_text().count("<DataSet") == 6


def test_dem_run_bad_scene_exits_with_a_message(device, tmp_path):
    d = base_scene()
    d["walls"][0]["centre"] = [0, 0, 0]
    scene = write_scene(tmp_path, d)
    res = CliRunner().invoke(main, ["run", str(scene), "--device", device, "--out", str(tmp_path / "out")])
    assert res.exit_code != 0
    assert isinstance(res.exception, SystemExit)
    assert "Error:" in res.output and "walls[0]: unknown key 'centre'" in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "out" / "snapshots.h5").exists()


def test_dem_run_unavailable_device_exits_with_a_message(tmp_path):
    scene = write_scene(tmp_path, base_scene())
    res = CliRunner().invoke(main, ["run", str(scene), "--device", "cuda:7", "--out", str(tmp_path / "out")])
    assert res.exit_code != 0
    assert isinstance(res.exception, SystemExit)
    assert "'cuda:7' is not available here" in res.output and "'cpu'" in res.output
    assert "Traceback" not in res.output


def test_dem_run_missing_scene_file(tmp_path):
    res = CliRunner().invoke(main, ["run", str(tmp_path / "missing.toml"), "--device", "cpu"])
    assert res.exit_code != 0 and isinstance(res.exception, SystemExit)
    assert "does not exist" in res.output and "Traceback" not in res.output


# ---------------------------------------------------------------------------- the bundled scene
def test_bundled_drop_scene_loads_and_builds(device):
    sc = load_scene(REPO / "assets" / "scenes" / "drop.toml")
    assert sc.duration == pytest.approx(0.3) and sc.output_interval == pytest.approx(0.05)
    model, state = sc.build(device)
    assert model.n_worlds == 1 and model.n_bodies == 200 and model.n_spheres == 200 and model.n_walls == 1
    assert [m.name for m in model.materials] == ["pellet", "steel"]
    assert model.wall_specs[0].kind == "box" and model.wall_specs[0].flags == 1 << 5  # +z open
    r = model.host["sphere_radius"]
    assert r.min() >= 0.004 and r.max() <= 0.006
    x = state.positions()
    assert np.all(np.abs(x[:, :2]) + r[:, None] <= 0.045 + 1e-12)
    # no two spheres overlap initially
    d = np.linalg.norm(x[:, None] - x[None], axis=2) - (r[:, None] + r[None])
    np.fill_diagonal(d, 1.0)
    assert d.min() >= -1e-12


def test_dem_run_snapshot_count_with_the_default_dt(device, tmp_path):
    d = base_scene()
    del d["simulation"]["dt"]  # default 0.2 T_R = 13.2 us: 0.002 s is 151.4 steps, 0.01 s is 757.0
    scene = write_scene(tmp_path, d)
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["run", str(scene), "--device", device, "--out", str(out), "--no-vtk"])
    assert res.exit_code == 0, res.output
    steps = list_snapshots(out / "snapshots.h5")
    times = [read_snapshot(out / "snapshots.h5", s)["time"] for s in steps]
    assert len(steps) == round(0.01 / 0.002) + 1, (steps, times)
    assert max(abs(t - 0.002 * k) for k, t in enumerate(times)) <= 13.3e-6  # within one step of k * interval


# ---------------------------------------------------------------------------- messages (issue 14, item 6)
def test_a_string_where_a_number_belongs_names_the_key(tmp_path):
    d = base_scene()
    d["materials"][0]["density"] = "3985"
    assert scene_error(tmp_path, d) == 'materials[0].density must be a number, got "3985"'
    d = base_scene()
    d["interactions"][1]["sliding"] = "0.36"
    assert scene_error(tmp_path, d) == 'interactions[1].sliding must be a number, got "0.36"'
    d = base_scene()
    d["walls"][0]["center"] = ["0", 0.0, 0.05]
    assert scene_error(tmp_path, d) == "walls[0]: wall center[0] = '0' is not a number; a finite real number is required"


def test_empty_particles_says_there_are_no_particles(tmp_path):
    d = base_scene()
    del d["particles"]
    path = tmp_path / "scene.toml"
    path.write_text("particles = []\n" + to_toml(d))
    with pytest.raises(SceneError) as exc:
        load_scene(path)
    msg = str(exc.value)
    assert msg.startswith("scene: particles = [] holds no particle group, so there are no particles")


def test_the_cli_names_the_scene_file_once(tmp_path):
    missing = tmp_path / "missing.toml"
    res = CliRunner().invoke(main, ["run", str(missing), "--device", "cpu", "--out", str(tmp_path / "out")])
    assert res.exit_code == 1 and res.output.count(str(missing)) == 1, res.output
    d = base_scene()
    d["materials"][0]["density"] = "3985"
    scene = write_scene(tmp_path, d)
    res = CliRunner().invoke(main, ["run", str(scene), "--device", "cpu", "--out", str(tmp_path / "out")])
    assert res.output == f'Error: {scene}: materials[0].density must be a number, got "3985"\n'


def test_a_snapshot_file_without_model_gets_a_named_error(tmp_path):
    import h5py

    h5 = tmp_path / "snapshots.h5"
    with h5py.File(h5, "w") as f:
        f.attrs["format"] = "segcal-dem"
        f.create_group("snapshots")
    with pytest.raises(ValueError, match=r"has no /model group: it is not a complete segcal DEM snapshot file"):
        read_snapshot(h5)
    res = CliRunner().invoke(main, ["info", str(tmp_path)])
    assert res.exit_code == 1 and "has no /model group" in res.output and "Traceback" not in res.output
