"""K parameter sets of one rig as K worlds of one model, advanced together.

:func:`build_batch` builds one model with one world per parameter set (each world its own
interaction table, particle densities and insertion seed); :func:`run_batch` runs every
world through its own stages (:mod:`calibrate.rigs.stages`), renders one screenshot per
world and measures its KPIs. A single run is a batch of one. On the CPU a world gives the
same trajectory, to the last bit, alone and in any batch: the time step follows a rule
that depends on neither the seed nor the calibrated values (:func:`~calibrate.rigs.base.rule_dt`),
each world's insertion has its own generator, and the engine sums every body's forces in
an order that does not depend on the other worlds.
"""

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dem.builder import ModelBuilder
from dem.simulation import Simulation
from dem.solver import SolverOptions

from .base import GRAVITY, Rig, WorldSetup, mass_balance, rule_dt, set_world_interactions, tidy, world_spheres
from .config import ConfigError, RigConfig, load_rig_scene
from .kpis import camera_dict
from .pouring import add_materials
from .stages import BatchDriver, WorldRun

log = logging.getLogger(__name__)


@dataclass
class WorldResult:
    """The outcome of one world of a batch.

    Attributes
    ----------
    params : the rig's Params
    status : {"ok", "suspect", "failed"}
        "ok": every KPI measured and every stage ended on its criterion; "suspect": KPIs
        measured but a stage ended on its time cap with the material still moving, the
        image measurement did not pass imaging's quality gates, the screenshot's and the
        positions' angle disagree (:func:`slopes_disagree`), the mass balance does
        not close, or some KPIs (not all) could not be measured (``warnings`` says which;
        the measured ones are kept); "failed": the world diverged or no KPI could be
        measured (``error`` says why).
    kpis : dict
        ``{name: value}`` for the rig's ``kpi_names`` (deg, kg/m^3, dimensionless).
    error : str or None
    warnings : list of str
    stages : list of dict
        The world's stage records.
    sim_time : float
        Simulated time when the world finished (s).
    steps : int
    wall_s : float
        Wall seconds of the whole batch's run (build excluded).
    n_particles : int
        Particles poured into the world.
    image : numpy.ndarray or None
        The world's screenshot (RGB).
    details : dict
        Everything else of the world's result (mass balance, rig info, image measurement).
    """

    params: object
    status: str
    kpis: dict
    error: str | None = None
    warnings: list = field(default_factory=list)
    stages: list = field(default_factory=list)
    sim_time: float = 0.0
    steps: int = 0
    wall_s: float = 0.0
    n_particles: int = 0
    image: object = None
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready (without the image)."""
        return tidy(dict(params=self.params.as_dict(), status=self.status, kpis=self.kpis, error=self.error,
                         warnings=self.warnings, stages=self.stages, sim_time=self.sim_time, steps=self.steps,
                         wall_s=self.wall_s, n_particles=self.n_particles, **self.details))


@dataclass
class Batch:
    """A built batch: the simulation, its worlds' setups and configurations."""

    rig: Rig
    params: list
    cfg: RigConfig
    sim: Simulation
    setups: list
    world_cfgs: list
    build_s: float

    def world_runs(self) -> list:
        return [WorldRun(k, self.rig, su, wc, self.rig.stages(wc, su))
                for k, (su, wc) in enumerate(zip(self.setups, self.world_cfgs))]


def base_config(rig: Rig, scene=None, coarse: float | None = None, **changes) -> RigConfig:
    """The rig's configuration from its scene file (default: the packaged
    ``assets/scenes/<rig>.toml``) with ``coarse`` and other fields replaced."""
    from .config import ASSETS

    path = Path(scene) if scene is not None else ASSETS.parent / "scenes" / f"{rig.name}.toml"
    cfg = load_rig_scene(path)
    if cfg.kind != rig.config_kind:
        raise ConfigError(f"{path} is a {cfg.kind!r} scene, not one of the {rig.name!r} rig")
    if coarse is not None:
        changes["coarse"] = coarse
    return dataclasses.replace(cfg, **changes) if changes else cfg


