"""The paper's four calibration stages, each reading what the earlier ones decided.

Each stage function takes a :class:`Context` (campaign, directory, ledger, execution
settings), asks the runner for its runs (those already in the ledger are not run again),
decides with the replicates that finished, stores its decision in the ledger (and as JSON
in ``DIR/decisions/``) and returns it. Failed runs are counted in the decision, which
then rests on the replicates it has.

1. :func:`bulk_density`: per material, bracketed root finding on the particle density.
2. :func:`single`: per material, the sliding x rolling grid on the ledge and bin tests, the
   permissible region and the picks P1-P3 / S1-S3.
3. :func:`screen`: the nine PiSj combinations on the mixture bin; the best one.
4. :func:`mixture`: the pellet-sinter sliding x rolling matrix; the calibrated sets (also
   written as materials files, ``DIR/calibrated/``).
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import decisions as rules
from .calibrated import write_sets
from .campaign import Campaign, load_experiments
from .experiments import write_experiments
from .ledger import Ledger, RunSpec
from .provenance import code_version
from .runner import Settings, execute, kpi_values

log = logging.getLogger(__name__)

STAGES = ("bulk_density", "single", "screen", "mixture")
PICK_LABELS = {"pellet": ("P1", "P2", "P3"), "sinter": ("S1", "S2", "S3")}
MIXTURE_KPIS = ("aor", "rsd_pellet", "rsd_sinter")
SINGLE_RIGS = {"ledge": "ledge_aor", "bin": "bin_aor"}


class StageError(RuntimeError):
    """A stage cannot start: what an earlier stage decides is missing."""


@dataclass
class Context:
    """What a stage works with."""

    campaign: Campaign
    directory: Path
    ledger: Ledger
    settings: Settings

    def spec(self, stage: str, subject: str, rig: str, params: dict, seed: int) -> RunSpec:
        """A run of ``rig`` at the campaign's scale for that rig."""
        r = self.campaign.rig(rig)
        return RunSpec(stage, subject, rig, params, int(seed), r.coarse, r.scene)

    def decide(self, stage: str, subject: str, data: dict) -> dict:
        """Store a decision in the ledger and in ``decisions/<stage>-<subject>.json``."""
        data = dict(data, demonstration=self.campaign.demonstration)
        self.ledger.decide(stage, subject, data, code_version())
        folder = self.directory / "decisions"
        folder.mkdir(exist_ok=True)
        (folder / f"{stage}-{subject}.json").write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")
        return data


def seeds(replicates: int) -> range:
    """The insertion seeds of ``replicates`` replicates: 1, 2, ..."""
    return range(1, replicates + 1)


def with_experiments(campaign: Campaign, directory: Path) -> Campaign:
    """The campaign with its experiments: from its KPI file, or measured from its photos
    once (``DIR/experiments.toml``, reused afterwards)."""
    if campaign.experiments is not None:
        return campaign
    path = Path(directory) / "experiments.toml"
    if not path.exists():
        write_experiments(campaign.experiments_photos, path)
    return replace(campaign, experiments=load_experiments(path))


def _stats_of(rows, kpi):
    s = rules.replicate_stats(kpi_values(rows, kpi))
    s["failed"] = sum(r.status == "failed" for r in rows)
    s["missing"] = sum(r.ok and r.kpis is not None and kpi not in r.kpis for r in rows)  # measured, not this KPI
    s["suspect"] = sum(r.rig_status == "suspect" for r in rows)
    s["errors"] = sorted({(r.error or "").splitlines()[0] for r in rows if r.status == "failed" and r.error})
    return s


