"""The campaign report: ``DIR/report/index.html`` with PNG figures of the paper's kinds.

Drawn from the ledger alone (decisions and runs), so it can be written at any time, also
for a campaign half done: AoR contour maps over sliding x rolling per material and rig
with the experimental CI band and the permissible region shaded, the picks marked; the
bulk-density iterations; the screening bars with 95% CIs against the experimental band;
the mixture matrix of RSDs and AoR with pass/fail; the run-to-run spread of the
replicates; the calibrated sets; the ledger's counts, failures and cost per run.
"""

from __future__ import annotations

import html
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from .ledger import FILE_NAME, Ledger

RIG_TITLES = {"ledge": "ledge test", "bin": "filling the bin"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> str:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path.name


def _fmt(x, digits=3) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}"


def _table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


# ------------------------------------------------------------------ figures
def contour_maps(d: dict, folder: Path) -> str:
    """The single stage of one material: per rig the mean AoR over the grid, the experimental
    CI band (dashed lines, hatched), the permissible region (shaded) and the picks."""
    plt = _plt()
    s, r = np.asarray(d["sliding"]), np.asarray(d["rolling"])
    fs, fr = np.asarray(d["fine_sliding"]), np.asarray(d["fine_rolling"])
    fine = np.asarray(d["permissible_surface"], float)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for ax, rig in zip(axes, ("ledge", "bin")):
        mean = np.asarray(d["aor"][rig]["mean"], float)
        lo, hi = d["experiments"][rig][0] - d["experiments"][rig][1], d["experiments"][rig][0] + d["experiments"][rig][1]
        finite = np.isfinite(mean)
        if finite.sum() >= 1:
            vmin, vmax = np.nanmin(mean), np.nanmax(mean)
            levels = np.linspace(min(vmin, lo) - 1e-6, max(vmax, hi) + 1e-6, 12)
            cs = ax.contourf(s, r, np.where(finite, mean, np.nan).T, levels=levels, cmap="viridis")
            fig.colorbar(cs, ax=ax, label="AoR [deg]")
            if np.nanmin(mean) < hi and np.nanmax(mean) > lo:
                ax.contour(s, r, mean.T, levels=[lo, hi], colors="white", linestyles="--", linewidths=1.2)
                ax.contourf(s, r, mean.T, levels=[lo, hi], colors="none", hatches=["//"])
        if fine.any():
            ax.contourf(fs, fr, fine.T, levels=[0.5, 1.5], colors=["red"], alpha=0.3)
        ss, rr = np.meshgrid(s, r, indexing="ij")
        ax.plot(ss.ravel(), rr.ravel(), "k.", ms=4)
        for label, p in d["picks"].items():
            ax.plot(p["sliding"], p["rolling"], "w*", ms=14, mec="k", clip_on=False, zorder=5)
            ax.annotate(label, (p["sliding"], p["rolling"]), textcoords="offset points", xytext=(6, 6), color="k",
                        fontweight="bold", annotation_clip=False, zorder=6)
        pad_s, pad_r = 0.04 * (s[-1] - s[0]), 0.04 * (r[-1] - r[0])
        ax.set_xlim(s[0] - pad_s, s[-1] + pad_s)
        ax.set_ylim(r[0] - pad_r, r[-1] + pad_r)
        ax.set(xlabel="sliding friction", ylabel="rolling friction",
               title=f"{d['material']}: {RIG_TITLES[rig]} (experiment {lo:.1f}-{hi:.1f} deg)")
    fig.suptitle("mean AoR of the replicates; dashed/hatched: experimental 95% CI; red: permissible region")
    return _save(fig, folder / f"single_{d['material']}.png")