def _world_config(rig, cfg, params) -> RigConfig:
    if not isinstance(params, rig.Params):
        raise ConfigError(f"the {rig.name!r} rig takes {rig.Params.__name__} parameters, got {type(params).__name__}")
    changes = dict(materials=params.apply(cfg.materials), seed=params.seed)
    if hasattr(params, "material"):
        changes["material"] = params.material
    return dataclasses.replace(cfg, **changes)


def build_batch(rig: Rig, params_list, cfg: RigConfig, device="cpu") -> Batch:
    """One model with one world of ``rig`` per entry of ``params_list``."""
    params_list = list(params_list)
    if not params_list:
        raise ConfigError("params_list is empty: a batch needs at least one parameter set")
    t0 = time.perf_counter()
    # no KPI reads a single sphere's orientation (positions, masses, screenshots of spheres): it is
    # not integrated (bench/NOTES_cpu.md, session 21: every rig's KPIs and snapshots the same to the
    # bit, q of the single spheres aside); clumps turn as always
    b = ModelBuilder(gravity=(0.0, 0.0, -GRAVITY), sphere_orientation=False)
    ids = add_materials(b, cfg.materials)
    world_cfgs = [_world_config(rig, cfg, p) for p in params_list]
    used = sorted({m for p in params_list for m in p.materials_used})
    dt = cfg.dt if cfg.dt is not None else rule_dt(cfg, used)
    if cfg.dt is None and len({p.materials_used for p in params_list}) > 1:
        log.warning("the batch mixes materials %s: every world steps at dt = %.3g s, the smallest one's, so "
                    "its results differ from the same runs alone (batch one material at a time)", used, dt)
    lo, hi = rig.domain(cfg)
    setups: list[WorldSetup] = []
    for k, wc in enumerate(world_cfgs):
        w = b.add_world(domain_lo=lo, domain_hi=hi)
        set_world_interactions(b, w, wc.materials, ids)
        setups.append(rig.build_world(b, w, wc, ids, np.random.default_rng(wc.seed)))
    model, state = b.finalize(device)
    sim = Simulation(model, state, SolverOptions(dt=dt))
    log.info("%s batch of %d: %d bodies (%d spheres), dt = %.3g s", rig.name, len(params_list), model.n_bodies,
             model.n_spheres, sim.dt)
    return Batch(rig, params_list, cfg, sim, setups, world_cfgs, time.perf_counter() - t0)


def missing_kpis(names, measured: dict, errors: dict) -> tuple[list, str]:
    """The KPIs of ``names`` not in ``measured`` and a text naming each with its error
    (``errors`` by KPI name, or by its stem: ``aor`` for ``aor_left``).

    Examples
    --------
    >>> missing_kpis(["aor", "aor_left", "aor_positions"], {"aor_positions": 31.2}, {"aor": "NoEdgeError: flat"})
    (['aor', 'aor_left'], 'aor: NoEdgeError: flat; aor_left: NoEdgeError: flat')
    >>> missing_kpis(["aor"], {"aor": 40.1}, {})
    ([], '')
    """
    missing = [k for k in names if k not in measured]
    text = "; ".join(f"{k}: {errors.get(k, errors.get(k.split('_')[0], 'not measured'))}" for k in missing)
    return missing, text


AOR_AGREEMENT_DEG = 5.0  # the screenshot's and the positions' angle of one slope further apart: suspect


