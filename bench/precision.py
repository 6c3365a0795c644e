"""float32 against float64 on the rigs: the same K parameter sets (seeds 1..K) as one batch
in each precision, and their KPIs compared with the replicates' spread.

    python bench/precision.py [--device cpu] [--rigs ledge,bin] [--coarse 3] [--worlds 4] [--cap S]

The precision is fixed when the engine is imported (``SEGCAL_DEM_PRECISION``), so each one
runs in a child process. One line per rig and KPI:

    BENCH case=precision rig=ledge kpi=aor worlds=4 f64_mean=... f64_sd=... f32_mean=... f32_sd=...
          diff=... diff_per_sd=... f64=[...] f32=[...]

``diff_per_sd`` is |mean32 - mean64| over the float64 replicates' standard deviation: below 1
the two precisions give the same KPI within the replicate spread (a trajectory in float32
departs from float64's within a few thousand steps, as two seeds do, so the worlds are
compared as samples, not one by one).
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def child(a):
    from calibrate.rigs import get_rig
    from calibrate.rigs.batch import base_config, build_batch, drive
    from dem.devices import init_warp
    from rigs import capped  # bench/rigs.py, beside this script

    init_warp(a.device)
    out = {}
    for name in a.rigs.split(","):
        rig = get_rig(name)
        cfg = capped(base_config(rig, None, a.coarse), a.cap)
        t0 = time.perf_counter()
        res = drive(build_batch(rig, [rig.default_params(seed=1 + k) for k in range(a.worlds)], cfg, a.device))
        out[name] = {key: [r.kpis.get(key, float("nan")) for r in res] for key in rig.kpi_names}
        out[name]["status"] = [r.status for r in res]
        out[name]["wall_s"] = time.perf_counter() - t0  # the build, its compile and the run
    print("RESULT " + json.dumps(out), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--rigs", default="ledge,bin")
    ap.add_argument("--coarse", type=float, default=3.0)
    ap.add_argument("--worlds", type=int, default=4)
    ap.add_argument("--cap", type=float, default=None, help="limit every stage cap to this many simulated seconds")
    ap.add_argument("--keep", default=None, metavar="JSON",
                    help="keep each precision's results in this file; a later run with the same device, rigs, "
                         "coarse, worlds and cap reuses float64's (float32 always runs: the one a change targets)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a)
        return
    runs = {}
    key = f"{a.device} {a.rigs} coarse={a.coarse:g} worlds={a.worlds} cap={a.cap}"
    kept = {}
    if a.keep and os.path.exists(a.keep):
        with open(a.keep) as f:
            kept = json.load(f)
    for precision in ("float64", "float32"):
        if precision == "float64" and f"{key} {precision}" in kept:
            runs[precision] = kept[f"{key} {precision}"]
            print(f"# {precision}: the results kept in {a.keep}", flush=True)
            continue
        cmd = [sys.executable, __file__, "--child", "--device", a.device, "--rigs", a.rigs, "--coarse", str(a.coarse),
               "--worlds", str(a.worlds)] + ([] if a.cap is None else ["--cap", str(a.cap)])
        proc = subprocess.run(cmd, env=dict(os.environ, SEGCAL_DEM_PRECISION=precision), capture_output=True, text=True)
        line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
        if proc.returncode or not line:
            sys.exit(f"{precision} run failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
        runs[precision] = json.loads(line[-1][len("RESULT "):])
        if a.keep:
            kept[f"{key} {precision}"] = runs[precision]
            with open(a.keep, "w") as f:
                json.dump(kept, f)
    for name in a.rigs.split(","):
        print(f"BENCH case=precision-time rig={name} device={a.device} coarse={a.coarse:g} worlds={a.worlds} "
              f"f64_wall_s={runs['float64'][name]['wall_s']:.1f} f32_wall_s={runs['float32'][name]['wall_s']:.1f}", flush=True)
        for key, v64 in runs["float64"][name].items():
            if key in ("status", "wall_s"):
                continue
            x64, x32 = np.asarray(v64, float), np.asarray(runs["float32"][name][key], float)
            m64, m32 = np.nanmean(x64), np.nanmean(x32)
            sd64, sd32 = np.nanstd(x64, ddof=1), np.nanstd(x32, ddof=1)
            print(f"BENCH case=precision rig={name} kpi={key} device={a.device} coarse={a.coarse:g} worlds={a.worlds} "
                  f"f64_mean={m64:.3f} f64_sd={sd64:.3f} f32_mean={m32:.3f} f32_sd={sd32:.3f} diff={m32 - m64:+.3f} "
                  f"diff_per_sd={abs(m32 - m64) / sd64:.2f} f64={np.round(x64, 2).tolist()} f32={np.round(x32, 2).tolist()} "
                  f"status64={','.join(runs['float64'][name]['status'])} status32={','.join(runs['float32'][name]['status'])}",
                  flush=True)


if __name__ == "__main__":
    main()
