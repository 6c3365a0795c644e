"""Sieve classes -> number distribution -> per-particle sampling; the assets' data files."""

import dataclasses
import math

import numpy as np
import pytest

from calibrate.rigs.config import ConfigError, load_kpis, load_materials, load_rigs, rig_config_from_dict
from calibrate.rigs.psd import SieveClasses, mass_fractions, particle_mass

PELLET = SieveClasses((0.008, 0.010, 0.0125), (0.010, 0.0125, 0.016), (0.15, 0.50, 0.35))


def test_number_per_mass_closed_form():
    # one class [a, b], mass spread uniformly over d: N/M = 6/(rho pi) (a^-2 - b^-2) / (2 (b - a))
    a, b, rho = 0.01, 0.02, 4000.0
    s = SieveClasses((a,), (b,), (1.0,))
    assert s.number_per_mass(rho)[0] == pytest.approx(6 / (rho * math.pi) * (a**-2 - b**-2) / (2 * (b - a)), rel=1e-12)
    # the mean particle mass lies between the masses of the class bounds
    m = s.mean_particle_mass(rho)
    assert particle_mass(a, rho) < m < particle_mass(b, rho)


def test_sample_reproduces_the_mass_fractions():
    d = PELLET.sample(200_000, np.random.default_rng(3))
    assert d.min() >= 0.008 and d.max() <= 0.016
    np.testing.assert_allclose(mass_fractions(d, PELLET), PELLET.mass_fraction, atol=0.005)
    # more small particles in number than in mass
    nf = PELLET.number_fractions()
    assert nf[0] > PELLET.mass_fraction[0] and nf[2] < PELLET.mass_fraction[2]
    np.testing.assert_allclose([np.mean((d >= lo) & (d < hi)) for lo, hi in zip(PELLET.lower, PELLET.upper)], nf,
                               atol=0.005)


def test_sample_mass_stops_at_the_first_particle_reaching_the_target():
    d = PELLET.sample_mass(5.0, 3985.0, np.random.default_rng(1))
    m = particle_mass(d, 3985.0)
    assert m.sum() >= 5.0 and m[:-1].sum() < 5.0


def test_coarse_graining_scales_sizes_not_fractions():
    s = PELLET.scaled(2.0)
    assert s.lower == pytest.approx((0.016, 0.020, 0.025)) and s.mass_fraction == PELLET.mass_fraction
    np.testing.assert_allclose(s.number_fractions(), PELLET.number_fractions())


@pytest.mark.parametrize("args, msg", [
    (((0.01,), (0.005,), (1.0,)), "lower < upper"),
    (((0.01, 0.02), (0.02, 0.03), (0.5, 0.4)), "sum to 1"),
    (((0.01, 0.015), (0.02, 0.03), (0.5, 0.5)), "overlap"),
])
def test_bad_sieve_classes(args, msg):
    with pytest.raises(ValueError, match=msg):
        SieveClasses(*args)


def test_assets_load_in_si_with_assumed_values_flagged():
    mats = load_materials()
    assert mats.materials["pellet"].density == 3985.0
    assert mats.materials["sinter"].sieve.upper[-1] == pytest.approx(0.0224)
    assert "mass_fraction" not in mats.materials["pellet"].assumed  # flagged in the sieve table, not the material
    ps = mats.interaction("pellet", "sinter")
    pp, ss = mats.interaction("pellet", "pellet"), mats.interaction("sinter", "sinter")
    assert ps.sliding == pytest.approx(0.5 * (pp.sliding + ss.sliding)) and ps.restitution == 0.385
    # overriding a material's friction moves the averaged pellet-sinter pair with it
    m2 = mats.with_interaction("pellet", "pellet", sliding=0.9)
    assert m2.interaction("pellet", "sinter").sliding == pytest.approx(0.5 * (0.9 + ss.sliding))
    rigs = load_rigs()
    assert rigs["ledge"].length == pytest.approx(0.2) and rigs["bin"].tilt == pytest.approx(math.radians(150))
    assert rigs["bin"].height == 0.7
    k = load_kpis()
    assert k["ledge_aor"]["pellet"] == (40.5, 1.1) and k["mixture"]["rsd_sinter"] == (0.164, 0.04)


@pytest.mark.parametrize("data, msg", [
    ({"rig": {"type": "ledger"}}, "rig.type"),
    ({"rig": {"type": "ledge", "coarse": -1}}, "rig.coarse"),
    ({"rig": {"type": "ledge"}, "geometry": {"lenght_mm": 3}}, "lenght_mm"),
    ({"rig": {"type": "ledge"}, "geometry": {"door_speed_m_per_s": 0}}, "door_speed"),
    ({"rig": {"type": "ledge", "material": "steel"}}, "rig material"),
    ({"rig": {"type": "ledge"}, "interactions": [{"pair": ["pellet", "pellet"], "sliding": -0.1}]}, "sliding"),
    ({"rig": {"type": "ledge"}, "stages": {"hold_s": 0.001}}, "hold"),
])
def test_bad_rig_scene_values_name_the_key(data, msg):
    with pytest.raises(ConfigError, match=msg):
        rig_config_from_dict(data)


