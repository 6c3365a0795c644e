"""How close two runs of one model on a GPU must be when they differ only in how the steps
were launched (captured or eager, restarted from a snapshot, a neighbour list grown).

On the CPU such runs are equal to the bit, and the tests assert that. On a GPU the contact
forces of a body are added with atomics in whatever order the threads arrive, so two runs
differ by round-off from the first contact on, and a pile's dynamics amplify that over a
test's thousands of steps: the collisions of a forming pile multiply a difference many times.
Measured on an NVIDIA H100 and H200 (2026-12-21), as a share of max(|array|, its scale): a pile
of 1500 steps grown from a full list and from one of 16 slots, 5e-7; four worlds against one,
4000 steps, 2e-9; a restart of clumps continued 5000 steps, 3e-4 (so those tests compare a
shorter continuation on a GPU). ``GPU_REPEAT_RTOL`` leaves a factor of 20 above the first.
A GPU run against a CPU run differs from the first step (the GPU's fused multiply-adds round
otherwise): ``GPU_CPU_RTOL``, measured up to 7e-5 (orientations after 1500 steps of the pile)."""

import numpy as np

GPU_REPEAT_RTOL = 1e-5
GPU_CPU_RTOL = 1e-3


def assert_repeat_close(got, ref, scale=1.0, what="", rtol=GPU_REPEAT_RTOL):
    """``got`` equals ``ref`` within ``rtol`` of max(|ref|, ``scale``)."""
    ref = np.asarray(ref)
    bound = rtol * max(float(np.max(np.abs(ref), initial=0.0)), scale)
    err = float(np.max(np.abs(np.asarray(got) - ref), initial=0.0))
    assert err <= bound, f"{what}: GPU run differs by {err:.3g} (allowed {bound:.3g})"
