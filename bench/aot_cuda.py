"""Compile every Warp module of the engine for a CUDA architecture ahead of time, here.

A bare GPU machine otherwise spends its first minute or two of device time compiling the
kernels. Warp's compiler (NVRTC, inside the wheel) needs no GPU, so the CUBIN and PTX files can
be made on this machine and carried: the GPU run then finds them in its kernel cache, as long
as the sources, Warp's version and the precision are the same (the module hash covers them).

    python bench/aot_cuda.py --out .wcache [--arch 90]

`bench/gpu_run.sh` copies a carried `.wcache/` into its kernel cache before it starts.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import time

import warp as wp

# Every module of the product that defines kernels; the @wp.func modules compile into them.
ENGINE_MODULES = (
    "dem.collision",
    "dem.contacts",
    "dem.diagnostics",
    "dem.insertion",
    "dem.integrate",
    "dem.render",
)

log = logging.getLogger("aot_cuda")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="kernel cache folder to fill")
    parser.add_argument("--arch", type=int, default=90, help="CUDA compute capability (90: H100/H200)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    wp.config.quiet = True
    wp.config.kernel_cache_dir = args.out
    wp.init()
    for name in ENGINE_MODULES:
        importlib.import_module(name)
    from warp._src.context import user_modules

    for module in list(user_modules.values()):
        if not module.kernels:
            continue
        for use_ptx in (False, True):
            t0 = time.perf_counter()
            paths = wp.compile_aot_module(module, arch=args.arch, use_ptx=use_ptx)
            log.info("%-24s %-5s %6.1f s  %s", module.name, "ptx" if use_ptx else "cubin",
                     time.perf_counter() - t0, paths[0].name)


if __name__ == "__main__":
    main()
