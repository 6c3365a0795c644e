"""Loading the assets TOML files into validated dataclasses.

This is the edge where units change: the data files give lengths in mm (keys ending in
``_mm``), speeds in m/s, rates in kg/s, angles in degrees (``_deg``) and times in s;
every dataclass here holds SI values (m, rad, s). A wrong key or value raises
:class:`ConfigError` naming the file, the table and the allowed range.
"""

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from dem.validation import check_range
from .psd import SieveClasses

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "paper"
SHAPES = ("sphere", "sinter3", "wall")
RIG_TYPES = ("bulk_density", "ledge", "bin", "bin_mixture")


class ConfigError(ValueError):
    """A data or scene file has an unknown key or a bad value."""


def read_toml(path, what: str = "file", error=None) -> dict:
    """A TOML file as a dict; a missing or malformed file raises ``error`` (default
    :class:`ConfigError`) naming ``what`` it is and the path."""
    path = Path(path)
    error = error or ConfigError
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{what} {path} is not valid TOML: {e}") from None


def _num(where, v, lo=None, hi=None, lo_open=False, integer=False):
    """A number of a data file, checked by :mod:`dem.validation` and raised as :class:`ConfigError`."""
    try:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{where} = {v!r} is not allowed; a finite number is required")
        x = check_range(where, v, -math.inf if lo is None else lo, math.inf if hi is None else hi, lo_open=lo_open)
        if integer and int(x) != x:
            raise ValueError(f"{where} = {v!r} is not allowed; an integer is required")
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return int(x) if integer else x


def _pos(where, v):
    return _num(where, v, 0.0, lo_open=True)


# ------------------------------------------------------------------ materials
@dataclass(frozen=True)
class MaterialSpec:
    """One material of the data file (SI)."""

    name: str
    shape: str
    density: float
    shear_modulus: float
    poisson: float
    sieve: SieveClasses | None = None
    bulk_density_measured: float | None = None
    assumed: tuple = ()


@dataclass(frozen=True)
class InteractionSpec:
    pair: tuple
    sliding: float
    rolling: float
    restitution: float


@dataclass(frozen=True)
class MaterialSet:
    """Materials and their pair interactions (``"average"`` friction already resolved)."""

    materials: dict
    interactions: dict  # (a, b) sorted names -> InteractionSpec
    source: str = ""

    def interaction(self, a: str, b: str) -> InteractionSpec:
        key = tuple(sorted((a, b)))
        if key not in self.interactions:
            raise ConfigError(f"no interaction for the pair {list(key)} in {self.source}")
        return self.interactions[key]

    def with_interaction(self, a: str, b: str, **values) -> "MaterialSet":
        """A copy with the pair's sliding / rolling / restitution replaced (checked);
        pairs set to ``"average"`` in the data file follow their partners."""
        key = tuple(sorted((a, b)))
        if key not in self.interactions:
            raise ConfigError(f"interaction pair {list(key)} is not defined; defined: {[list(k) for k in self.interactions]}")
        for name, v in values.items():
            if name not in ("sliding", "rolling", "restitution"):
                raise ConfigError(f"interaction key {name!r} is not allowed; use sliding, rolling, restitution")
            _check_coeff(f"interaction {list(key)} {name}", v, name)
        raw = dict(self._raw)
        raw[key] = dict(raw[key], **values)
        return _resolve(self.materials, raw, self.source)


def _check_coeff(where, v, name):
    if name == "restitution":
        return _num(where, v, 0.0, 1.0, lo_open=True)
    return _num(where, v, 0.0, 10.0)


def _resolve(materials, raw, source) -> MaterialSet:
    out = {}
    for key, r in raw.items():
        vals = {}
        for name in ("sliding", "rolling", "restitution"):
            v = r[name]
            if v == "average":
                a, b = key
                try:
                    va, vb = raw[(a, a)][name], raw[(b, b)][name]
                except KeyError:
                    raise ConfigError(f"{source}: interaction {list(key)} {name} = 'average' needs the pairs "
                                      f"[{a}, {a}] and [{b}, {b}]") from None
                if "average" in (va, vb):
                    raise ConfigError(f"{source}: 'average' of an 'average' in interaction {list(key)}")
                v = 0.5 * (va + vb)
            vals[name] = _check_coeff(f"{source}: interaction {list(key)} {name}", v, name)
        out[key] = InteractionSpec(key, **vals)
    ms = MaterialSet(materials, out, source)
    object.__setattr__(ms, "_raw", raw)
    return ms


