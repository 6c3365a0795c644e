"""Scenes of the paper (design/benchmarks.md): wall seconds per simulated second of each
rig, at paper scale (coarse 1) by default, on one device, alone or as batches.

    python bench/rigs.py --device cuda:0 [--coarse 1] [--rigs ledge,bin] [--batch 1,4,16] [--cap S] [--material sinter] [--scene FILE] [--profile | --profile-after T | --device-times-after T]

Runs every rig through all its stages as batches of K worlds (K parameter sets: the
rig's default point with seeds 1..K; ``--cap`` limits every stage cap to S simulated
seconds, for slow devices) and prints one line per rig and K:

    BENCH case=rig-ledge device=... coarse=1 worlds=K bodies=... dt=... sim_s=... wall_s=...
          wall_per_sim_s=... wall_per_sim_s_per_world=... stages=fill:0.86s,... kpi=...

``wall_per_sim_s`` is the batch's wall seconds per simulated second of its longest world;
``wall_per_sim_s_per_world`` divides it by K (the cost of one world in the batch).
"""

import argparse
import contextlib
import dataclasses
import logging
import time

import numpy as np
import warp as wp

from calibrate.rigs import get_rig
from calibrate.rigs.batch import base_config, build_batch, drive
from dem.devices import init_warp
from dem.launch import StepPolicy, registers_tag
from dem.precision import PRECISION
from stage_timer import StageTimer  # bench/stage_timer.py, beside this script

RIGS = ("bulk_density", "ledge", "bin", "bin_mixture")


def capped(cfg, cap):
    """``cfg`` with every stage cap limited to ``cap`` simulated seconds (None: unchanged)."""
    if cap is None:
        return cfg
    st = cfg.stages
    return dataclasses.replace(cfg, stages=dataclasses.replace(
        st, pour_cap=min(st.pour_cap, cap), settle_cap=min(st.settle_cap, cap), drain_cap=min(st.drain_cap, cap)))


class ProfileDone(Exception):
    """Raised by :class:`ProfileWindow` after its table: the run stops there."""


class ProfileWindow:
    """A drive() progress callback: at the first host wake after ``after`` simulated seconds
    the steps turn eager under a :class:`StageTimer`; at the next wake the timer's table is
    printed and the run stopped (:class:`ProfileDone`)."""

    def __init__(self, sim, after: float, what: str):
        self.sim, self.after, self.what = sim, after, what
        self.timer = None

    def __call__(self, driver):
        sim = self.sim
        if self.timer is None:
            if sim.state.time >= self.after:
                sim.solver.policy = StepPolicy(sim.model.device, graph_steps=0)
                self.timer = StageTimer(sim.model.device).__enter__()
                self.step0, self.t0 = sim.state.step, time.perf_counter()
            return
        wp.synchronize_device(sim.model.device)
        wall, steps = time.perf_counter() - self.t0, sim.state.step - self.step0
        self.timer.__exit__(None, None, None)
        print(f"stage times of {self.what} from t = {sim.state.time:.3f} s back {steps} steps "
              f"({sim.model.n_bodies} bodies, {int(sim.state.active().sum())} in the run):\n"
              f"{self.timer.report(wall, steps)}", flush=True)
        raise ProfileDone


