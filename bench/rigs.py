"""Scenes of the paper (design/benchmarks.md): wall seconds per simulated second of each
rig, at paper scale (coarse 1) by default, on one device.

    python bench/rigs.py --device cuda:0 [--coarse 1] [--rigs ledge,bin] [--cap S]

Runs every rig of ``assets/scenes`` through all its stages (``--cap`` limits every stage
cap to S simulated seconds, for slow devices) and prints per rig one line:

    BENCH case=rig-ledge device=... coarse=1 bodies=... spheres=... dt=... sim_s=... wall_s=... wall_per_sim_s=...
          stages=fill:0.86s/12.3,... kpi=...

(``stages`` gives simulated seconds / wall seconds per simulated second of each stage.)
"""

import argparse
import dataclasses
import logging
import time

import warp as wp

from dem.rigs.config import load_rig_scene
from dem.rigs.run import run_rig

RIGS = ("bulk_density", "ledge", "bin", "bin_mixture")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--coarse", type=float, default=1.0)
    ap.add_argument("--rigs", default=",".join(RIGS))
    ap.add_argument("--cap", type=float, default=None, help="limit every stage cap to this many simulated seconds")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("-v", action="store_true")
    a = ap.parse_args()
    logging.basicConfig(level=logging.INFO if a.v else logging.WARNING)
    logging.getLogger("dem.solver").setLevel(logging.WARNING)
    wp.config.quiet = True
    wp.init()
    for name in a.rigs.split(","):
        cfg = load_rig_scene(f"assets/scenes/{name}.toml")
        cfg = dataclasses.replace(cfg, coarse=a.coarse, seed=a.seed)
        if a.cap is not None:
            st = cfg.stages
            cfg = dataclasses.replace(cfg, stages=dataclasses.replace(
                st, pour_cap=min(st.pour_cap, a.cap), settle_cap=min(st.settle_cap, a.cap),
                drain_cap=min(st.drain_cap, a.cap)))
        wp.synchronize()
        t0 = time.perf_counter()
        res = run_rig(cfg, a.device)
        wp.synchronize()
        total = time.perf_counter() - t0
        stages = ",".join(f"{s['name'].replace(' ', '_')}:{s['t_end'] - s['t_start']:.2f}s/"
                          f"{s['wall_s'] / max(s['t_end'] - s['t_start'], 1e-12):.3g}" for s in res["stages"])
        k = res["kpis"]
        if "bulk_density" in k:
            kpi = f"bulk_density={k['bulk_density']:.1f}"
        else:
            kpi = f"aor_image={k['aor_image'].get('aor_deg')} aor_positions={k['aor_positions'].get('aor_deg')}"
            if "rsd" in k:
                kpi += f" rsd_pellet={k['rsd'].get('rsd_pellet')} rsd_sinter={k['rsd'].get('rsd_sinter')}"
        print(f"BENCH case=rig-{name} device={a.device} coarse={a.coarse:g} bodies={res['n_bodies']} "
              f"spheres={res['n_spheres']} inserted={res['mass_balance']['inserted']} dt={res['dt']:.3g} "
              f"sim_s={res['sim_time']:.3f} wall_s={res['wall_s']:.1f} wall_per_sim_s={res['wall_s_per_sim_s']:.3g} "
              f"build_s={res['build_s']:.1f} total_s={total:.1f} stages={stages} {kpi}", flush=True)


if __name__ == "__main__":
    main()
