"""Command line ``calibrate``: one subcommand per stage of a campaign, and ``calibrate rig``
for one rig scene."""

import logging

import click

from .rigs.cli import register


@click.group()
@click.option("-v", "--verbose", is_flag=True, help="Log progress details.")
def main(verbose):
    """segcal calibration."""
    level = logging.INFO if verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for h in logging.getLogger().handlers:  # run.log lowers the package loggers to INFO; the console keeps its level
        h.setLevel(level)


register(main)
