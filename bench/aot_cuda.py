"""Compile every Warp module of the engine for a CUDA architecture ahead of time, here.

A bare GPU machine otherwise spends its first minute or two of device time compiling the
kernels. Warp's compiler (NVRTC, inside the wheel) needs no GPU, so the CUBIN and PTX files can
be made on this machine and carried: the GPU run then finds them in its kernel cache, as long
as the sources, Warp's version and the precision are the same (the module hash covers them).

    python bench/aot_cuda.py --out .wcache [--arch 90]
    SEGCAL_DEM_PRECISION=float32 python bench/aot_cuda.py --out .wcache   # the float32 build too
    SEGCAL_DEM_MAX_REGISTERS=wall_forces=128 python bench/aot_cuda.py --out .wcache --modules dem.contacts

`bench/gpu_run.sh` copies a carried `.wcache/` into its kernel cache before it starts.
It also prints the compiler's resource report read from each CUBIN (registers and stack frame
per kernel: a frame above zero in a hot kernel means local-memory traffic), at no device time.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import struct
import time
from pathlib import Path

import warp as wp

import dem

log = logging.getLogger("aot_cuda")

# .nv.info attributes (format 4: symbol index, value) of the CUDA ELF
_EIATTR = {0x2F: "regs", 0x11: "frame"}


def resource_report(cubin: Path) -> dict[str, dict[str, int]]:
    """Registers and stack frame (bytes) of every kernel in a CUBIN (a 64-bit CUDA ELF)."""
    b = cubin.read_bytes()
    if b[:4] != b"\x7fELF" or b[4] != 2:
        raise ValueError(f"{cubin} is not a 64-bit ELF file")
    shoff = struct.unpack_from("<Q", b, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", b, 0x3A)
    secs = [struct.unpack_from("<IIQQQQIIQQ", b, shoff + i * shentsize) for i in range(shnum)]

    def cstr(base, off):
        return b[base + off:b.index(b"\0", base + off)].decode()

    names = [cstr(secs[shstrndx][4], s[0]) for s in secs]
    symtab = next(s for s in secs if s[1] == 2)  # SHT_SYMTAB
    strtab = secs[symtab[6]][4]
    syms = [cstr(strtab, struct.unpack_from("<I", b, symtab[4] + i * 24)[0]) for i in range(symtab[5] // 24)]
    out: dict[str, dict[str, int]] = {}
    for s, name in zip(secs, names):
        if name != ".nv.info":
            continue
        o, end = s[4], s[4] + s[5]
        while o < end:
            fmt, attr = b[o], b[o + 1]
            if fmt == 4:  # attribute with a 16-bit size and data
                size = struct.unpack_from("<H", b, o + 2)[0]
                if attr in _EIATTR and size == 8:
                    sym, value = struct.unpack_from("<II", b, o + 4)
                    kernel = syms[sym].split("_cuda_kernel_forward")[0]
                    if syms[sym].endswith("_cuda_kernel_forward"):
                        out.setdefault(kernel, {})[_EIATTR[attr]] = value
                o += 4 + size
            elif fmt in (1, 2, 3):  # no value, 1 byte, 2 bytes
                o += (2, 4, 4)[fmt - 1]
            else:
                break
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="kernel cache folder to fill")
    parser.add_argument("--arch", type=int, default=90, help="CUDA compute capability (90: H100/H200)")
    parser.add_argument("--block-dims", default="256,128",
                        help="threads per block to compile for (comma-separated; SolverOptions.block_dim)")
    parser.add_argument("--modules", default=None,
                        help="only these modules (comma-separated, e.g. dem.contacts: a variant of one module)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    wp.config.quiet = True
    wp.config.kernel_cache_dir = args.out
    wp.init()
    # every module of the engine, so that each one that defines kernels is registered with Warp
    for info in pkgutil.walk_packages(dem.__path__, "dem."):
        importlib.import_module(info.name)
    from warp._src.context import user_modules

    from dem.launch import SCAN_CHUNKS

    block_dims = [int(v) for v in args.block_dims.split(",")]
    # the scan's tile kernel runs as one block of SCAN_CHUNKS threads: its module is loaded at that size too
    tiles = {"dem.launch": [SCAN_CHUNKS]}
    only = None if args.modules is None else set(args.modules.split(","))
    for module in list(user_modules.values()):
        if not module.kernels or (only is not None and module.name not in only):
            continue
        default = module.options["block_dim"]
        for block_dim in block_dims + [b for b in tiles.get(module.name, []) if b not in block_dims]:
            module.options["block_dim"] = block_dim  # Warp compiles one variant per block size
            for use_ptx in (False, True):
                t0 = time.perf_counter()
                paths = wp.compile_aot_module(module, arch=args.arch, use_ptx=use_ptx)
                log.info("%-24s %4d %-5s %6.1f s  %s", module.name, block_dim, "ptx" if use_ptx else "cubin",
                         time.perf_counter() - t0, paths[0].name)
                if not use_ptx:
                    for kernel, res in sorted(resource_report(paths[0]).items()):
                        log.info("    %-40s registers %3d  frame %4d B", kernel, res.get("regs", -1),
                                 res.get("frame", 0))
        module.options["block_dim"] = default

if __name__ == "__main__":
    main()
