"""The stages' decision rules on inputs with a known answer."""

import math

import numpy as np
import pytest

from calibrate.campaign import Estimate
from calibrate.decisions import (best_combination, calibrated_sets, judge, next_density, permissible_region,
                                 replicate_stats, single_decision)

S = np.round(np.arange(0.3, 0.9001, 0.1), 10)      # the paper's pellet grid
R = np.round(np.arange(0.2, 0.5001, 0.05), 10)
LEDGE, BIN = Estimate(40.5, 1.1), Estimate(26.7, 1.3)


def _surfaces(s, r, ci=0.0):
    """Planes: ledge 30 + 10 s + 20 r, bin 15 + 10 s + 20 r. Both agree where 10 s + 20 r
    lies in [10.4, 11.6] (the ledge band is [9.4, 11.6], the bin band [10.4, 13.0])."""
    ss, rr = np.meshgrid(s, r, indexing="ij")
    c = 10 * ss + 20 * rr
    return {"ledge": (30 + c, np.full_like(c, ci)), "bin": (15 + c, np.full_like(c, ci))}, c


def test_permissible_region_of_planes_is_the_known_band():
    surfaces, c = _surfaces(S, R, ci=math.nan)
    region = permissible_region(S, R, surfaces, {"ledge": LEDGE, "bin": BIN}, refine=10)
    expected = (c >= 10.4 - 1e-9) & (c <= 11.6 + 1e-9)
    assert expected.sum() == 5 and np.array_equal(region["grid"], expected)
    # bilinear interpolation of a plane is exact: the fine mask is the same band on the fine grid
    fs, fr = region["fine_sliding"], region["fine_rolling"]
    _, fc = _surfaces(fs, fr)
    inside = (fc >= 10.4 + 1e-6) & (fc <= 11.6 - 1e-6)
    outside = (fc < 10.4 - 1e-6) | (fc > 11.6 + 1e-6)
    assert region["fine"][inside].all() and not region["fine"][outside].any()
    assert 0.1 < region["fraction_surface"] < 0.3


def test_picks_on_the_band_are_its_extremes_and_middle():
    surfaces, _ = _surfaces(S, R)
    d = single_decision(S, R, surfaces, {"ledge": LEDGE, "bin": BIN}, refine=10, picks_from="surface")
    p1, p2, p3 = d["picks"]
    # low sliding / high rolling: s = 0.3 on the band's upper edge 10 s + 20 r = 11.6 -> r = 0.43
    assert p1["sliding"] == pytest.approx(0.3) and p1["rolling"] == pytest.approx(0.43, abs=0.006)
    # high sliding / low rolling: r = 0.2 on the upper edge -> s = 0.76
    assert p3["rolling"] == pytest.approx(0.2) and p3["sliding"] == pytest.approx(0.76, abs=0.011)
    assert p1["sliding"] < p2["sliding"] < p3["sliding"] and p1["rolling"] > p2["rolling"] > p3["rolling"]
    assert 10.4 - 1e-6 <= 10 * p2["sliding"] + 20 * p2["rolling"] <= 11.6 + 1e-6
    assert d["source"] == "surface" and d["fallback"] is None and "least t" in d["rule"]
    grid = single_decision(S, R, surfaces, {"ledge": LEDGE, "bin": BIN}, picks_from="grid")
    assert grid["source"] == "grid" and grid["picks"][0] == {"sliding": 0.3, "rolling": 0.4}


def test_replicate_noise_and_the_overlap_rule():
    surfaces, c = _surfaces(S, R, ci=2.0)
    mean_rule = permissible_region(S, R, surfaces, {"ledge": LEDGE, "bin": BIN}, rule="mean")["grid"]
    overlap = permissible_region(S, R, surfaces, {"ledge": LEDGE, "bin": BIN}, rule="overlap")["grid"]
    # overlap widens the band by the replicates' CI: [10.4 - 2, 11.6 + 2]
    assert np.array_equal(overlap, (c >= 8.4 - 1e-9) & (c <= 13.6 + 1e-9))
    assert overlap.sum() > mean_rule.sum()
    assert judge(42.5, 0.5, LEDGE, "overlap") is False and judge(42.0, 0.5, LEDGE, "overlap") is True
    assert judge(float("nan"), 1.0, LEDGE) is False


def test_empty_region_falls_back_to_the_nearest_points_and_says_so():
    surfaces, c = _surfaces(S, R)
    surfaces["bin"] = (surfaces["bin"][0] - 20.0, surfaces["bin"][1])   # no bin AoR reaches 26.7 - 1.3
    d = single_decision(S, R, surfaces, {"ledge": LEDGE, "bin": BIN})
    assert not d["region"]["grid"].any() and d["source"] == "nearest"
    assert "no point is permissible" in d["fallback"] and len(d["picks"]) == 3
    # misfit = max(|ledge - 40.5| / 1.1, |bin - 26.7| / 1.3) is least (9.77) at the corner (0.9, 0.5);
    # within one CI of it: (0.8, 0.5) and (0.9, 0.45)
    assert d["picks"] == [{"sliding": 0.8, "rolling": 0.5}, {"sliding": 0.9, "rolling": 0.5},
                          {"sliding": 0.9, "rolling": 0.45}]


