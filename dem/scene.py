"""Scene files: a TOML description of a simulation, read into :class:`ModelBuilder` calls.

A scene file is a saved call of the builder; every key is checked, and a wrong key
or value raises :class:`SceneError` naming it (``walls[2].center``, ...). Lengths in
m, times in s, angles in rad. Example (``assets/scenes/drop.toml``)::

    [simulation]
    duration = 0.2            # s
    output_interval = 0.05    # s, snapshot spacing
    gravity = [0.0, 0.0, -9.81]
    seed = 1
    worlds = 1                # replicas of the scene, each with its own seed
    max_removed_fraction = 0.01   # share of a world's bodies that may leave the domain
                                  # (more: a warning; an error with dem run --strict)
    sphere_orientation = true     # integrate single spheres' orientation (false: kept as
                                  # placed; it enters no force, clumps always turn)

    [[materials]]
    name = "pellet"
    density = 3985.0
    shear_modulus = 1e8
    poisson = 0.25

    [[interactions]]
    pair = ["pellet", "pellet"]
    sliding = 0.5
    rolling = 0.3
    restitution = 0.42

    [[walls]]
    type = "box"              # plane | rect | box | cylinder | mesh
    material = "pellet"
    center = [0.0, 0.0, 0.1]
    half_extents = [0.05, 0.05, 0.1]
    open_faces = ["+z"]

    [[particles]]
    material = "pellet"
    shape = "sphere"          # or the name of a [[templates]] entry
    count = 200
    radius = [0.004, 0.006]   # one value, or [min, max] uniform
    placement = "random"      # random | lattice
    region = { type = "box", lo = [-0.045, -0.045, 0.01], hi = [0.045, 0.045, 0.19] }
"""

import math
import tomllib
from pathlib import Path

import numpy as np

from .builder import ModelBuilder
from .materials import Interaction, Material
from .motion import Motion
from .placement import lattice_in_box, random_in_box, random_in_cylinder
from .solver import SolverOptions


class SceneError(ValueError):
    """A scene file has an unknown key or a bad value."""


_TOP = {"simulation", "options", "materials", "interactions", "templates", "domain", "walls", "particles"}
_SIM = {"duration": True, "output_interval": False, "dt": False, "gravity": False, "seed": False, "worlds": False,
        "max_removed_fraction": False, "sphere_orientation": False}
_OPTIONS = {"force_dt", "integrator", "clip_attractive", "coulomb_spring_only", "rolling_cap_total", "eta_r", "f_r",
            "kr_factor", "skin", "cell_size"}
_MATERIAL = {"name": True, "density": True, "shear_modulus": True, "poisson": True, "rigid": False}
_INTERACTION = {"pair": True, "sliding": True, "rolling": True, "restitution": True}
_TEMPLATE = {"name": True, "builtin": False, "offsets": False, "radii": False}
_DOMAIN = {"lo": True, "hi": True}
_MOTION = {"translation": False, "rotation": False, "pivot": False, "axis": False}
_WALL_COMMON = {"type": True, "material": True, "name": False, "motion": False}
_WALL = {
    "plane": {"point": True, "normal": True},
    "rect": {"center": True, "u": True, "v": True, "half_u": True, "half_v": True},
    "box": {"center": True, "half_extents": True, "open_faces": False, "axes": False},
    "cylinder": {"center": True, "radius": True, "height": True, "axis": False, "bottom": False, "top": False},
    "mesh": {"file": True, "scale": False},
}
_PARTICLES = {"material": True, "shape": False, "count": True, "radius": False, "diameter": False,
              "placement": False, "region": True, "velocity": False, "spacing": False, "orientation": False}
_REGION = {"box": {"type": True, "lo": True, "hi": True},
           "cylinder": {"type": True, "center": True, "radius": True, "z_lo": True, "z_hi": True}}


def _check_keys(where: str, table, spec) -> None:
    if not isinstance(table, dict):
        raise SceneError(f"{where} must be a table, got {type(table).__name__} {table!r}")
    allowed = set(spec)
    for key in table:
        if key not in allowed:
            raise SceneError(f"{where}: unknown key '{key}'; allowed keys: {sorted(allowed)}")
    if isinstance(spec, dict):
        for key, required in spec.items():
            if required and key not in table:
                raise SceneError(f"{where}: missing required key '{key}'")


