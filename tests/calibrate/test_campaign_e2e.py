"""The whole demo campaign with the real rigs (slow: ``pytest -m campaign_e2e``)."""

import json

import pytest
from click.testing import CliRunner

from calibrate.cli import main
from calibrate.ledger import Ledger
from conftest import ROOT


@pytest.mark.campaign_e2e
def test_demo_campaign_end_to_end(tmp_path):
    directory = tmp_path / "demo"
    runner = CliRunner()
    result = runner.invoke(main, ["run", str(ROOT / "assets" / "campaigns" / "demo.toml"), "--out", str(directory),
                                  "--no-progress"])
    assert result.exit_code == 0, result.output
    assert result.output.strip().splitlines()[-1] == f"report: {directory / 'report' / 'index.html'}"
    with Ledger(directory) as ledger:
        counts = ledger.counts()
        decisions = ledger.decisions()
    assert counts["left"] == counts["running"] == 0 and counts["completions"] == counts["done"] > 0
    assert {s for s, _ in decisions} == {"bulk_density", "single", "screen", "mixture"}
    assert len(decisions[("single", "pellet")]["picks"]) == 3
    assert decisions[("screen", "mixture")]["best"] in {f"P{i}S{j}" for i in (1, 2, 3) for j in (1, 2, 3)}
    again = runner.invoke(main, ["run", str(directory), "--no-progress"])    # resumes: nothing left to run
    assert again.exit_code == 0
    status = json.loads(runner.invoke(main, ["status", str(directory), "--json"]).output)
    assert status["completions"] == counts["completions"]
