"""The ``calibrate`` command: a stage on a new directory, status, report, provenance, refusals."""

import json

from click.testing import CliRunner

from calibrate.cli import main
from campaign_files import tiny_campaign


def test_stage_status_report_and_provenance(tmp_path):
    campaign = tiny_campaign(tmp_path, replicates=2)
    directory = tmp_path / "dir"
    runner = CliRunner()
    result = runner.invoke(main, ["bulk-density", str(directory), "--campaign", str(campaign), "--executor", "processes",
                                  "--workers", "2", "--timeout", "0.05", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "bulk density pellet: particle density 3985.0 kg/m3 (failed" in result.output
    assert "not a calibration" in result.output
    status = json.loads(runner.invoke(main, ["status", str(directory), "--json"]).output)
    assert {k: status[k] for k in ("done", "failed", "running", "left", "completions")} == \
        dict(done=0, failed=4, running=0, left=0, completions=0)
    assert status["stages"]["bulk_density"]["decided"] == ["pellet", "sinter"]
    report = runner.invoke(main, ["report", str(directory)])
    assert report.exit_code == 0, report.output
    page = (directory / "report" / "index.html").read_text()
    assert "Failed runs" in page and "timed out after 0.05 s" in page and "Demonstration, not a calibration" in page
    assert (directory / "report" / "bulk_density.png").stat().st_size > 1000
    assert (directory / "campaign.toml").read_text() == campaign.read_text()
    prov = json.loads((directory / "provenance.json").read_text())
    assert prov["campaign_file"] == str(campaign.resolve()) and prov["code_version"].startswith("segcal ")
    assert "timed out" in (directory / "campaign.log").read_text()
    # another campaign file into the same directory is refused, nothing overwritten
    (tmp_path / "other").mkdir()
    other = tiny_campaign(tmp_path / "other", replicates=3)
    refused = runner.invoke(main, ["bulk-density", str(directory), "--campaign", str(other), "--no-progress"])
    assert refused.exit_code != 0 and "differs" in refused.output
    assert (directory / "campaign.toml").read_text() == campaign.read_text()


def test_a_stage_without_its_inputs_says_which_stage_first(tmp_path):
    campaign = tiny_campaign(tmp_path)
    result = CliRunner().invoke(main, ["screen", str(tmp_path / "dir"), "--campaign", str(campaign), "--no-progress"])
    assert result.exit_code != 0 and "run `calibrate single` first" in result.output
    missing = CliRunner().invoke(main, ["single", str(tmp_path / "nowhere")])
    assert missing.exit_code != 0 and "is not a campaign directory" in missing.output
