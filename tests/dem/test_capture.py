"""Runs of steps captured as graphs (dem.launch.StepPolicy, dem.solver.Solver.run): the
captured run gives the trajectory of eager stepping (bit for bit on the CPU; a GPU is
compared with the CPU within round-off), stops at the exact step of a non-finite body,
grows an overflowing neighbour list and captures again, replays its graphs without
capturing them anew or replacing any array, and caps its launches at ``graph_steps``."""

import numpy as np
import pytest
import warp as wp

from dem.builder import ModelBuilder
from dem.clump import sinter_template
from dem.diagnostics import contact_counts
from dem.launch import LaunchCache
from dem.materials import Interaction, Material
from dem.motion import Motion
from dem.placement import random_in_box
from dem.simulation import Simulation
from dem.solver import NonFiniteStateError, SolverOptions
from dem.state import MAX_WALL_CONTACTS
from repeat_tolerance import GPU_CPU_RTOL, assert_repeat_close
from test_list_capacity import _all_pointers, _pile

GRAIN = Material("grain", 2500.0, 1e7, 0.25)
STEEL = Material("steel", 7800.0, 1e7, 0.25)
SOFT = Material("soft", 2500.0, 2e5, 0.25)
H = 0.016  # box half width, m


def _scene(device, options, n=80, seed=4):
    """Two worlds: spheres (world 0) and sinter clumps (world 1) thrown into open boxes
    whose -x face is a held door (a rect that slides up once started); world 0's floor is a
    plane rising slowly from t = 0. Friction, rolling friction, pair and wall history."""
    rng = np.random.default_rng(seed)
    b = ModelBuilder()
    g = b.add_material(SOFT)  # soft: a time step long enough to settle in a few hundred steps
    s = b.add_material(STEEL)
    b.set_interaction(g, g, Interaction(0.5, 0.2, 0.5))
    b.set_interaction(g, s, Interaction(0.4, 0.1, 0.5))
    t = b.add_template("sinter", *sinter_template())
    walls = []
    for k in range(2):
        w = b.add_world(domain_lo=(-0.1, -0.1, -0.05), domain_hi=(0.1, 0.1, 0.2))
        walls.append(b.add_box(w, (0.0, 0.0, H), (H, H, H), s, open_faces=("+z", "-x", "-z")))
        door = Motion(translation=[(0.0, (0.0, 0.0, 0.5))], held=True)
        walls.append(b.add_rect(w, (-H, 0.0, H), (0, 1, 0), (0, 0, 1), H, H, s, motion=door))
        floor = Motion(translation=[(0.0, (0.0, 0.0, 0.01))]) if k == 0 else None
        b.add_plane(w, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), s, motion=floor)
        r = rng.uniform(1.5e-3, 3e-3, n)
        pos = random_in_box(r, (-H, -H, 0.0), (H, H, 0.05), rng=rng)
        vel = rng.normal(0.0, 0.1, (n, 3)) + (0.0, 0.0, -0.5)
        if k == 0:
            b.add_spheres(w, pos, r, g, velocities=vel)
        else:
            b.add_clumps(w, t, pos, r / 1.6, g, orientations=rng.normal(size=(n, 4)), velocities=vel)
    # three spheres waiting above world 0's box, inserted during the run
    waiting = b.add_spheres(0, [[0.0, 0.0, 0.06 + 0.01 * i] for i in range(3)], 2e-3, g, active=False)
    sim = Simulation(*b.finalize(device), options)
    return sim, dict(box0=walls[0], door0=walls[1], door1=walls[3], waiting=waiting)


def _snapshot(sim):
    st = sim.state
    n = sim.solver.pairs.total
    out = dict(x=st.positions(), q=st.orientations(), v=st.velocities(), w=st.angular_velocities(),
               xs=st.sphere_positions(), f=st.loads.f.numpy(), xi=st.pair_xi.numpy()[:n], mr=st.pair_mr.numpy()[:n],
               wall_count=st.wall_hist.count.numpy(), wall_xi=st.wall_history()["xi"],
               active=st.active(), removed=st.removed_counts())
    out = {k: np.array(v, copy=True) for k, v in out.items()}  # on the CPU .numpy() is a view of the live buffer
    slots = MAX_WALL_CONTACTS
    used = np.arange(len(out["wall_xi"])) % slots < np.repeat(out["wall_count"], slots)
    out["wall_xi"][~used] = 0.0  # slots past a sphere's count hold what an earlier contact left
    return out