def _wrap(where: str, fn, *args, **kwargs):
    """Call a builder function; re-raise its ValueError with the scene location."""
    try:
        return fn(*args, **kwargs)
    except SceneError:
        raise
    except (ValueError, TypeError) as e:
        raise SceneError(f"{where}: {e}") from None


def _motion(where, spec) -> Motion | None:
    if spec is None:
        return None
    _check_keys(where, spec, _MOTION)
    return _wrap(where, Motion, translation=[tuple(e) for e in spec.get("translation", [])],
                 rotation=[tuple(e) for e in spec.get("rotation", [])], pivot=tuple(spec.get("pivot", (0, 0, 0))),
                 axis=tuple(spec.get("axis", (0, 0, 1))))


class Scene:
    """A parsed scene: simulation settings plus a function that fills a builder.

    Use :func:`load_scene` to read a file, then :meth:`build` for (model, state)
    and :attr:`options` for the solver options.
    """

    def __init__(self, data: dict, base_dir: Path):
        self.base_dir = base_dir
        _check_keys("scene", data, _TOP)
        for key in ("simulation", "materials", "particles"):
            if key not in data:
                raise SceneError(f"scene: missing required table [{key}]" if key == "simulation"
                                 else f"scene: missing required array [[{key}]]")
        sim = data["simulation"]
        _check_keys("simulation", sim, _SIM)
        self.duration = _wrap("simulation.duration", _positive, sim["duration"])
        self.output_interval = _wrap("simulation.output_interval", _positive, sim.get("output_interval", self.duration))
        self.seed = _integer("simulation.seed", sim.get("seed", 0))
        self.worlds = _integer("simulation.worlds", sim.get("worlds", 1))
        if self.worlds < 1:
            raise SceneError(f"simulation.worlds = {self.worlds} is not allowed; it must be >= 1")
        self.gravity = tuple(_wrap("simulation.gravity", _vec3, sim.get("gravity", [0.0, 0.0, -9.81])))
        self.sphere_orientation = _boolean("simulation.sphere_orientation", sim.get("sphere_orientation", True))
        self.max_removed_fraction = None
        if "max_removed_fraction" in sim:
            v = _number("simulation.max_removed_fraction", sim["max_removed_fraction"])
            if not 0.0 <= v <= 1.0:
                raise SceneError(f"simulation.max_removed_fraction = {v:g} is not allowed; it must lie in [0, 1]")
            self.max_removed_fraction = v
        if not isinstance(data["particles"], list) or not data["particles"]:
            raise SceneError(f"scene: particles = {data['particles']!r} holds no particle group, so there are no "
                             "particles; add at least one [[particles]] table")
        if not isinstance(data["materials"], list) or not data["materials"]:
            raise SceneError(f"scene: materials = {data['materials']!r} holds no material; add at least one "
                             "[[materials]] table")
        opts = dict(data.get("options", {}))
        _check_keys("options", opts, _OPTIONS)
        for key in ("eta_r", "f_r", "kr_factor", "skin", "cell_size"):
            if key in opts:
                _number(f"options.{key}", opts[key])
        for key in ("force_dt", "clip_attractive", "coulomb_spring_only", "rolling_cap_total"):
            if key in opts:
                _boolean(f"options.{key}", opts[key])
        if "dt" in sim:
            _number("simulation.dt", sim["dt"])
        if "dt" in sim:
            opts["dt"] = sim["dt"]
        self.options = _wrap("options", SolverOptions, **opts)
        self.data = data

    def included_files(self) -> list[Path]:
        """Files the scene refers to (mesh files of its walls), as the loader resolves them."""
        out = []
        for w in self.data.get("walls", []):
            if isinstance(w, dict) and w.get("type") == "mesh" and isinstance(w.get("file"), str):
                path = Path(w["file"])
                out.append(path if path.is_absolute() else self.base_dir / path)
        return out

    def build(self, device="cpu"):
        """Fill a :class:`ModelBuilder` and finalize it on ``device``; returns (model, state)."""
        b = self.builder()
        return _wrap("scene", b.finalize, device)

    def builder(self) -> ModelBuilder:
        d = self.data
        b = _wrap("simulation.gravity", ModelBuilder, gravity=self.gravity, sphere_orientation=self.sphere_orientation)
        for k, m in enumerate(d["materials"]):
            where = f"materials[{k}]"
            _check_keys(where, m, _MATERIAL)
            for key in ("density", "shear_modulus", "poisson"):
                _number(f"{where}.{key}", m[key])
            _wrap(where, lambda: b.add_material(Material(m["name"], m["density"], m["shear_modulus"], m["poisson"],
                                                         bool(m.get("rigid", False)))))
        for k, it in enumerate(d.get("interactions", [])):
            where = f"interactions[{k}]"
            _check_keys(where, it, _INTERACTION)
            for key in ("sliding", "rolling", "restitution"):
                _number(f"{where}.{key}", it[key])
            pair = it["pair"]
            if not isinstance(pair, list) or len(pair) != 2:
                raise SceneError(f"{where}.pair = {pair!r} must list two material names")
            a, c = (_wrap(f"{where}.pair", b.material_id, name) for name in pair)
            inter = _wrap(where, Interaction, it["sliding"], it["rolling"], it["restitution"])
            b.set_interaction(a, c, inter)
        templates = {}
        for k, t in enumerate(d.get("templates", [])):
            where = f"templates[{k}]"
            _check_keys(where, t, _TEMPLATE)
            if "builtin" in t:
                if t["builtin"] != "sinter":
                    raise SceneError(f"{where}.builtin = {t['builtin']!r} is not allowed; use 'sinter'")
                from .clump import sinter_template

                offsets, radii = sinter_template()
            else:
                if "offsets" not in t or "radii" not in t:
                    raise SceneError(f"{where}: give either 'builtin' or both 'offsets' and 'radii'")
                offsets, radii = t["offsets"], t["radii"]
            templates[t["name"]] = _wrap(where, b.add_template, t["name"], offsets, radii)
        dom = d.get("domain")
        lo = hi = None
        if dom is not None:
            _check_keys("domain", dom, _DOMAIN)
            lo, hi = dom["lo"], dom["hi"]
        rng = np.random.default_rng(self.seed)
        for w in range(self.worlds):
            world = _wrap("domain", b.add_world, lo, hi)
            for k, wall in enumerate(d.get("walls", [])):
                self._add_wall(b, world, f"walls[{k}]", wall)
            for k, p in enumerate(d["particles"]):
                self._add_particles(b, world, f"particles[{k}]", p, templates, rng)
        return b

    def _add_wall(self, b, world, where, w):
        if not isinstance(w, dict) or w.get("type") not in _WALL:
            kind = w.get("type") if isinstance(w, dict) else w
            raise SceneError(f"{where}.type = {kind!r} is not allowed; use one of {list(_WALL)}")
        kind = w["type"]
        _check_keys(where, w, {**_WALL_COMMON, **_WALL[kind]})
        mat = _wrap(f"{where}.material", b.material_id, w["material"])
        motion = _motion(f"{where}.motion", w.get("motion"))
        name = w.get("name", "")
        if kind == "plane":
            _wrap(where, b.add_plane, world, w["point"], w["normal"], mat, motion, name)
        elif kind == "rect":
            _wrap(where, b.add_rect, world, w["center"], w["u"], w["v"], w["half_u"], w["half_v"], mat, motion, name)
        elif kind == "box":
            _wrap(where, b.add_box, world, w["center"], w["half_extents"], mat, tuple(w.get("open_faces", ())),
                  w.get("axes"), motion, name)
        elif kind == "cylinder":
            _wrap(where, b.add_cylinder, world, w["center"], w["radius"], w["height"], mat, tuple(w.get("axis", (0, 0, 1))),
                  bool(w.get("bottom", False)), bool(w.get("top", False)), motion, name)
        else:
            path = Path(w["file"])
            if not path.is_absolute():
                path = self.base_dir / path
            _wrap(where, b.add_mesh_file, world, path, mat, float(w.get("scale", 1.0)), motion, name)

    def _add_particles(self, b, world, where, p, templates, rng):
        _check_keys(where, p, _PARTICLES)
        mat = _wrap(f"{where}.material", b.material_id, p["material"])
        n = p["count"]
        if not isinstance(n, int) or n < 1:
            raise SceneError(f"{where}.count = {n!r} is not allowed; a positive integer is required")
        if ("radius" in p) == ("diameter" in p):
            raise SceneError(f"{where}: give exactly one of 'radius' or 'diameter'")
        size = p.get("radius", None)
        factor = 1.0
        if size is None:
            size, factor = p["diameter"], 0.5
        if isinstance(size, list):
            if len(size) != 2 or not all(isinstance(v, (int, float)) and v > 0 for v in size) or size[1] < size[0]:
                raise SceneError(f"{where}: size range {size!r} must be [min, max] with 0 < min <= max")
            radii = factor * rng.uniform(size[0], size[1], n)
        elif isinstance(size, (int, float)) and size > 0:
            radii = np.full(n, factor * float(size))
        else:
            raise SceneError(f"{where}: size {size!r} must be a positive number or [min, max]")
        shape = p.get("shape", "sphere")
        if shape != "sphere" and shape not in templates:
            raise SceneError(f"{where}.shape = {shape!r} is not allowed; use 'sphere' or one of {sorted(templates)}")
        # a clump is placed by its bounding sphere: radius * (template extent)
        extent = 1.0
        if shape != "sphere":
            tpl = b.templates[templates[shape]]
            scale_to_r = 1.0 / (3.0 * tpl.volume / (4.0 * math.pi)) ** (1.0 / 3.0)  # scale for equal-volume radius 1
            extent = scale_to_r * float(np.max(np.linalg.norm(tpl.offsets, axis=1) + tpl.radii))
        region = p["region"]
        if not isinstance(region, dict) or region.get("type") not in _REGION:
            raise SceneError(f"{where}.region.type = {region.get('type') if isinstance(region, dict) else region!r} "
                             f"is not allowed; use one of {list(_REGION)}")
        _check_keys(f"{where}.region", region, _REGION[region["type"]])
        placement = p.get("placement", "random")
        if placement == "lattice":
            if region["type"] != "box":
                raise SceneError(f"{where}: lattice placement needs a box region")
            spacing = p.get("spacing", 2.0 * float(radii.max()) * extent * 1.05)
            pos = _wrap(where, lattice_in_box, region["lo"], region["hi"], spacing)
            if len(pos) < n:
                raise SceneError(f"{where}: the lattice holds {len(pos)} particles, fewer than count = {n}")
            pos = pos[:n]
        elif placement == "random":
            bound = radii * extent
            if region["type"] == "box":
                pos = _wrap(where, random_in_box, bound, region["lo"], region["hi"], rng=rng)
            else:
                pos = _wrap(where, random_in_cylinder, bound, region["center"], region["radius"], region["z_lo"],
                            region["z_hi"], rng=rng)
        else:
            raise SceneError(f"{where}.placement = {placement!r} is not allowed; use 'random' or 'lattice'")
        vel = p.get("velocity")
        vels = None if vel is None else np.tile(np.asarray(_wrap(f"{where}.velocity", _vec3, vel)), (n, 1))
        if shape == "sphere":
            _wrap(where, b.add_spheres, world, pos, radii, mat, velocities=vels)
        else:
            tpl = b.templates[templates[shape]]
            scales = radii / (3.0 * tpl.volume / (4.0 * math.pi)) ** (1.0 / 3.0)
            q = rng.normal(size=(n, 4)) if p.get("orientation", "random") == "random" else None
            _wrap(where, b.add_clumps, world, templates[shape], pos, scales, mat, orientations=q, velocities=vels)


def _shown(v) -> str:
    """A TOML value as the user wrote it: strings in double quotes."""
    return '"' + v + '"' if isinstance(v, str) else repr(v)


def _number(where: str, v) -> float:
    """``v`` as a float, or a SceneError naming ``where`` when it is not a number."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SceneError(f"{where} must be a number, got {_shown(v)}")
    return float(v)


def _boolean(where: str, v) -> bool:
    """``v`` if it is true or false, or a SceneError naming ``where`` (not 0, 1 or a string)."""
    if not isinstance(v, bool):
        raise SceneError(f"{where} must be true or false, got {_shown(v)}")
    return v


def _integer(where: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise SceneError(f"{where} must be an integer, got {_shown(v)}")
    return v


def _positive(v):
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"{v!r} is not allowed; a positive number is required")
    return float(v)


def _vec3(v):
    if not isinstance(v, list) or len(v) != 3 or not all(isinstance(c, (int, float)) and not isinstance(c, bool)
                                                         for c in v):
        raise ValueError(f"{v!r} is not a vector of 3 numbers")
    return v


def load_scene(path) -> Scene:
    """Read and check a scene file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise SceneError(f"scene file {path} does not exist") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{path} is not valid TOML: {e}") from None
    return Scene(data, path.parent)
