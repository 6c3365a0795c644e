"""Command line ``calibrate``: one subcommand per stage of a campaign, and ``calibrate rig``
for one rig scene."""

import logging

import click

from .rigs.cli import register


@click.group()
@click.option("-v", "--verbose", is_flag=True, help="Log progress details.")
def main(verbose):
    """segcal calibration."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")


register(main)
