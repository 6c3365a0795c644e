"""Contact force laws as Warp functions: Hertz-Mindlin (no slip) with tangential
history and rolling friction type C, exactly as ``docs/contact-model.md``.

Conventions: ``n`` is the unit normal pointing from the partner (j, or the wall)
towards particle i; ``delta > 0`` is the overlap; ``v_rel`` is the velocity of i
relative to j at the contact point; ``w_rel = omega_i - omega_j``. Every returned
force and torque acts on i; j receives the opposite.

Coulomb limit: by default (``coulomb_spring_only`` = 1) the tangential spring force
alone is tested against mu_s |F_n|, as the contact model specifies and as LIGGGHTS'
``tangential history`` model does (it compares the shear spring force with the
Coulomb bound and adds the damping only while below it); the damping then acts in
full while the spring is below the cap, so the total can briefly exceed mu_s |F_n|
early in a sliding contact. ``coulomb_spring_only`` = 0 tests spring + damping
instead, so that the friction force never exceeds Coulomb's bound. When the limit is
reached the spring is rescaled to carry mu_s |F_n| along the tested force and no
damping acts that step.

Rolling friction: as type C, the damping torque acts in full while the spring torque
is below mu_r R* |F_n| (at contact onset it can then exceed that bound);
``rolling_cap_total`` caps spring + damping instead, as the Coulomb limit does.

Damping always opposes the relative motion: with beta = ln(e)/sqrt(ln(e)^2 + pi^2)
(beta <= 0) the normal damping force on i is +2 sqrt(5/6) beta sqrt(S_n m*) v_n, which
is the design document's formula with v_n taken as the approach speed.
"""

import warp as wp

from .precision import real, vec3

SQRT_5_6 = wp.constant(real(0.9128709291752769))


@wp.struct
class ContactOptions:
    """Switches of the contact model (see ``SolverOptions`` for the Python side)."""

    clip_attractive: int  # 1: F_n >= 0
    coulomb_spring_only: int  # 1 (default): test only the spring force against mu |F_n| (0: spring + damping)
    rolling_cap_total: int  # 1: cap spring + damping rolling torque at mu_r R* |F_n| (0: the spring, as type C)
    eta_r: real  # rolling viscous damping ratio
    f_r: real  # factor on the rolling damping torque at the cap
    kr_factor: real  # k_r = kr_factor * k_n * mu_r^2 * R*^2 (2.25 in type C)


@wp.func
def tangent_part(a: vec3, n: vec3):
    return a - wp.dot(a, n) * n


@wp.func
def hertz_mindlin(
    n: vec3,
    delta: real,
    v_rel: vec3,
    w_rel: vec3,
    xi_old: vec3,
    mr_old: vec3,
    e_star: real,
    g_star: real,
    r_star: real,
    m_star: real,
    i_roll: real,
    beta: real,
    mu_s: real,
    mu_r: real,
    dt: real,
    opt: ContactOptions,
):
    """Force and rolling torque on i for one active contact.

    Returns (force on i, rolling torque on i, new tangential spring, new rolling spring torque).
    """
    sq = wp.sqrt(r_star * delta)
    # normal: Hertz spring + Tsuji damping
    s_n = real(2.0) * e_star * sq
    v_n = wp.dot(v_rel, n)
    fn = real(4.0) / real(3.0) * e_star * sq * delta + real(2.0) * SQRT_5_6 * beta * wp.sqrt(s_n * m_star) * v_n
    if opt.clip_attractive != 0:
        fn = wp.max(fn, real(0.0))
    fn_abs = wp.abs(fn)

    # tangential: Mindlin no-slip spring with history, Coulomb cap
    v_t = v_rel - v_n * n
    xi = tangent_part(xi_old + v_t * dt, n)
    s_t = real(8.0) * g_star * sq
    f_spring = -s_t * xi
    ft = f_spring + real(2.0) * SQRT_5_6 * beta * wp.sqrt(s_t * m_star) * v_t
    f_cap = mu_s * fn_abs
    f_test = ft
    if opt.coulomb_spring_only != 0:
        f_test = f_spring
    f_test_len = wp.length(f_test)
    if f_test_len > f_cap:
        # sliding: the spring alone carries mu |F_n| along the tested force (no damping this step)
        ft = f_test * (f_cap / f_test_len)
        xi = -ft / s_t

    # rolling friction type C (elastic-plastic spring-dashpot)
    mr = vec3(real(0.0), real(0.0), real(0.0))
    md = vec3(real(0.0), real(0.0), real(0.0))
    if mu_r > real(0.0):
        k_n = real(4.0) / real(3.0) * e_star * sq
        k_r = opt.kr_factor * k_n * mu_r * mu_r * r_star * r_star
        w_t = tangent_part(w_rel, n)
        mr = tangent_part(mr_old, n) - k_r * (w_t * dt)
        m_cap = mu_r * r_star * fn_abs
        mr_len = wp.length(mr)
        c_r = opt.eta_r * real(2.0) * wp.sqrt(i_roll * k_r)
        md = -c_r * w_t
        if mr_len > m_cap:
            if mr_len > real(0.0):
                mr = mr * (m_cap / mr_len)
            md = md * opt.f_r
        elif opt.rolling_cap_total != 0:
            m_tot = mr + md
            m_tot_len = wp.length(m_tot)
            if m_tot_len > m_cap:
                # the total torque at the cap: the spring carries it, no damping this step
                mr = m_tot * (m_cap / m_tot_len)
                md = vec3(real(0.0), real(0.0), real(0.0))
    return fn * n + ft, mr + md, xi, mr


@wp.func
def zero3():
    return vec3(real(0.0), real(0.0), real(0.0))
