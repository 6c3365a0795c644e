"""`calibrate rig` in a run folder: refusing a previous run, --overwrite starting clean,
a run stopped by its time limit and resumed ending with the same result as an
uninterrupted run, run.log and provenance, `calibrate measure` naming a partial run."""

import json
import os
import signal

import numpy as np
import pytest
from click.testing import CliRunner

from calibrate.cli import main
from dem.snapshots import read_snapshot

SCENE = "assets/scenes/ledge.toml"
ARGS = ["--coarse", "4", "--no-vtk", "--progress-interval", "0.5"]


def _rig(out, *extra):
    return CliRunner().invoke(main, ["rig", SCENE, "--out", str(out), *ARGS, *extra])


def test_a_previous_run_is_refused_and_overwrite_starts_clean(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "result.json").write_text("{}")
    (out / "stale.vtp").write_text("old")
    r = _rig(out)
    assert r.exit_code != 0 and "--overwrite" in r.output and "--resume" in r.output
    assert (out / "stale.vtp").exists()
    r = CliRunner().invoke(main, ["rig", SCENE, "--out", str(out), "--overwrite", "--resume"])
    assert r.exit_code != 0 and "exclude each other" in r.output


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    r = _rig(out)
    assert r.exit_code == 0, r.output
    return out, json.loads((out / "result.json").read_text())


def test_stopped_by_its_time_limit_then_resumed_ends_as_the_uninterrupted_run(uninterrupted, tmp_path):
    full_dir, full = uninterrupted
    out = tmp_path / "run"
    r = _rig(out, "--time-limit", "0")    # stops at its first check, whatever the speed
    assert r.exit_code == 3, r.output
    part = json.loads((out / "result.json").read_text())
    assert part["status"] == "partial" and part["stopped_by"] == "time limit"
    assert "--resume" in part["continue_with"] and 0 < part["steps"] < full["steps"]
    m = CliRunner().invoke(main, ["measure", str(out)])
    assert m.exit_code != 0 and "did not finish" in m.output and "--resume" in m.output
    r = _rig(out, "--resume")
    assert r.exit_code == 0, r.output
    done = json.loads((out / "result.json").read_text())
    assert done["status"] == "complete" and done["kpi_status"] == full["kpi_status"]
    assert done["kpis"] == full["kpis"] and done["steps"] == full["steps"]
    assert [s["steps"] for s in done["stages"]] == [s["steps"] for s in full["stages"]]
    a, b = read_snapshot(full_dir / "snapshots.h5"), read_snapshot(out / "snapshots.h5")
    assert a["step"] == b["step"] and np.array_equal(a["body_x"], b["body_x"])
    log = (out / "run.log").read_text()
    assert "resumed run" in log and "run stopped (time limit)" in log
    prov = json.loads((out / "provenance" / "provenance.json").read_text())
    assert prov["resumes"] and (out / "provenance" / "scene" / "ledge.toml").exists()
    opts = json.loads((out / "provenance" / "options.json").read_text())
    assert opts["rig"] == "ledge" and opts["coarse"] == 4.0 and opts["params"]["sliding"] == 0.5
    r = _rig(out, "--resume")
    assert r.exit_code == 0 and "nothing to resume" in r.output


def test_sigint_while_the_door_lifts_then_resume_ends_as_the_uninterrupted_run(uninterrupted, tmp_path):
    """A real SIGINT 0.1 s into the drain (the door still lifting): a partial result and a
    snapshot with the stage progress; `calibrate rig --resume` ends with the uninterrupted
    run's final state and KPIs, to the last bit."""
    from calibrate.rigs.rundir import run_rig_folder

    full_dir, full = uninterrupted
    out = tmp_path / "run"
    sent = []

    def interrupt(driver):
        w = driver.worlds[0]
        if not sent and w.running and w.stages[w.index].name == "drain" and w.t_in(driver) > 0.1:
            sent.append(driver.sim.state.step)
            os.kill(os.getpid(), signal.SIGINT)

    d = run_rig_folder(SCENE, out_dir=out, coarse=4.0, vtk=False, on_check=interrupt,
                       argv=["calibrate", "rig", SCENE, "--out", str(out), *ARGS])
    assert d["status"] == "partial" and d["stopped_by"] == "SIGINT" and d["steps"] == sent[0]
    assert d["continue_with"].endswith("--resume")
    r = _rig(out, "--resume")
    assert r.exit_code == 0, r.output
    done = json.loads((out / "result.json").read_text())
    assert done["kpis"] == full["kpis"] and done["steps"] == full["steps"]
    a, b = read_snapshot(full_dir / "snapshots.h5"), read_snapshot(out / "snapshots.h5")
    assert np.array_equal(a["body_x"], b["body_x"]) and np.array_equal(a["body_v"], b["body_v"])
