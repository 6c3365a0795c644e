"""Wall time per kernel and per stage of the engine's step, for bench/settle_box.py --profile.

Wraps ``wp.launch``, the replays of :class:`dem.launch.LaunchCache`, Warp's sort and scan,
array clears and copies, and the solver's list rebuild, synchronising the device after each
call, so that each kernel's time is its own (on the CPU, launches run synchronously anyway).
The time that no wrapper accounts for is the Python of the step loop.
"""

import logging
import time
from collections import defaultdict

import warp as wp

log = logging.getLogger(__name__)

REBUILD = "[rebuild_lists, all of it]"


class StageTimer:
    """Accumulates seconds and calls per name while installed (a context manager)."""

    def __init__(self, device):
        self.device = device
        self.seconds = defaultdict(float)
        self.calls = defaultdict(int)
        self._depth = 0
        self._undo = []

    def _timed(self, name_of, fn, outer=False):
        timer = self

        def wrapper(*args, **kwargs):
            if timer._depth:
                return fn(*args, **kwargs)  # inside another timed call: counted there
            step = 0 if outer else 1  # an outer stage lets the calls inside it be timed too
            timer._depth += step
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                wp.synchronize_device(timer.device)
                name = name_of(args, kwargs)
                timer.seconds[name] += time.perf_counter() - t0
                timer.calls[name] += 1
                timer._depth -= step

        return wrapper

    def _patch(self, owner, attr, name_of, outer=False):
        old = getattr(owner, attr)
        setattr(owner, attr, self._timed(name_of, old, outer))
        self._undo.append((owner, attr, old))

    def __enter__(self):
        from dem import launch, solver

        self._patch(wp, "launch", lambda a, k: a[0].key)
        self._patch(launch.LaunchCache, "launch", lambda a, k: a[1].key)
        self._patch(wp.utils, "radix_sort_pairs", lambda a, k: "radix_sort_pairs")
        self._patch(wp.utils, "array_scan", lambda a, k: "array_scan")
        self._patch(wp, "copy", lambda a, k: "wp.copy")
        self._patch(solver.Solver, "rebuild_lists", lambda a, k: REBUILD, outer=True)
        self._patch(wp.array, "zero_", lambda a, k: "array.zero_")
        return self

    def __exit__(self, *exc):
        for owner, attr, old in reversed(self._undo):
            setattr(owner, attr, old)
        self._undo.clear()

    def report(self, wall: float, steps: int) -> str:
        """A table: name, calls, total s, us per step, share of ``wall``."""
        rows = sorted(self.seconds.items(), key=lambda kv: -kv[1])
        accounted = sum(s for n, s in rows if n != REBUILD)
        lines = [f"{'stage':<28} {'calls':>7} {'s':>8} {'us/step':>9} {'share':>6}"]
        for name, s in rows:
            lines.append(f"{name:<28} {self.calls[name]:>7} {s:>8.3f} {1e6 * s / steps:>9.1f} {100 * s / wall:>5.1f}%")
        rest = wall - accounted
        lines.append(f"{'python and other':<28} {'':>7} {rest:>8.3f} {1e6 * rest / steps:>9.1f} {100 * rest / wall:>5.1f}%")
        return "\n".join(lines)