# ------------------------------------------------------------------ 1. bulk density
def bulk_density(ctx: Context) -> dict:
    """Step 1: per material, the particle density whose bulk density matches the experiment.

    Returns
    -------
    dict
        material -> decision (``density`` kg/m3, ``status``, ``reason``, ``iterations``:
        per density tried its ``how``, replicate statistics and failures).
    """
    c = ctx.campaign
    stage = c.bulk_density
    out = {}
    searches = {}
    for m in ("pellet", "sinter"):
        if m in stage.materials:
            # the bracket's two ends go together; then one density per round
            searches[m] = dict(target=c.experiments.bulk_density[m], history=[], iterations=[],
                               pending=[float(x) for x in stage.bracket])
        else:
            out[m] = ctx.decide("bulk_density", m, dict(material=m, density=c.materials[m].density, status="given",
                                                        reason="not calibrated in this campaign: the starting value",
                                                        iterations=[]))

    def spec(m, x, seed):
        start = c.materials[m]
        return ctx.spec("bulk_density", m, "bulk_density",
                        dict(material=m, sliding=start.sliding, rolling=start.rolling, density=x), seed)

    # the materials' searches advance in lock-step: each round's runs go to the executor together
    while searches:
        wanted, steps = {}, {}
        for m, st in list(searches.items()):
            step = rules.next_density(st["history"], st["target"], stage.bracket, stage.limits, stage.max_iterations)
            if step["status"] != "iterate":
                out[m] = _bulk_decision(ctx, m, step, st)
                del searches[m]
                continue
            xs, st["pending"] = st["pending"] or [step["density"]], []
            steps[m] = step
            wanted.update({(m, x): [spec(m, x, seed) for seed in seeds(stage.replicates)] for x in xs})
        if not wanted:
            break
        label = "bulk density " + ", ".join(f"{m} {x:.0f}" for m, x in wanted)
        rows = execute(ctx.ledger, [sp for v in wanted.values() for sp in v], ctx.settings, label=label)
        by_key = {r.key: r for r in rows}
        for (m, x), sps in wanted.items():
            rs = [by_key[sp.key] for sp in sps]
            stats = _stats_of(rs, "bulk_density")
            searches[m]["history"].append((x, stats["mean"]))
            searches[m]["iterations"].append(dict(density=x, how=steps[m]["how"],
                                                  values=kpi_values(rs, "bulk_density"), **stats))
    return {m: out[m] for m in ("pellet", "sinter")}


def _bulk_decision(ctx: Context, m: str, step: dict, search: dict) -> dict:
    start = ctx.campaign.materials[m]
    density = step["best"] if step["best"] is not None else start.density
    reason = step["reason"] if step["best"] is not None else f"{step['reason']}; the starting value is kept"
    target = search["target"]
    log.info("bulk density %s: %s (%s)", m, density, reason)
    return ctx.decide("bulk_density", m, dict(material=m, density=density, status=step["status"], reason=reason,
                                              target=[target.mean, target.ci95], iterations=search["iterations"]))


def _density(ctx: Context, material: str) -> float:
    d = ctx.ledger.decision("bulk_density", material)
    if d is None:
        raise StageError(f"no particle density of {material} decided yet: run `calibrate bulk-density` first")
    return float(d["density"])


