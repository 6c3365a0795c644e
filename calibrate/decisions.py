"""The decision rules of the stages, as pure functions of KPIs (no simulation, no ledger).

- :func:`replicate_stats` and :func:`judge`: a point is judged by its replicates' mean and
  95% CI against the experiment's CI (rule ``"mean"``: the mean inside the experimental
  CI, the paper's reading; ``"overlap"``: the two CIs overlap).
- :func:`next_density`: one step of the bracketed root finding of the bulk-density stage.
- :func:`permissible_region` and :func:`picks`: the single-component stage.
- :func:`best_combination` and :func:`calibrated_sets`: the two mixture stages.
"""

from __future__ import annotations

import math

import numpy as np

from .campaign import Estimate

#: How the picks are chosen, stated in every output of the single stage.
PICK_RULE = (
    "with sliding and rolling normalised to [0, 1] over the grid and t = sliding_n - rolling_n: "
    "P1/S1 (low sliding, high rolling) is the permissible point of least t, "
    "P3/S3 (high sliding, low rolling) the one of greatest t, "
    "P2/S2 (medium, medium) the one nearest to the permissible region's centroid"
)


def replicate_stats(values) -> dict:
    """Mean, sample std, n, 95% CI half-width (Student t) and spread (max - min) of the finite values.

    Examples
    --------
    >>> s = replicate_stats([40.0, 41.0, 42.0, float("nan")])
    >>> s["mean"], s["n"], s["spread"], round(s["ci95"], 4)
    (41.0, 3, 2.0, 2.4841)
    """
    from scipy import stats

    v = np.asarray([x for x in values if x is not None], float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return dict(mean=math.nan, std=math.nan, n=0, ci95=math.nan, spread=math.nan)
    std = float(v.std(ddof=1)) if n > 1 else math.nan
    ci = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else math.nan
    return dict(mean=float(v.mean()), std=std, n=n, ci95=ci, spread=float(v.max() - v.min()))


def judge(mean: float, ci95: float, experiment: Estimate, rule: str = "mean") -> bool:
    """Whether a simulated KPI (replicates' mean and CI half-width) agrees with the experiment.

    ``"mean"``: the mean lies inside the experimental CI. ``"overlap"``: the intervals
    ``mean +- ci95`` and the experimental one overlap (a single replicate has no CI and is
    judged by its mean). NaN means never agree.

    Examples
    --------
    >>> e = Estimate(40.5, 1.1)
    >>> judge(41.0, 5.0, e), judge(43.0, 5.0, e), judge(43.0, 5.0, e, "overlap")
    (True, False, True)
    """
    if not math.isfinite(mean):
        return False
    if rule == "mean" or not math.isfinite(ci95):
        return experiment.contains(mean)
    if rule == "overlap":
        return mean - ci95 <= experiment.high and mean + ci95 >= experiment.low
    raise ValueError(f"rule {rule!r} is not allowed; 'mean' or 'overlap'")


# ------------------------------------------------------------------ bulk density
def next_density(history, target: Estimate, bracket, limits, max_iterations: int) -> dict:
    """The next particle density of the bracketed root finding, or the end of the search.

    Parameters
    ----------
    history : list of (float, float)
        (particle density, replicates' mean bulk density) of the iterations so far, in
        order; a NaN mean (all replicates failed) ends the search.
    target : Estimate
        The experimental bulk density; the search stops when a mean lies inside its CI.
    bracket : (float, float)
        The first two densities tried.
    limits : (float, float)
        Densities are never proposed outside these.
    max_iterations : int
        Densities tried at most.

    Returns
    -------
    dict
        ``status``: ``"iterate"`` (with ``density``, the next one to try and ``how``:
        ``"bracket"``, ``"false position"`` inside a bracket or ``"extrapolate"`` towards
        one), ``"converged"``, ``"not converged"`` (iterations used up), ``"outside
        limits"`` or ``"failed"``; ending states carry ``best`` (the density whose mean is
        nearest to the target) and ``reason``.

    Examples
    --------
    Bulk density 0.5 x particle density, target 2000 +- 7: the false position from the
    bracket (3000, 5000) hits 4000 at once.

    >>> t = Estimate(2000.0, 7.0)
    >>> next_density([(3000.0, 1500.0), (5000.0, 2500.0)], t, (3000.0, 5000.0), (500.0, 2e4), 10)["density"]
    4000.0
    >>> next_density([(3000.0, 1500.0), (5000.0, 2500.0), (4000.0, 2001.0)], t, (3000.0, 5000.0), (500.0, 2e4), 10)["status"]
    'converged'
    """
    pts = [(float(x), float(m) - target.mean) for x, m in history]
    if pts and not math.isfinite(pts[-1][1]):
        return dict(status="failed", best=None, reason=f"every replicate at {pts[-1][0]:g} kg/m3 failed")
    pts = [p for p in pts if math.isfinite(p[1])]

    def end(status, reason):
        best = min(pts, key=lambda p: abs(p[1]))[0] if pts else None
        return dict(status=status, best=best, reason=reason)

    inside = [p for p in pts if abs(p[1]) <= target.ci95]
    if inside:
        x = min(inside, key=lambda p: abs(p[1]))[0]
        return dict(status="converged", best=x, reason=f"bulk density at {x:g} kg/m3 lies inside {target.mean:g} +- {target.ci95:g}")
    if len(history) >= max_iterations:
        return end("not converged", f"{max_iterations} iterations used and no mean inside the experiment's CI")
    if len(pts) == 0:
        return dict(status="iterate", density=float(bracket[0]), how="bracket")
    if len(pts) == 1:
        return dict(status="iterate", density=float(bracket[1]), how="bracket")
    below = [p for p in pts if p[1] < 0]
    above = [p for p in pts if p[1] > 0]
    if below and above:
        # the tightest sign change among the points tried
        a, b = min(((lo, hi) for lo in below for hi in above), key=lambda ab: abs(ab[0][0] - ab[1][0]))
        x = a[0] - a[1] * (b[0] - a[0]) / (b[1] - a[1])
        lo_x, hi_x = sorted((a[0], b[0]))
        margin = 0.1 * (hi_x - lo_x)
        x = min(max(x, lo_x + margin), hi_x - margin)
        how = "false position"
    else:
        (x0, f0), (x1, f1) = sorted(pts, key=lambda p: abs(p[1]))[:2]
        width = bracket[1] - bracket[0]
        xs = [p[0] for p in pts]
        slope = (f1 - f0) / (x1 - x0) if x1 != x0 else 0.0
        # bulk density grows with particle density: move towards the root, at most two widths out
        direction = 1.0 if f0 < 0 else -1.0
        x = x0 - f0 / slope if slope > 0 else (max(xs) if direction > 0 else min(xs)) + direction * width
        x = min(max(x, min(xs) - 2 * width), max(xs) + 2 * width)
        how = "extrapolate"
    x = float(min(max(x, limits[0]), limits[1]))
    if any(abs(x - p[0]) < 1e-9 * max(1.0, abs(x)) for p in pts):
        return end("outside limits", f"the root lies beyond the limits {limits[0]:g}-{limits[1]:g} kg/m3")
    return dict(status="iterate", density=round(x, 6), how=how)


# ------------------------------------------------------------------ single component
def _inside(mean, ci, experiment: Estimate, rule: str):
    mean = np.asarray(mean, float)
    ci = np.asarray(ci, float)
    ok = np.isfinite(mean) & (mean >= experiment.low) & (mean <= experiment.high)
    if rule == "overlap":
        has_ci = np.isfinite(ci)
        overlap = np.isfinite(mean) & (mean - ci <= experiment.high) & (mean + ci >= experiment.low)
        ok = np.where(has_ci, overlap, ok)
    return ok


def permissible_region(sliding, rolling, surfaces: dict, experiments: dict, *, rule: str = "mean", refine: int = 10) -> dict:
    """Where every rig's simulated AoR agrees with its experiment, on the grid and on an
    interpolated surface.

    Parameters
    ----------
    sliding, rolling : sequence of float
        The grid axes (n_s and n_r values, increasing).
    surfaces : dict
        rig -> (mean, ci95), arrays of shape (n_s, n_r) of the replicates' mean AoR and its
        95% CI half-width (NaN where no replicate finished).
    experiments : dict
        rig -> :class:`Estimate`.
    rule : {"mean", "overlap"}
        See :func:`judge`.
    refine : int
        Points of the interpolated surface per grid interval.

    Returns
    -------
    dict
        ``grid``: bool array (n_s, n_r); ``fine_sliding``, ``fine_rolling`` and ``fine``: the
        interpolated (bilinear) axes and bool array; ``fine_surfaces``: rig -> interpolated
        mean; ``fraction_grid`` and ``fraction_surface``: the permissible share of each.
    """
    from scipy.interpolate import RegularGridInterpolator

    s = np.asarray(sliding, float)
    r = np.asarray(rolling, float)
    fs = np.linspace(s[0], s[-1], (len(s) - 1) * refine + 1)
    fr = np.linspace(r[0], r[-1], (len(r) - 1) * refine + 1)
    mesh = np.stack(np.meshgrid(fs, fr, indexing="ij"), axis=-1)
    grid = np.ones((len(s), len(r)), bool)
    fine = np.ones((len(fs), len(fr)), bool)
    fine_surfaces = {}
    for rig, (mean, ci) in surfaces.items():
        mean = np.asarray(mean, float)
        ci = np.asarray(ci, float)
        grid &= _inside(mean, ci, experiments[rig], rule)
        fm = RegularGridInterpolator((s, r), mean, method="linear")(mesh)
        fc = RegularGridInterpolator((s, r), np.where(np.isfinite(ci), ci, np.nan), method="linear")(mesh)
        fine_surfaces[rig] = fm
        fine &= _inside(fm, fc, experiments[rig], rule)
    return dict(grid=grid, fine_sliding=fs, fine_rolling=fr, fine=fine, fine_surfaces=fine_surfaces,
                fraction_grid=float(grid.mean()), fraction_surface=float(fine.mean()))


def misfit(surfaces: dict, experiments: dict) -> np.ndarray:
    """Per grid point the worst normalised distance max_rig |mean - experiment| / CI (inf where NaN)."""
    worst = None
    for rig, (mean, _ci) in surfaces.items():
        e = experiments[rig]
        d = np.abs(np.asarray(mean, float) - e.mean) / max(e.ci95, 1e-12)
        d = np.where(np.isfinite(d), d, np.inf)
        worst = d if worst is None else np.maximum(worst, d)
    return worst


def picks(points, sliding_range, rolling_range) -> list[dict]:
    """The three picks (low sliding/high rolling, medium/medium, high sliding/low rolling)
    of a set of permissible (sliding, rolling) points, by :data:`PICK_RULE`.

    Examples
    --------
    >>> [tuple(p.values()) for p in picks([(0.9, 0.2), (0.6, 0.35), (0.3, 0.5)], (0.3, 0.9), (0.2, 0.5))]
    [(0.3, 0.5), (0.6, 0.35), (0.9, 0.2)]
    """
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) == 0:
        return []
    s0, s1 = sliding_range
    r0, r1 = rolling_range
    n = np.column_stack([(p[:, 0] - s0) / ((s1 - s0) or 1.0), (p[:, 1] - r0) / ((r1 - r0) or 1.0)])
    t = n[:, 0] - n[:, 1]
    centroid = n.mean(axis=0)
    # ties of t: the one nearer to the centroid, then the lower index
    low = min(range(len(p)), key=lambda i: (t[i], float(np.hypot(*(n[i] - centroid))), i))
    high = min(range(len(p)), key=lambda i: (-t[i], float(np.hypot(*(n[i] - centroid))), i))
    mid = min(range(len(p)), key=lambda i: (float(np.hypot(*(n[i] - centroid))), i))
    return [dict(sliding=round(float(p[i, 0]), 6), rolling=round(float(p[i, 1]), 6)) for i in (low, mid, high)]


