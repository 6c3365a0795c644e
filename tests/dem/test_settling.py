"""Per-world settling checks on the device (dem.settling): the decisions of the host's rule
recomputed from the checks' own energies, the energies equal to the host's, the trajectory
unchanged by the checks, captured and eager alike, and the run stopping only at an end."""

import numpy as np
import pytest

from dem.builder import ModelBuilder
from dem.diagnostics import _body_energy_mass, kinetic_energy_per_kg
from dem.materials import Interaction, Material
from dem.settling import RUNNING, SETTLED, TIME_CAP, SettleChecks, steps_at_least
from dem.simulation import Simulation
from dem.solver import SolverOptions

DT = 2e-5


def _bouncing_worlds(n_worlds=4, spheres=6, graph_steps=None, device="cpu"):
    """Worlds of a few spheres dropped on a plane from different heights (so that they come to
    rest at different times), the bodies of the worlds interleaved in body order."""
    b = ModelBuilder()
    m = b.add_material(Material("glass", 2500.0, 1e8, 0.25))
    b.set_interaction(m, m, Interaction(0.5, 0.1, 0.3))
    worlds = [b.add_world() for _ in range(n_worlds)]
    for w in worlds:
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), m)
    rng = np.random.default_rng(3)
    for i in range(spheres):
        for w in worlds:  # interleaved: body k belongs to world k % n_worlds
            x, y = 0.025 * i, 0.01 * rng.random()
            b.add_sphere(w, (x, y, 0.011 + 0.004 * w + 0.002 * rng.random()), 0.01, m,
                         velocity=(0.05 * rng.standard_normal(), 0.0, 0.0))
    return Simulation(*b.finalize(device), SolverOptions(dt=DT, graph_steps=graph_steps))


def _host_decision(trace, steps, start, threshold, min_time, hold, cap, dt):
    """The host's rule (calibrate.rigs.stages.WorldRun.step, Settle) on the checks' energies
    ``trace`` at ``steps``: (index of the ending check, "settled" / "time cap") or None."""
    half_dt = 0.5 * dt
    below_since = None
    for i, (ke, step) in enumerate(zip(trace, steps)):
        t_in = (step - start) * dt
        if ke < threshold and t_in >= min_time - half_dt:
            below_since = step if below_since is None else below_since
            if (step - below_since) * dt >= hold - half_dt:
                return i, "settled"
        else:
            below_since = None
        if t_in >= cap - half_dt:
            return i, "time cap"
    return None


