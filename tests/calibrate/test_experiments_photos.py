"""`calibrate experiments`: folders of photos measured by imaging into a KPI file with 95% CIs."""

import numpy as np
import pytest
from click.testing import CliRunner

from calibrate.campaign import load_experiments
from calibrate.cli import main
from calibrate.experiments import ExperimentsError, write_experiments
from imaging import summarize, write_image
from imaging.synthetic import heap_image, mixture_image, slope_image

LEDGE = {"pellet": (39.5, 40.5, 41.5), "sinter": (44.0, 46.0, 47.0)}
BIN = {"pellet": ((26.0, 27.0), (27.5, 26.5)), "sinter": ((21.0, 22.0), (22.5, 21.5), (21.8, 21.8))}


@pytest.fixture
def photos(tmp_path):
    root = tmp_path / "photos"
    (root / "bulk_density").mkdir(parents=True)
    for sub in ("ledge/pellet", "ledge/sinter", "bin/pellet", "bin/sinter", "mixture"):
        (root / sub).mkdir(parents=True)
    (root / "bulk_density" / "pellet.txt").write_text("1948\n1953  # second filling\n1952\n")
    (root / "bulk_density" / "sinter.txt").write_text("1728\n1734\n")
    for m, angles in LEDGE.items():
        for i, a in enumerate(angles):
            write_image(root / "ledge" / m / f"l{i}.png", slope_image(angle_deg=a, material=m, seed=i).image)
    for m, flanks in BIN.items():
        for i, (left, right) in enumerate(flanks):
            write_image(root / "bin" / m / f"b{i}.png",
                        heap_image(left_deg=left, right_deg=right, material=m, seed=i).image)
    truths = []
    for i in range(3):
        sample = mixture_image(seed=i, segregation=0.4 + 0.2 * i)
        truths.append(sample.truth)
        write_image(root / "mixture" / f"m{i}.png", sample.image)
    (root / "photos.toml").write_text('[defaults]\nbackground = "exact"\n[mixture]\nmm_per_px = 1.0\n')
    return root, truths


def test_photos_to_kpi_file(photos, tmp_path):
    root, truths = photos
    out = tmp_path / "kpis.toml"
    result = CliRunner().invoke(main, ["experiments", str(root), "--out", str(out)])
    assert result.exit_code == 0, result.output
    exp = load_experiments(out)
    assert exp.bulk_density["pellet"].mean == pytest.approx(1951.0)
    assert exp.bulk_density["pellet"].ci95 == pytest.approx(summarize([1948, 1953, 1952])["ci95_half_width"])
    assert exp.ledge_aor["pellet"].mean == pytest.approx(40.5, abs=0.4)
    assert exp.ledge_aor["sinter"].mean == pytest.approx(np.mean(LEDGE["sinter"]), abs=0.4)
    assert exp.ledge_aor["pellet"].ci95 == pytest.approx(2.48, abs=0.6)      # t(0.975, 2) * 1 / sqrt(3)
    assert exp.bin_aor["sinter"].mean == pytest.approx(np.mean([np.mean(f) for f in BIN["sinter"]]), abs=0.5)
    rsd = [t["rsd_pellet"] for t in truths]
    assert exp.mixture["rsd_pellet"].mean == pytest.approx(np.mean(rsd), rel=1e-6)
    assert exp.mixture["rsd_pellet"].ci95 == pytest.approx(summarize(rsd)["ci95_half_width"], rel=1e-5)
    assert "ledge AoR pellet" in result.output
    again = CliRunner().invoke(main, ["experiments", str(root), "--out", str(out)])
    assert again.exit_code != 0 and "exists" in again.output


def test_one_replicate_has_no_ci(photos, tmp_path):
    root, _ = photos
    for f in list((root / "ledge" / "sinter").iterdir())[1:]:
        f.unlink()
    with pytest.raises(ExperimentsError, match="ledge AoR sinter: 1 measured replicate"):
        write_experiments(root, tmp_path / "k.toml")
