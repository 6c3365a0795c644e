"""A campaign directory's provenance: the campaign file it was made from, the code version,
the git revision, and its log file ``campaign.log``.

A directory is made from one campaign file: ``campaign.toml`` there is a verbatim copy and
``provenance.json`` records where it came from (relative paths of the campaign resolve
against the original's folder). Running a different campaign file into an existing
directory is refused rather than overwriting anything.
"""

from __future__ import annotations

import json
import logging
import platform
import subprocess
import sys
import time
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from .campaign import Campaign, CampaignError, campaign_from_text

CAMPAIGN_COPY = "campaign.toml"
PROVENANCE = "provenance.json"
LOG_FILE = "campaign.log"
_ROOT = Path(__file__).resolve().parents[1]


@lru_cache(maxsize=1)
def git_revision() -> str:
    """The git revision of the code (``-dirty`` when it has uncommitted changes), or ``unknown``."""
    try:
        rev = subprocess.run(["git", "-C", str(_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(_ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return rev[:12] + ("-dirty" if dirty else "")


@lru_cache(maxsize=1)
def code_version() -> str:
    """``segcal <version> <git revision>``: written with every run of the ledger."""
    try:
        version = metadata.version("segcal")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return f"segcal {version} {git_revision()}"


def open_directory(directory, campaign_file=None) -> Campaign:
    """Make or reopen a campaign directory and return its campaign.

    Parameters
    ----------
    directory : Path
        The campaign directory.
    campaign_file : Path, optional
        The campaign file. A new directory needs one; an existing directory accepts only
        the file it was made from (the same text).

    Raises
    ------
    CampaignError
        No campaign here and none given, or a different one given.
    """
    directory = Path(directory)
    copy = directory / CAMPAIGN_COPY
    if copy.exists():
        prov = json.loads((directory / PROVENANCE).read_text(encoding="utf-8"))
        text = copy.read_text(encoding="utf-8")
        if campaign_file is not None and Path(campaign_file).read_text(encoding="utf-8") != text:
            raise CampaignError(
                f"{directory} holds the campaign made from {prov['campaign_file']}, which differs from {campaign_file}; "
                "give a new --out directory (nothing is overwritten)")
        return campaign_from_text(text, Path(prov["campaign_file"]), Path(prov["base_dir"]))
    if campaign_file is None:
        raise CampaignError(f"{directory} is not a campaign directory (no {CAMPAIGN_COPY}); start it with "
                            "`calibrate run CAMPAIGN --out DIR` or give --campaign")
    campaign_file = Path(campaign_file).resolve()
    from .campaign import load_campaign

    campaign = load_campaign(campaign_file)
    directory.mkdir(parents=True, exist_ok=True)
    copy.write_text(campaign.text, encoding="utf-8")
    prov = dict(campaign_file=str(campaign_file), base_dir=str(campaign_file.parent), code_version=code_version(),
                git_revision=git_revision(), python=sys.version.split()[0], platform=platform.platform(),
                created=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    (directory / PROVENANCE).write_text(json.dumps(prov, indent=2) + "\n", encoding="utf-8")
    return campaign


def attach_log(directory) -> logging.Handler:
    """Log the ``calibrate`` loggers (INFO and up) to ``directory/campaign.log`` (appended)."""
    handler = logging.FileHandler(Path(directory) / LOG_FILE, encoding="utf-8")
    handler.setLevel(logging.INFO)
    handler.setFormatter(logging.Formatter("%(asctime)s %(process)d %(levelname)s %(name)s: %(message)s"))
    logger = logging.getLogger("calibrate")
    logger.addHandler(handler)
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)   # the console handlers keep their own levels
    return handler