def bulk_density_figure(decisions: dict, folder: Path) -> str:
    """The bulk-density iterations per material against the experimental band."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(decisions), figsize=(5.5 * len(decisions), 4), squeeze=False)
    for ax, (m, d) in zip(axes[0], decisions.items()):
        it = d.get("iterations", [])
        if d.get("target"):
            mean, ci = d["target"]
            ax.axhspan(mean - ci, mean + ci, color="tab:green", alpha=0.3, label="experiment 95% CI")
        for k, x in enumerate(it, 1):
            ax.errorbar(x["density"], x["mean"], yerr=0 if not math.isfinite(x["ci95"]) else x["ci95"], fmt="o",
                        color="tab:blue", capsize=3)
            ax.plot([x["density"]] * len(x["values"]), x["values"], "k.", ms=3)
            ax.annotate(str(k), (x["density"], x["mean"]), textcoords="offset points", xytext=(5, 5))
        ax.axvline(d["density"], color="tab:red", ls="--", label=f"decided {d['density']:.0f} kg/m3")
        ax.set(xlabel="particle density [kg/m3]", ylabel="bulk density [kg/m3]", title=f"{m}: {d['status']}")
        ax.legend(fontsize=8)
    return _save(fig, folder / "bulk_density.png")


def screen_figure(d: dict, folder: Path) -> str:
    """Mixture AoR of the nine combinations with 95% CIs against the experimental band."""
    plt = _plt()
    names = list(d["combinations"])
    means = [d["combinations"][n]["aor"]["mean"] for n in names]
    cis = [d["combinations"][n]["aor"]["ci95"] for n in names]
    fig, ax = plt.subplots(figsize=(8, 4))
    mean, ci = d["experiment"]
    ax.axhspan(mean - ci, mean + ci, color="tab:green", alpha=0.3, label="experiment 95% CI")
    colours = ["tab:red" if n == d["best"] else "tab:blue" for n in names]
    ax.bar(names, [m if math.isfinite(m) else 0 for m in means], color=colours,
           yerr=[c if math.isfinite(c) else 0 for c in cis], capsize=4)
    ax.set(ylabel="mixture AoR [deg]", title=f"screening: best {d['best']} (red)")
    ax.legend()
    return _save(fig, folder / "screen.png")


def mixture_figure(d: dict, folder: Path) -> str:
    """The mixture matrix: RSD of pellets and sinter and mixture AoR per set, pass/fail."""
    plt = _plt()
    s, r = d["sliding"], d["rolling"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
    for ax, kpi in zip(axes, ("rsd_pellet", "rsd_sinter", "aor")):
        grid = np.full((len(r), len(s)), np.nan)
        for n, x in d["sets"].items():
            i, j = divmod(int(n) - 1, len(s))
            grid[i, j] = x[kpi]["mean"]
        im = ax.imshow(grid, origin="lower", cmap="coolwarm", aspect="auto")
        fig.colorbar(im, ax=ax)
        for n, x in d["sets"].items():
            i, j = divmod(int(n) - 1, len(s))
            ok = d["pass"][str(n)][kpi]
            ax.text(j, i, f"set {n}\n{_fmt(x[kpi]['mean'])} +- {_fmt(x[kpi]['ci95'], 2)}\n{'pass' if ok else 'fail'}",
                    ha="center", va="center", fontsize=8, color="k" if ok else "0.4",
                    fontweight="bold" if int(n) in d["calibrated"] else "normal")
        mean, ci = d["experiments"][kpi]
        ax.set_xticks(range(len(s)), [f"{v:g}" for v in s])
        ax.set_yticks(range(len(r)), [f"{v:g}" for v in r])
        ax.set(xlabel="pellet-sinter sliding", ylabel="pellet-sinter rolling",
               title=f"{kpi}: experiment {mean:g} +- {ci:g}")
    fig.suptitle(f"mixture matrix ({d['combination']}); calibrated sets in bold: {d['calibrated'] or 'none'}")
    return _save(fig, folder / "mixture.png")


# ------------------------------------------------------------------ page
def _spread_rows(runs) -> list:
    groups = defaultdict(list)
    for run in runs:
        if run.ok and run.kpis:
            point = (run.stage, run.rig, run.subject, tuple(sorted((k, str(v)) for k, v in run.params.items())))
            groups[point].append(run.kpis)
    by_rig = defaultdict(lambda: defaultdict(list))
    for (stage, rig, _, _), values in groups.items():
        if len(values) < 2:
            continue
        for kpi in ("aor", "bulk_density", "rsd_pellet", "rsd_sinter"):
            v = [x[kpi] for x in values if kpi in x and math.isfinite(x[kpi])]
            if len(v) >= 2:
                by_rig[(stage, rig)][kpi].append((max(v) - min(v), float(np.std(v, ddof=1)), len(v)))
    rows = []
    for (stage, rig), kpis in sorted(by_rig.items()):
        for kpi, vals in kpis.items():
            spreads, stds, ns = zip(*vals)
            rows.append([stage, rig, kpi, len(vals), int(np.median(ns)), _fmt(float(np.median(spreads))),
                         _fmt(float(np.max(spreads))), _fmt(float(np.median(stds)))])
    return rows


def _cost_rows(runs) -> list:
    groups = defaultdict(list)
    for run in runs:
        if run.wall_s is not None:
            groups[(run.rig, run.coarse, run.device)].append(run)
    rows = []
    for (rig, coarse, device), rs in sorted(groups.items(), key=lambda kv: str(kv[0])):
        batches = defaultdict(list)
        for run in rs:
            batches[run.batch].append(run)
        # a run's wall_s is its batch's wall time: the cost per run is the batch's time / its runs
        per_run = [b[0].wall_s / len(b) for b in batches.values()]
        rows.append([rig, f"{coarse:g}", device, len(rs), len(batches), _fmt(float(np.mean(per_run))),
                     _fmt(float(np.mean([r.n_particles or 0 for r in rs])))])
    return rows


def write_report(directory) -> Path:
    """Write ``DIR/report/index.html`` and its figures; returns the page's path."""
    directory = Path(directory)
    if not (directory / FILE_NAME).exists():
        raise FileNotFoundError(f"{directory} has no ledger ({FILE_NAME})")
    folder = directory / "report"
    folder.mkdir(exist_ok=True)
    with Ledger(directory) as ledger:
        decisions = ledger.decisions()
        runs = ledger.runs()
        counts = ledger.counts()
    by_stage = defaultdict(dict)
    for (stage, subject), d in decisions.items():
        by_stage[stage][subject] = d
    demonstration = any(d.get("demonstration") for d in decisions.values())
    parts = [f"<h1>Calibration campaign: {html.escape(directory.name)}</h1>"]
    if demonstration:
        parts.append("<p class='warn'><b>Demonstration, not a calibration:</b> the rigs ran coarse-grained "
                     "(coarse &gt; 1); the replicates' spread is far wider than the experiments' CIs.</p>")
    parts.append(f"<p>runs: {counts['done']} done, {counts['failed']} failed, {counts['running']} running, "
                 f"{counts['left']} left; {counts['completions']} completions.</p>")
    if "bulk_density" in by_stage:
        d = by_stage["bulk_density"]
        parts.append("<h2>1. Bulk density</h2>")
        parts.append(f"<img src='{bulk_density_figure(d, folder)}'>")
        parts.append(_table(["material", "particle density [kg/m3]", "status", "reason", "iterations"],
                            [[m, _fmt(x["density"], 5), x["status"], html.escape(x["reason"]), len(x["iterations"])]
                             for m, x in d.items()]))
    if "single" in by_stage:
        parts.append("<h2>2. Single component: ledge and bin</h2>")
        for m, d in by_stage["single"].items():
            parts.append(f"<h3>{m}</h3><img src='{contour_maps(d, folder)}'>")
            parts.append(f"<p>permissible: {d['permissible_fraction_grid']:.0%} of the grid points, "
                         f"{d['permissible_fraction_surface']:.0%} of the interpolated surface; picks from the "
                         f"{d['picks_source']}. Rule: {html.escape(d['pick_rule'])}.</p>")
            if d["fallback"]:
                parts.append(f"<p class='warn'>{html.escape(d['fallback'])}</p>")
            parts.append(_table(["pick", "sliding", "rolling"],
                                [[k, _fmt(p["sliding"]), _fmt(p["rolling"])] for k, p in d["picks"].items()]))
    if "screen" in by_stage:
        d = by_stage["screen"]["mixture"]
        parts.append(f"<h2>3. Screening the nine combinations</h2><img src='{screen_figure(d, folder)}'>"
                     f"<p>{html.escape(d['reason'])}</p>")
    if "mixture" in by_stage:
        d = by_stage["mixture"]["matrix"]
        parts.append(f"<h2>4. Pellet-sinter friction matrix</h2><img src='{mixture_figure(d, folder)}'>"
                     f"<p>{html.escape(d['reason'])}</p>")
        def set_row(n):
            x = d["sets"][str(n)]
            p = x["params"]
            return [n, _fmt(p["pellet_density"], 5), _fmt(p["sinter_density"], 5), f"{p['pellet']}",
                    f"{p['sinter']}", f"{p['pellet_sinter']}",
                    *(f"{_fmt(x[k]['mean'])} +- {_fmt(x[k]['ci95'], 2)}" for k in ("aor", "rsd_pellet", "rsd_sinter"))]

        head = ["set", "pellet density", "sinter density", "pellet [sliding, rolling]", "sinter [sliding, rolling]",
                "pellet-sinter", "mixture AoR", "RSD pellet", "RSD sinter"]
        parts.append("<h2>Calibrated sets</h2>")
        if d["calibrated"]:
            parts.append(_table(head, [set_row(n) for n in d["calibrated"]]))
        else:
            parts.append("<p class='warn'>none: no set agrees with every experimental KPI.</p>")
            near = d.get("nearest")
            if near is not None:
                parts.append(f"<p>Nearest set, <b>not calibrated</b> (its worst KPI is "
                             f"{d['deviation'][str(near)]:.2f} experimental CIs off; calibrated/nearest_set.toml):</p>")
                parts.append(_table(head, [set_row(near)]))
        parts.append("<p>files: " + ", ".join(html.escape(f) for f in d["files"]) + "</p>")
    parts.append("<h2>Run-to-run spread of the replicates</h2>")
    parts.append(_table(["stage", "rig", "KPI", "points", "replicates", "median spread (max-min)", "largest spread",
                         "median std"], _spread_rows(runs)))
    parts.append("<h2>Cost per run</h2>")
    parts.append(_table(["rig", "coarse", "device", "runs", "batches", "wall s per run", "particles"], _cost_rows(runs)))
    suspect = [r for r in runs if r.rig_status == "suspect"]
    if suspect:
        parts.append(f"<h2>Suspect runs</h2><p>{len(suspect)} runs were measured although a stage ended on its "
                     "time cap with the material still moving (their KPIs are used):</p>")
        parts.append(_table(["id", "stage", "rig", "subject", "seed", "warning"],
                            [[r.id, r.stage, r.rig, r.subject, r.seed, html.escape("; ".join(r.warnings or [])[:300])]
                             for r in suspect]))
    failed = [r for r in runs if r.status == "failed"]
    if failed:
        parts.append("<h2>Failed runs</h2>")
        parts.append(_table(["id", "stage", "rig", "subject", "seed", "error"],
                            [[r.id, r.stage, r.rig, r.subject, r.seed, html.escape((r.error or "").splitlines()[0])]
                             for r in failed]))
    style = ("body{font-family:sans-serif;max-width:1200px;margin:auto} img{max-width:100%} table{border-collapse:"
             "collapse;margin:1em 0} td,th{border:1px solid #bbb;padding:3px 8px} .warn{background:#fee;padding:6px}")
    page = folder / "index.html"
    page.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(directory.name)}</title>"
                    f"<style>{style}</style></head><body>{''.join(parts)}</body></html>\n", encoding="utf-8")
    return page