def slopes_disagree(kpis: dict, limit_deg: float = AOR_AGREEMENT_DEG) -> str | None:
    """A warning if the angle of repose from the screenshot (``aor``) and from the particle
    positions (``aor_positions``) differ by more than ``limit_deg`` (deg): two measures of one
    slope that far apart say that the slope itself is ill-defined (a handful of coarse grains,
    a bed still moving), so neither is trusted; None if they agree or one is missing.

    Examples
    --------
    >>> slopes_disagree({"aor": 34.7, "aor_positions": 45.7})
    'the screenshot and the positions give slopes 11.0 deg apart (34.7 and 45.7 deg; at most 5 allowed)'
    >>> slopes_disagree({"aor": 38.5, "aor_positions": 38.4}) is None
    True
    >>> slopes_disagree({"aor_positions": 38.4}) is None
    True
    """
    if "aor" not in kpis or "aor_positions" not in kpis:
        return None
    a, b = kpis["aor"], kpis["aor_positions"]
    if abs(a - b) <= limit_deg:
        return None
    return (f"the screenshot and the positions give slopes {abs(a - b):.1f} deg apart ({a:.1f} and {b:.1f} deg; "
            f"at most {limit_deg:g} allowed)")


def results_of(batch: Batch, runs, wall_s: float, render=True) -> list:
    """Screenshots, KPIs and records of every world after its run."""
    from dem.render import render_simulation

    rig, sim = batch.rig, batch.sim
    out = []
    for run, su, wc, p in zip(runs, batch.setups, batch.world_cfgs, batch.params):
        image = render_simulation(sim, su.camera, world=su.world) if render else None
        details = dict(world=su.world, mass_balance=mass_balance(sim, su), info=dict(su.info),
                       camera=camera_dict(su.camera), s_range=list(su.s_range), aor_kind=rig.aor_kind,
                       snapshot_steps=dict(run.snapshot_steps), dt=sim.dt, rig=rig.name, coarse=wc.coarse,
                       geometry=dataclasses.asdict(wc.geometry))
        stages = [r.as_dict() for r in run.records]
        n_part = int(sum(len(pr.pool.ids) for pr in su.pourers))
        res = WorldResult(p, "ok", {}, stages=stages, sim_time=sim.time if run.status != "failed" else
                          float(run.error.get("step", 0)) * sim.dt, wall_s=wall_s, n_particles=n_part, image=image,
                          details=details)
        res.steps = int(sum(r["steps"] for r in stages))
        if run.status == "failed":
            res.status, res.error = "failed", run.error["message"]
            details["failure"] = run.error
            out.append(res)
            continue
        m = rig.measure(image, world_spheres(sim.model, sim.state, su.world), su, wc)
        res.kpis = {k: float(m[k]) for k in rig.kpi_names if k in m and m[k] is not None and np.isfinite(m[k])}
        details["measurement"] = {k: v for k, v in m.items() if k not in rig.kpi_names}
        missing, text = missing_kpis(rig.kpi_names, res.kpis, m.get("errors", {}))
        if missing and res.kpis:  # the others were measured: kept, the run is suspect and says what is missing
            res.warnings.append(f"not measured: {text}")
        elif missing:
            res.status, res.error = "failed", text
        for r in run.records:
            if r.note:
                res.warnings.append(f"stage {r.name} {r.note}")
        if not details["mass_balance"]["balanced"]:
            res.warnings.append("the mass balance does not close (inserted != inside + removed + struck)")
        doubted = [f"{key}: {'; '.join(v.get('reasons') or [v['status']])}"
                   for key, v in details["measurement"].items() if isinstance(v, dict) and v.get("status", "ok") != "ok"]
        res.warnings += [f"the screenshot's {d} (imaging's quality gates)" for d in doubted]
        apart = slopes_disagree(res.kpis)
        if apart:
            res.warnings.append(apart)
        moving = any(r.ended == "time cap" and r.ke_end >= wc.stages.ke_threshold for r in run.records)
        if res.status == "ok" and (moving or doubted or missing or apart or not details["mass_balance"]["balanced"]):
            res.status = "suspect"
        out.append(res)
    return out


