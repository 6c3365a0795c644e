"""Command line ``calibrate``: one subcommand per stage of a campaign, ``run`` for all of them,
``status``, ``report``, ``experiments`` (lab photos to experimental KPIs), and the rigs'
commands (``calibrate rig``...).

A stage command works on a campaign directory (``DIR``); ``--campaign FILE`` starts a new
one. Every command can be killed at any moment and run again: the ledger keeps what
finished.
"""

import json
import logging
from pathlib import Path

import click

from .campaign import EXECUTORS, CampaignError
from .rigs.cli import register

log = logging.getLogger("calibrate")

DEMONSTRATION = ("coarse-grained rigs (coarse > 1): this campaign demonstrates the procedure; "
                 "it is not a calibration")


@click.group()
@click.option("-v", "--verbose", is_flag=True, help="Log progress details.")
def main(verbose):
    """segcal calibration."""
    from rich.logging import RichHandler

    console = RichHandler(show_time=False, show_path=False)
    console.setLevel(logging.INFO if verbose else logging.WARNING)
    if not verbose:  # a world's stage warnings go to the ledger and campaign.log, not to the screen
        console.addFilter(lambda record: record.levelno >= logging.ERROR or not record.name.startswith("calibrate.rigs"))
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", handlers=[console], force=True)


