import csv
import json

import pytest
from click.testing import CliRunner

from imaging import read_image, write_image
from imaging.cli import main
from imaging.results import AOR_COLUMNS, RSD_COLUMNS
from imaging.synthetic import heap_image, mixture_image, photo_like, slope_image


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture
def ledge_folder(tmp_path):
    folder = tmp_path / "ledge"
    folder.mkdir()
    for i, angle in enumerate((39.5, 40.5, 41.5)):
        write_image(folder / f"run{i}.png", slope_image(angle_deg=angle, seed=i).image)
    (folder / "corrupt.jpg").write_bytes(b"\xff\xd8 broken")
    write_image(folder / "empty.png", slope_image(angle_deg=40.0).image[:50])  # only background
    return folder


def test_aor_folder_writes_table_summary_and_overlays(ledge_folder, tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["aor", str(ledge_folder), "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = {r["file"]: r for r in _rows(out / "aor.csv")}
    assert list(_rows(out / "aor.csv")[0]) == list(AOR_COLUMNS)
    for i, angle in enumerate((39.5, 40.5, 41.5)):
        assert rows[f"run{i}.png"]["status"] == "ok"
        assert abs(float(rows[f"run{i}.png"]["aor_deg"]) - angle) < 0.5
        assert rows[f"run{i}.png"]["band"] == "0.15-0.85"
        assert read_image(out / f"run{i}_aor.png").shape == (400, 600, 3)
    assert rows["corrupt.jpg"]["status"].startswith("unreadable:")
    assert rows["empty.png"]["status"].startswith("no_material:")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["images"] == 5 and summary["measured"] == 3
    stats = summary["metrics"]["aor_deg"]
    assert stats["n"] == 3
    assert abs(stats["mean"] - 40.5) < 0.3
    assert abs(stats["ci95_half_width"] - 4.302653 * stats["std"] / 3**0.5) < 1e-6


def test_aor_heap_with_roi_and_band(tmp_path):
    folder = tmp_path / "heap"
    folder.mkdir()
    write_image(folder / "heap.tif", heap_image(left_deg=30.0, right_deg=24.0, seed=1).image)
    result = CliRunner().invoke(main, ["aor", str(folder), "--kind", "heap", "--roi", "20,0,780,400",
                                       "--band", "0.2,0.8"])
    assert result.exit_code == 0, result.output
    row = _rows(folder / "imaging" / "aor.csv")[0]
    assert abs(float(row["aor_left_deg"]) - 30.0) < 0.5
    assert abs(float(row["aor_right_deg"]) - 24.0) < 0.5
    assert row["band"] == "0.2-0.8"


def test_rsd_folder_with_plate_and_roi_in_mm(tmp_path):
    folder = tmp_path / "mix"
    folder.mkdir()
    truths = []
    for i in range(2):
        sample = mixture_image(seed=i)
        photo = photo_like(sample, seed=50 + i, scene_seed=3, blur=0.7, jpeg_quality=90)
        write_image(folder / f"mix{i}.png", photo.image)
        truths.append(sample.truth)
    write_image(folder / "plate.png", photo.plate)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["rsd", str(folder), "--out", str(out), "--mm-per-px", "1.0",
                                       "--plate", str(folder / "plate.png"), "--roi-mm", "0,0,1000,500",
                                       "--tile-mm", "100", "--min-occupancy", "0.2"])
    assert result.exit_code == 0, result.output
    rows = _rows(out / "rsd.csv")
    assert [r["file"] for r in rows] == ["mix0.png", "mix1.png"]  # the plate is not measured
    assert list(rows[0]) == list(RSD_COLUMNS)
    for row, truth in zip(rows, truths):
        assert abs(float(row["rsd_pellet"]) - truth["rsd_pellet"]) < 0.01
        assert int(row["tiles_kept"]) == truth["tiles_kept"]
        assert int(row["tiles_dropped"]) == truth["tiles_dropped"]
    assert (out / "mix0_tiles.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["metrics"]["rsd_pellet"]["n"] == 2
    assert summary["settings"]["ddof"] == 1


def test_segment_writes_masks(tmp_path):
    folder = tmp_path / "seg"
    folder.mkdir()
    sample = mixture_image(seed=2)
    write_image(folder / "m.png", sample.image)
    result = CliRunner().invoke(main, ["segment", str(folder)])
    assert result.exit_code == 0, result.output
    out = folder / "imaging"
    assert (read_image(out / "m_pellet.png")[..., 0] > 0).sum() == (sample.labels == 1).sum()
    assert (read_image(out / "m_sinter.png")[..., 0] > 0).sum() == (sample.labels == 2).sum()
    assert (read_image(out / "m_material.png")[..., 0] > 0).sum() == (sample.labels > 0).sum()
    assert (out / "m_green.png").exists() and (out / "m_labels.png").exists()


@pytest.mark.parametrize("command", ["aor", "segment"])
def test_empty_folder_exits_non_zero(tmp_path, command):
    (tmp_path / "notes.txt").write_text("no images here")
    result = CliRunner().invoke(main, [command, str(tmp_path)])
    assert result.exit_code != 0
    assert "no images in" in result.output


def test_folder_where_nothing_measures_exits_non_zero(tmp_path):
    (tmp_path / "a.png").write_bytes(b"garbage")
    result = CliRunner().invoke(main, ["aor", str(tmp_path)])
    assert result.exit_code != 0
    assert "no image could be measured" in result.output
    assert _rows(tmp_path / "imaging" / "aor.csv")[0]["status"].startswith("unreadable")


@pytest.mark.parametrize("args, message", [
    (["--roi", "10,10,5"], "x0,y0,x1,y1"),
    (["--roi", "50,10,20,30"], "empty"),
    (["--mm-per-px", "0"], "mm_per_px must be a positive"),
    (["--kind", "cone"], "'cone' is not one of 'ledge', 'heap'"),
    (["--band", "0.9,0.2"], "0 <= lo < hi <= 1"),
    (["--roi-mm", "0,0,10,10"], "--roi-mm needs"),
    (["--scale-points", "0,0,0,0,100"], "coincide"),
])
def test_bad_options_are_clear_errors(ledge_folder, args, message):
    result = CliRunner().invoke(main, ["aor", str(ledge_folder), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output


def test_rsd_needs_a_scale(ledge_folder):
    result = CliRunner().invoke(main, ["rsd", str(ledge_folder)])
    assert result.exit_code == 2
    assert "--mm-per-px" in result.output


def test_a_plate_in_the_folder_is_the_plate_never_a_replicate(tmp_path):
    folder = tmp_path / "rig"
    folder.mkdir()
    for i, angle in enumerate((40.0, 42.0)):
        photo = photo_like(slope_image(angle_deg=angle, seed=i), seed=20 + i, scene_seed=5)
        write_image(folder / f"photo_{i}.jpg", photo.image, jpeg_quality=92)
    write_image(folder / "plate.png", photo.plate)
    result = CliRunner().invoke(main, ["aor", str(folder)])
    assert result.exit_code == 0, result.output
    rows = _rows(folder / "imaging" / "aor.csv")
    assert [r["file"] for r in rows] == ["photo_0.jpg", "photo_1.jpg"]
    summary = json.loads((folder / "imaging" / "summary.json").read_text())
    assert summary["settings"]["plate"] == "plate.png"
    assert abs(summary["metrics"]["aor_deg"]["mean"] - 41.0) < 0.5


def test_suspect_rows_are_left_out_of_the_summary(tmp_path):
    folder = tmp_path / "heaps"
    folder.mkdir()
    write_image(folder / "good.png", heap_image(left_deg=30.0, right_deg=28.0, seed=1).image)
    write_image(folder / "lopsided.png", heap_image(left_deg=40.0, right_deg=12.0, seed=2).image)
    result = CliRunner().invoke(main, ["aor", str(folder), "--kind", "heap", "--background", "exact"])
    assert result.exit_code == 0, result.output
    rows = {r["file"]: r for r in _rows(folder / "imaging" / "aor.csv")}
    assert rows["good.png"]["status"] == "ok"
    assert rows["lopsided.png"]["status"].startswith("suspect: the heap's flanks disagree")
    summary = json.loads((folder / "imaging" / "summary.json").read_text())
    assert summary["measured"] == 1 and summary["left_out"] == {"suspect": 1}
    assert abs(summary["metrics"]["aor_deg"]["mean"] - 29.0) < 0.5


def test_reproduce_command_measures_one_file_the_same_way(tmp_path):
    import shlex

    from imaging import Roi, measure_aor

    image = slope_image(angle_deg=36.0, material="mixture", seed=3).image
    image[:, :80] = (255, 255, 255)  # a wall of the rig, outside the ROI
    write_image(tmp_path / "shot.png", image)
    res = measure_aor(image, roi=Roi(100, 0, 600, 400), background="exact", mm_per_px=0.5)
    words = shlex.split(res.reproduce_command(tmp_path / "shot.png"))
    assert words[:2] == ["imaging", "aor"]
    result = CliRunner().invoke(main, words[1:])
    assert result.exit_code == 0, result.output
    row = _rows(tmp_path / "imaging" / "aor.csv")[0]
    assert float(row["aor_deg"]) == pytest.approx(res.aor_deg, abs=1e-6)
    assert row["status"] == "ok"


def test_a_previous_run_is_refused_and_overwrite_replaces_it(ledge_folder, tmp_path):
    """A second run into the same output folder is refused (nothing is touched); with
    --overwrite the old results go first, so no stale overlay of a removed image stays."""
    out = tmp_path / "out"
    assert CliRunner().invoke(main, ["aor", str(ledge_folder), "--out", str(out)]).exit_code == 0
    stale = out / "gone_aor.png"
    stale.write_bytes((out / "aor.csv").read_bytes())
    again = CliRunner().invoke(main, ["aor", str(ledge_folder), "--out", str(out)])
    assert again.exit_code != 0 and "--overwrite" in again.output and stale.exists()
    over = CliRunner().invoke(main, ["aor", str(ledge_folder), "--out", str(out), "--overwrite"])
    assert over.exit_code == 0, over.output
    assert not stale.exists() and (out / "aor.csv").exists() and (out / "summary.json").exists()


def test_version_is_the_installed_one():
    """The installed version; "unknown" from a source tree that was not installed (the GPU
    machine runs the suite so)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        expected = version("segcal")
    except PackageNotFoundError:
        expected = "unknown"
    r = CliRunner().invoke(main, ["--version"])
    assert r.exit_code == 0 and r.output.strip() == expected
