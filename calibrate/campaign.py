"""The campaign file: what to calibrate, against which experiments, on what machine.

A campaign is a TOML file (see ``assets/campaigns/paper.toml`` and ``docs/calibration.md``)
read once into the frozen dataclasses below. Every key is checked: an unknown key, a
missing one or a bad value raises :class:`CampaignError` naming the key (``table.key``),
the value and what is allowed. Units: densities kg/m3, angles deg (as the experiments give
them), times s, friction coefficients dimensionless; the file uses the same units.

Grids are MATLAB-style ranges ``"start:step:stop"`` (stop included, as in the paper) or
arrays of explicit values.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

#: The shipped data of the paper (materials, experimental KPIs), relative to this package.
PAPER_ASSETS = Path(__file__).resolve().parents[1] / "assets" / "paper"
MATERIALS = ("pellet", "sinter")
RIGS = ("bulk_density", "ledge", "bin", "bin_mixture")
EXECUTORS = ("serial", "processes", "batch", "dask")
RULES = ("mean", "overlap")
PICK_SOURCES = ("surface", "grid")


class CampaignError(ValueError):
    """A campaign or experiments file has an unknown key, a missing key or a bad value."""


@dataclass(frozen=True)
class Estimate:
    """An experimental KPI: mean and 95% confidence half-width (same unit as the KPI)."""

    mean: float
    ci95: float

    @property
    def low(self) -> float:
        """Lower end of the confidence interval."""
        return self.mean - self.ci95

    @property
    def high(self) -> float:
        """Upper end of the confidence interval."""
        return self.mean + self.ci95

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies inside the confidence interval (ends included)."""
        return self.low <= value <= self.high


@dataclass(frozen=True)
class Experiments:
    """The experiments' KPIs (mean, 95% CI half-width).

    ``bulk_density`` (kg/m3), ``ledge_aor`` and ``bin_aor`` (deg) are keyed by material;
    ``mixture`` by KPI (``aor`` deg, ``rsd_pellet``, ``rsd_sinter``). ``source`` is the
    file they were read from.
    """

    bulk_density: dict
    ledge_aor: dict
    bin_aor: dict
    mixture: dict
    source: str = ""


@dataclass(frozen=True)
class MaterialStart:
    """A material's starting values: particle density (kg/m3), particle-particle friction."""

    name: str
    density: float
    sliding: float
    rolling: float


@dataclass(frozen=True)
class RigSettings:
    """A rig's scale (``coarse``: particle size factor, 1 = paper scale) and optional scene file
    handed to :func:`calibrate.rigs.run_batch` (stage caps, geometry overrides)."""

    name: str
    coarse: float
    scene: str | None = None


@dataclass(frozen=True)
class BulkDensityStage:
    """Step 1: per material, the particle density whose simulated bulk density matches.

    ``bracket`` (kg/m3) is the first bracket of the root finding; it is widened outwards
    (within ``limits``) until it holds the root. The search stops when the replicates' mean
    lies inside the experiment's CI, or after ``max_iterations`` densities.
    """

    materials: tuple
    bracket: tuple
    limits: tuple
    replicates: int
    max_iterations: int


@dataclass(frozen=True)
class SingleStage:
    """Step 2: per material, the sliding x rolling grid on the ledge and the bin test.

    ``grids`` maps material -> (sliding values, rolling values). ``picks_from`` takes the three
    picks from the interpolated ``"surface"`` (``refine`` points per grid interval) or the
    simulated ``"grid"``.
    """

    grids: dict
    replicates: int
    picks_from: str
    refine: int


@dataclass(frozen=True)
class ScreenStage:
    """Step 3: the nine PiSj combinations on the mixture bin, pellet-sinter friction the average."""

    replicates: int


@dataclass(frozen=True)
class MixtureStage:
    """Step 4: the pellet-sinter sliding x rolling matrix on the mixture bin."""

    sliding: tuple
    rolling: tuple
    replicates: int


