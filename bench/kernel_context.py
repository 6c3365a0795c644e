"""Kernel times in the context of the step: the launches of two recorded steps (A -> B, B -> A)
replayed in order, each timed, so that each kernel finds the caches as the step leaves them
(bench/kernel_times.py replays one kernel alone, on data it has just touched: it hides the
misses that the step's other kernels cause).

    PYTHONPATH=. python bench/kernel_context.py STATE.npz [--rounds 5] [--reps 30] [--sphere-orientation off]

STATE.npz: settled kinematics as ``kernel_times.py --state`` writes them (written here after
``--settle`` steps if it does not exist). Prints per kernel the best of ``--rounds`` rounds of
``--reps`` replayed pairs of steps, process CPU time, us per step and ns per sphere (the loads'
three ``zero_`` calls as one line). Pair history starts at zero; replays add the same loads again.
"""

import argparse
import os
import time
from collections import defaultdict

import numpy as np
import warp as wp

from settle_box import build

from dem import launch as dem_launch
from dem.simulation import Simulation
from dem.solver import SolverOptions

FIELDS = ("body_x", "body_q", "body_v", "body_w", "body_L", "body_active", "sphere_x")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("state")
    ap.add_argument("--n", type=int, default=27000)
    ap.add_argument("--settle", type=int, default=4500)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--sphere-orientation", choices=("on", "off"), default="on",
                    help="ModelBuilder.sphere_orientation of the replayed steps (the state file is the same)")
    args = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    model, state = build(args.n, 1, "cpu", sphere_orientation=args.sphere_orientation == "on")
    if os.path.exists(args.state):
        saved = np.load(args.state)
        for f in FIELDS:
            getattr(state.kin, f).assign(saved[f])
    else:
        sim = Simulation(model, state, SolverOptions(dt=2e-5))
        sim.advance(args.settle)
        state = sim.state
        np.savez(args.state, **{f: getattr(state.kin, f).numpy() for f in FIELDS})
    sim = Simulation(model, state, SolverOptions(dt=2e-5, graph_steps=0))  # eager: launches to record
    sim.advance(3)
    rec = []
    old = dem_launch.LaunchCache.launch

    def spy(self, kernel, dim, inputs, vary=None):
        old(self, kernel, dim, inputs, vary)
        rec.append((kernel.key, self._cmds[(kernel.key, dim, self._signature(inputs, vary))][0]))

    dem_launch.LaunchCache.launch = spy
    try:
        sim.advance(2)
    finally:
        dem_launch.LaunchCache.launch = old
    zeros = [sim.state.loads.f, sim.state.loads.t, sim._spare.loads.f, sim._spare.loads.t]
    best = defaultdict(lambda: float("inf"))
    for _ in range(args.rounds):
        tt = defaultdict(float)
        for _ in range(args.reps):
            for name, cmd in rec:
                t0 = time.process_time()
                cmd.launch()
                tt[name] += time.process_time() - t0
            t0 = time.process_time()
            for a in zeros:
                a.zero_()
            tt["zero loads"] += time.process_time() - t0
        for k, v in tt.items():
            best[k] = min(best[k], v / (2 * args.reps))
    n = model.n_spheres
    for k, v in sorted(best.items(), key=lambda kv: -kv[1]):
        print(f"KERNEL {k}: {1e6 * v:.1f} us per step, {1e9 * v / n:.1f} ns per sphere")
    print(f"SUM {1e9 * sum(best.values()) / n:.1f} ns per sphere")


if __name__ == "__main__":
    main()