def single_decision(sliding, rolling, surfaces, experiments, *, rule="mean", refine=10, picks_from="surface") -> dict:
    """The single-component decision: permissible region, picks and how they were chosen.

    When no point is permissible, the picks come from the grid points nearest to the
    experiments (:func:`misfit` at most one CI more than the least one, at least three
    points), and
    ``fallback`` says so.

    Returns
    -------
    dict
        ``region`` (see :func:`permissible_region`), ``picks`` (three dicts), ``source``
        (``"surface"``, ``"grid"`` or ``"nearest"``), ``rule`` (text), ``fallback`` (None or text).
    """
    region = permissible_region(sliding, rolling, surfaces, experiments, rule=rule, refine=refine)
    s = np.asarray(sliding, float)
    r = np.asarray(rolling, float)
    fallback = None
    if picks_from == "surface" and region["fine"].any():
        i, j = np.nonzero(region["fine"])
        pts, source = np.column_stack([region["fine_sliding"][i], region["fine_rolling"][j]]), "surface"
    elif region["grid"].any():
        i, j = np.nonzero(region["grid"])
        pts, source = np.column_stack([s[i], r[j]]), "grid"
    else:
        m = misfit(surfaces, experiments)
        finite = np.isfinite(m)
        if not finite.any():
            return dict(region=region, picks=[], source="none", rule=PICK_RULE,
                        fallback="no grid point has a finished run: nothing to pick")
        order = np.argsort(m, axis=None)
        least = float(m.flat[order[0]])
        chosen = [k for k in order if np.isfinite(m.flat[k]) and m.flat[k] <= least + 1.0]
        chosen = chosen if len(chosen) >= 3 else [k for k in order[:3] if np.isfinite(m.flat[k])]
        i, j = np.unravel_index(chosen, m.shape)
        pts, source = np.column_stack([s[i], r[j]]), "nearest"
        fallback = (f"no point is permissible; the picks come from the {len(chosen)} grid points nearest to the "
                    f"experiments (worst |mean - experiment| / CI from {least:.2f} to {float(m.flat[chosen[-1]]):.2f})")
    chosen_picks = picks(pts, (s[0], s[-1]), (r[0], r[-1]))
    return dict(region=region, picks=chosen_picks, source=source, rule=PICK_RULE, fallback=fallback)