@dataclass(frozen=True)
class Execution:
    """Where the runs go: executor, workers (0 = one per core), worlds per batch (0 = a
    stage's runs of each rig and material split evenly over the workers), device, Dask scheduler address (None = a
    LocalCluster), GPUs of a local Dask cluster of one worker per GPU (``"all"`` or a count as
    text, None = none), per-batch wall limit (s), lease (s)."""

    executor: str = "processes"
    workers: int = 0
    batch: int = 1
    device: str = "cpu"
    scheduler: str | None = None
    gpus: str | None = None
    timeout_s: float = 3600.0
    lease_s: float = 60.0


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file.

    ``rule`` judges every simulated KPI against its experiment (:func:`calibrate.decisions.judge`):
    ``"mean"`` (the replicates' mean inside the experimental CI) or ``"overlap"`` (the
    replicates' 95% CI overlaps the experimental one).
    """

    name: str
    path: Path
    rule: str
    materials_file: Path
    materials: dict
    rigs: dict
    experiments: Experiments
    bulk_density: BulkDensityStage
    single: SingleStage
    screen: ScreenStage
    mixture: MixtureStage
    execution: Execution
    experiments_photos: Path | None = None
    text: str = field(default="", repr=False)

    @property
    def demonstration(self) -> bool:
        """True when any rig runs coarse-grained (coarse > 1): the result demonstrates the
        procedure, it is not a calibration."""
        return any(r.coarse > 1.0 for r in self.rigs.values())

    def rig(self, name: str) -> RigSettings:
        """The settings of rig ``name``."""
        return self.rigs[name]


# ------------------------------------------------------------------ checks
def _keys(where: str, table, required=(), optional=()) -> dict:
    if not isinstance(table, dict):
        raise CampaignError(f"{where} must be a table, got {table!r}")
    allowed = tuple(required) + tuple(optional)
    for key in table:
        if key not in allowed:
            raise CampaignError(f"{where}.{key} is not a known key; allowed: {', '.join(allowed)}")
    for key in required:
        if key not in table:
            raise CampaignError(f"{where}.{key} is missing (required keys: {', '.join(required)})")
    return table


def _number(where: str, value, lo=-math.inf, hi=math.inf, *, lo_open=False, integer=False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and integer:
        ok = float(value).is_integer()
    if ok:
        ok = (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        kind = "an integer" if integer else "a number"
        lo_txt = f"{'>' if lo_open else '>='} {lo:g}" if lo > -math.inf else ""
        hi_txt = f"<= {hi:g}" if hi < math.inf else ""
        bounds = " and ".join(t for t in (lo_txt, hi_txt) if t)
        raise CampaignError(f"{where} = {value!r} is not allowed; {kind}{' ' + bounds if bounds else ''} is required")
    return int(value) if integer else float(value)


def _choice(where: str, value, allowed) -> str:
    if value not in allowed:
        raise CampaignError(f"{where} = {value!r} is not allowed; one of {', '.join(map(repr, allowed))}")
    return value


def _text(where: str, value) -> str:
    if not isinstance(value, str) or not value:
        raise CampaignError(f"{where} = {value!r} is not allowed; a non-empty string is required")
    return value


def grid_values(where: str, value, lo=0.0, hi=math.inf) -> tuple:
    """Grid points from ``"start:step:stop"`` (stop included) or an array of values.

    Examples
    --------
    >>> grid_values("g", "0.3:0.1:0.6")
    (0.3, 0.4, 0.5, 0.6)
    >>> grid_values("g", [0.7, 0.9])
    (0.7, 0.9)
    """
    if isinstance(value, str):
        parts = value.split(":")
        try:
            start, step, stop = (float(p) for p in parts)
        except ValueError:
            raise CampaignError(f"{where} = {value!r} is not allowed; 'start:step:stop' or an array of numbers") from None
        if step <= 0 or stop < start:
            raise CampaignError(f"{where} = {value!r} is not allowed; step > 0 and stop >= start are required")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        values = tuple(round(start + i * step, 10) for i in range(n))
    elif isinstance(value, list) and value:
        values = tuple(_number(f"{where}[{i}]", v) for i, v in enumerate(value))
        if any(b <= a for a, b in zip(values, values[1:])):
            raise CampaignError(f"{where} = {value!r} is not allowed; values must increase")
    else:
        raise CampaignError(f"{where} = {value!r} is not allowed; 'start:step:stop' or an array of numbers")
    for v in values:
        _number(where, v, lo, hi)
    return values


def read_toml(path: Path, what: str = "file") -> dict:
    """A TOML file as a dict; a missing or malformed file raises :class:`CampaignError`."""
    from .rigs.config import read_toml as read

    return read(path, what, CampaignError)


# ------------------------------------------------------------------ experiments
def _estimate(where: str, value) -> Estimate:
    _keys(where, value, ("mean", "ci95"), ("n", "std"))
    return Estimate(_number(f"{where}.mean", value["mean"]), _number(f"{where}.ci95", value["ci95"], 0.0))


def experiments_from_dict(data: dict, source: str = "") -> Experiments:
    """Validated experimental KPIs from the ``kpis.toml`` layout (see ``assets/paper/kpis.toml``)."""
    _keys(source or "experiments", data, ("bulk_density", "ledge_aor", "bin_aor", "mixture"), ("provenance",))
    per_material = {}
    for table in ("bulk_density", "ledge_aor", "bin_aor"):
        _keys(table, data[table], optional=MATERIALS)
        per_material[table] = {m: _estimate(f"{table}.{m}", v) for m, v in data[table].items()}
    _keys("mixture", data["mixture"], ("aor", "rsd_pellet", "rsd_sinter"))
    mixture = {k: _estimate(f"mixture.{k}", v) for k, v in data["mixture"].items()}
    return Experiments(mixture=mixture, source=source, **per_material)


def load_experiments(path) -> Experiments:
    """Read an experimental KPI file (the layout of ``assets/paper/kpis.toml``)."""
    path = Path(path)
    try:
        return experiments_from_dict(read_toml(path, "experiments file"), str(path))
    except CampaignError as exc:
        raise CampaignError(f"{path}: {exc}") from None


# ------------------------------------------------------------------ campaign
def _path(base: Path, where: str, value) -> Path:
    p = Path(_text(where, value)).expanduser()
    return p if p.is_absolute() else (base / p).resolve()


def _friction(where: str, value) -> float:
    return _number(where, value, 0.0, 10.0)


def _materials(table: dict, base: Path) -> tuple[Path, dict]:
    _keys("materials", table, MATERIALS, ("file",))
    file = _path(base, "materials.file", table["file"]) if "file" in table else PAPER_ASSETS / "materials.toml"
    if not file.exists():
        raise CampaignError(f"materials.file = {str(file)!r} does not exist")
    starts = {}
    for name in MATERIALS:
        t = _keys(f"materials.{name}", table[name], ("density", "sliding", "rolling"))
        starts[name] = MaterialStart(
            name,
            _number(f"materials.{name}.density", t["density"], 0.0, 30000.0, lo_open=True),
            _friction(f"materials.{name}.sliding", t["sliding"]),
            _friction(f"materials.{name}.rolling", t["rolling"]),
        )
    return file, starts


def _rigs(table: dict, default_coarse: float, base: Path) -> dict:
    _keys("rigs", table, optional=RIGS)
    rigs = {}
    for name in RIGS:
        t = _keys(f"rigs.{name}", table.get(name, {}), optional=("coarse", "scene"))
        coarse = _number(f"rigs.{name}.coarse", t.get("coarse", default_coarse), 1.0, 10.0)
        scene = str(_path(base, f"rigs.{name}.scene", t["scene"])) if "scene" in t else None
        if scene is not None and not Path(scene).exists():
            raise CampaignError(f"rigs.{name}.scene = {scene!r} does not exist")
        rigs[name] = RigSettings(name, coarse, scene)
    return rigs


def _replicates(where: str, t: dict) -> int:
    return _number(f"{where}.replicates", t["replicates"], 1, 1000, integer=True)


def _stages(table: dict):
    _keys("stages", table, ("bulk_density", "single", "screen", "mixture"))
    t = _keys("stages.bulk_density", table["bulk_density"], ("bracket", "replicates"),
              ("materials", "limits", "max_iterations"))
    where = "stages.bulk_density"

    def pair(key, value):
        if not (isinstance(value, list) and len(value) == 2):
            raise CampaignError(f"{where}.{key} = {value!r} is not allowed; [low, high] densities in kg/m3")
        lo, hi = (_number(f"{where}.{key}", v, 0.0, 30000.0, lo_open=True) for v in value)
        if hi <= lo:
            raise CampaignError(f"{where}.{key} = {value!r} is not allowed; low < high is required")
        return lo, hi

    bracket = pair("bracket", t["bracket"])
    limits = pair("limits", t.get("limits", [500.0, 20000.0]))
    if not (limits[0] <= bracket[0] and bracket[1] <= limits[1]):
        raise CampaignError(f"{where}.bracket = {list(bracket)} is not allowed; it must lie inside limits {list(limits)}")
    materials = t.get("materials", list(MATERIALS))
    if not isinstance(materials, list) or not materials:
        raise CampaignError(f"{where}.materials = {materials!r} is not allowed; an array of {', '.join(MATERIALS)}")
    bulk = BulkDensityStage(
        tuple(_choice(f"{where}.materials", m, MATERIALS) for m in materials), bracket, limits,
        _replicates(where, t), _number(f"{where}.max_iterations", t.get("max_iterations", 12), 2, 100, integer=True),
    )

    where = "stages.single"
    t = _keys(where, table["single"], ("replicates",) + MATERIALS, ("picks_from", "refine"))
    grids = {}
    for m in MATERIALS:
        g = _keys(f"{where}.{m}", t[m], ("sliding", "rolling"))
        sliding = grid_values(f"{where}.{m}.sliding", g["sliding"], 0.0, 10.0)
        rolling = grid_values(f"{where}.{m}.rolling", g["rolling"], 0.0, 10.0)
        if len(sliding) < 2 or len(rolling) < 2:
            raise CampaignError(f"{where}.{m}: the grid needs at least 2 sliding and 2 rolling values")
        grids[m] = (sliding, rolling)
    single = SingleStage(
        grids, _replicates(where, t),
        _choice(f"{where}.picks_from", t.get("picks_from", "surface"), PICK_SOURCES),
        _number(f"{where}.refine", t.get("refine", 10), 1, 100, integer=True),
    )

    where = "stages.screen"
    t = _keys(where, table["screen"], ("replicates",), ("pellet_sinter",))
    _choice(f"{where}.pellet_sinter", t.get("pellet_sinter", "average"), ("average",))
    screen = ScreenStage(_replicates(where, t))

    where = "stages.mixture"
    t = _keys(where, table["mixture"], ("sliding", "rolling", "replicates"))
    mixture = MixtureStage(grid_values(f"{where}.sliding", t["sliding"], 0.0, 10.0),
                           grid_values(f"{where}.rolling", t["rolling"], 0.0, 10.0), _replicates(where, t))
    return bulk, single, screen, mixture


def _execution(table: dict) -> Execution:
    where = "execution"
    t = _keys(where, table, optional=("executor", "workers", "batch", "device", "scheduler", "gpus", "timeout_s",
                                      "lease_s"))
    device = _text(f"{where}.device", t.get("device", "cpu"))
    if not (device == "cpu" or device.startswith("cuda")):
        raise CampaignError(f"{where}.device = {device!r} is not allowed; 'cpu', 'cuda' or 'cuda:N'")
    gpus = t.get("gpus")
    if gpus is not None and gpus != "all":
        if not (isinstance(gpus, int) and not isinstance(gpus, bool) and 1 <= gpus <= 4096):
            raise CampaignError(f"{where}.gpus = {gpus!r} is not allowed; 'all' or a count 1..4096")
        gpus = str(gpus)
    return Execution(
        gpus=gpus,
        executor=_choice(f"{where}.executor", t.get("executor", "processes"), EXECUTORS),
        workers=_number(f"{where}.workers", t.get("workers", 0), 0, 4096, integer=True),
        batch=_number(f"{where}.batch", t.get("batch", 1), 0, 100000, integer=True),
        device=device,
        scheduler=_text(f"{where}.scheduler", t["scheduler"]) if "scheduler" in t else None,
        timeout_s=_number(f"{where}.timeout_s", t.get("timeout_s", 3600.0), 0.0, lo_open=True),
        lease_s=_number(f"{where}.lease_s", t.get("lease_s", 60.0), 1.0),
    )


def campaign_from_text(text: str, path: Path, base: Path | None = None) -> Campaign:
    """Validate a campaign given as TOML text; relative paths resolve against ``base``
    (default the file's folder)."""
    path = Path(path)
    base = Path(base) if base is not None else path.resolve().parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path} is not valid TOML: {exc}") from None
    try:
        _keys("campaign file", data, ("campaign", "materials", "experiments", "stages"), ("rigs", "execution"))
        head = _keys("campaign", data["campaign"], ("name",), ("coarse", "rule"))
        rule = _choice("campaign.rule", head.get("rule", "mean"), RULES)
        name = _text("campaign.name", head["name"])
        coarse = _number("campaign.coarse", head.get("coarse", 1.0), 1.0, 10.0)
        materials_file, materials = _materials(data["materials"], base)
        exp = _keys("experiments", data["experiments"], optional=("kpis", "photos"))
        if ("kpis" in exp) == ("photos" in exp):
            raise CampaignError("experiments: give exactly one of 'kpis' (a KPI file) or 'photos' (a folder of lab photos)")
        photos = None
        if "kpis" in exp:
            experiments = load_experiments(_path(base, "experiments.kpis", exp["kpis"]))
        else:
            photos = _path(base, "experiments.photos", exp["photos"])
            if not photos.is_dir():
                raise CampaignError(f"experiments.photos = {str(photos)!r} is not a folder")
            experiments = None
        rigs = _rigs(data.get("rigs", {}), coarse, base)
        bulk, single, screen, mixture = _stages(data["stages"])
        execution = _execution(data.get("execution", {}))
    except CampaignError as exc:
        raise CampaignError(f"{path}: {exc}") from None
    for m in bulk.materials:
        if experiments is not None and m not in experiments.bulk_density:
            raise CampaignError(f"{path}: stages.bulk_density.materials names {m!r} but the experiments give no bulk density for it")
    return Campaign(name, path, rule, materials_file, materials, rigs, experiments, bulk, single, screen, mixture, execution,
                    experiments_photos=photos, text=text)


def load_campaign(path, base=None) -> Campaign:
    """Read and validate a campaign file.

    Parameters
    ----------
    path : str or Path
        The TOML file.
    base : Path, optional
        Folder that relative paths resolve against (default: the file's folder).

    Returns
    -------
    Campaign
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CampaignError(f"campaign file {path} does not exist") from None
    return campaign_from_text(text, path, base)