def load_materials(path=ASSETS / "materials.toml") -> MaterialSet:
    """Read a materials file (see ``assets/paper/materials.toml``)."""
    data = read_toml(path)
    src = str(path)
    unknown = set(data) - {"materials", "interactions"}
    if unknown:
        raise ConfigError(f"{src}: unknown top-level keys {sorted(unknown)}; allowed: materials, interactions")
    mats = {}
    for name, m in data.get("materials", {}).items():
        where = f"{src}: materials.{name}"
        allowed = {"shape", "density", "density_measured", "shear_modulus", "poisson", "bulk_density_measured",
                   "assumed", "sieve"}
        if set(m) - allowed:
            raise ConfigError(f"{where}: unknown keys {sorted(set(m) - allowed)}; allowed: {sorted(allowed)}")
        shape = m.get("shape", "sphere")
        if shape not in SHAPES:
            raise ConfigError(f"{where}.shape = {shape!r} is not allowed; use one of {list(SHAPES)}")
        sieve = None
        if "sieve" in m:
            s = m["sieve"]
            if set(s) - {"lower_mm", "upper_mm", "mass_fraction", "assumed"}:
                raise ConfigError(f"{where}.sieve: unknown keys {sorted(set(s) - {'lower_mm', 'upper_mm', 'mass_fraction', 'assumed'})}")
            try:
                sieve = SieveClasses(tuple(_pos(f"{where}.sieve.lower_mm", v) / 1000.0 for v in s["lower_mm"]),
                                     tuple(_pos(f"{where}.sieve.upper_mm", v) / 1000.0 for v in s["upper_mm"]),
                                     tuple(s["mass_fraction"]))
            except KeyError as e:
                raise ConfigError(f"{where}.sieve: missing key {e}") from None
            except ValueError as e:
                raise ConfigError(f"{where}.sieve: {e}") from None
        elif shape != "wall":
            raise ConfigError(f"{where}: a particle material needs a [sieve] table")
        _check_assumed(where, m)
        mats[name] = MaterialSpec(
            name, shape, _pos(f"{where}.density", m.get("density")), _pos(f"{where}.shear_modulus", m.get("shear_modulus")),
            _num(f"{where}.poisson", m.get("poisson"), -1.0, 0.5, lo_open=True), sieve,
            None if "bulk_density_measured" not in m else _pos(f"{where}.bulk_density_measured", m["bulk_density_measured"]),
            tuple(m.get("assumed", ())))
    raw = {}
    for k, it in enumerate(data.get("interactions", [])):
        where = f"{src}: interactions[{k}]"
        allowed = {"pair", "sliding", "rolling", "restitution", "assumed"}
        if set(it) - allowed:
            raise ConfigError(f"{where}: unknown keys {sorted(set(it) - allowed)}; allowed: {sorted(allowed)}")
        pair = it.get("pair")
        if not (isinstance(pair, list) and len(pair) == 2 and all(p in mats for p in pair)):
            raise ConfigError(f"{where}.pair = {pair!r} must name two materials of {sorted(mats)}")
        missing = {"sliding", "rolling", "restitution"} - set(it)
        if missing:
            raise ConfigError(f"{where}: missing keys {sorted(missing)}")
        _check_assumed(where, it)
        raw[tuple(sorted(pair))] = {n: it[n] for n in ("sliding", "rolling", "restitution")}
    return _resolve(mats, raw, src)


def _check_assumed(where, table):
    a = table.get("assumed", [])
    if not isinstance(a, list) or any(k not in table for k in a):
        raise ConfigError(f"{where}.assumed = {a!r} must list keys of this table")


# ------------------------------------------------------------------ rigs
_SUFFIX = (("_kg_per_s", 1.0), ("_m_per_s", 1.0), ("_mm", 1000.0), ("_deg", 180.0 / math.pi), ("_s", 1.0))  # divisors


