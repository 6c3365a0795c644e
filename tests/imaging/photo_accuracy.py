"""The accuracy table of docs/imaging.md: photos without plate, generated with exact truth.

Run from the repository root (about 3 minutes on one core)::

    python -m tests.imaging.photo_accuracy            # the markdown table
    python -m tests.imaging.photo_accuracy --rows     # and one line per image
    python -m tests.imaging.photo_accuracy --sweep    # objects touching the material, 640 images
    python -m tests.imaging.photo_accuracy --gaps     # RSD with shadowed gaps, screen and plate
    python -m tests.imaging.photo_accuracy --gaps --no-gaps  # the same photos without gaps
    python -m tests.imaging.photo_accuracy --lighting # RSD with side light and vignetting, 12 seeds
    python -m tests.imaging.photo_accuracy --lighting --split --only "shadowed gaps"  # RSD error split per image

Every image is measured with the defaults (``background="auto"``, no plate, no ROI), as a
new user would. Error = |measured - truth| (heaps: the worse flank; RSD: the worse of
pellet and sinter). "wrong ok" counts rows whose status is ok and whose error exceeds the
target (ledge 1.0 deg, heap flanks 1.5 deg, RSD 0.01): it must be 0. Not collected by
pytest (the tests in test_real_photos.py check single cases of each kind).
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter

import numpy as np

from imaging import measure_aor, measure_rsd
from imaging.errors import ImagingError
from imaging.measure import segment_image
from imaging.synthetic import heap_image, mixture_image, photo_like, slope_image, tile_truth

#: With ``--gaps`` the clutter scene is measured with its plate (the table's rows never are).
GAP_PLATES = False
#: With ``--split`` every RSD row's per-image line adds the error split (see :func:`split_error`).
SPLIT = False
TARGET = {"ledge": 1.0, "heap": 1.5, "rsd": 0.01}
SCENES = ("board", "wall", "gradient", "clutter")
MATERIALS = ("pellet", "mixture", "sinter")
NAMES = {"board": "grey board", "wall": "off-white wall", "gradient": "gradient wall", "clutter": "clutter",
         "green": "green screen (`key`)"}
#: Objects above the material, clear of it by 10 px (the generator's default).
OBJECTS = [("crest",), ("beside",), ("toe",), ("crest", "toe"), ("beside", "toe"), ("crest", "beside", "toe")]
#: Objects touching the material: the first one named stands on the crest or apex (or on
#: the upper slope for "beside"), with no background between; clearance 0 or -15 px
#: (reaching behind the material, so it touches along its width).
TOUCHING = [("crest",), ("crest", "beside"), ("beside", "crest"), ("toe", "beside", "crest"), ("beside",),
            ("crest", "toe")]


def _photo(sample, scene, i, seed, **extra):
    return photo_like(sample, background=scene, objects=extra.pop("objects", OBJECTS[i % len(OBJECTS)]),
                      vignette=0.3 * (i % 2), side_light=0.3 if i % 4 in (2, 3) else 0.0,
                      jpeg_quality=(60, 75, 90)[i % 3], gaps=True, blur=1.0, noise=0.02, seed=seed, **extra)


def ledge_cases(scene, material, touching=False):
    for i in range(12):
        angle = 15.0 + 40.0 * i / 11
        mat = ("pellet", "mixture")[i % 2] if touching else material
        sample = slope_image(angle_deg=angle, descends=("right", "left")[(i // 2) % 2], material=mat,
                             seed=i + 20 * MATERIALS.index(mat) + (50 if touching else 0))
        extra = {"objects": TOUCHING[i % len(TOUCHING)], "object_clearance": (0, -15)[(i // 6) % 2]} if touching else {}
        yield (sample.truth["aor_deg"],), _photo(sample, scene, i, 100 + i, **extra)


def heap_cases(scene, touching=False):
    for i in range(12):
        left, right = 22.0 + 18.0 * i / 11, 40.0 - 18.0 * ((5 * i) % 12) / 11
        sample = heap_image(left_deg=left, right_deg=right, apex_x=320 + 160 * i / 11,
                            material=("pellet", "mixture")[i % 2], seed=60 + i + (50 if touching else 0))
        extra = {"objects": TOUCHING[i % len(TOUCHING)], "object_clearance": (0, -15)[(i // 6) % 2]} if touching else {}
        yield (left, right), _photo(sample, scene, i, 300 + i, **extra)


#: The wider sweep of objects touching the material (``--sweep``): per case one of these
#: object sets, clearances 0, -5, -15 and -30 px.
SWEEP_OBJECTS = [("crest",), ("crest", "beside"), ("beside", "crest"), ("toe", "beside", "crest"), ("beside",)]
SWEEP_CLEARANCES = (0, -5, -15, -30)


def sweep_cases(scene, kind):
    """Ledges (10 per clearance: 15.3-51.3 deg, pellet or mixture) or heaps (10 per clearance
    and seed set, 3 seed sets: flanks 22-40 deg, apex 320-464 px) with objects touching."""
    for clearance in SWEEP_CLEARANCES:
        for offset in ((0,) if kind == "ledge" else (0, 1000, 2000)):
            for i in range(10):
                objects, material = SWEEP_OBJECTS[i % len(SWEEP_OBJECTS)], ("pellet", "mixture")[i % 2]
                look = dict(background=scene, objects=objects, object_clearance=clearance, gaps=True,
                            jpeg_quality=(60, 75, 90)[i % 3], vignette=0.3 * (i % 2))
                if kind == "ledge":
                    angle = 15.3 + 4 * i
                    sample = slope_image(angle_deg=angle, descends=("right", "left")[(i // 2) % 2], material=material,
                                         seed=i)
                    yield (angle,), photo_like(sample, seed=200 + i, **look)
                else:
                    left, right = 22.0 + 2 * i, 40.0 - 1.5 * i
                    sample = heap_image(left_deg=left, right_deg=right, apex_x=320 + 16 * i, material=material,
                                        seed=50 + i + offset)
                    yield (left, right), photo_like(sample, seed=300 + i + offset, **look)


def gap_cases(scene, blur, quality, gaps=True):
    """``--gaps``: mixtures seeds 0-11 with shadowed gaps (``--gaps --no-gaps``: without),
    photo seed = seed + 40, no objects; the clutter scene is measured with its plate."""
    for seed in range(12):
        photo = photo_like(mixture_image(seed=seed), background=scene, seed=seed + 40, blur=blur,
                           jpeg_quality=quality, gaps=gaps)
        yield (photo.truth["rsd_pellet"], photo.truth["rsd_sinter"]), photo


def lighting_cases(scene, gaps, lit):
    """``--lighting``: mixtures seeds 0-11 (photo seed = seed + 140), objects above crest and
    toe or beside the crest in turn; with gaps blur 1 and JPEG 75, without blur 0.7 and JPEG
    90; ``lit``: side light 0.3 and vignetting 0.3 together."""
    for seed in range(12):
        objects = (("crest", "toe"), ("beside",))[seed % 2]
        photo = photo_like(mixture_image(seed=seed), background=scene, objects=objects, blur=1.0 if gaps else 0.7, jpeg_quality=75 if gaps else 90, gaps=gaps,
                           vignette=0.3 if lit else 0.0, side_light=0.3 if lit else 0.0, seed=seed + 140)
        yield (photo.truth["rsd_pellet"], photo.truth["rsd_sinter"]), photo


def rsd_cases(scene):
    """Seeds 0-5: odd seeds with shadowed gaps (blur 1, JPEG 75), even without (blur 0.7, JPEG 90);
    seeds 4-5 vignetting 0.3; a label and a tool above crest and toe."""
    for seed in range(6):
        gaps = seed % 2 == 1
        sample = mixture_image(seed=seed)
        photo = photo_like(sample, background=scene, objects=("crest", "toe"), blur=1.0 if gaps else 0.7,
                           jpeg_quality=75 if gaps else 90, gaps=gaps, vignette=0.3 if seed >= 4 else 0.0,
                           seed=seed + 40)
        yield (photo.truth["rsd_pellet"], photo.truth["rsd_sinter"]), photo



def split_error(photo, plate=None):
    """The RSD error of one photo split into its two sources, against the drawn labels.

    "labels": the measured pellet/sinter labels where both the truth and the measurement
    see a particle, the truth's labels elsewhere (the outline and the gaps as drawn);
    "outline": the truth's labels inside the measured material (and gaps), nothing outside
    it. Returns (labels, outline) as the signed errors of the pellet and sinter RSD (ddof 1,
    the truth's tiles). The two need not add up to the whole error.
    """
    true = photo.labels
    measured = segment_image(photo.image, plate=plate)
    both = (true > 0) & (measured > 0)
    labels_only = true.copy()
    labels_only[both] = measured[both]
    outline_only = np.where(measured > 0, true, 0).astype(np.uint8)
    tile = photo.truth["tile_px"]

    def errors(lab):
        t = tile_truth(lab, tile_px=tile, min_occupancy=photo.truth["min_occupancy"])
        return t["rsd_pellet"] - photo.truth["rsd_pellet"], t["rsd_sinter"] - photo.truth["rsd_sinter"]

    return errors(labels_only), errors(outline_only)


def measure(kind, truth, photo):
    """(error, status, code, seconds) of one image; code is the error class for a refusal."""
    start = time.perf_counter()
    try:
        if kind == "ledge":
            res = measure_aor(photo.image)
            error = abs(res.aor_deg - truth[0])
        elif kind == "heap":
            res = measure_aor(photo.image, kind="heap")
            error = max(abs(res.aor_left_deg - truth[0]), abs(res.aor_right_deg - truth[1]))
        else:
            plate = photo.plate if photo.truth["photo"]["background"] == "clutter" and GAP_PLATES else None
            res = measure_rsd(photo.image, mm_per_px=1.0, plate=plate)
            error = max(abs(res.rsd_pellet - truth[0]), abs(res.rsd_sinter - truth[1]))
    except ImagingError as exc:
        return math.nan, "refused", exc.status, time.perf_counter() - start
    seconds = time.perf_counter() - start
    why = "; ".join(res.reasons)
    if SPLIT and kind == "rsd":
        (lp, ls), (op, os_) = split_error(photo, plate)
        why = (f"P {res.rsd_pellet - truth[0]:+.4f} (labels {lp:+.4f}, outline {op:+.4f}), "
               f"S {res.rsd_sinter - truth[1]:+.4f} (labels {ls:+.4f}, outline {os_:+.4f}) {why}")
    return error, res.status, why, seconds


def rows():
    """(row name, kind, cases) for every row of the table."""
    out = []
    for scene in SCENES:
        name = NAMES[scene]
        for material in MATERIALS:
            out.append((f"ledge, {material}, {name}", "ledge", lambda s=scene, m=material: ledge_cases(s, m)))
        out.append((f"heap flanks, {name}", "heap", lambda s=scene: heap_cases(s)))
        out.append((f"ledge, object touching, {name}", "ledge", lambda s=scene: ledge_cases(s, None, touching=True)))
        out.append((f"heap, object touching, {name}", "heap", lambda s=scene: heap_cases(s, touching=True)))
        out.append((f"RSD, {name}", "rsd", lambda s=scene: rsd_cases(s)))
    out.append((f"RSD, {NAMES['green']}", "rsd", lambda: rsd_cases("green")))
    return out


def gap_rows(gaps=True):
    """Rows of ``--gaps``: RSD with shadowed gaps, green screen and clutter with plate; with
    ``gaps=False`` the photo-like rows without gaps (blur 0.7, 1, 1.5)."""
    settings = ((1.0, 75), (1.5, 60)) if gaps else ((0.7, 90), (1.0, 80), (1.5, 60))
    return [(f"RSD, {'shadowed gaps' if gaps else 'photo-like'} (blur {blur:g}, JPEG {quality}), "
             f"{'green screen' if scene == 'green' else 'clutter + plate'}", "rsd",
             lambda s=scene, b=blur, q=quality: gap_cases(s, b, q, gaps))
            for blur, quality in settings for scene in ("green", "clutter")]


def lighting_rows():
    """Rows of ``--lighting``: RSD per scene with and without gaps, side light and vignetting."""
    return [(f"RSD, {NAMES[scene]}, {'shadowed gaps' if gaps else 'no gaps'}, "
             f"{'side light + vignetting 0.3' if lit else 'even light'}", "rsd",
             lambda s=scene, g=gaps, v=lit: lighting_cases(s, g, v))
            for scene in ("green", "board", "gradient", "wall") for gaps in (False, True) for lit in (False, True)]


def sweep_rows():
    """Rows of ``--sweep``: objects touching the material, wider than the table's rows."""
    return [(f"sweep: {kind}, object touching, {NAMES[scene]}", kind, lambda s=scene, k=kind: sweep_cases(s, k))
            for kind in ("ledge", "heap") for scene in SCENES]


def _fmt(kind, value):
    if not np.isfinite(value):
        return "–"
    return f"{value:.4f}" if kind == "rsd" else f"{value:.2f}°"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", action="store_true", help="print one line per image too")
    parser.add_argument("--only", default="", help="only rows whose name contains this")
    parser.add_argument("--gaps", action="store_true",
                        help="RSD with shadowed gaps instead, green screen and clutter with plate (48 images)")
    parser.add_argument("--no-gaps", action="store_true",
                        help="with --gaps: the same photos without gaps, blur 0.7, 1 and 1.5 (72 images)")
    parser.add_argument("--lighting", action="store_true",
                        help="RSD per scene with and without gaps, side light and vignetting instead (192 images)")
    parser.add_argument("--sweep", action="store_true",
                        help="the wider sweep of objects touching the material instead (160 ledges, 480 heaps)")
    parser.add_argument("--split", action="store_true",
                        help="with --rows: split each RSD error into the pellet/sinter labelling's and the outline's")
    args = parser.parse_args(argv)
    print("| kind | n | ok | max error, ok | rms, ok | wrong ok | suspect (max error) | refused | max s |")
    print("|---|---|---|---|---|---|---|---|---|")
    global GAP_PLATES, SPLIT
    GAP_PLATES = args.gaps
    SPLIT = args.split
    args.rows = args.rows or args.split
    chosen = sweep_rows() if args.sweep else gap_rows(not args.no_gaps) if args.gaps else lighting_rows() if args.lighting else rows()
    for name, kind, cases in chosen:
        if args.only not in name:
            continue
        results = [measure(kind, truth, photo) for truth, photo in cases()]
        ok = np.array([e for e, s, _, _ in results if s == "ok"])
        suspect = np.array([e for e, s, _, _ in results if s == "suspect"])
        refused = Counter(c for _, s, c, _ in results if s == "refused")
        wrong = int(np.sum(ok > TARGET[kind]))
        seconds = max(t for *_, t in results)
        print(f"| {name} | {len(results)} | {ok.size} | {_fmt(kind, ok.max() if ok.size else math.nan)} | "
              f"{_fmt(kind, math.sqrt(np.mean(ok**2)) if ok.size else math.nan)} | {wrong} | "
              f"{suspect.size}{f' ({_fmt(kind, suspect.max())})' if suspect.size else ''} | "
              f"{', '.join(f'{n} {c}' for c, n in sorted(refused.items())) or 0} | {seconds:.1f} |", flush=True)
        if args.rows:
            for i, (e, s, why, t) in enumerate(results):
                print(f"    {i:2d} {_fmt(kind, e):>8s} {s:8s} {t:4.1f}s {why[:150 + 100 * SPLIT]}")


if __name__ == "__main__":
    main()