# ------------------------------------------------------------------ 2. single component
def single(ctx: Context) -> dict:
    """Step 2: per material, the sliding x rolling grid on the ledge and bin tests.

    Returns
    -------
    dict
        material -> decision (grid axes, per rig the replicates' mean, CI, std and spread
        of the AoR per point, the permissible region on the grid and on the interpolated
        surface, the three picks with their labels, the rule, any fallback).
    """
    c = ctx.campaign
    stage = c.single
    out = {}
    densities = {m: _density(ctx, m) for m in ("pellet", "sinter")}
    specs = {(m, rig, s, r): [ctx.spec("single", m, rig, dict(material=m, sliding=s, rolling=r, density=densities[m]),
                                       seed) for seed in seeds(stage.replicates)]
             for m in ("pellet", "sinter") for rig in SINGLE_RIGS for s in stage.grids[m][0] for r in stage.grids[m][1]}
    # both materials' runs at once: the executor packs them by rig
    all_rows = execute(ctx.ledger, [x for v in specs.values() for x in v], ctx.settings, label="single")
    by_key = {r.key: r for r in all_rows}
    for m in ("pellet", "sinter"):
        density = densities[m]
        sliding, rolling = stage.grids[m]
        rows = [by_key[x.key] for (mm, *_), v in specs.items() if mm == m for x in v]
        surfaces, tables = {}, {}
        for rig in SINGLE_RIGS:
            shape = (len(sliding), len(rolling))
            table = {k: np.full(shape, math.nan) for k in ("mean", "ci95", "std", "spread", "n", "failed", "suspect")}
            for i, s in enumerate(sliding):
                for j, r in enumerate(rolling):
                    st = _stats_of([by_key[x.key] for x in specs[(m, rig, s, r)]], "aor")
                    for k in table:
                        table[k][i, j] = st[k]
            surfaces[rig] = (table["mean"], table["ci95"])
            tables[rig] = {k: v.tolist() for k, v in table.items()}
        experiments = {rig: getattr(c.experiments, key)[m] for rig, key in SINGLE_RIGS.items()}
        d = rules.single_decision(sliding, rolling, surfaces, experiments, rule=c.rule, refine=stage.refine,
                                  picks_from=stage.picks_from)
        region = d["region"]
        picks = {label: p for label, p in zip(PICK_LABELS[m], d["picks"])}
        out[m] = ctx.decide("single", m, dict(
            material=m, density=density, sliding=list(sliding), rolling=list(rolling), rule=c.rule,
            experiments={rig: [e.mean, e.ci95] for rig, e in experiments.items()}, aor=tables,
            permissible_grid=region["grid"].tolist(), permissible_fraction_grid=region["fraction_grid"],
            permissible_fraction_surface=region["fraction_surface"],
            fine_sliding=region["fine_sliding"].tolist(), fine_rolling=region["fine_rolling"].tolist(),
            permissible_surface=region["fine"].tolist(), picks=picks, picks_source=d["source"],
            pick_rule=d["rule"], fallback=d["fallback"],
            runs=len(rows), failed=sum(r.status == "failed" for r in rows)))
        log.info("single %s: picks %s (%s)", m, picks, d["fallback"] or d["source"])
    return out


def _picks(ctx: Context, material: str) -> dict:
    d = ctx.ledger.decision("single", material)
    if d is None or not d["picks"]:
        raise StageError(f"no picks of {material} decided yet: run `calibrate single` first")
    return d["picks"]


def _mixture_params(ctx, pellet, sinter, pellet_sinter) -> dict:
    return dict(pellet=[pellet["sliding"], pellet["rolling"]], sinter=[sinter["sliding"], sinter["rolling"]],
                pellet_sinter=[round(pellet_sinter[0], 10), round(pellet_sinter[1], 10)],
                pellet_density=_density(ctx, "pellet"), sinter_density=_density(ctx, "sinter"))


# ------------------------------------------------------------------ 3. screening
def screen(ctx: Context) -> dict:
    """Step 3: the nine combinations PiSj (pellet-sinter friction the average), mixture AoR
    against its CI; the best combination.

    Returns
    -------
    dict
        ``combinations`` (name -> params and replicate statistics of ``aor``,
        ``rsd_pellet``, ``rsd_sinter``), ``best``, ``passing``, ``reason``.
    """
    c = ctx.campaign
    p_picks, s_picks = _picks(ctx, "pellet"), _picks(ctx, "sinter")
    combos = {}
    for pl, p in p_picks.items():
        for sl, s in s_picks.items():
            avg = ((p["sliding"] + s["sliding"]) / 2, (p["rolling"] + s["rolling"]) / 2)
            combos[pl + sl] = _mixture_params(ctx, p, s, avg)
    specs = {name: [ctx.spec("screen", name, "bin_mixture", params, seed) for seed in seeds(c.screen.replicates)]
             for name, params in combos.items()}
    rows = execute(ctx.ledger, [x for v in specs.values() for x in v], ctx.settings, label="screen")
    by_key = {r.key: r for r in rows}
    results = {}
    for name, sp in specs.items():
        rs = [by_key[x.key] for x in sp]
        results[name] = dict(params=combos[name], **{k: _stats_of(rs, k) for k in MIXTURE_KPIS})
    e = c.experiments.mixture["aor"]
    best = rules.best_combination({k: v["aor"] for k, v in results.items()}, e, c.rule)
    data = dict(combinations=results, experiment=[e.mean, e.ci95], rule=c.rule, **best)
    log.info("screen: %s", best["reason"])
    return ctx.decide("screen", "mixture", data)


