"""The neighbour search's row ranges (dem.collision._search): a row of cells whose table slots
wrap around the end of the hash table is searched cell by cell, the others as one range;
either way the list equals the brute-force pairs, each once, by its owner."""

import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.collision import PairList
from dem.materials import Interaction, Material


def _host_hash(w, cx, cy, cz, mask):
    """dem.collision.cell_hash on the host (uint32 arithmetic)."""
    m32 = 0xFFFFFFFF
    h = ((cy * 19349663) & m32) ^ ((cz * 83492791) & m32)
    h ^= (w * 1013904223) & m32
    return ((h + cx) & m32) & mask


def _brute(x, r, world, skin):
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    near = (d < r[:, None] + r[None, :] + skin) & (world[:, None] == world[None, :])
    i, j = np.nonzero(np.triu(near, 1))
    return set(zip(i.tolist(), j.tolist()))


@pytest.mark.parametrize("seed, cell", [(1, 1.1e-3), (2, 1.1e-3), (3, 1.1e-3), (4, 0.15e-3)],
                         ids=["rows-1", "rows-2", "rows-3", "rows-longer-than-the-table"])
def test_rows_wrapping_around_the_table_are_searched_cell_by_cell(device, seed, cell):
    """Few spheres (a table of 64 slots) and cells much smaller than the spheres (rows of
    many cells): many searched rows wrap around the table, and with the smallest cells a
    row is longer than the table (its cells share slots). The list is exactly the
    brute-force one, with two worlds at the same coordinates."""
    rng = np.random.default_rng(seed)
    b = ModelBuilder()
    m = b.add_material(Material("m", 2500.0, 1e7, 0.25))
    b.set_interaction(m, m, Interaction(0.5, 0.1, 0.5))
    n = 12
    pos = rng.uniform(-0.007, 0.007, (n, 3))
    radii = rng.choice([2e-3, 3e-3, 4e-3], n)
    for _ in range(2):
        w = b.add_world()
        b.add_spheres(w, pos, radii, m)
    model, state = b.finalize(device)
    skin = 0.5e-3
    pl = PairList(model, skin, cell)
    pl.rebuild(state)
    listed = pl.pairs()
    unordered = [tuple(sorted(p)) for p in listed.tolist()]
    assert len(unordered) == len(set(unordered)), "a pair is listed twice"
    x = state.sphere_positions()
    r = model.host["sphere_radius"]
    world = model.host["sphere_world"]
    ref = _brute(x, r, world, skin)
    assert set(unordered) == ref and len(ref) > 10
    # the case is meant: rows whose slots wrap around the table were searched
    wraps = 0
    for i in range(len(r)):
        reach = 2 * r[i] + skin
        lo = np.floor((x[i] - reach) / cell).astype(int)
        hi = np.floor((x[i] + reach) / cell).astype(int)
        for cz in range(lo[2], hi[2] + 1):
            for cy in range(lo[1], hi[1] + 1):
                k_lo = _host_hash(int(world[i]), int(lo[0]), cy, cz, pl.mask)
                k_hi = _host_hash(int(world[i]), int(hi[0]), cy, cz, pl.mask)
                wraps += k_hi - k_lo != hi[0] - lo[0]
    assert wraps > 0
    if cell < 1e-3:
        assert 2 * (2 * r.max() + skin) / cell > pl.mask + 1  # rows longer than the table
