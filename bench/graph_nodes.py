"""What one node of a captured CUDA graph costs, by kind: the floor under a small model's step.

    python bench/graph_nodes.py --device cuda:0 [--nodes 12] [--loops 5000] [--n 4096]

A graph is captured as the engine captures its steps (``wp.capture_while`` over a device flag
that a one-thread kernel counts down), its body one of: ``nodes`` kernels over ``n`` elements
in a chain, ``nodes`` memsets of an ``n``-element vec3 array, or ``nodes`` ``wp.capture_if``
nodes each around one such kernel. Prints one line per kind, the wall time per loop minus the
bare loop's (a body of the count-down alone) divided by ``nodes``:

    BENCH case=graph-nodes kind=kernel|memset|if_kernel device=... n=... us_per_node=...

The engine's step on CUDA is about a dozen such nodes (dem.solver.Solver._step); this says
which of them to fuse first. Runs on the CPU too (Warp's CPU capture), where it measures the
replay's per-operation cost instead.
"""

import argparse
import logging
import time

import warp as wp

log = logging.getLogger("graph_nodes")


@wp.kernel
def _touch(a: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    a[i] = a[i] + wp.vec3d(1.0, 0.0, 0.0)


@wp.kernel
def _count_down(flag: wp.array(dtype=wp.int32), left: wp.array(dtype=wp.int32)):
    c = left[0] - 1
    left[0] = c
    if c <= 0:
        flag[0] = 0


def _time(device, body, flag, left, loops: int) -> float:
    """Seconds per loop of a captured while-loop whose body is ``body()`` and the count-down."""

    def one():
        body()
        wp.launch(_count_down, 1, inputs=[flag, left], device=device)

    with wp.ScopedCapture(device=device) as cap:
        wp.capture_while(flag, one)
    best = float("inf")
    for _ in range(3):
        flag.fill_(1)
        left.fill_(loops)
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        wp.capture_launch(cap.graph)
        wp.synchronize_device(device)
        best = min(best, (time.perf_counter() - t0) / loops)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--nodes", type=int, default=12, help="nodes per loop body")
    ap.add_argument("--loops", type=int, default=5000)
    ap.add_argument("--n", type=int, default=4096, help="elements per kernel and memset (a small rig's spheres)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    wp.config.quiet = True
    wp.init()
    dev = wp.get_device(args.device)
    a = wp.zeros(args.n, dtype=wp.vec3d, device=dev)
    flag = wp.ones(1, dtype=wp.int32, device=dev)
    left = wp.zeros(1, dtype=wp.int32, device=dev)
    on = wp.ones(1, dtype=wp.int32, device=dev)

    def kernels():
        for _ in range(args.nodes):
            wp.launch(_touch, args.n, inputs=[a], device=dev)

    def memsets():
        for _ in range(args.nodes):
            a.zero_()

    def ifs():
        for _ in range(args.nodes):
            wp.capture_if(on, lambda: wp.launch(_touch, args.n, inputs=[a], device=dev))

    wp.launch(_touch, args.n, inputs=[a], device=dev)  # load the module before any capture
    bare = _time(dev, lambda: None, flag, left, args.loops)
    print(f"BENCH case=graph-nodes kind=loop device={args.device} n={args.n} us_per_loop={1e6 * bare:.2f}", flush=True)
    per_kernel = None
    for kind, body in (("kernel", kernels), ("memset", memsets), ("if_kernel", ifs)):
        t = _time(dev, body, flag, left, args.loops)
        us = 1e6 * (t - bare) / args.nodes
        extra = ""
        if kind == "kernel":
            per_kernel = us
        elif kind == "if_kernel":
            extra = f" us_per_condition={us - per_kernel:.2f}"
        print(f"BENCH case=graph-nodes kind={kind} device={args.device} n={args.n} nodes={args.nodes} "
              f"us_per_node={us:.2f}{extra}", flush=True)


if __name__ == "__main__":
    main()