class DeviceTimes:
    """A drive() progress callback for CUDA: from the first host wake after ``after`` simulated
    seconds, one wake of captured steps timed on the device (Warp's activity timing of graph
    launches), then one wake of eager steps with every kernel, copy and memset timed on the
    device (CUDA events: no launch gap, no host time, unlike :class:`ProfileWindow`); prints
    both, per step, and stops the run (:class:`ProfileDone`). The captured step less the sum
    of its kernels' device times is what the graph costs around them (its nodes, conditions
    and gaps; Warp's sorts and scans run CUB kernels that the activity timing does not see)."""

    def __init__(self, sim, after: float, what: str):
        self.sim, self.after, self.what = sim, after, what
        self.phase = 0

    def __call__(self, driver):
        sim = self.sim
        if self.phase == 0:
            if sim.state.time >= self.after:
                wp.timing_begin(cuda_filter=wp.TIMING_GRAPH)
                self.phase, self.step0, self.t0 = 1, sim.state.step, time.perf_counter()
            return
        if self.phase == 1:
            graphs = wp.timing_end()
            self.captured = (sum(r.elapsed for r in graphs) * 1e3, time.perf_counter() - self.t0,
                             sim.state.step - self.step0, len(graphs))
            sim.solver.policy = StepPolicy(sim.model.device, graph_steps=0)
            wp.timing_begin(cuda_filter=wp.TIMING_ALL)
            self.phase, self.step0, self.t0 = 2, sim.state.step, time.perf_counter()
            return
        results = wp.timing_end()
        wall, steps = time.perf_counter() - self.t0, sim.state.step - self.step0
        per = {}
        for r in results:
            name = r.name.removeprefix("forward kernel ")
            total, calls = per.get(name, (0.0, 0))
            per[name] = (total + r.elapsed * 1e3, calls + 1)
        g_us, g_wall, g_steps, g_launches = self.captured
        lines = [f"device times of {self.what} at t = {sim.state.time:.3f} s ({sim.model.n_bodies} bodies, "
                 f"{int(sim.state.active().sum())} in the run):",
                 f"  captured: {g_steps} steps in {g_launches} graph launches, device {g_us / max(g_steps, 1):.1f} us "
                 f"per step (wall {g_wall / max(g_steps, 1) * 1e6:.1f})",
                 f"  eager: {steps} steps, wall {wall / max(steps, 1) * 1e6:.1f} us per step; device time per kernel:"]
        for name, (us, calls) in sorted(per.items(), key=lambda kv: -kv[1][0]):
            lines.append(f"    {name:40s} {us / max(steps, 1):9.2f} us per step  {calls / max(steps, 1):6.2f} calls per "
                         f"step  {us / calls:8.2f} us per call")
        lines.append(f"    {'(all of them)':40s} {sum(v[0] for v in per.values()) / max(steps, 1):9.2f} us per step")
        print("\n".join(lines), flush=True)
        raise ProfileDone


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--coarse", type=float, default=1.0)
    ap.add_argument("--rigs", default=",".join(RIGS))
    ap.add_argument("--batch", default="1", help="comma-separated batch sizes K")
    ap.add_argument("--cap", type=float, default=None, help="limit every stage cap to this many simulated seconds")
    ap.add_argument("--seed", type=int, default=1, help="seed of the first world (world k gets seed + k)")
    ap.add_argument("--scene", default=None, help="a rig scene file whose settings replace the packaged scene's")
    ap.add_argument("--material", default=None, help="material of the single-material rigs (default: the rig's)")
    ap.add_argument("--profile", action="store_true",
                    help="step eagerly and time every kernel and stage (bench/stage_timer.py), a table per rig and K")
    ap.add_argument("--profile-after", type=float, default=None, metavar="T",
                    help="run captured to T simulated seconds (a filled bed), then profile the driver's next "
                         "advance as --profile does, print its table and stop")
    ap.add_argument("--device-times-after", type=float, default=None, metavar="T",
                    help="CUDA: run captured to T simulated seconds, then time one host wake of captured steps "
                         "and one of eager steps on the device, per kernel (Warp's activity timing), and stop")
    ap.add_argument("-v", action="store_true")
    a = ap.parse_args()
    logging.basicConfig(level=logging.INFO if a.v else logging.WARNING)
    init_warp(a.device)
    for name in a.rigs.split(","):
        rig = get_rig(name)
        cfg = capped(base_config(rig, a.scene, a.coarse), a.cap)
        for k in (int(v) for v in a.batch.split(",")):
            params = [rig.default_params(seed=a.seed + i) for i in range(k)]
            if a.material is not None and hasattr(params[0], "material"):
                params = [dataclasses.replace(p, material=a.material) for p in params]
            wp.synchronize()
            t0 = time.perf_counter()
            batch = build_batch(rig, params, cfg, a.device)
            timer = contextlib.nullcontext()
            if a.profile:  # the timer wraps Python launches: eager steps
                batch.sim.solver.policy = StepPolicy(a.device, graph_steps=0)
                timer = StageTimer(batch.sim.model.device)
            if a.profile_after is not None or a.device_times_after is not None:
                what = f"rig {name}, {k} worlds"
                window = (ProfileWindow(batch.sim, a.profile_after, what) if a.profile_after is not None
                          else DeviceTimes(batch.sim, a.device_times_after, what))
                try:
                    drive(batch, progress=window)
                except ProfileDone:
                    continue
                raise SystemExit(f"the run ended before {window.after} simulated s: nothing profiled")
            with timer:
                res = drive(batch)
                wp.synchronize()
            if a.profile:
                steps = batch.sim.state.step
                print(f"stage times of rig {name}, {k} worlds, over {steps} steps:\n"
                      f"{timer.report(time.perf_counter() - t0, steps)}", flush=True)
            total = time.perf_counter() - t0
            sim_s = max(r.sim_time for r in res)
            wall = res[0].wall_s
            st = ",".join(f"{s['name'].replace(' ', '_')}:{s['t_end'] - s['t_start']:.2f}s" for s in res[0].stages)
            kpis = {key: float(np.mean([r.kpis[key] for r in res if key in r.kpis])) for key in rig.kpi_names}
            kpi = " ".join(f"{key}={v:.4g}" for key, v in kpis.items())
            status = ",".join(sorted({r.status for r in res}))
            mat = f" material={params[0].material}" if hasattr(params[0], "material") else ""
            print(f"BENCH case=rig-{name}{mat} device={a.device} coarse={a.coarse:g} worlds={k} "
                  f"bodies={batch.sim.model.n_bodies} dt={batch.sim.dt:.3g} sim_s={sim_s:.3f} wall_s={wall:.1f} "
                  f"wall_per_sim_s={wall / sim_s:.3g} wall_per_sim_s_per_world={wall / sim_s / k:.3g} "
                  f"build_s={batch.build_s:.1f} total_s={total:.1f} precision={PRECISION} pair_threads={batch.sim.solver.pair_threads} "
                  f"max_registers={registers_tag()} rebuilds={batch.sim.solver.pairs.builds} "
                  f"status={status} stages={st} {kpi}", flush=True)


if __name__ == "__main__":
    main()