def _si_table(where, table: dict, cls):
    """Map a data-file table (unit suffixes) onto the SI fields of ``cls``."""
    names = {f.name for f in fields(cls)}
    out = {}
    for key, v in table.items():
        if key == "assumed":
            continue
        name, factor = key, None
        for suf, fac in _SUFFIX:
            if key.endswith(suf):
                name, factor = key[: -len(suf)], fac
                break
        if name not in names:
            allowed = sorted(k for k in _file_keys(cls))
            raise ConfigError(f"{where}: unknown key {key!r}; allowed: {allowed}")
        out[name] = v / factor if factor is not None and not isinstance(v, (list, str, bool)) else v
    return out


_UNITS = {}


def _file_keys(cls):
    return [f.name + _UNITS.get((cls.__name__, f.name), "") for f in fields(cls)]


def _units(cls, **units):
    for k, v in units.items():
        _UNITS[(cls.__name__, k)] = v
    return cls


@dataclass(frozen=True)
class BulkDensityRig:
    """Cylinder (inner diameter, height, m) filled by pouring and struck level."""

    inner_diameter: float = 0.2
    height: float = 0.2
    overfill: float = 1.25
    packing_fraction: float = 0.6
    pour_rate: float = 15.0
    drop_height: float = 0.03

    def __post_init__(self):
        _pos("bulk_density.inner_diameter", self.inner_diameter)
        _pos("bulk_density.height", self.height)
        _num("bulk_density.overfill", self.overfill, 1.0, 3.0)
        _num("bulk_density.packing_fraction", self.packing_fraction, 0.05, 0.9)
        _pos("bulk_density.pour_rate", self.pour_rate)
        _num("bulk_density.drop_height", self.drop_height, 0.0, 2.0)


@dataclass(frozen=True)
class LedgeRig:
    """Ledge box L x W x H (m) with the +x end wall as door, lifted at ``door_speed``."""

    length: float = 0.2
    width: float = 0.14
    height: float = 0.2
    fill_level: float = 0.95
    packing_fraction: float = 0.6
    pour_rate: float = 15.0
    drop_height: float = 0.03
    door_speed: float = 0.2
    door_lift: float = 0.21
    roi_margin: float = 0.015

    def __post_init__(self):
        for n in ("length", "width", "height", "pour_rate", "door_speed", "door_lift"):
            _pos(f"ledge.{n}", getattr(self, n))
        _num("ledge.fill_level", self.fill_level, 0.05, 2.0)
        _num("ledge.packing_fraction", self.packing_fraction, 0.05, 0.9)
        _num("ledge.drop_height", self.drop_height, 0.0, 2.0)
        _num("ledge.roi_margin", self.roi_margin, 0.0, 0.45 * self.length)


@dataclass(frozen=True)
class BinRig:
    """Quasi-3D bin (width x, depth y, height z; m) filled from a tilting bucket."""

    width: float = 1.0
    depth: float = 0.3
    height: float = 0.7
    bucket_diameter: float = 0.3
    bucket_height: float = 0.29
    bucket_gap: float = 0.1
    tilt: float = math.radians(150.0)
    tilt_time: float = 2.0
    fill_level: float = 0.85
    packing_fraction: float = 0.6
    pour_rate: float = 30.0
    drop_height: float = 0.02
    layers: tuple = ("sinter", "pellet", "sinter")
    roi_margin: float = 0.05
    tile: float = 0.1
    min_occupancy: float = 0.2

    def __post_init__(self):
        for n in ("width", "depth", "height", "bucket_diameter", "bucket_height", "tilt_time", "pour_rate", "tile"):
            _pos(f"bin.{n}", getattr(self, n))
        _num("bin.bucket_gap", self.bucket_gap, 0.0, 5.0)
        _num("bin.tilt", self.tilt, 0.0, math.pi, lo_open=True)
        _num("bin.fill_level", self.fill_level, 0.05, 1.0)
        _num("bin.packing_fraction", self.packing_fraction, 0.05, 0.9)
        _num("bin.drop_height", self.drop_height, 0.0, 2.0)
        _num("bin.roi_margin", self.roi_margin, 0.0, 0.45 * self.width)
        _num("bin.min_occupancy", self.min_occupancy, 0.0, 1.0)
        if not isinstance(self.layers, (list, tuple)) or not self.layers or not all(isinstance(s, str) for s in self.layers):
            raise ConfigError(f"bin.layers = {self.layers!r} must be a non-empty list of material names")
        object.__setattr__(self, "layers", tuple(self.layers))
        if self.bucket_diameter > self.width:
            raise ConfigError(f"bin.bucket_diameter = {self.bucket_diameter} m exceeds the bin width {self.width} m")