def run_batch(rig, params_list, *, device="cpu", coarse: float | None = None, scene=None, out_dir=None,
              progress=None, snapshots: bool = False, wall_limit_s: float | None = None, **config_changes) -> list:
    """Run the parameter sets of ``params_list`` as worlds of one model of ``rig``.

    Parameters
    ----------
    rig : Rig or str
        A rig or its registry name (see :func:`calibrate.rigs.rig_names`).
    params_list : sequence of rig.Params
    device : str
        "cpu" or "cuda:N".
    coarse : float, optional
        Particle size factor (1 = paper scale); default the scene's.
    scene : path, optional
        A rig scene file (default: the packaged one of the rig).
    out_dir : path, optional
        Writes ``world_NNN/screenshot.png`` and ``world_NNN/result.json`` per world (and
        ``snapshots.h5`` of the whole batch with ``snapshots=True``).
    progress : callable, optional
        ``progress(driver)`` after every advance (see :class:`~calibrate.rigs.stages.BatchDriver`).
    wall_limit_s : float, optional
        Wall seconds of simulation after which the worlds still running fail as timed out.
    **config_changes
        Other fields of :class:`~calibrate.rigs.config.RigConfig` (``stages``, ``dt``, ...).

    Returns
    -------
    list of WorldResult
        In the order of ``params_list``.
    """
    from . import get_rig
    from .output import BatchOutput

    rig = get_rig(rig) if isinstance(rig, str) else rig
    cfg = base_config(rig, scene, coarse, **config_changes)
    batch = build_batch(rig, params_list, cfg, device)
    out = BatchOutput(out_dir, batch, snapshots=snapshots) if out_dir is not None else None
    results = drive(batch, out, progress, wall_limit_s=wall_limit_s)
    if out is not None:
        out.write_worlds(results)
    return results


def drive(batch: Batch, out=None, progress=None, wall_limit_s: float | None = None) -> list:
    """Run every world of ``batch`` through its stages (snapshots to ``out``, a
    :class:`~calibrate.rigs.output.BatchOutput`, if given; worlds still running after
    ``wall_limit_s`` wall seconds fail as timed out); returns the WorldResults."""
    runs = batch.world_runs()
    driver = BatchDriver(batch.sim, runs, out.writer if out else None, batch.cfg.output_interval, progress,
                         wall_limit_s=wall_limit_s)
    t0 = time.perf_counter()
    try:
        driver.start()
        driver.run()
        if out is not None and out.writer is not None:
            driver.write()
    finally:
        if out is not None:
            out.close()
    return results_of(batch, runs, time.perf_counter() - t0)


def scene_params(rig, cfg: RigConfig):
    """The rig's Params of a scene's own calibration point (its interactions, the materials
    file's densities, its seed)."""
    from .params import Friction, MixtureParams, SingleParams

    ms = cfg.materials
    if rig.Params is SingleParams:
        it = ms.interaction(cfg.material, cfg.material)
        return SingleParams(cfg.material, sliding=it.sliding, rolling=it.rolling, seed=cfg.seed)
    f = {k: Friction(ms.interaction(*k).sliding, ms.interaction(*k).rolling)
         for k in (("pellet", "pellet"), ("sinter", "sinter"), ("pellet", "sinter"))}
    return MixtureParams(pellet=f[("pellet", "pellet")], sinter=f[("sinter", "sinter")],
                         pellet_sinter=f[("pellet", "sinter")], seed=cfg.seed)


def run_scene(cfg: RigConfig, *, device="cpu", out_dir=None, progress=None, snapshots: bool = True):
    """One rig scene as a batch of one; its files (``snapshots.h5``, ``screenshot.png``,
    ``result.json``) in ``out_dir`` itself. Returns ``(WorldResult, batch)``."""
    from . import rig_for_kind
    from .output import BatchOutput

    rig = rig_for_kind(cfg.kind)
    batch = build_batch(rig, [scene_params(rig, cfg)], cfg, device)
    out = BatchOutput(out_dir, batch, snapshots=snapshots, single=True) if out_dir is not None else None
    res = drive(batch, out, progress)
    if out is not None:
        res[0].details["files"] = out.write_worlds(res)[0]["files"]
    return res[0], batch
