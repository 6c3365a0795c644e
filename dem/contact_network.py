"""The contact network of a state: particle pairs in contact with their normal force.

:func:`contact_network` finds the touching pairs on the host
(:func:`dem.overlaps.overlapping_sphere_pairs`, independent of the solver's lists) and evaluates, for every touching pair of spheres of different bodies, the overlap and the
normal force of the contact model (Hertz spring plus Tsuji damping with the normal
relative velocity at the contact point, as :func:`dem.contact_laws.hertz_mindlin`;
clipped at zero with ``clip_attractive``). ParaView draws it as lines
(:func:`dem.vtk_export.export_contacts`) to show force chains, as LIGGGHTS users do
with ``compute pair/gran/local`` and ``dump local``.
"""

import math

import numpy as np

SQRT_5_6 = math.sqrt(5.0 / 6.0)


def contact_network(sim) -> dict:
    """Touching pairs of the simulation's current state.

    Returns
    -------
    dict
        ``i``, ``j`` (P,) sphere ids; ``body_i``, ``body_j`` (P,) body ids; ``world`` (P,);
        ``point`` (P, 3) contact point, m; ``normal`` (P, 3) unit normal from j to i;
        ``overlap`` (P,), m; ``normal_force`` (P,) signed normal force on i along the
        normal, N (> 0: repulsive); ``x_i``, ``x_j`` (P, 3) sphere centres, m.
    """
    from .overlaps import overlapping_sphere_pairs

    m = sim.model
    st = sim.state
    h = m.host
    r = h["sphere_radius"]
    sb = h["sphere_body"]
    x = st.sphere_positions()
    i, j, delta = overlapping_sphere_pairs(m, x, st.active()[sb] if m.n_spheres else np.zeros(0, bool))
    d = x[i] - x[j]
    dist = np.linalg.norm(d, axis=1)
    keep = dist > 0
    i, j, d, dist, delta = i[keep], j[keep], d[keep], dist[keep], delta[keep]
    n = d / dist[:, None]
    bi, bj = sb[i], sb[j]
    xb = st.positions()
    v = st.velocities()
    w = st.angular_velocities()
    ci = (r[i] - 0.5 * delta)[:, None]
    cj = (r[j] - 0.5 * delta)[:, None]
    arm_i = x[i] - ci * n - xb[bi]
    arm_j = x[j] + cj * n - xb[bj]
    v_rel = (v[bi] + np.cross(w[bi], arm_i)) - (v[bj] + np.cross(w[bj], arm_j))
    v_n = np.einsum("ij,ij->i", v_rel, n)
    mat_i, mat_j = h["sphere_material"][i], h["sphere_material"][j]
    world = h["sphere_world"][i]
    ih = m.interaction_host
    e_star = ih["e_star"][mat_i, mat_j]
    beta = ih["beta"][world, mat_i, mat_j]
    mass = h["body_mass"]
    r_star = r[i] * r[j] / (r[i] + r[j])
    m_star = mass[bi] * mass[bj] / (mass[bi] + mass[bj])
    sq = np.sqrt(r_star * delta)
    s_n = 2.0 * e_star * sq
    fn = 4.0 / 3.0 * e_star * sq * delta + 2.0 * SQRT_5_6 * beta * np.sqrt(s_n * m_star) * v_n
    if sim.solver.options.clip_attractive:
        fn = np.maximum(fn, 0.0)
    return dict(i=i, j=j, body_i=bi, body_j=bj, world=world, point=x[i] - ci * n, normal=n, overlap=delta,
                normal_force=fn, x_i=x[i], x_j=x[j])