def _assert_same(got, ref, exact, rtol=1e-8):
    """Equal arrays (``exact``: the CPU), else equal within ``rtol`` (a GPU: atomic sums in another
    order, see repeat_tolerance; there the pair history is compared only where both lists have
    the same length, a rebuild a step apart giving another, equally valid, list)."""
    for key in ref:
        if not exact and got[key].shape != ref[key].shape:
            continue
        if exact or ref[key].dtype.kind in "ib":
            assert np.array_equal(got[key], ref[key]), key
        else:
            assert_repeat_close(got[key], ref[key], 1.0, key, rtol=rtol)


def _script(sim, ids):
    """Advance in odd and even chunks; between them start the doors, take bodies out and
    insert the waiting ones, take world 0's box out of the run, freeze world 1."""
    sim.advance(151)
    sim.start_motion(ids["door0"])
    sim.deactivate([0, 1, 2])
    sim.advance(120)
    sim.start_motion(ids["door1"])
    sim.activate(ids["waiting"], [[0.0, 0.0, 0.035 + 0.006 * i] for i in range(3)], velocities=[[0.0, 0.0, -0.5]] * 3)
    sim.advance(77)
    sim.freeze([1])
    sim.disable_wall(ids["box0"])
    sim.advance(52)


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_captured_run_equals_eager_stepping(device, integrator):
    """The two-world scene over 400 steps in four advances (doors started, bodies taken out
    and inserted, a wall taken out, a world frozen between them: device arrays that the
    captured graphs read, so they are replayed, not captured again): captured graphs (the
    default) and eager stepping (graph_steps=0) give the same positions, orientations,
    velocities, loads, pair and wall history, list builds, step and time, bit for bit on the
    CPU; on a GPU the captured run matches the CPU's eager run to round-off."""
    eager, d0 = _scene("cpu", SolverOptions(integrator=integrator, graph_steps=0))
    graph, d1 = _scene(device, SolverOptions(integrator=integrator))
    assert not eager.solver.policy.captured and graph.solver.policy.captured
    _script(eager, d0)
    _script(graph, d1)
    ref = _snapshot(eager)
    assert eager.solver._cache.captures == 0 and graph.solver._cache.captures == 2  # one per buffer parity
    assert contact_counts(eager)[0] > 15 and contact_counts(eager)[1] > 8
    assert np.count_nonzero(np.linalg.norm(ref["xi"], axis=1)) > 15
    assert graph.state.step == eager.state.step == 400 and graph.state.time == eager.state.time
    assert abs(graph.solver.pairs.builds - eager.solver.pairs.builds) <= (0 if device == "cpu" else 1)
    assert eager.solver.pairs.builds > 5
    assert ref["active"].sum() == 2 * 80 and not ref["active"][:3].any() and ref["active"][-3:].all()
    z_door = graph.model.walls.disp.numpy()[:, 2]
    assert np.count_nonzero(z_door > 0.004) >= 2  # the doors (and the floor) moved
    _assert_same(_snapshot(graph), ref, exact=device == "cpu")


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_settle_checks_leave_the_captured_run_unchanged(device, integrator):
    """The same scene and script with settle checks in the captured runs (dem.settling):
    world 0 checked every 13 steps and never ending, world 1 every 5 steps up to its cap,
    which stops the run at step 200 (inside the script's second advance, which then goes
    on from there): the trajectory is the eager run's without checks, bit for bit on the
    CPU; the checks took place at their steps."""
    from dem.settling import RUNNING, TIME_CAP, SettleChecks

    eager, d0 = _scene("cpu", SolverOptions(integrator=integrator, graph_steps=0))
    checked, d1 = _scene(device, SolverOptions(integrator=integrator))
    checks = SettleChecks(checked.model)
    checked.attach_checks(checks)
    checks.arm(0, step=13, start=0, interval=13, threshold=0.0, min_steps=0, hold_steps=0, cap_steps=10**9)
    checks.arm(1, step=5, start=0, interval=5, threshold=0.0, min_steps=0, hold_steps=0, cap_steps=200)
    plain, stops, traces = checked.advance, [], [[], []]

    def advance(n):  # the script's advances, gone on after a stop
        target = checked.state.step + n
        while checked.state.step < target:
            plain(target - checked.state.step)
            r = checks.read()
            for w in (0, 1):
                traces[w] += r["trace"][w]
            if r["ended"][1] != RUNNING:
                assert r["ended"][1] == TIME_CAP
                stops.append(checked.state.step)

    checked.advance = advance
    _script(eager, d0)
    _script(checked, d1)
    assert stops == [200] and checked.state.step == 400
    assert len(traces[0]) == 400 // 13 and len(traces[1]) == 200 // 5
    assert all(ke > 0.0 for ke in traces[0] + traces[1])
    _assert_same(_snapshot(checked), _snapshot(eager), exact=device == "cpu")