_units(BulkDensityRig, inner_diameter="_mm", height="_mm", pour_rate="_kg_per_s", drop_height="_mm")
_units(LedgeRig, length="_mm", width="_mm", height="_mm", pour_rate="_kg_per_s", drop_height="_mm",
       door_speed="_m_per_s", door_lift="_mm", roi_margin="_mm")
_units(BinRig, width="_mm", depth="_mm", height="_mm", bucket_diameter="_mm", bucket_height="_mm", bucket_gap="_mm",
       tilt="_deg", tilt_time="_s", pour_rate="_kg_per_s", drop_height="_mm", roi_margin="_mm", tile="_mm")
RIG_CLASSES = {"bulk_density": BulkDensityRig, "ledge": LedgeRig, "bin": BinRig}


def rig_from_table(kind: str, table: dict, where: str = "", base=None):
    """A rig dataclass from a data-file table (unit suffixes), on top of ``base`` if given."""
    cls = RIG_CLASSES[kind]
    vals = _si_table(where or kind, table, cls)
    try:
        return replace(base, **vals) if base is not None else cls(**vals)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where or kind}: {e}") from None


def load_rigs(path=ASSETS / "rigs.toml") -> dict:
    """Read a rigs file into ``{"bulk_density": BulkDensityRig, "ledge": LedgeRig, "bin": BinRig}``."""
    data = read_toml(path)
    unknown = set(data) - set(RIG_CLASSES)
    if unknown:
        raise ConfigError(f"{path}: unknown tables {sorted(unknown)}; allowed: {sorted(RIG_CLASSES)}")
    out = {}
    for kind in RIG_CLASSES:
        t = data.get(kind, {})
        _check_assumed(f"{path}: {kind}", t)
        out[kind] = rig_from_table(kind, t, f"{path}: {kind}")
    return out


def load_kpis(path=ASSETS / "kpis.toml") -> dict:
    """Experimental KPIs: ``{table: {name: (mean, ci95)}}``."""
    data = read_toml(path)
    out = {}
    for table, entries in data.items():
        out[table] = {}
        for name, v in entries.items():
            if not (isinstance(v, dict) and set(v) == {"mean", "ci95"}):
                raise ConfigError(f"{path}: {table}.{name} must be {{ mean = ..., ci95 = ... }}")
            out[table][name] = (_num(f"{table}.{name}.mean", v["mean"]), _num(f"{table}.{name}.ci95", v["ci95"], 0.0))
    return out


# ------------------------------------------------------------------ stages and rig scenes
@dataclass(frozen=True)
class StageSettings:
    """When a stage ends: kinetic energy per unit mass (J/kg) below ``ke_threshold`` for
    ``hold`` seconds, checked every ``check_interval`` s, or at the stage's time cap."""

    ke_threshold: float = 1e-4
    hold: float = 0.1
    check_interval: float = 0.01
    pour_cap: float = 5.0
    settle_cap: float = 1.5
    drain_cap: float = 4.0

    def __post_init__(self):
        for f in fields(self):
            _pos(f"stages.{f.name}", getattr(self, f.name))
        if self.hold < self.check_interval:
            raise ConfigError(f"stages.hold = {self.hold} s must be >= stages.check_interval = {self.check_interval} s")


_units(StageSettings, hold="_s", check_interval="_s", pour_cap="_s", settle_cap="_s", drain_cap="_s")


@dataclass(frozen=True)
class RigConfig:
    """Everything one rig run needs (SI)."""

    kind: str
    materials: MaterialSet
    geometry: object
    material: str = "pellet"
    coarse: float = 1.0
    seed: int = 1
    stages: StageSettings = field(default_factory=StageSettings)
    mm_per_px: float | None = None
    output_interval: float = 0.1
    dt: float | None = None
    rayleigh_fraction: float = 0.2

    def __post_init__(self):
        if self.kind not in RIG_TYPES:
            raise ConfigError(f"rig type = {self.kind!r} is not allowed; use one of {list(RIG_TYPES)}")
        _num("rig.coarse", self.coarse, 0.1, 20.0)
        _num("rig.seed", self.seed, 0, integer=True)
        _pos("output.interval", self.output_interval)
        _num("options.rayleigh_fraction", self.rayleigh_fraction, 0.01, 0.4)
        if self.mm_per_px is not None:
            _pos("camera.mm_per_px", self.mm_per_px)
        needed = self.geometry.layers if self.kind == "bin_mixture" else (self.material,)
        for name in needed:
            m = self.materials.materials.get(name)
            if m is None or m.shape == "wall":
                raise ConfigError(f"rig material {name!r} is not a particle material of {self.materials.source}; "
                                  f"choose from {[k for k, v in self.materials.materials.items() if v.shape != 'wall']}")
        if "geometry" not in self.materials.materials:
            raise ConfigError(f"{self.materials.source} has no 'geometry' material (the rigs' walls)")


