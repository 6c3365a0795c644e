"""The calibrated sets as files the rigs and scenes read.

For each calibrated set N, ``calibrated/set_NN.toml`` is the campaign's materials file
(the layout of ``assets/paper/materials.toml``) with the calibrated particle densities and
particle-particle friction written in: a scene uses it with ``materials = "..."``.
``calibrated/sets.toml`` lists the sets with their values.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{v!r} cannot be written to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"{type(v).__name__} cannot be written to TOML")


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps(data: dict, prefix: str = "") -> str:
    """TOML text of nested dicts, lists, arrays of tables and scalars.

    Examples
    --------
    >>> print(dumps({"a": 1, "t": {"b": [1.5, "x"]}, "rows": [{"c": True}]}).strip())
    a = 1
    <BLANKLINE>
    [t]
    b = [1.5, "x"]
    <BLANKLINE>
    [[rows]]
    c = true
    """
    lines = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict) and not _is_table_array(v)]
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines += ["", f"[{name}]", dumps(v, name + ".").rstrip("\n")]
        elif _is_table_array(v):
            for item in v:
                lines += ["", f"[[{name}]]", dumps(item, name + ".").rstrip("\n")]
    return "\n".join(line for line in lines if line is not None).lstrip("\n") + "\n"


def materials_for(materials_file: Path, params: dict) -> dict:
    """The materials file's data with a set's densities and particle-particle friction.

    ``params`` is a mixture run's parameters (``pellet``, ``sinter``, ``pellet_sinter`` as
    [sliding, rolling]; ``pellet_density``, ``sinter_density`` kg/m3).
    """
    with open(materials_file, "rb") as fh:
        data = tomllib.load(fh)
    data["materials"]["pellet"]["density"] = float(params["pellet_density"])
    data["materials"]["sinter"]["density"] = float(params["sinter_density"])
    pairs = {("pellet", "pellet"): params["pellet"], ("sinter", "sinter"): params["sinter"],
             ("pellet", "sinter"): params["pellet_sinter"]}
    for inter in data["interactions"]:
        key = tuple(sorted(inter["pair"]))
        if key in pairs:
            inter["sliding"], inter["rolling"] = (float(x) for x in pairs[key])
            inter["assumed"] = [a for a in inter.get("assumed", []) if a not in ("sliding", "rolling")]
    return data


def write_sets(folder: Path, campaign, sets: dict, nearest: tuple | None = None) -> list[Path]:
    """Write ``set_NN.toml`` per calibrated set and ``sets.toml``; returns the set files.

    Parameters
    ----------
    folder : Path
        ``DIR/calibrated``.
    campaign : Campaign
    sets : dict
        set number -> mixture params.
    nearest : tuple, optional
        (number, params, worst deviation in experimental CIs) of the set nearest to the
        experiments when none agrees: written as ``nearest_set.toml``, marked as not
        calibrated, and listed in ``sets.toml`` as ``nearest`` (never among ``sets``).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files, index = [], []
    extra = {}
    if nearest is not None and not sets:
        n, params, worst = nearest
        path = folder / "nearest_set.toml"
        path.write_text(f"# NOT a calibrated set: no set of campaign {campaign.name!r} agrees with every experimental KPI.\n"
                        f"# Set {n} is the nearest: its worst KPI lies {worst:.2f} experimental CIs from the experiment.\n"
                        + dumps(materials_for(campaign.materials_file, params)), encoding="utf-8")
        extra["nearest"] = dict(set=int(n), materials=path.name, worst_deviation_ci=float(worst), agrees=False)
    note = ("demonstration at coarse scale: not a calibration" if campaign.demonstration else "calibrated")
    for n, params in sorted(sets.items()):
        path = folder / f"set_{int(n):02d}.toml"
        header = (f"# Calibrated set {n} of campaign {campaign.name!r} ({note}).\n"
                  "# The campaign's materials file with the calibrated densities and particle-particle friction.\n")
        path.write_text(header + dumps(materials_for(campaign.materials_file, params)), encoding="utf-8")
        files.append(path)
        index.append(dict(set=int(n), materials=path.name, pellet_density=params["pellet_density"],
                          sinter_density=params["sinter_density"], pellet=dict(zip(("sliding", "rolling"), params["pellet"])),
                          sinter=dict(zip(("sliding", "rolling"), params["sinter"])),
                          pellet_sinter=dict(zip(("sliding", "rolling"), params["pellet_sinter"]))))
    text = f"# Calibrated sets of campaign {campaign.name!r} ({note}); friction: [sliding, rolling].\n"
    body = {"campaign": campaign.name, "demonstration": campaign.demonstration, **extra}
    if index:
        body["sets"] = index
    (folder / "sets.toml").write_text(text + dumps(body), encoding="utf-8")
    return files