# ------------------------------------------------------------------ mixtures
def best_combination(results: dict, experiment: Estimate, rule: str = "mean") -> dict:
    """The screening decision: the combination whose mixture AoR agrees with the experiment
    and lies nearest to its mean (or the nearest of all, if none agrees).

    Parameters
    ----------
    results : dict
        name -> :func:`replicate_stats` of its mixture AoR.

    Returns
    -------
    dict
        ``best``, ``passing`` (names), ``reason``.

    Examples
    --------
    >>> r = {"P1S1": replicate_stats([25, 26]), "P3S3": replicate_stats([30, 31]), "P2S2": replicate_stats([29, 33])}
    >>> best_combination(r, Estimate(30.34, 2.71))["best"]
    'P3S3'
    """
    passing = [k for k, v in results.items() if judge(v["mean"], v["ci95"], experiment, rule)]
    candidates = passing or [k for k, v in results.items() if math.isfinite(v["mean"])]
    if not candidates:
        return dict(best=None, passing=[], reason="no combination has a finished run")
    best = min(candidates, key=lambda k: (abs(results[k]["mean"] - experiment.mean), k))
    d = results[best]["mean"] - experiment.mean
    if passing:
        reason = f"{len(passing)} of {len(results)} agree with {experiment.mean:g} +- {experiment.ci95:g}; {best} is nearest (mean {d:+.2f})"
    else:
        reason = f"none of {len(results)} agrees with {experiment.mean:g} +- {experiment.ci95:g}; {best} is nearest (mean {d:+.2f})"
    return dict(best=best, passing=passing, reason=reason)


