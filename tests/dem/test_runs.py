"""Feature tests of unattended runs (dem.runfolder, dem.scenerun, `dem run` / `dem info`):
output folders refused, overwritten and resumed; a SIGINT mid-run then --resume ending
in the same state as an uninterrupted run; run.log and progress lines through a pipe;
provenance; stops on an unstable run, deep overlaps and lost particles."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dem.cli import main
from dem.runfolder import RunFolderError, package_version, prepare
from dem.scene import load_scene
from dem.scenerun import run_scene
from dem.snapshots import list_snapshots, read_snapshot

from test_scene_cli import base_scene, write_scene

REPO = Path(__file__).resolve().parents[2]


def dem_run(*args):
    return CliRunner().invoke(main, ["run", *map(str, args)])


def interrupted_scene():
    """base_scene with snapshots every 500 steps (1000 steps of 1e-5 s): chunks end at
    200, 400, 500, 700, 900, 1000, so a stop after the second chunk is mid-interval."""
    d = base_scene()
    d["simulation"]["output_interval"] = 0.005
    return d


# ---------------------------------------------------------------------------- folders
def test_a_folder_with_a_previous_run_is_refused_and_overwrite_starts_clean(device, tmp_path):
    scene = write_scene(tmp_path, base_scene())
    out = tmp_path / "out"
    assert dem_run(scene, "--device", device, "--out", out, "--no-vtk").exit_code == 0
    stale = out / "vtk" / "spheres_99999999.vtp"
    stale.parent.mkdir()
    stale.write_text("stale")
    again = dem_run(scene, "--device", device, "--out", out, "--no-vtk")
    assert again.exit_code != 0 and isinstance(again.exception, SystemExit)
    assert "holds a previous run" in again.output and "--overwrite" in again.output and "--resume" in again.output
    assert stale.exists()
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--overwrite")
    assert res.exit_code == 0, res.output
    assert not stale.exists() and not stale.parent.exists()
    assert list_snapshots(out / "snapshots.h5") == [0, 200, 400, 600, 800, 1000]


def test_a_non_empty_folder_that_holds_no_run_is_refused_even_with_overwrite(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    for mode in ("new", "overwrite", "resume"):
        with pytest.raises(RunFolderError, match="holds no previous run"):
            prepare(tmp_path, mode)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_resume_of_a_folder_without_a_run_is_refused(tmp_path):
    with pytest.raises(RunFolderError, match="no previous run to resume"):
        prepare(tmp_path / "fresh", "resume")


# ---------------------------------------------------------------------------- stop and resume
def _final(out):
    s = read_snapshot(out / "snapshots.h5")
    return s["step"], {k: s[k] for k in ("body_x", "body_q", "body_v", "body_omega", "body_L", "sphere_x")}


def test_sigint_mid_run_then_resume_gives_the_uninterrupted_final_state(device, tmp_path):
    """A real SIGINT after the second chunk (step 400, between the outputs at 0 and 500):
    the run writes a snapshot with restart data at 400 and a partial result saying how to
    continue; --resume ends at step 1000 in the state of an uninterrupted run (bitwise on
    the CPU, to round-off on CUDA: atomic accumulation order)."""
    scene = write_scene(tmp_path, interrupted_scene())
    ref = tmp_path / "ref"
    assert dem_run(scene, "--device", device, "--out", ref, "--no-vtk").exit_code == 0
    out = tmp_path / "out"
    chunks = []

    def interrupt(sim):
        chunks.append(sim.state.step)
        assert json.loads((out / "result.json").read_text())["status"] == "running"  # what kill -9 would leave
        if len(chunks) == 2:
            os.kill(os.getpid(), signal.SIGINT)

    res = run_scene(scene, device, out, vtk=False, on_chunk=interrupt, argv=["dem", "run", str(scene), "--out", str(out)])
    assert chunks == [200, 400]
    assert res["status"] == "partial" and res["stopped_by"] == "SIGINT" and res["steps"] == 400
    assert res["continue_with"] == f"dem run {scene} --out {out} --resume"  # the argv given, plus --resume
    assert json.loads((out / "result.json").read_text())["status"] == "partial"
    assert list_snapshots(out / "snapshots.h5") == [0, 400]
    assert "stopped (SIGINT) at step 400 of 1000" in (out / "run.log").read_text()
    resumed = dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--resume")
    assert resumed.exit_code == 0, resumed.output
    assert list_snapshots(out / "snapshots.h5") == [0, 400, 500, 1000]
    step, got = _final(out)
    ref_step, want = _final(ref)
    assert step == ref_step == 1000
    for k in want:
        if device == "cpu":
            assert np.array_equal(got[k], want[k]), k
        else:
            assert np.allclose(got[k], want[k], rtol=1e-9, atol=1e-12), k
    assert json.loads((out / "result.json").read_text())["status"] == "complete"
    again = dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--resume")
    assert again.exit_code == 0 and "nothing to resume" in again.output


def test_time_limit_stops_with_a_partial_result_and_exit_code_3(device, tmp_path):
    """--time-limit 0 stops at the end of the first chunk (step 200)."""
    scene = write_scene(tmp_path, interrupted_scene())
    out = tmp_path / "out"
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--time-limit", "0")
    assert res.exit_code == 3, res.output
    assert "stopped (time limit) at step 200 of 1000" in res.output and "--resume" in res.output
    assert list_snapshots(out / "snapshots.h5") == [0, 200]
    info = CliRunner().invoke(main, ["info", str(out)])
    assert info.exit_code == 0
    assert "result: partial, step 200 of 1000" in info.output and "stopped by time limit" in info.output
    assert "step        200  t = 0.002 s  (restart data)" in info.output


def test_resume_with_a_changed_scene_is_refused(device, tmp_path):
    scene = write_scene(tmp_path, interrupted_scene())
    out = tmp_path / "out"
    assert dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--time-limit", "0").exit_code == 3
    d = interrupted_scene()
    d["interactions"][0]["sliding"] = 0.6
    write_scene(tmp_path, d)
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--resume")
    assert res.exit_code == 1 and "was run from another scene" in res.output


# ---------------------------------------------------------------------------- logs and provenance
def test_progress_lines_and_run_log_when_stdout_is_a_pipe(tmp_path):
    """Through a pipe (not a terminal) a line per chunk with --progress-interval 0, the
    same lines in run.log; no CUDA-driver warning on a CPU run."""
    scene = write_scene(tmp_path, base_scene())
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "dem", "run", str(scene), "--device", "cpu", "--out", str(out), "--no-vtk",
                        "--progress-interval", "0"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("t = ")]
    assert len(lines) == 6, p.stdout  # chunks end at 200, 400, ..., 1000, plus the final line
    for field in ("step 1000", "KE = ", "contacts/particle = ", "removed = 0", "wall s per sim s = ", "time left = "):
        assert field in lines[-1]
    assert lines[-1].startswith("t = 0.01 / 0.01 s")
    log = (out / "run.log").read_text()
    assert sum("dem.progress: t = " in ln for ln in log.splitlines()) == 6
    assert "CUDA driver" not in p.stderr and "CUDA driver" not in p.stdout


def test_provenance_files_are_present_and_loadable(device, tmp_path):
    """The scene copy (with its mesh file at the same relative place) loads and builds the
    same model; options.json holds the dt, precision, device and seed of the run."""
    d = base_scene()
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "floor.obj").write_text(
        "v -0.1 -0.1 0\nv 0.1 -0.1 0\nv 0.1 0.1 0\nv -0.1 0.1 0\nf 1 2 3\nf 1 3 4\n")
    d["walls"].append({"type": "mesh", "material": "steel", "file": "meshes/floor.obj"})
    scene = write_scene(tmp_path, d)
    out = tmp_path / "out"
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk")
    assert res.exit_code == 0, res.output
    prov = out / "provenance"
    opts = json.loads((prov / "options.json").read_text())
    assert opts["dt"] == 1e-5 and opts["device"] == device and opts["seed"] == 2 and opts["precision"] in ("float64", "float32")
    meta = json.loads((prov / "provenance.json").read_text())
    assert meta["version"] == package_version() and meta["command"] == (
        f"dem run {scene} --device {device} --out {out} --no-vtk --progress-interval 5.0")
    assert (prov / "scene" / "meshes" / "floor.obj").read_text() == (tmp_path / "meshes" / "floor.obj").read_text()
    copy, _ = load_scene(prov / "scene" / "scene.toml").build(device)
    orig, _ = load_scene(scene).build(device)
    assert copy.n_walls == orig.n_walls == 2
    assert np.array_equal(copy.host["sphere_radius"], orig.host["sphere_radius"])
    version = CliRunner().invoke(main, ["--version"])
    assert version.exit_code == 0 and package_version() in version.output


# ---------------------------------------------------------------------------- stop on nonsense
def test_ten_times_the_time_step_stops_as_unstable(device, tmp_path):
    """force_dt with 10 x the default time step (2 T_R) sends pellets flying: the run
    stops with "unstable", naming body, world, step and the time step as the cause."""
    d = base_scene()
    d["simulation"]["dt"] = 10 * 0.2 * 5.42e-5  # T_R of a 3 mm pellet (G = 1e8) is ~5.4e-5 s
    d["options"] = {"force_dt": True}
    d["particles"][0]["count"] = 60
    d["particles"][0]["region"] = {"type": "box", "lo": [-0.025, -0.025, 0.005], "hi": [0.025, 0.025, 0.09]}
    d["simulation"]["duration"] = 0.2
    scene = write_scene(tmp_path, d)
    out = tmp_path / "out"
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk")
    assert res.exit_code == 1, res.output
    assert "unstable: body " in res.output and " of world 0 " in res.output and " m/s by step " in res.output
    assert "likely cause: the time step" in res.output and "above the stable 0.4 T_R" in res.output
    assert json.loads((out / "result.json").read_text())["status"] == "failed"


def test_deep_overlaps_are_an_error_naming_the_bodies_or_moved_apart(device, tmp_path):
    """A lattice with spacing 4 mm for radius 3 mm spheres: neighbours overlap by 2 mm
    (67 % of a radius). Refused, naming the pairs; with --separate-overlaps the run
    starts with no overlap deeper than 5 % of a radius."""
    d = base_scene()
    d["particles"][0] = {"material": "pellet", "count": 8, "radius": 0.003, "placement": "lattice", "spacing": 0.004,
                         "region": {"type": "box", "lo": [-0.01, -0.01, 0.02], "hi": [0.01, 0.01, 0.04]}}
    scene = write_scene(tmp_path, d)
    res = dem_run(scene, "--device", device, "--out", tmp_path / "out", "--no-vtk")
    assert res.exit_code == 1
    assert "deep overlaps at insertion" in res.output and "bodies 0 and 1 (world 0, 67 % of a radius)" in res.output
    assert "--separate-overlaps" in res.output
    assert str(scene) in res.output and res.output.count(str(scene)) == 1
    out = tmp_path / "sep"
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--separate-overlaps")
    assert res.exit_code == 0, res.output
    s0 = read_snapshot(out / "snapshots.h5", 0)
    x, r = s0["sphere_x"], s0["sphere_radius"]
    gap = np.linalg.norm(x[:, None] - x[None], axis=2) - (r[:, None] + r[None])
    np.fill_diagonal(gap, 1.0)
    assert gap.min() >= -0.05 * 0.003
    assert "moved apart" in json.loads((out / "result.json").read_text())["warnings"][0]


def test_a_sphere_deep_in_a_wall_is_an_error_naming_it(device, tmp_path):
    """A small rectangle at z = 0.03 m under a lone 3 mm sphere centred 0.45 mm above it."""
    d = base_scene()
    d["walls"].append({"type": "rect", "material": "steel", "center": [0.05325, 0.05325, 0.03], "u": [1.0, 0.0, 0.0],
                       "v": [0.0, 1.0, 0.0], "half_u": 0.005, "half_v": 0.005})
    d["particles"].append({"material": "pellet", "count": 1, "radius": 0.003, "placement": "lattice",
                           "region": {"type": "box", "lo": [0.05, 0.05, 0.0272], "hi": [0.0565, 0.0565, 0.0337]}})
    scene = write_scene(tmp_path, d)
    res = dem_run(scene, "--device", device, "--out", tmp_path / "out", "--no-vtk")
    assert res.exit_code == 1
    assert "1 sphere(s) lie deeper than 5 % of their radius in a wall: body 20 in wall 1" in res.output


def test_lost_particles_warn_or_with_strict_stop(device, tmp_path):
    """The box floor is removed, so all 20 pellets fall out of the domain (bottom at
    z = -0.1 m after 0.2 s): a warning in the log and the result; an error with --strict."""
    d = base_scene()
    d["walls"] = [{"type": "plane", "material": "steel", "point": [0.0, 0.0, 0.5], "normal": [0.0, 0.0, -1.0]}]
    d["domain"] = {"lo": [-0.2, -0.2, 0.0], "hi": [0.2, 0.2, 0.5]}
    d["simulation"]["duration"] = 0.12
    d["simulation"]["output_interval"] = 0.12
    scene = write_scene(tmp_path, d)
    out = tmp_path / "out"
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk")
    assert res.exit_code == 0, res.output
    result = json.loads((out / "result.json").read_text())
    assert result["removed"] == [20]
    assert any("left the domain" in w and "more than the allowed 1 %" in w for w in result["warnings"])
    assert "left the domain" in (out / "run.log").read_text()
    res = dem_run(scene, "--device", device, "--out", out, "--no-vtk", "--overwrite", "--strict")
    assert res.exit_code == 1 and "left the domain" in res.output and "--strict" in res.output


def test_contacts_option_writes_the_contact_network_per_output(device, tmp_path):
    pytest.importorskip("pyvista")
    scene = write_scene(tmp_path, base_scene())
    out = tmp_path / "out"
    res = dem_run(scene, "--device", device, "--out", out, "--contacts")
    assert res.exit_code == 0, res.output
    files = sorted(p.name for p in (out / "vtk").glob("contacts_*.vtp"))
    assert files == [f"contacts_{s:08d}.vtp" for s in range(0, 1001, 200)]
    assert (out / "vtk" / "contacts.pvd").read_text().count("<DataSet") == 6


def test_overwrite_with_a_bad_scene_keeps_the_previous_run(device, tmp_path):
    """The folder is emptied only once the new scene has loaded, built and passed the
    overlap check: a scene error leaves the old run whole."""
    scene = write_scene(tmp_path, base_scene())
    out = tmp_path / "out"
    assert dem_run(scene, "--device", device, "--out", out, "--no-vtk").exit_code == 0
    d = base_scene()
    d["particles"][0]["count"] = "20"
    bad = write_scene(tmp_path, d, name="bad.toml")
    res = dem_run(bad, "--device", device, "--out", out, "--no-vtk", "--overwrite")
    assert res.exit_code == 1 and "particles[0].count" in res.output
    assert list_snapshots(out / "snapshots.h5") == [0, 200, 400, 600, 800, 1000]


def test_on_a_terminal_the_bar_shows_and_run_log_still_gets_the_lines(device, tmp_path, capsys):
    scene = write_scene(tmp_path, base_scene())
    out = tmp_path / "out"
    res = run_scene(scene, device, out, vtk=False, terminal=True, progress_interval_s=0.0)
    assert res["status"] == "complete"
    assert not [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("t = ")]  # no plain lines
    lines = [ln for ln in (out / "run.log").read_text().splitlines() if "dem.progress: t = " in ln]
    assert len(lines) == 6 and "step 1000" in lines[-1]


def test_sigterm_from_outside_stops_cleanly_with_exit_code_3(tmp_path):
    """`dem run` in a child process, SIGTERM sent once its first progress line arrives
    (step 200 of 5000): it ends at a chunk boundary with a snapshot, a partial result and
    exit status 3."""
    d = base_scene()
    d["simulation"]["duration"] = 0.05
    d["simulation"]["output_interval"] = 0.05
    scene = write_scene(tmp_path, d)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "dem", "run", str(scene), "--device", "cpu", "--out", str(out),
                          "--no-vtk", "--progress-interval", "0"], cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    first = p.stdout.readline()
    assert first.startswith("t = "), first
    p.send_signal(signal.SIGTERM)
    rest, err = p.communicate(timeout=300)
    assert p.returncode == 3, (rest, err)
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == "partial" and result["stopped_by"] == "SIGTERM" and result["steps"] < 5000
    assert list_snapshots(out / "snapshots.h5")[-1] == result["steps"]
    assert "--resume" in rest
