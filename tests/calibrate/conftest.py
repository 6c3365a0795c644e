"""Fixtures of the calibrate tests; the ``campaign_e2e`` marker (slow end-to-end campaigns)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def pytest_configure(config):
    config.addinivalue_line("markers", "campaign_e2e: a whole campaign with real rigs (slow; -m campaign_e2e)")


@pytest.fixture
def campaigns_dir():
    """The shipped campaign files."""
    return ROOT / "assets" / "campaigns"
