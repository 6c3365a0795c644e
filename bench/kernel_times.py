"""Time of the step's main kernels alone, in ns per body (per sphere for the contact kernels).

    PYTHONPATH=. python bench/kernel_times.py [--n 27000] [--settle 200] [--reps 50] [--rounds 5] [--worlds W]

Builds the settle box of bench/settle_box.py, runs ``--settle`` steps (so that the pile has
contacts; captured), then two eager steps, records the launches of one more step and replays each of ``advance_bodies``,
``pair_forces``, ``wall_forces`` (and any kernel named with ``--kernel``) ``--reps`` times in a
row; prints the best of ``--rounds`` rounds per kernel. The replays repeat the same launch on
the same state (advance_bodies writes the same output again; the contact kernels add the same
loads again), so the figures are each kernel's own cost on that configuration. Times are the
process's CPU time (Warp runs CPU kernels on the calling thread), so that other jobs on a
shared machine slow the figures less than they slow wall time (they still share caches).
"""

import argparse
import os
import time

import numpy as np

import warp as wp

from settle_box import build

from dem import launch as dem_launch
from dem.simulation import Simulation
from dem.solver import SolverOptions


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=27000)
    ap.add_argument("--worlds", type=int, default=1)
    ap.add_argument("--settle", type=int, default=200)
    ap.add_argument("--reps", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--kernel", action="append", default=[])
    ap.add_argument("--clumps", action="store_true", help="settle_box's dimer case (every body a clump of two spheres)")
    ap.add_argument("--rebuilds", type=int, default=0,
                    help="also time this many whole neighbour-list rebuilds of the state (per round)")
    ap.add_argument("--state", default=None,
                    help="npz of the settled kinematics: loaded if it exists (no settling), else written after "
                         "settling (compares kernel variants on one configuration; pair history starts at zero)")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    model, state = build(args.n, args.worlds, "cpu", clumps=args.clumps)
    fields = ("body_x", "body_q", "body_v", "body_w", "body_L", "body_active", "sphere_x")
    if args.state and os.path.exists(args.state):
        saved = np.load(args.state)
        for f in fields:
            getattr(state.kin, f).assign(saved[f])
        settled = state
    else:
        sim = Simulation(model, state, SolverOptions(dt=2e-5))  # settle in captured graphs (faster)
        sim.advance(args.settle)
        settled = sim.state
        if args.state:
            np.savez(args.state, **{f: getattr(settled.kin, f).numpy() for f in fields})
    sim = Simulation(model, settled, SolverOptions(dt=2e-5, graph_steps=0))  # eager: launches to record
    sim.advance(2)
    recorded = {}
    old = dem_launch.LaunchCache.launch

    def spy(self, kernel, dim, inputs, vary=None):
        old(self, kernel, dim, inputs, vary)
        key = (kernel.key, dim, self._signature(inputs, vary))
        recorded.setdefault(kernel.key, self._cmds[key][0])

    dem_launch.LaunchCache.launch = spy
    try:
        sim.advance(1)
    finally:
        dem_launch.LaunchCache.launch = old
    pairs = sim.solver.pairs
    listed = pairs.total
    print(f"LIST {listed} listed pairs ({listed / model.n_spheres:.2f} per sphere)")
    per = {"advance_bodies": model.n_bodies, "pair_forces": model.n_spheres, "wall_forces": model.n_spheres}
    names = ["advance_bodies", "pair_forces", "wall_forces"] + args.kernel
    for name in names:
        cmd = recorded.get(name)
        if cmd is None:
            print(f"{name}: not launched")
            continue
        best = float("inf")
        for _ in range(args.rounds):
            t0 = time.process_time()
            for _ in range(args.reps):
                cmd.launch()
            wp.synchronize_device("cpu")
            best = min(best, (time.process_time() - t0) / args.reps)
        n = per.get(name, model.n_bodies)
        print(f"KERNEL {name}: {1e6 * best:.1f} us per launch, {1e9 * best / n:.1f} ns per element (N={n})")
    if args.rebuilds:
        time_rebuilds(sim, args.rebuilds, args.rounds)


def time_rebuilds(sim, reps: int, rounds: int):
    """The whole neighbour-list rebuild (hash, sort, cell ranges, copies aside, search with
    the history transfer) of the current state, repeated: best of ``rounds`` rounds, CPU time."""
    pairs, st = sim.solver.pairs, sim.state
    best = float("inf")
    for _ in range(rounds):
        t0 = time.process_time()
        for _ in range(reps):
            pairs.rebuild(st, check=False)
        wp.synchronize_device("cpu")
        best = min(best, (time.process_time() - t0) / reps)
    n = sim.model.n_spheres
    print(f"KERNEL rebuild: {1e6 * best:.1f} us per launch, {1e9 * best / n:.1f} ns per element (N={n})")


if __name__ == "__main__":
    main()
