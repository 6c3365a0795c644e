"""Bitwise trajectory check for engine refactors that must not change results.

    python bench/trajectory_check.py save before.npz
    python bench/trajectory_check.py compare before.npz

Runs two cases on the CPU and stores (or compares to the last bit) the final body
positions, velocities, angular momenta, loads, pair history and wall history:

- settle-box N = 8000 (bench/settle_box.py's scene), 600 steps: several list rebuilds;
- a rig-like case: two worlds, polydisperse spheres and sinter clumps poured into an
  open box past a swinging rectangle door and a rising plane, 3000 steps.
"""

import argparse
import logging
import sys

import numpy as np
import warp as wp

sys.path.insert(0, __file__.rsplit("/", 1)[0])

from settle_box import build as build_settle  # noqa: E402

from dem.builder import ModelBuilder  # noqa: E402
from dem.clump import sinter_template  # noqa: E402
from dem.materials import Interaction, Material  # noqa: E402
from dem.motion import Motion  # noqa: E402
from dem.placement import random_in_box  # noqa: E402
from dem.simulation import Simulation  # noqa: E402
from dem.solver import SolverOptions  # noqa: E402

log = logging.getLogger("trajectory_check")


def _rig():
    b = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    g = b.add_material(Material("grain", 2500.0, 1e7, 0.25))
    s = b.add_material(Material("steel", 7800.0, 1e7, 0.25))
    b.set_interaction(g, g, Interaction(0.5, 0.1, 0.5))
    b.set_interaction(g, s, Interaction(0.4, 0.05, 0.5))
    t = b.add_template("sinter", *sinter_template())
    for seed in (1, 2):
        w = b.add_world()
        rng = np.random.default_rng(seed)
        r = rng.uniform(1.5e-3, 3.5e-3, 300)
        b.add_spheres(w, random_in_box(r, (-0.02, -0.02, 0.01), (0.02, 0.02, 0.07), rng=rng), r, g,
                      velocities=rng.normal(0.0, 0.1, (300, 3)))
        b.add_clumps(w, t, rng.uniform((-0.02, -0.02, 0.075), (0.02, 0.02, 0.09), (30, 3)), 2e-3, g,
                     orientations=rng.normal(size=(30, 4)))
        b.add_box(w, (0.0, 0.0, 0.05), (0.025, 0.025, 0.05), s, open_faces=("+z",))
        b.add_rect(w, (0.0, 0.0, 0.03), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.01, 0.01, s,
                   motion=Motion(rotation=[(0.01, 8.0)], pivot=(0.0, -0.01, 0.03), axis=(1.0, 0.0, 0.0)))
        b.add_plane(w, (0.0, 0.0, 0.001), (0.0, 0.0, 1.0), s, motion=Motion(translation=[(0.02, (0.0, 0.0, 0.05))]))
    return Simulation(*b.finalize("cpu"), SolverOptions(dt=1e-5))


def _fingerprint(sim, prefix: str) -> dict:
    st = sim.state
    p = sim.solver.pairs
    out = {
        "x": st.kin.body_x.numpy(), "q": st.kin.body_q.numpy(), "v": st.kin.body_v.numpy(),
        "L": st.kin.body_L.numpy(), "f": st.loads.f.numpy(), "t": st.loads.t.numpy(),
        "wall_xi": st.wall_history()["xi"], "wall_count": st.wall_hist.count.numpy(),
        "pairs": p.pairs(), "pair_xi": st.pair_xi.numpy()[: p.total], "pair_mr": st.pair_mr.numpy()[: p.total],
        "builds": np.array([p.builds]),
    }
    return {f"{prefix}_{k}": v for k, v in out.items()}


def run_cases() -> dict:
    model, state = build_settle(8000, 1, "cpu")
    sim = Simulation(model, state, SolverOptions(dt=2e-5))
    sim.advance(600)
    data = _fingerprint(sim, "settle")
    rig = _rig()
    rig.advance(3000)
    data.update(_fingerprint(rig, "rig"))
    log.info("settle: %d builds, rig: %d builds, %d rig pairs", data["settle_builds"][0], data["rig_builds"][0],
             len(data["rig_pairs"]))
    return data


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("action", choices=("save", "compare"))
    ap.add_argument("path")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    wp.config.quiet = True
    wp.init()
    data = run_cases()
    if args.action == "save":
        np.savez(args.path, **data)
        log.info("saved %d arrays to %s", len(data), args.path)
        return
    ref = np.load(args.path)
    bad = [k for k in ref.files if ref[k].shape != data[k].shape or not np.array_equal(ref[k], data[k])]
    for k in bad:
        log.error("differs: %s", k)
    log.info("TRAJECTORY %s (%d arrays compared)", "IDENTICAL" if not bad else "DIFFERENT", len(ref.files))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