# ------------------------------------------------------------------ 4. mixture matrix
def mixture(ctx: Context) -> dict:
    """Step 4: the pellet-sinter sliding x rolling matrix with the best combination's
    materials; RSDs and mixture AoR against their CIs; the calibrated sets.

    Sets are numbered row-major as in the paper: rolling rows, sliding columns.

    Returns
    -------
    dict
        ``sets`` (number -> params, statistics), ``pass``, ``calibrated`` (numbers),
        ``combination``, ``files`` (the calibrated materials files).
    """
    c = ctx.campaign
    sd = ctx.ledger.decision("screen", "mixture")
    if sd is None or sd["best"] is None:
        raise StageError("no best combination decided yet: run `calibrate screen` first")
    base = sd["combinations"][sd["best"]]["params"]
    sets, specs = {}, {}
    number = 0
    for r in c.mixture.rolling:
        for s in c.mixture.sliding:
            number += 1
            params = dict(base, pellet_sinter=[s, r])
            sets[number] = params
            specs[number] = [ctx.spec("mixture", f"set{number:02d}", "bin_mixture", params, seed)
                             for seed in seeds(c.mixture.replicates)]
    rows = execute(ctx.ledger, [x for v in specs.values() for x in v], ctx.settings, label="mixture")
    by_key = {r.key: r for r in rows}
    stats = {n: {k: _stats_of([by_key[x.key] for x in sp], k) for k in MIXTURE_KPIS} for n, sp in specs.items()}
    verdict = rules.calibrated_sets(stats, {k: c.experiments.mixture[k] for k in MIXTURE_KPIS}, c.rule)
    near = verdict["nearest"]
    files = write_sets(ctx.directory / "calibrated", c, {n: sets[n] for n in verdict["calibrated"]},
                       nearest=None if near is None else (near, sets[near], verdict["deviation"][near]))
    data = dict(combination=sd["best"], sliding=list(c.mixture.sliding), rolling=list(c.mixture.rolling),
                sets={str(n): dict(params=sets[n], **stats[n]) for n in sets},
                experiments={k: [c.experiments.mixture[k].mean, c.experiments.mixture[k].ci95] for k in MIXTURE_KPIS},
                rule=c.rule, **{"pass": {str(n): v for n, v in verdict["pass"].items()}},
                calibrated=verdict["calibrated"], files=[str(f) for f in files], nearest=near,
                deviation={str(n): d for n, d in verdict["deviation"].items()},
                reason=(f"{len(verdict['calibrated'])} of {len(sets)} sets agree with all three KPIs"
                        if verdict["calibrated"] else
                        f"none of {len(sets)} sets agrees with all three KPIs" + (
                            "" if near is None else f"; set {near} is the nearest (worst KPI "
                            f"{verdict['deviation'][near]:.2f} experimental CIs off), not a calibrated set")))
    log.info("mixture: %s", data["reason"])
    return ctx.decide("mixture", "matrix", data)


STAGE_FUNCTIONS = {"bulk_density": bulk_density, "single": single, "screen": screen, "mixture": mixture}


def run_all(ctx: Context, stages=STAGES) -> dict:
    """Run ``stages`` in order (each skips the runs it finds in the ledger); their decisions."""
    return {name: STAGE_FUNCTIONS[name](ctx) for name in stages}