_RIG_KEYS = {"type", "materials", "rigs", "material", "coarse", "seed"}
_SCENE_TOP = {"rig", "geometry", "interactions", "stages", "camera", "output", "options"}


def rig_config_from_dict(data: dict, base_dir: Path = Path("."), source: str = "scene") -> RigConfig:
    """A :class:`RigConfig` from a scene file's tables (see ``assets/scenes/ledge.toml``)."""
    unknown = set(data) - _SCENE_TOP
    if unknown:
        raise ConfigError(f"{source}: unknown top-level tables {sorted(unknown)}; allowed: {sorted(_SCENE_TOP)}")
    rig = data.get("rig", {})
    if set(rig) - _RIG_KEYS:
        raise ConfigError(f"{source}: [rig] unknown keys {sorted(set(rig) - _RIG_KEYS)}; allowed: {sorted(_RIG_KEYS)}")
    kind = rig.get("type")
    if kind not in RIG_TYPES:
        raise ConfigError(f"{source}: rig.type = {kind!r} is not allowed; use one of {list(RIG_TYPES)}")

    def path_of(key, default):
        p = rig.get(key)
        return default if p is None else (base_dir / p).resolve()

    mats = load_materials(path_of("materials", ASSETS / "materials.toml"))
    for k, it in enumerate(data.get("interactions", [])):
        if not isinstance(it, dict) or "pair" not in it or set(it) - {"pair", "sliding", "rolling", "restitution"}:
            raise ConfigError(f"{source}: interactions[{k}] needs pair and some of sliding, rolling, restitution")
        vals = {n: it[n] for n in ("sliding", "rolling", "restitution") if n in it}
        mats = mats.with_interaction(*it["pair"], **vals)
    rigs = load_rigs(path_of("rigs", ASSETS / "rigs.toml"))
    geom_kind = "bin" if kind == "bin_mixture" else kind
    geometry = rig_from_table(geom_kind, data.get("geometry", {}), f"{source}: [geometry]", base=rigs[geom_kind])
    st = data.get("stages", {})
    stages = StageSettings(**_si_table(f"{source}: [stages]", st, StageSettings))
    cam = data.get("camera", {})
    if set(cam) - {"mm_per_px"}:
        raise ConfigError(f"{source}: [camera] allows only mm_per_px")
    out = data.get("output", {})
    if set(out) - {"interval_s"}:
        raise ConfigError(f"{source}: [output] allows only interval_s")
    opts = data.get("options", {})
    if set(opts) - {"dt", "rayleigh_fraction"}:
        raise ConfigError(f"{source}: [options] unknown keys {sorted(set(opts) - {'dt', 'rayleigh_fraction'})}; "
                          "allowed: dt (s), rayleigh_fraction (of the smallest sphere's Rayleigh time, 0.01 to 0.4)")
    if "dt" in opts and "rayleigh_fraction" in opts:
        raise ConfigError(f"{source}: [options] gives both dt and rayleigh_fraction; give one")
    try:
        return RigConfig(kind=kind, materials=mats, geometry=geometry, material=rig.get("material", "pellet"),
                         coarse=rig.get("coarse", 1.0), seed=rig.get("seed", 1), stages=stages,
                         mm_per_px=cam.get("mm_per_px"), output_interval=out.get("interval_s", 0.1),
                         dt=None if "dt" not in opts else _pos("options.dt", opts["dt"]),
                         rayleigh_fraction=opts.get("rayleigh_fraction", 0.2))
    except TypeError as e:
        raise ConfigError(f"{source}: {e}") from None


def load_rig_scene(path) -> RigConfig:
    """Read a rig scene file (a TOML file with a ``[rig]`` table)."""
    path = Path(path)
    return rig_config_from_dict(read_toml(path), path.parent, str(path))