def _execution_options(func):
    options = [
        click.option("--executor", type=click.Choice(EXECUTORS), default=None,
                     help="Where the runs go [default: the campaign's]."),
        click.option("--workers", type=click.IntRange(min=0), default=None,
                     help="Processes or LocalCluster workers (0 = one per core)."),
        click.option("--batch", type=click.IntRange(min=0), default=None,
                     help="Runs per batch (worlds of one model); 0 = the runs of each rig and material of a stage split evenly over the workers."),
        click.option("--device", default=None, help="cpu, cuda (each worker its own card) or cuda:N."),
        click.option("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address (executor dask)."),
        click.option("--gpus", default=None, metavar="all|N",
                     help="One local Dask worker per GPU of this host (all, or the first N), each pinned to its "
                          "card (the executor is then dask, the device cuda); the batch is then 0 (each group's runs split evenly over the cards, parts "
                          "that fit a card) unless --batch is given."),
        click.option("--timeout", "timeout_s", type=click.FloatRange(min=0, min_open=True), default=None,
                     help="Wall limit of one batch, s (processes, dask)."),
        click.option("--progress/--no-progress", default=True, show_default=True, help="Draw a progress bar."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def _campaign_option(func):
    return click.option("--campaign", "campaign_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
                        default=None, help="Campaign file, to start a new DIR.")(func)


class _Session:
    """A command's campaign, ledger, executor and progress, opened and closed together."""

    def __init__(self, directory, campaign_file, executor, workers, batch, device, scheduler, gpus, timeout_s, progress):
        from .ledger import Ledger
        from .provenance import attach_log, open_directory
        from .runner import Progress, Settings
        from .executors import GpuError, make_executor, select_gpus
        from .stages import Context, with_experiments

        if gpus is not None:  # before the directory is made: a host without the GPUs asked for
            if executor not in (None, "dask"):
                raise click.ClickException(f"--gpus {gpus} needs --executor dask (one Dask worker per GPU), "
                                           f"not {executor!r}")
            try:
                select_gpus(gpus)
            except GpuError as exc:
                raise click.ClickException(str(exc)) from None
        try:
            campaign = open_directory(directory, campaign_file)
        except CampaignError as exc:
            raise click.ClickException(str(exc)) from None
        self._handler = attach_log(directory)
        log.info("command: %s", click.get_current_context().command_path)
        campaign = with_experiments(campaign, directory)
        ex = campaign.execution
        gpus = gpus if gpus is not None else ex.gpus
        kind = executor or ("dask" if gpus is not None else ex.executor)
        try:
            if gpus is not None and device not in (None, "cuda"):
                raise GpuError(f"--gpus {gpus} pins every worker to its card (cuda:0 inside it); --device {device} "
                               "is not allowed with it: leave --device out or give cuda")
            self.device = "cuda" if gpus is not None else device or ex.device
            batch = (0 if gpus is not None else ex.batch) if batch is None else batch
            executor_object = make_executor(kind, workers=ex.workers if workers is None else workers, device=self.device,
                                            scheduler=scheduler or ex.scheduler, gpus=gpus)
        except GpuError as exc:
            logging.getLogger("calibrate").removeHandler(self._handler)
            self._handler.close()
            raise click.ClickException(str(exc)) from None
        self.executor = executor_object
        self.ledger = Ledger(directory, ex.lease_s)
        self.progress = Progress() if progress else None
        settings = Settings(self.executor, batch=batch, device=self.device, timeout_s=timeout_s or ex.timeout_s,
                            progress=self.progress)
        self.context = Context(campaign, Path(directory), self.ledger, settings)
        log.info("campaign %s in %s: executor %s, %d slot(s), batch %d, device %s", campaign.name, directory, kind,
                 self.executor.slots, batch, self.device)
        if campaign.demonstration:
            log.warning(DEMONSTRATION)

    def close(self):
        if self.progress is not None:
            self.progress.close()
        self.executor.close()
        self.ledger.close()
        logging.getLogger("calibrate").removeHandler(self._handler)
        self._handler.close()


def _run_stages(directory, campaign_file, stages, options) -> tuple:
    from .stages import STAGES, StageError, run_all

    session = _Session(directory, campaign_file, **options)
    try:
        decisions = run_all(session.context, stages or STAGES)
    except StageError as exc:
        raise click.ClickException(str(exc)) from None
    finally:
        session.close()
    return session.context.campaign, decisions


def _echo_decisions(campaign, decisions):
    for stage, d in decisions.items():
        if stage == "bulk_density":
            for m, x in d.items():
                click.echo(f"bulk density {m}: particle density {x['density']:.1f} kg/m3 ({x['status']}: {x['reason']})")
        elif stage == "single":
            for m, x in d.items():
                picks = ", ".join(f"{k} ({p['sliding']:.3g}, {p['rolling']:.3g})" for k, p in x["picks"].items())
                click.echo(f"single {m}: permissible {x['permissible_fraction_grid']:.0%} of the grid, "
                           f"{x['permissible_fraction_surface']:.0%} of the surface; picks (sliding, rolling): {picks}")
                if x["fallback"]:
                    click.echo(f"  {x['fallback']}")
                click.echo(f"  rule: {x['pick_rule']}")
        elif stage == "screen":
            click.echo(f"screen: best {d['best']} ({d['reason']})")
        elif stage == "mixture":
            click.echo(f"mixture: {d['reason']}; calibrated sets {d['calibrated'] or 'none'}")
            for f in d["files"]:
                click.echo(f"  {f}")
    if campaign.demonstration:
        click.echo(f"note: {DEMONSTRATION}")


_STAGE_HELP = {
    "bulk_density": "Step 1: per material, the particle density whose bulk density matches the experiment.",
    "single": "Step 2: per material, the sliding x rolling grid on the ledge and bin tests; picks P1-P3, S1-S3.",
    "screen": "Step 3: the nine PiSj combinations on the mixture bin; the best one.",
    "mixture": "Step 4: the pellet-sinter friction matrix; the calibrated sets.",
}


def _stage_command(name, stage):
    @main.command(name=name, help=_STAGE_HELP[stage] + " DIRECTORY is the campaign directory.")
    @click.argument("directory", type=click.Path(file_okay=False, path_type=Path))
    @_campaign_option
    @_execution_options
    def command(directory, campaign_file, **options):
        campaign, decisions = _run_stages(directory, campaign_file, (stage,), options)
        _echo_decisions(campaign, decisions)

    return command


for _name, _stage in (("bulk-density", "bulk_density"), ("single", "single"), ("screen", "screen"),
                      ("mixture", "mixture")):
    _stage_command(_name, _stage)


@main.command()
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", "directory", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Campaign directory [default: out/<campaign name>].")
@_execution_options
def run(source, directory, **options):
    """Run every stage of a campaign (SOURCE: a campaign file or an existing campaign directory),
    then write its report."""
    from .report import write_report

    if source.is_dir():
        directory, campaign_file = directory or source, None
    else:
        campaign_file = source
        if directory is None:
            from .campaign import load_campaign

            directory = Path("out") / load_campaign(source).name
    campaign, decisions = _run_stages(directory, campaign_file, None, options)
    _echo_decisions(campaign, decisions)
    click.echo(f"report: {write_report(directory)}")


@main.command()
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object.")
def status(directory, as_json):
    """What is done, running, failed and left in a campaign directory."""
    from .ledger import FILE_NAME, Ledger
    from .stages import STAGES

    if not (directory / FILE_NAME).exists():
        raise click.ClickException(f"{directory} has no ledger ({FILE_NAME})")
    with Ledger(directory) as ledger:
        out = ledger.counts()
        per_stage = {}
        for stage in STAGES:
            rows = ledger.runs(stage)
            per_stage[stage] = dict(runs=len(rows), done=sum(r.status == "done" for r in rows),
                                    failed=sum(r.status == "failed" for r in rows),
                                    decided=sorted(s for (_, s) in ledger.decisions(stage)))
        out["stages"] = per_stage
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
    click.echo(f"{directory}: {out['done']} done, {out['failed']} failed, {out['running']} running, "
               f"{out['left']} left ({out['completions']} completions)")
    for stage, s in per_stage.items():
        decided = ", ".join(s["decided"]) if s["decided"] else "not decided"
        click.echo(f"  {stage:13s} {s['runs']:4d} runs, {s['done']:4d} done, {s['failed']:3d} failed; {decided}")


@main.command()
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
def report(directory):
    """Write DIR/report/index.html with the figures and the calibrated sets."""
    from .report import write_report

    click.echo(f"report: {write_report(directory)}")


@main.command()
@click.argument("photos", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Experimental KPI file [default: PHOTOS/kpis.toml]; never overwritten.")
def experiments(photos, out):
    """Measure folders of lab photos (ledge, bin, mixture; replicates) into an experimental KPI file."""
    from .experiments import ExperimentsError, write_experiments

    out = out or photos / "kpis.toml"
    try:
        summary = write_experiments(photos, out)
    except ExperimentsError as exc:
        raise click.ClickException(str(exc)) from None
    for line in summary:
        click.echo(line)
    click.echo(f"experiments: {out}")


register(main)
