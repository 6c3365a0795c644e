"""Campaign files: the shipped ones load; a wrong key or value is named with what is allowed."""

import re

import pytest

from calibrate.campaign import CampaignError, campaign_from_text, grid_values, load_campaign


def _text(campaigns_dir, old, new):
    text = (campaigns_dir / "demo.toml").read_text()
    assert old in text
    return text.replace(old, new, 1)


def test_shipped_campaigns_load(campaigns_dir):
    paper = load_campaign(campaigns_dir / "paper.toml")
    demo = load_campaign(campaigns_dir / "demo.toml")
    assert paper.single.grids["pellet"] == ((0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9), (0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5))
    assert paper.single.grids["sinter"][1] == (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
    assert len(paper.mixture.sliding) * len(paper.mixture.rolling) == 12
    assert not paper.demonstration and demo.demonstration
    assert demo.experiments.ledge_aor["pellet"].mean == 40.5 and demo.experiments.ledge_aor["pellet"].ci95 == 1.1
    assert min(demo.bulk_density.replicates, demo.single.replicates, demo.screen.replicates, demo.mixture.replicates) >= 2


@pytest.mark.parametrize("old, new, message", [
    ("replicates = 2\npicks_from", "replicas = 2\npicks_from",
     r"stages\.single\.replicas is not a known key; allowed: replicates, pellet, sinter, picks_from, refine"),
    ('executor = "processes"', 'executor = "threads"',
     r"execution\.executor = 'threads' is not allowed; one of 'serial', 'processes', 'batch', 'dask'"),
    ("coarse = 4.0", "coarse = 0.5", r"campaign\.coarse = 0\.5 is not allowed; a number >= 1 and <= 10"),
    ("bracket = [3500.0, 4500.0]", "bracket = [4500.0, 3500.0]", r"stages\.bulk_density\.bracket .* low < high"),
    ('sliding = [0.3, 0.9], rolling', 'sliding = "0.3:-0.1:0.9", rolling',
     r"stages\.single\.pellet\.sliding = '0\.3:-0\.1:0\.9' is not allowed; step > 0"),
    ("replicates = 2\npellet_sinter", "replicates = 2.5\npellet_sinter",
     r"stages\.screen\.replicates = 2\.5 is not allowed; an integer >= 1"),
    ('rule = "mean"', 'rule = "median"', r"campaign\.rule = 'median' is not allowed; one of 'mean', 'overlap'"),
])
def test_errors_name_key_value_and_allowed(campaigns_dir, old, new, message):
    with pytest.raises(CampaignError, match=message):
        campaign_from_text(_text(campaigns_dir, old, new), campaigns_dir / "demo.toml")


def test_missing_files_and_keys(campaigns_dir):
    with pytest.raises(CampaignError, match=r"experiments file .*nope\.toml does not exist"):
        campaign_from_text(_text(campaigns_dir, '"../paper/kpis.toml"', '"nope.toml"'), campaigns_dir / "demo.toml")
    with pytest.raises(CampaignError, match=re.escape("stages.mixture.replicates is missing")):
        campaign_from_text(_text(campaigns_dir, "replicates = 2\nsliding = [0.7", "sliding = [0.7"), campaigns_dir / "demo.toml")


def test_grid_ranges_include_stop():
    assert grid_values("g", "0.0:0.05:0.25") == (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
    assert grid_values("g", "0.3:0.1:0.9")[-1] == 0.9
    with pytest.raises(CampaignError, match="values must increase"):
        grid_values("g", [0.5, 0.4])