def _run_checks(sim, limits, chunk=3000, total=40000):
    """Arm every world with ``limits[w]`` (seconds), advance in chunks until every world
    ended; per world (trace, check steps, end step, how it ended), the number of advance calls
    that stopped early and of advance calls in all."""
    checks = SettleChecks(sim.model, capacity=4)
    sim.attach_checks(checks)
    out = {}
    for w, (interval, thr, min_time, hold, cap) in enumerate(limits):
        n = max(1, int(round(interval / DT)))
        half = 0.5 * DT
        checks.ensure_capacity(chunk // n + 2)
        checks.arm(w, step=sim.state.step + n, start=sim.state.step, interval=n, threshold=thr,
                   min_steps=steps_at_least(min_time - half, DT), hold_steps=steps_at_least(hold - half, DT),
                   cap_steps=steps_at_least(cap - half, DT))
        out[w] = dict(trace=[], steps=[], first=sim.state.step + n, n=n, start=sim.state.step, end=None, ended=None)
    stops = calls = 0
    while sim.state.step < total and any(o["end"] is None for o in out.values()):
        before = sim.state.step
        sim.advance(min(chunk, total - before))
        calls += 1
        if sim.state.step < before + min(chunk, total - before):
            stops += 1
        r = checks.read()
        for w, o in out.items():
            for ke in r["trace"][w]:
                o["steps"].append(o["first"] + o["n"] * len(o["trace"]))
                o["trace"].append(ke)
            if r["ended"][w] != RUNNING:
                assert o["steps"][-1] == sim.state.step  # the run stopped right after the ending check
                o["end"], o["ended"] = sim.state.step, {SETTLED: "settled", TIME_CAP: "time cap"}[int(r["ended"][w])]
    return out, stops, calls


LIMITS = [(4e-3, 1e-4, 0.0, 0.02, 0.5), (4e-3, 1e-4, 0.05, 0.02, 0.5), (2e-3, 1e-4, 0.0, 0.03, 0.5),
          (4e-3, 1e-12, 0.0, 0.02, 0.12)]  # the last one cannot settle: its cap


@pytest.fixture(scope="module")
def checked_run():
    sim = _bouncing_worlds()
    out, stops, calls = _run_checks(sim, LIMITS)
    return sim, out, stops, calls


def test_device_decisions_are_the_host_rule_on_the_same_energies(checked_run):
    """Each world ends at the check, and in the way, that the host's rule gives on the
    energies the device recorded; the worlds end at different steps, one on its cap."""
    sim, out, stops, _ = checked_run
    for w, (interval, thr, min_time, hold, cap) in enumerate(LIMITS):
        o = out[w]
        assert o["end"] is not None
        i, ended = _host_decision(o["trace"], o["steps"], o["start"], thr, min_time, hold, cap, DT)
        assert i == len(o["trace"]) - 1 and o["steps"][i] == o["end"] and ended == o["ended"]
    assert [out[w]["ended"] for w in range(3)] == ["settled"] * 3 and out[3]["ended"] == "time cap"
    assert len({out[w]["end"] for w in out}) == len(out)  # different steps
    assert 0 < stops <= len(out)  # the run stopped early for the ends only


def test_device_energies_are_the_host_ones():
    """kinetic_energy_per_kg (the host's path) equals numpy's per-world sums of the bodies'
    energies to the last bit, with the worlds' bodies interleaved; the checks use the same."""
    import warp as wp

    sim = _bouncing_worlds()
    sim.advance(700)
    m, st = sim.model, sim.state
    e = wp.empty(m.n_bodies, dtype=wp.float64, device=m.device)
    ms = wp.empty(m.n_bodies, dtype=wp.float64, device=m.device)
    wp.launch(_body_energy_mass, m.n_bodies, inputs=[st.kin, m.bodies, e, ms], device=m.device)
    world = m.host["body_world"]
    en = np.bincount(world, weights=e.numpy(), minlength=m.n_worlds)
    mass = np.bincount(world, weights=ms.numpy(), minlength=m.n_worlds)
    expect = np.divide(en, mass, out=np.zeros_like(en), where=mass > 0)
    assert np.array_equal(kinetic_energy_per_kg(m, st), expect)
    checks = SettleChecks(m)
    sim.attach_checks(checks)
    for w in range(m.n_worlds):
        checks.arm(w, step=sim.state.step + 1, start=0, interval=1, threshold=0.0, min_steps=0, hold_steps=10,
                   cap_steps=10**6)
    sim.advance(1)
    assert np.array_equal(np.array([t[0] for t in checks.read()["trace"]]), kinetic_energy_per_kg(m, sim.state))


def test_checks_leave_the_trajectory_unchanged(checked_run):
    """The same steps without checks, and with checks eagerly (graph_steps=0), give the same
    state to the last bit at the checked run's end; its graph launches are few."""
    sim, out, stops, calls = checked_run
    ref = _bouncing_worlds()
    ref.advance(sim.state.step)
    assert np.array_equal(ref.state.positions(), sim.state.positions())
    assert np.array_equal(ref.state.velocities(), sim.state.velocities())
    eager = _bouncing_worlds(graph_steps=0)
    out_e, stops_e, _ = _run_checks(eager, LIMITS)
    assert eager.state.step == sim.state.step and stops_e == stops
    assert np.array_equal(eager.state.positions(), sim.state.positions())
    for w in out:
        assert out_e[w]["trace"] == out[w]["trace"] and out_e[w]["end"] == out[w]["end"]
    # graph launches: two per chunk of 3000 steps at most (the policy's 2000 a launch), not one per check
    n_checks = sum(len(o["trace"]) for o in out.values())
    assert sim.solver._cache.replays <= 2 * calls < n_checks / 3


def test_nothing_armed_runs_to_the_end_in_one_launch():
    """Checks attached and none armed: advance runs all its steps in the policy's launches."""
    sim = _bouncing_worlds(graph_steps=5000)
    sim.attach_checks(SettleChecks(sim.model))
    sim.advance(1)  # the first list build (eager)
    r0 = sim.solver._cache.replays
    sim.advance(4999)
    assert sim.state.step == 5000 and sim.solver._cache.replays - r0 == 1


def test_steps_at_least_is_the_float_test():
    """(k * dt >= x) is (k >= steps_at_least(x, dt)) for every k: the device's integer tests
    decide as the host's float ones."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        dt = float(10 ** rng.uniform(-6, -4))
        x = float(rng.uniform(-1e-3, 0.5)) if rng.random() < 0.7 else float(rng.integers(1, 5000)) * dt - 0.5 * dt
        K = steps_at_least(x, dt)
        for k in range(max(0, K - 3), K + 3):
            assert (k * dt >= x) == (k >= K)


def test_checks_in_cuda_graphs(device):
    """On a GPU (CUDA graphs with conditional nodes: the segments' loops nest in the steps'):
    every world ends where the host's rule ends it on the device's energies, and the energy
    of an ending check is kinetic_energy_per_kg's at that step."""
    if device == "cpu":
        pytest.skip("the CPU runs the tests above")
    sim = _bouncing_worlds(device=device)
    ends = {}
    checks = SettleChecks(sim.model, capacity=4)
    sim.attach_checks(checks)
    n = 200
    for w, (_, thr, min_time, hold, cap) in enumerate(LIMITS):
        checks.ensure_capacity(3000 // n + 2)
        checks.arm(w, step=n, start=0, interval=n, threshold=thr, min_steps=steps_at_least(min_time - 0.5 * DT, DT),
                   hold_steps=steps_at_least(hold - 0.5 * DT, DT), cap_steps=steps_at_least(cap - 0.5 * DT, DT))
    traces = {w: [] for w in range(len(LIMITS))}
    while len(ends) < len(LIMITS) and sim.state.step < 40000:
        sim.advance(3000)
        r = checks.read()
        for w in traces:
            traces[w] += r["trace"][w]
            if r["ended"][w] != RUNNING:
                assert r["trace"][w][-1] == float(kinetic_energy_per_kg(sim.model, sim.state)[w])
                ends[w] = (sim.state.step, {SETTLED: "settled", TIME_CAP: "time cap"}[int(r["ended"][w])])
    assert len(ends) == len(LIMITS)
    for w, (_, thr, min_time, hold, cap) in enumerate(LIMITS):
        steps = [n * (i + 1) for i in range(len(traces[w]))]
        i, how = _host_decision(traces[w], steps, 0, thr, min_time, hold, cap, DT)
        assert (steps[i], how) == ends[w] and i == len(traces[w]) - 1
