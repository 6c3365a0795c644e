"""Result tables (``aor.csv``, ``rsd.csv``) and the replicate summary (``summary.json``) of a folder."""

from __future__ import annotations

import csv
import json
import math

from imaging.stats import summarize

AOR_COLUMNS = ("file", "aor_deg", "aor_left_deg", "aor_right_deg", "residual_px", "band", "status")
RSD_COLUMNS = ("file", "rsd_pellet", "rsd_sinter", "lacey", "tiles_kept", "tiles_dropped", "status")
#: The numeric columns summarised over a folder's images (its replicates).
AOR_METRICS = ("aor_deg", "aor_left_deg", "aor_right_deg", "residual_px")
RSD_METRICS = ("rsd_pellet", "rsd_sinter", "lacey", "tiles_kept", "tiles_dropped")


def status_of(error, result=None):
    """``"ok"``; ``"suspect: <reasons>"`` for a result that did not pass the quality gates;
    or ``"<code>: <reason>"`` for an error (code from the exception's ``status``).

    Examples
    --------
    >>> from imaging.errors import NoEdgeError
    >>> from imaging.results import status_of
    >>> status_of(NoEdgeError("flat"))
    'no_edge: flat'
    """
    if error is not None:
        return f"{getattr(error, 'status', 'error')}: {error}"
    if result is not None and result.status != "ok":
        return f"{result.status}: {'; '.join(result.reasons)}"
    return "ok"


def aor_row(file, result=None, error=None):
    """One ``aor.csv`` row (a dict) for a measured image, or for one that failed with ``error``."""
    row = dict.fromkeys(AOR_COLUMNS, math.nan)
    row.update(file=str(file), band="", status=status_of(error, result))
    if result is not None:
        lo, hi = result.band
        row.update(aor_deg=result.aor_deg, aor_left_deg=result.aor_left_deg, aor_right_deg=result.aor_right_deg,
                   residual_px=result.residual_px, band=f"{lo:g}-{hi:g}")
    return row


def rsd_row(file, result=None, error=None):
    """One ``rsd.csv`` row (a dict) for a measured image, or for one that failed with ``error``."""
    row = dict.fromkeys(RSD_COLUMNS, math.nan)
    row.update(file=str(file), status=status_of(error, result))
    if result is not None:
        row.update(rsd_pellet=result.rsd_pellet, rsd_sinter=result.rsd_sinter, lacey=result.lacey,
                   tiles_kept=result.tiles_kept, tiles_dropped=result.tiles_dropped)
    return row


def _cell(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6f}"
    return value


def write_csv(path, rows, columns):
    """Write rows (dicts) with the given columns; NaN becomes an empty cell, floats get 6 decimals."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns))
        writer.writeheader()
        for row in rows:
            writer.writerow({c: _cell(row[c]) for c in columns})


def folder_summary(rows, metrics, *, settings=None):
    """Summary over a folder's images: per metric mean, std, n and 95% CI half-width of the ok rows.

    Only ``"ok"`` rows are summarised; ``left_out`` counts the others by status code
    (``suspect``, ``no_edge``, ...) and ``failed`` gives each one's status.

    Examples
    --------
    >>> from imaging.results import folder_summary
    >>> rows = [{"file": "a.png", "aor_deg": 40.0, "status": "ok"},
    ...         {"file": "b.png", "aor_deg": 42.0, "status": "ok"},
    ...         {"file": "c.png", "aor_deg": float("nan"), "status": "no_edge: flat"}]
    >>> s = folder_summary(rows, ["aor_deg"])
    >>> s["images"], s["measured"], s["metrics"]["aor_deg"]["mean"], s["left_out"]
    (3, 2, 41.0, {'no_edge': 1})
    """
    ok = [row for row in rows if row["status"] == "ok"]
    left_out = {}
    for row in rows:
        if row["status"] != "ok":
            code = row["status"].split(":", 1)[0]
            left_out[code] = left_out.get(code, 0) + 1
    return {
        "images": len(rows),
        "measured": len(ok),
        "left_out": left_out,
        "failed": {row["file"]: row["status"] for row in rows if row["status"] != "ok"},
        "metrics": {m: summarize([float(row[m]) for row in ok]) for m in metrics},
        "settings": settings or {},
    }


def write_summary(path, summary):
    """Write a summary dict (see :func:`folder_summary`) as JSON."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2, allow_nan=False)
        fh.write("\n")