def test_callback_steps_eagerly_with_the_same_trajectory(device):
    """advance(n, callback) calls back after every step (steps 1..n, in order) and ends
    where the captured advance(n) ends."""
    a, _ = _scene(device, SolverOptions())
    b, _ = _scene(device, SolverOptions())
    seen = []
    a.advance(90, lambda st: seen.append((st.step, float(st.positions()[3, 2]))))
    b.advance(90)
    assert [s for s, _ in seen] == list(range(1, 91))
    assert len({z for _, z in seen}) > 80  # the body moved between the calls
    assert a.solver._cache.captures == 0
    _assert_same(_snapshot(a), _snapshot(b), exact=device == "cpu")


def _runaway(device, integrator="euler"):
    """Three worlds without gravity, dt = 1e200 s (force_dt) and speeds of 1e-203 m/s, so
    that a body moves 1 mm per step: world 1 holds two spheres 11 mm apart closing in, whose
    first contact sends them to infinity in one step (after a dozen finite steps); the lone
    spheres of worlds 0 and 2 drift on."""
    b = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    g = b.add_material(GRAIN)
    b.set_interaction(g, g, Interaction(0.5, 0.0, 0.5))
    v = 1e-203
    b.add_sphere(b.add_world(), (0.0, 0.0, 0.0), 0.005, g, velocity=(0.0, v, 0.0))
    b.add_spheres(b.add_world(), [[-0.0105, 0.0, 0.0], [0.0105, 0.0, 0.0]], 0.005, g,
                  velocities=[[v, 0.0, 0.0], [0.0, 0.0, 0.0]])
    b.add_sphere(b.add_world(), (0.0, 0.0, 0.0), 0.005, g, velocity=(0.0, 0.0, v))
    return Simulation(*b.finalize(device), SolverOptions(dt=1e200, force_dt=True, integrator=integrator))


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_non_finite_body_stops_the_graph_at_its_step(device, integrator):
    """The runaway sphere inside a captured advance(40): the error names step n, world 1,
    body 1; the state kept is that of step n - 1 (finite), equal to an eager run's."""
    sim = _runaway(device, integrator)
    ref = _runaway("cpu", integrator)
    ref.solver.policy.captured = False
    with pytest.raises(NonFiniteStateError) as exc_ref:
        ref.advance(40)
    n = exc_ref.value.step
    assert 10 <= n <= 14 and ref.state.step == n - 1  # the eager run's step: contact after 11 mm of travel
    with pytest.raises(NonFiniteStateError) as exc:
        sim.advance(40)  # one graph launch (after the first, eager, step)
    e = exc.value
    assert (e.step, e.world, e.body) == (n, 1, 1) and f"step {n} " in str(e) and "world 1, body 1" in str(e)
    assert str(e) == str(exc_ref.value)
    assert sim.state.step == n - 1 and sim.state.time == ref.state.time == pytest.approx((n - 1) * 1e200)
    x = sim.state.positions()
    assert np.all(np.isfinite(x)) and x[0, 1] == pytest.approx((n - 1) * 1e-3)
    _assert_same(_snapshot(sim), _snapshot(ref), exact=device == "cpu")


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_on_diverged_freezes_the_world_and_the_graph_goes_on(device, integrator):
    """With on_diverged, the captured advance(40) freezes world 1 at step n, retakes the
    step for the others and reaches step 40: the handler saw the error once; the frozen
    sphere kept its last finite position; the others fell as in an eager run."""
    sim = _runaway(device, integrator)
    ref = _runaway("cpu", integrator)
    ref.solver.policy.captured = False
    got, want = [], []
    sim.advance(40, on_diverged=got.append)
    ref.advance(40, on_diverged=want.append)
    assert [(e.step, e.world, e.body) for e in got] == [(e.step, e.world, e.body) for e in want]
    assert len(got) == 1 and got[0].world == 1 and 10 <= got[0].step <= 14
    assert sim.state.step == 40 and sim.control.frozen().tolist() == [False, True, False]
    assert sim.control.arrays.any_frozen.numpy().tolist() == [1]  # pair_forces tests the worlds then
    x = sim.state.positions()
    assert np.all(np.isfinite(x)) and x[0, 1] == pytest.approx(40e-3) and x[3, 2] == pytest.approx(40e-3)
    assert x[2, 0] - x[1, 0] < 0.01  # world 1 frozen in contact, at its last finite state
    _assert_same(_snapshot(sim), _snapshot(ref), exact=device == "cpu")


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_overflow_in_a_graph_grows_the_list_and_captures_again(device, integrator):
    """A list of 16 slots overflows as the pile forms, inside captured runs of 500 steps:
    each overflow stops the graph at the rebuild, the list grows on the host, the graph is
    captured again and the run goes on; the trajectory is the eager run's (bitwise on the
    CPU) and the builds are the same."""
    graph = _pile(device, 16, integrator=integrator)
    eager = _pile("cpu", 16, graph_steps=0, integrator=integrator)
    for _ in range(3):
        graph.advance(500)
        eager.advance(500)
    pg, pe = graph.solver.pairs, eager.solver.pairs
    assert pg.overflows >= 2 and pe.overflows >= 2
    assert pg.overflows == pe.overflows and pg.builds == pe.builds or device != "cpu"
    assert graph.solver._cache.captures >= 1 + pg.overflows - 1  # captured again after each regrowth in a graph
    assert np.array_equal(pg.pairs(), pe.pairs()) if device == "cpu" else pg.total > 800
    got, ref = _snapshot(graph), _snapshot(eager)
    if device != "cpu":  # against the CPU's eager run, 1500 steps of a forming pile: the bodies' motion within
        # GPU_CPU_RTOL; the loads and contact histories, which follow every overlap's round-off, are
        # compared to the bit on the CPU (an H100 had loads 1.6e-3 of their largest apart)
        got, ref = ({k: d[k] for k in ("x", "q", "v", "w", "xs", "active", "removed")} for d in (got, ref))
    _assert_same(got, ref, exact=device == "cpu", rtol=GPU_CPU_RTOL)


