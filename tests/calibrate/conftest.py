"""Fixtures of the calibrate tests; the ``campaign_e2e`` marker (slow end-to-end campaigns)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def pytest_configure(config):
    config.addinivalue_line("markers", "campaign_e2e: a whole campaign with real rigs (slow; run with -m campaign_e2e)")


def pytest_collection_modifyitems(config, items):
    if "campaign_e2e" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="a whole campaign (minutes): run with -m campaign_e2e")
    for item in items:
        if "campaign_e2e" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def campaigns_dir():
    """The shipped campaign files."""
    return ROOT / "assets" / "campaigns"


def calibrate_command(*args):
    """The ``calibrate`` command of this checkout, as a subprocess argument list."""
    import sys

    return [sys.executable, "-c", "from calibrate.cli import main; main()", *map(str, args)]


@pytest.fixture(scope="session")
def serial_reference(tmp_path_factory):
    """The tiny campaign's bulk-density stage run once, uninterrupted, by the serial executor:
    (campaign file, campaign directory, wall seconds)."""
    import subprocess
    import time

    from campaign_files import tiny_campaign

    folder = tmp_path_factory.mktemp("reference")
    campaign = tiny_campaign(folder)
    directory = folder / "dir"
    t0 = time.monotonic()
    subprocess.run(calibrate_command("bulk-density", directory, "--campaign", campaign, "--no-progress"),
                   check=True, cwd=ROOT, capture_output=True)
    return campaign, directory, time.monotonic() - t0
