"""Pellets lost from the ledge box before its door opens (bounced out while pouring), per
world of one batch of seeds 1..K at coarse 3, with each world's AoR and status.

    python bench/ledge_door_losses.py [--device cpu] [--worlds 16]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from calibrate.rigs import get_rig
from calibrate.rigs.batch import run_batch
from dem.devices import init_warp
from dem.snapshots import read_snapshot

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--worlds", type=int, default=16)
    a = ap.parse_args()
    init_warp(a.device)
    rig = get_rig("ledge")
    out = Path(tempfile.mkdtemp())
    res = run_batch(rig, [rig.default_params(seed=1 + k) for k in range(a.worlds)], device=a.device, coarse=3.0,
                    out_dir=out, snapshots=True)
    lost = []
    for w, r in enumerate(res):
        snap = read_snapshot(out / "snapshots.h5", r.details["snapshot_steps"]["settle"])
        mb = r.details["mass_balance"]
        lost.append(int(snap["removed"][w]) / mb["inserted"])
        print(f"world {w} seed {w + 1}: lost before the door {int(snap['removed'][w])} of {mb['inserted']}, "
              f"status {r.status}, aor {r.kpis.get('aor', float('nan')):.2f} / {r.kpis.get('aor_positions', float('nan')):.2f}")
    print(f"BENCH case=ledge-door-losses device={a.device} worlds={a.worlds} lost_share_mean={np.mean(lost):.4f} "
          f"lost_share_max={np.max(lost):.4f} aor_mean={np.nanmean([r.kpis.get('aor', np.nan) for r in res]):.2f}")


if __name__ == "__main__":
    main()