def test_graph_replays_without_capturing_again_or_reallocating(device):
    """After warming up, ten captured advance(100) calls replay the graphs captured first:
    no new capture, no array of the lists or states replaced, the lists rebuilt on the
    device many times."""
    sim = _pile(device, 4000)
    sim.advance(20)
    sim.advance(100)
    captures = sim.solver._cache.captures
    replays = sim.solver._cache.replays
    before, states_before = _all_pointers(sim)
    builds = sim.solver.pairs.builds
    for _ in range(10):
        sim.advance(100)
    after, states_after = _all_pointers(sim)
    assert sim.solver._cache.captures == captures and sim.solver._cache.replays == replays + 10
    assert sim.solver.pairs.builds - builds >= 10 and sim.solver.pairs.overflows == 0
    assert {k for k in before if before[k] != after.get(k)} == set() and states_after == states_before


def test_graph_steps_caps_the_steps_per_launch(device):
    """graph_steps = 7: advance(30) is five graph launches (7 + 7 + 7 + 7 + 2), with the
    trajectory of one uncapped launch."""
    capped = _pile(device, 4000, graph_steps=7)
    free = _pile(device, 4000)
    for sim in (capped, free):
        sim.advance(2)  # the first build (eager), then graphs
    r0 = capped.solver._cache.replays
    capped.advance(30)
    free.advance(30)
    assert capped.solver._cache.replays - r0 == 5
    _assert_same(_snapshot(capped), _snapshot(free), exact=device == "cpu")