def test_failed_points_are_never_permissible():
    surfaces, c = _surfaces(S, R)
    ledge = surfaces["ledge"][0].copy()
    band = np.argwhere((c >= 10.4) & (c <= 11.6))
    ledge[tuple(band[0])] = math.nan
    surfaces["ledge"] = (ledge, surfaces["ledge"][1])
    region = permissible_region(S, R, surfaces, {"ledge": LEDGE, "bin": BIN})
    assert region["grid"].sum() == len(band) - 1 and not region["grid"][tuple(band[0])]


def _search(bulk, target, bracket, limits=(500.0, 20000.0), max_iterations=12):
    history = []
    while True:
        step = next_density(history, target, bracket, limits, max_iterations)
        if step["status"] != "iterate":
            return step, history
        history.append((step["density"], bulk(step["density"])))


def test_bulk_density_root_inside_the_ci():
    target = Estimate(1951.0, 7.0)
    step, history = _search(lambda x: 0.49 * x + 30 * math.sin(x / 300.0), target, (3000.0, 5000.0))
    assert step["status"] == "converged" and len(history) <= 6
    assert abs(0.49 * step["best"] + 30 * math.sin(step["best"] / 300.0) - 1951.0) <= 7.0


def test_bulk_density_widens_a_bracket_that_misses_the_root():
    step, history = _search(lambda x: 0.5 * x, Estimate(1800.0, 7.0), (1000.0, 2000.0))
    assert step["status"] == "converged" and step["best"] == pytest.approx(3600.0, abs=14.0)
    assert [h[0] for h in history[:2]] == [1000.0, 2000.0]


def test_bulk_density_reports_limits_failures_and_iterations_used():
    step, _ = _search(lambda x: 0.5 * x, Estimate(1800.0, 7.0), (1000.0, 2000.0), limits=(500.0, 2500.0))
    assert step["status"] == "outside limits" and step["best"] == 2500.0
    step, history = _search(lambda x: 0.5 * x + (40.0 if x > 3000 else -40.0), Estimate(1550.0, 1.0),
                            (2000.0, 4000.0), max_iterations=5)
    assert step["status"] == "not converged" and len(history) == 5
    assert next_density([(3000.0, math.nan)], Estimate(1.0, 1.0), (1, 2), (0, 9), 5)["status"] == "failed"


def test_screen_picks_the_nearest_agreeing_combination():
    e = Estimate(30.34, 2.71)
    results = {f"P{i}S{j}": replicate_stats([20 + i * 2 + j + d for d in (-0.5, 0.5)]) for i in (1, 2, 3) for j in (1, 2, 3)}
    d = best_combination(results, e)
    # means 23 + 2 i + j - 2: P3S3 = 29.0 + ... -> nearest to 30.34 among 27.6..33.0
    means = {k: v["mean"] for k, v in results.items()}
    assert d["best"] == min(means, key=lambda k: abs(means[k] - 30.34))
    assert set(d["passing"]) == {k for k, m in means.items() if abs(m - 30.34) <= 2.71}
    none = best_combination({"a": replicate_stats([25.0, 26.0]), "b": replicate_stats([50.0])}, e)
    assert none["best"] == "a" and none["passing"] == [] and none["reason"].startswith("none of 2")


def test_mixture_sets_pass_only_inside_all_three_cis():
    exp = {"aor": Estimate(30.34, 2.71), "rsd_pellet": Estimate(0.165, 0.023), "rsd_sinter": Estimate(0.164, 0.04)}
    good = {"aor": replicate_stats([30, 31]), "rsd_pellet": replicate_stats([0.16, 0.17]), "rsd_sinter": replicate_stats([0.15])}
    bad_rsd = dict(good, rsd_pellet=replicate_stats([0.25, 0.26]))
    bad_aor = dict(good, aor=replicate_stats([36.0, 37.0]))
    out = calibrated_sets({1: good, 2: bad_rsd, 3: bad_aor, 4: good}, exp)
    assert out["calibrated"] == [1, 4]
    assert out["pass"][2] == {"aor": True, "rsd_pellet": False, "rsd_sinter": True}


def test_when_no_set_passes_the_nearest_is_named_and_not_calibrated():
    exp = {"aor": Estimate(30.34, 2.71), "rsd_pellet": Estimate(0.165, 0.023), "rsd_sinter": Estimate(0.164, 0.04)}
    base = {"aor": replicate_stats([30, 31]), "rsd_pellet": replicate_stats([0.16, 0.17]), "rsd_sinter": replicate_stats([0.15])}
    far_aor = dict(base, aor=replicate_stats([40.0, 41.0]))               # (40.5 - 30.34) / 2.71 = 3.75 CIs
    far_rsd = dict(base, rsd_pellet=replicate_stats([0.23, 0.24]))        # (0.235 - 0.165) / 0.023 = 3.04 CIs
    none_run = dict(base, rsd_sinter=replicate_stats([]))
    out = calibrated_sets({1: far_aor, 2: far_rsd, 3: none_run}, exp)
    assert out["calibrated"] == [] and out["nearest"] == 2
    assert abs(out["deviation"][1] - 10.16 / 2.71) < 1e-9 and abs(out["deviation"][2] - 0.07 / 0.023) < 1e-9
    assert out["deviation"][3] != out["deviation"][3]                      # NaN: never the nearest
