"""The launch configuration is a speed knob only: CUDA block sizes give the same physics,
and bad values are refused at the edge."""

import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.diagnostics import contact_counts
from dem.materials import Interaction, Material
from dem.simulation import Simulation
from dem.solver import SolverOptions

GRAIN = Material("grain", 2500.0, 1e7, 0.25)


def _box_of_spheres(device, block_dim):
    """343 spheres on a loose lattice in a closed box of planes, random velocities, under
    gravity: many pair and wall contacts with history after 1500 steps."""
    b = ModelBuilder()
    g = b.add_material(GRAIN)
    b.set_interaction(g, g, Interaction(0.5, 0.3, 0.4))
    w = b.add_world()
    n, d = 7, 0.004
    idx = (np.arange(n) + 0.5) * 1.02 * d
    pos = np.stack(np.meshgrid(idx, idx, idx, indexing="ij"), -1).reshape(-1, 3)
    vel = np.random.default_rng(3).uniform(-0.2, 0.2, pos.shape)
    b.add_spheres(w, pos, 0.5 * d, g, velocities=vel)
    side = n * 1.02 * d
    for axis in range(3):
        for s in (0.0, 1.0):
            p, nrm = np.zeros(3), np.zeros(3)
            p[axis], nrm[axis] = s * side, 1.0 - 2.0 * s
            b.add_plane(w, p, nrm, g)
    return Simulation(*b.finalize(device), SolverOptions(dt=2e-6, block_dim=block_dim))


def test_cuda_block_size_leaves_the_trajectory_unchanged(device):
    """64-thread blocks give the positions and velocities of the default 256-thread blocks,
    to the rounding that the order of the atomic force sums allows."""
    if device == "cpu":
        pytest.skip("block_dim applies to CUDA devices only")
    runs = []
    for block_dim in (256, 64):
        sim = _box_of_spheres(device, block_dim)
        sim.advance(1500)
        runs.append(sim)
    a, c = runs
    assert contact_counts(a)[0] > 100  # the spheres touch: contacts and springs were exercised
    for x, y in ((a.state.positions(), c.state.positions()), (a.state.velocities(), c.state.velocities())):
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-9 * np.max(np.abs(x)))


@pytest.mark.parametrize("bad", [0, 100, 2048, 64.0, True])
def test_block_dim_outside_the_allowed_set_is_refused(bad):
    with pytest.raises(ValueError, match=rf"block_dim = {bad!r} is not allowed; use a multiple of 32 from 32 to 1024"):
        SolverOptions(block_dim=bad)


def _resource_report():
    """bench/aot_cuda.py's reader of a CUBIN's registers per kernel."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "bench" / "aot_cuda.py"
    spec = importlib.util.spec_from_file_location("aot_cuda", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.resource_report


def test_register_caps_reach_the_cuda_build(tmp_path):
    """dem.contacts compiled here for sm_90 (Warp's NVRTC needs no GPU): wall_forces, which
    takes 220 registers uncapped in float64, stays within its cap (dem.launch.MAX_REGISTERS),
    and the slot kernel, which has no cap, keeps its 106 (float64)."""
    import warp as wp

    import dem.contacts
    from dem.launch import max_registers
    from dem.precision import PRECISION

    cap = max_registers("wall_forces")
    assert cap == 128 and max_registers("pair_forces_slot") is None
    paths = wp.compile_aot_module(dem.contacts, arch=90, module_dir=tmp_path, use_ptx=False)
    regs = {name.rsplit("_", 1)[0]: r["regs"] for name, r in _resource_report()(paths[0]).items()}
    assert 64 < regs["wall_forces"] <= cap
    if PRECISION == "float64":
        assert regs["pair_forces_slot"] > 96