def calibrated_sets(results: dict, experiments: dict, rule: str = "mean") -> dict:
    """The mixture decision: the sets whose every KPI agrees with its experiment.

    Parameters
    ----------
    results : dict
        set number -> {kpi -> :func:`replicate_stats`} for the KPIs of ``experiments``.
    experiments : dict
        kpi -> :class:`Estimate` (``aor``, ``rsd_pellet``, ``rsd_sinter``).

    Returns
    -------
    dict
        ``pass``: set -> {kpi -> bool}; ``calibrated``: the sets passing all; ``deviation``:
        set -> its worst |mean - experiment| / experimental CI over the KPIs (NaN: a KPI
        without a finished run); ``nearest``: the set of least worst deviation (None if no
        set has every KPI), a candidate to look at when none passes, never a calibrated set.

    Examples
    --------
    >>> e = {"aor": Estimate(30.0, 2.0), "rsd": Estimate(0.16, 0.02)}
    >>> r = {1: {"aor": replicate_stats([35, 36]), "rsd": replicate_stats([0.15, 0.17])},
    ...      2: {"aor": replicate_stats([33, 33]), "rsd": replicate_stats([0.20, 0.21])}}
    >>> v = calibrated_sets(r, e)
    >>> v["calibrated"], v["nearest"], round(v["deviation"][1], 2), round(v["deviation"][2], 2)
    ([], 2, 2.75, 2.25)
    """
    verdict = {n: {k: judge(v[k]["mean"], v[k]["ci95"], e, rule) for k, e in experiments.items()} for n, v in results.items()}
    deviation = {n: float(np.max([abs(v[k]["mean"] - e.mean) / e.ci95 for k, e in experiments.items()]))
                 for n, v in results.items()}  # NaN if any KPI has no finished run
    finite = [n for n, d in deviation.items() if math.isfinite(d)]
    nearest = min(finite, key=lambda n: (deviation[n], n)) if finite else None
    return {"pass": verdict, "calibrated": [n for n, v in verdict.items() if all(v.values())], "deviation": deviation,
            "nearest": nearest}