@pytest.mark.parametrize("bad", [-1, 2.5, True, "8"])
def test_graph_steps_outside_the_allowed_set_is_refused(bad):
    with pytest.raises(ValueError, match=r"graph_steps = .* is not allowed"):
        SolverOptions(graph_steps=bad)


@pytest.mark.parametrize("n", [1, 7, 1024, 1025, 5000])
def test_own_scan_is_the_exclusive_prefix_sum(device, n):
    """The engine's own scan (the CUDA policy: no temporary storage inside a graph) gives the
    exclusive prefix sums of random counts, also when captured and replayed on new data."""
    cache = LaunchCache(device)
    cache.own_scan = True
    rng = np.random.default_rng(n)
    a = wp.array(rng.integers(0, 9, n).astype(np.int32), device=device)
    out = wp.zeros(n, dtype=wp.int32, device=device)
    cache.scan(a, out)
    want = np.concatenate([[0], np.cumsum(a.numpy())[:-1]])
    assert np.array_equal(out.numpy(), want)
    graph = cache.capture(lambda: cache.scan(a, out))
    b = rng.integers(0, 9, n).astype(np.int32)
    a.assign(b)
    cache.replay(graph)
    want = np.concatenate([[0], np.cumsum(b)[:-1]])
    assert np.array_equal(out.numpy(), want)
    # a scan captured before any eager one (a run restored from a snapshot captures its first
    # rebuild so): nothing may be allocated inside the capture (CUDA refuses it in a graph's body)
    fresh, out2 = LaunchCache(device), wp.zeros(n, dtype=wp.int32, device=device)
    fresh.own_scan = True
    fresh.replay(fresh.capture(lambda: fresh.scan(a, out2)))
    assert np.array_equal(out2.numpy(), want)


def test_count_scan_fill_lists_inside_a_graph(device):
    """The GPU's list build (count, scan with the engine's own kernels, fill) captured in a
    graph, here forced on the CPU too, with overflows: the trajectory and list of the CPU's
    eager one-pass build, slot for slot."""
    graph = _pile(device, 16)
    graph.solver._cache.serial = False
    graph.solver._cache.own_scan = True
    eager = _pile("cpu", 16, graph_steps=0)
    for sim in (graph, eager):
        sim.advance(700)
    pg, pe = graph.solver.pairs, eager.solver.pairs
    assert pg.overflows >= 1 and pe.overflows >= 1 and pg.total > 500
    assert pg.overflows == pe.overflows and pg.builds == pe.builds or device != "cpu"
    assert np.array_equal(pg.pairs(), pe.pairs()) if device == "cpu" else True
    _assert_same(_snapshot(graph), _snapshot(eager), exact=device == "cpu")


def test_restore_into_a_running_simulation_drops_its_graphs(device, tmp_path):
    """A snapshot at step 201 (a door moving, lists and history live), the run continued to
    step 300 in graphs; the same simulation restored to step 201 and advanced 99 steps
    again: its graphs are dropped and captured anew, and it reaches the state of step 300."""
    from dem.snapshots import SnapshotWriter, restore

    sim, ids = _scene(device, SolverOptions())
    sim.advance(151)
    sim.start_motion(ids["door0"])
    sim.advance(50)
    path = tmp_path / "run.h5"
    with SnapshotWriter(path, sim) as out:
        out.write()
    sim.advance(99)
    ref = _snapshot(sim)
    captures = sim.solver._cache.captures
    restore(sim, path, 201)
    assert sim.state.step == 201 and not sim.solver._cache.graphs
    sim.advance(99)
    assert sim.state.step == 300 and sim.solver._cache.captures > captures
    _assert_same(_snapshot(sim), ref, exact=device == "cpu")


