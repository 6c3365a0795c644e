"""settle-box benchmark of design/benchmarks.md: N = n^3 spheres settling in a closed box.

    python bench/settle_box.py --device cpu --n 27000 [--steps 5000] [--worlds W] [--eager | --graph-steps K] [--profile]
        [--clumps] [--sphere-orientation off]

Prints one line: BENCH case=settle-box device=... N=... worlds=... steps=... psps=... contacts_pp=... ke=...
launch=graph|eager us_per_step=... (float32 with SEGCAL_DEM_PRECISION=float32 in the environment; the
line says which). ``us_per_step`` is the wall time of a step averaged over the measured steps
(host and device together; on the CPU they are the same thread); ``cpu_s`` and ``cpu_psps`` use the
process's CPU time instead of wall time (on a machine shared with other jobs, the time this process
actually ran; the CPU device runs kernels on the calling thread). N need not be a cube: the
first N sites of the smallest cubic lattice that holds them (a 70-body world, say).
``--sphere-orientation off`` builds the model with ``ModelBuilder(sphere_orientation=False)``
(single spheres' orientations not integrated, as LIGGGHTS' nve/sphere keeps none; every other
quantity the same to the bit); the line says ``sphere_orientation=on|off``.
"""

import argparse
import contextlib
import logging
import time

import numpy as np
import warp as wp

from stage_timer import StageTimer

from dem.builder import ModelBuilder
from dem.diagnostics import contact_counts, kinetic_energy
from dem.launch import PAIR_THREADS, registers_tag
from dem.materials import Interaction, Material
from dem.precision import PRECISION
from dem.simulation import Simulation
from dem.solver import SolverOptions

D = 0.010
SPACING = 1.2 * D
log = logging.getLogger("settle_box")


DIMER = ([(-0.25, 0.0, 0.0), (0.25, 0.0, 0.0)], [0.25, 0.25])  # --clumps: two spheres of D/4, 1 D long


def build(n_total: int, worlds: int, device: str, seed: int = 1, frictions=None, clumps: bool = False,
          sphere_orientation: bool = True):
    n = round(n_total ** (1.0 / 3.0))
    while n**3 < n_total:
        n += 1
    L = n * SPACING
    b = ModelBuilder(gravity=(0.0, 0.0, -9.81), sphere_orientation=sphere_orientation)
    mat = b.add_material(Material("sphere", 3985.0, 1e8, 0.25))
    wall = b.add_material(Material("wall", 3985.0, 1e8, 0.25))
    dimer = b.add_template("dimer", *DIMER) if clumps else None
    idx = np.arange(n)
    g = np.stack(np.meshgrid(idx, idx, idx, indexing="ij"), -1).reshape(-1, 3)[:, ::-1]  # x fastest
    pos = ((g + 0.5) * SPACING)[:n_total]
    rng = np.random.default_rng(seed)
    for w in range(worlds):
        world = b.add_world(domain_lo=(-L, -L, -L), domain_hi=(2 * L, 2 * L, 2 * L))
        mu_s, mu_r = (0.5, 0.3) if frictions is None else frictions[w]
        b.set_interaction(mat, mat, Interaction(mu_s, mu_r, 0.42), world=world)
        b.set_interaction(mat, wall, Interaction(mu_s, mu_r, 0.42), world=world)
        vel = rng.uniform(-0.1, 0.1, size=(n_total, 3))
        if clumps:
            q = rng.normal(size=(n_total, 4))
            q /= np.linalg.norm(q, axis=1)[:, None]
            b.add_clumps(world, dimer, pos, np.full(n_total, D), mat, orientations=q, velocities=vel)
        else:
            b.add_spheres(world, pos, 0.5 * D, mat, velocities=vel)
        for axis in range(3):
            for side in (0, 1):
                p = np.zeros(3)
                p[axis] = side * L
                nrm = np.zeros(3)
                nrm[axis] = 1.0 if side == 0 else -1.0
                b.add_plane(world, p, nrm, wall)
    return b.finalize(device)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=int, default=27000)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--worlds", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--block-dim", type=int, default=256, help="CUDA threads per block (SolverOptions.block_dim)")
    ap.add_argument("--profile", action="store_true",
                    help="time every kernel and stage of the measured steps (bench/stage_timer.py) and log a table")
    ap.add_argument("--vary-friction", action="store_true", help="batched-worlds case: own sliding/rolling per world")
    ap.add_argument("--clumps", action="store_true",
                    help="clump case: every body a dimer of two spheres of D/4 (N bodies, 2 N spheres; psps counts bodies)")
    ap.add_argument("--sphere-orientation", choices=("on", "off"), default="on",
                    help="integrate single spheres' orientations (ModelBuilder.sphere_orientation; default on)")
    ap.add_argument("--eager", action="store_true", help="eager stepping (SolverOptions.graph_steps=0)")
    ap.add_argument("--graph-steps", type=int, default=None, help="steps per captured graph launch (default: all)")
    ap.add_argument("--pair-threads", choices=PAIR_THREADS, default=None,
                    help="pair-force threads by owner sphere or by list slot (default: the device's)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    wp.config.quiet = True
    wp.init()
    frictions = None
    if args.vary_friction:
        rng = np.random.default_rng(7)
        frictions = list(zip(rng.uniform(0.2, 0.9, args.worlds), rng.uniform(0.0, 0.5, args.worlds)))
    model, state = build(args.n, args.worlds, args.device, frictions=frictions, clumps=args.clumps,
                         sphere_orientation=args.sphere_orientation == "on")
    graph_steps = 0 if args.eager or args.profile else args.graph_steps  # the timer wraps Python launches
    sim = Simulation(model, state, SolverOptions(dt=2e-5, block_dim=args.block_dim, graph_steps=graph_steps,
                                                    pair_threads=args.pair_threads))
    launch = "graph" if sim.solver.policy.captured else "eager"
    sim.advance(args.warmup)
    wp.synchronize_device(model.device)
    timer = StageTimer(model.device) if args.profile else contextlib.nullcontext()
    with timer:
        t0, c0 = time.perf_counter(), time.process_time()
        sim.advance(args.steps - args.warmup)
        wp.synchronize_device(model.device)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
    if args.profile:
        log.warning("stage times over %d steps (%.2f s):\n%s", args.steps - args.warmup, wall,
                    timer.report(wall, args.steps - args.warmup))
    psps = args.n * args.worlds * (args.steps - args.warmup) / wall
    pairs, _ = contact_counts(sim)
    ke = kinetic_energy(model, sim.state) / args.worlds
    print(
        f"BENCH case={'batched-worlds' if args.vary_friction else 'settle-box'}{'-dimers' if args.clumps else ''} device={args.device} N={args.n} "
        f"worlds={args.worlds} steps={args.steps} psps={psps:.3g} contacts_pp={2.0 * pairs / (args.n * args.worlds):.3f} "
        f"ke={ke:.4g} rebuilds={sim.solver.pairs.builds} wall_s={wall:.2f} precision={PRECISION} block_dim={args.block_dim} "
        f"launch={launch}{'' if graph_steps is None else f' graph_steps={graph_steps}'} "
        f"sphere_orientation={args.sphere_orientation} pair_threads={sim.solver.pair_threads} "
        f"max_registers={registers_tag()} "
        f"us_per_step={1e6 * wall / (args.steps - args.warmup):.1f} cpu_s={cpu:.2f} "
        f"cpu_psps={args.n * args.worlds * (args.steps - args.warmup) / cpu:.3g}"
    )


if __name__ == "__main__":
    main()
