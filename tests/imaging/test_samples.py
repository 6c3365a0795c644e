"""The shipped samples in assets/samples measure to their recorded ground truth."""

import json
from pathlib import Path

import pytest

from imaging import measure_aor, measure_rsd, read_image

SAMPLES = Path(__file__).resolve().parents[2] / "assets" / "samples"
TRUTH = json.loads((SAMPLES / "truth.json").read_text())


@pytest.mark.parametrize("name", sorted(n for n, t in TRUTH.items() if "aor_deg" in t and "rsd_pellet" not in t))
def test_sample_angle_matches_truth(name):
    truth = TRUTH[name]
    plate = SAMPLES / Path(name).parent / "plate.png"
    result = measure_aor(read_image(SAMPLES / name), kind=truth["kind"],
                         plate=read_image(plate) if plate.exists() else None)
    tolerance = 1.5 if "photo" in truth else 0.5
    assert abs(result.aor_deg - truth["aor_deg"]) < tolerance


@pytest.mark.parametrize("name", sorted(n for n, t in TRUTH.items() if "rsd_pellet" in t))
def test_sample_rsd_matches_truth(name):
    truth = TRUTH[name]
    plate = SAMPLES / Path(name).parent / "plate.png"
    result = measure_rsd(read_image(SAMPLES / name), mm_per_px=truth["mm_per_px"], tile_mm=truth["tile_mm"],
                         plate=read_image(plate) if plate.exists() else None)
    assert abs(result.rsd_pellet - truth["rsd_pellet"]) < 0.01
    assert abs(result.rsd_sinter - truth["rsd_sinter"]) < 0.01