@pytest.mark.parametrize("data, msg", [
    ({"rig": {"type": "ledge", "coarse": 25}}, r"rig\.coarse = 25 is not allowed; it must lie in \[0\.1, 20\]"),
    ({"rig": {"type": "ledge", "seed": 1.5}}, r"rig\.seed = 1\.5 is not allowed; an integer is required"),
    ({"rig": {"type": "ledge", "seed": -2}}, r"rig\.seed = -2 is not allowed; it must be >= 0"),
    ({"rig": {"type": "ledge"}, "output": {"interval_s": 0}}, r"output\.interval = 0 is not allowed; it must be > 0"),
    ({"rig": {"type": "ledge"}, "output": {"interval_s": "often"}}, r"output\.interval = 'often' is not allowed; a finite number"),
    ({"rig": {"type": "ledge"}, "options": {"rayleigh_fraction": 0.5}},
     r"options\.rayleigh_fraction = 0\.5 is not allowed; it must lie in \[0\.01, 0\.4\]"),
    ({"rig": {"type": "ledge"}, "options": {"dt": 1e-5, "rayleigh_fraction": 0.3}}, r"gives both dt and rayleigh_fraction"),
    ({"rig": {"type": "ledge"}, "options": {"step": 1e-5}}, r"unknown keys \['step'\]; allowed: dt \(s\), rayleigh_fraction"),
])
def test_bad_rig_scene_values_state_the_allowed_range(data, msg):
    with pytest.raises(ConfigError, match=msg):
        rig_config_from_dict(data)


def test_rule_time_step_is_the_fraction_of_the_smallest_rayleigh_time():
    from calibrate.rigs.base import rule_dt
    from dem.timestep import rayleigh_time

    base = rig_config_from_dict({"rig": {"type": "ledge", "coarse": 3.0}})
    faster = rig_config_from_dict({"rig": {"type": "ledge", "coarse": 3.0}, "options": {"rayleigh_fraction": 0.35}})
    p = base.materials.materials["pellet"]
    r = 0.5 * p.sieve.scaled(3.0).d_min
    assert rule_dt(base, ["pellet"]) == pytest.approx(0.2 * rayleigh_time(r, p.density, p.shear_modulus, p.poisson), rel=1e-12)
    assert rule_dt(faster, ["pellet"]) == pytest.approx(1.75 * rule_dt(base, ["pellet"]), rel=1e-12)
    assert rule_dt(base, ["pellet", "sinter"]) == rule_dt(base, ["sinter"]) < rule_dt(base, ["pellet"])


def test_geometry_override_converts_mm():
    cfg = rig_config_from_dict({"rig": {"type": "ledge"}, "geometry": {"length_mm": 250.0}})
    assert cfg.geometry.length == 0.25 and cfg.geometry.width == pytest.approx(0.14)


def test_pourer_follows_the_mass_rate_without_overlaps(device):
    """Ledge inlet at coarse x3: after each batch the inserted mass is rate * (t + interval)
    to within one particle, and freshly inserted particles overlap nothing."""
    from scipy.spatial import cKDTree

    from calibrate.rigs import get_rig
    from calibrate.rigs.batch import base_config, build_batch

    rig = get_rig("ledge")
    batch = build_batch(rig, [rig.default_params()], base_config(rig, coarse=3.0), device)
    sim, p = batch.sim, batch.setups[0].pourers[0]
    mass = sim.model.host["body_mass"]
    n_steps = max(1, round(p.interval / sim.dt))
    for _ in range(6):
        t = sim.time
        p.insert_due(sim)
        got = mass[np.concatenate(p.inserted_ids)].sum()
        assert got <= p.rate * (t + p.interval) + mass.max() + 1e-12
        assert got >= min(p.pool.total_mass, p.rate * (t + p.interval)) - mass.max() - 1e-12
        act = sim.state.active()
        new = np.zeros(len(act), bool)
        new[p.inserted_ids[-1]] = True
        x = sim.state.sphere_positions()[act]
        r = sim.model.host["sphere_radius"][act]
        fresh = new[act]
        pairs = cKDTree(x).query_pairs(2 * r.max(), output_type="ndarray")
        pairs = pairs[fresh[pairs[:, 0]] | fresh[pairs[:, 1]]] if len(pairs) else pairs
        if len(pairs):
            gap = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) - r[pairs[:, 0]] - r[pairs[:, 1]]
            assert gap.min() > -1e-9
        sim.advance(n_steps)
    v = sim.state.velocities()[p.inserted_ids[-1]]
    # the last batch falls freely (unless a bouncing particle met it)
    assert np.median(v[:, 2]) == pytest.approx(-p.inlet.speed - 9.81 * n_steps * sim.dt, rel=1e-9)