@wp.kernel
def _add_one(a: wp.array(dtype=wp.int32)):
    i = wp.tid()
    a[i] = a[i] + 1


@wp.kernel
def _count_down(n: wp.array(dtype=wp.int32), keep: wp.array(dtype=wp.int32), odd: wp.array(dtype=wp.int32)):
    n[0] = n[0] - 1
    odd[0] = n[0] % 2
    if n[0] <= 0:
        keep[0] = 0


def test_warp_records_what_a_step_uses_inside_a_cpu_capture():
    """What the engine's steps rely on in a CPU capture (Warp's APIC recording): recorded
    launches, zero_, copy (with count), array_scan and radix_sort_pairs are recorded, not run,
    at capture, and replayed by capture_launch on the data of the moment; capture_if and
    capture_while (with a capture_if inside) take their conditions at replay."""
    dev = "cpu"
    a = wp.zeros(4, dtype=wp.int32, device=dev)
    z = wp.full(4, 7, dtype=wp.int32, device=dev)
    src = wp.array([1, 2, 3, 4], dtype=wp.int32, device=dev)
    dst = wp.zeros(4, dtype=wp.int32, device=dev)
    counts = wp.zeros(5, dtype=wp.int32, device=dev)
    offsets = wp.zeros(5, dtype=wp.int32, device=dev)
    keys = wp.zeros(10, dtype=wp.int32, device=dev)
    values = wp.zeros(10, dtype=wp.int32, device=dev)
    cmd = wp.launch(_add_one, 4, inputs=[a], device=dev, record_cmd=True)
    with wp.ScopedCapture(device=dev) as cap:
        cmd.launch()
        z.zero_()
        wp.copy(dst, src, count=2)
        wp.utils.array_scan(counts, offsets, inclusive=False)
        wp.utils.radix_sort_pairs(keys, values, 5)
    assert a.numpy().tolist() == [0] * 4 and z.numpy().tolist() == [7] * 4 and dst.numpy().tolist() == [0] * 4
    rng = np.random.default_rng(1)
    c = rng.integers(0, 5, 5).astype(np.int32)
    k = rng.integers(0, 100, 5).astype(np.int32)
    counts.assign(c)
    keys.assign(np.concatenate([k, np.zeros(5, np.int32)]))
    values.assign(np.arange(10, dtype=np.int32))
    wp.capture_launch(cap.graph)
    wp.capture_launch(cap.graph)
    assert a.numpy().tolist() == [2] * 4 and z.numpy().tolist() == [0] * 4 and dst.numpy().tolist() == [1, 2, 0, 0]
    assert offsets.numpy().tolist() == [0] + np.cumsum(c)[:-1].tolist()
    assert keys.numpy()[:5].tolist() == sorted(k.tolist())
    assert values.numpy()[:5].tolist() == np.argsort(k, kind="stable").tolist()

    n = wp.zeros(1, dtype=wp.int32, device=dev)
    keep = wp.zeros(1, dtype=wp.int32, device=dev)
    odd = wp.zeros(1, dtype=wp.int32, device=dev)
    hits = wp.zeros(1, dtype=wp.int32, device=dev)

    def body():
        wp.launch(_count_down, 1, inputs=[n, keep, odd], device=dev)
        wp.capture_if(odd, on_true=lambda: wp.launch(_add_one, 1, inputs=[hits], device=dev))

    with wp.ScopedCapture(device=dev) as cap:
        wp.capture_while(keep, body)
    for start, want_hits in ((7, 3), (4, 3 + 2)):
        n.assign([start])
        keep.assign([1])
        wp.capture_launch(cap.graph)
        assert n.numpy()[0] == 0 and keep.numpy()[0] == 0 and hits.numpy()[0] == want_hits
