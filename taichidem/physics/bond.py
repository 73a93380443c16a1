"""A cluster's bond: the members of one cluster that touch are joined by normal, shear and
rotational springs with dashpots (PHYSICS.md "Clusters"). A bond carries tension (the paper's
clusters are held together by it) and its shear is not capped; the rotational spring closes the
gear mode two members could otherwise turn in.

History: the elastic shear force (field b_es) and the elastic bending moment (b_em); the forces
b_fn, b_fs are outputs. The rest length b_length is fixed at the build.
"""
import taichi as ti

from . import damping
from .contact import History


def history(cfg) -> list:
    """The per-bond history, in the bond slots (fields of shape (particles, bond slots))."""
    return [History("b_es", True, "elastic shear force, N"), History("b_em", True, "elastic bending moment, N m"),
            History("b_fn", False, "normal force, N (negative: tension)"), History("b_fs", False, "shear force, N")]


@ti.func
def bond_law(cfg: ti.template(), rest_length, dist, du_s, v_n, v_s, w_rel, omega_i, omega_j, e_s_old, e_m_old,
             R_i, R_j, m_i, m_j, I_i, I_j, dt):
    """(f_n, f_s, the moment on i, e_s, e_m) of a bond: normal f_n = k_n (L - d) + eta_n v_n (tension
    negative), shear e_s <- e_s + k_s du_s and f_s = e_s + eta_s v_s, bending
    e_m <- e_m + k_r (omega_i - omega_j) dt and m_b = e_m + eta_r w_rel, with k_s = shear_ratio k_n,
    k_r = rot_ratio k_n R_i R_j, and the dashpots' masses from `damping.damping_mass` of the
    masses (normal, shear) and of the moments of inertia (bending). w_rel: the members' relative
    spin as the dashpots see it. The force on i is -f_n n - f_s t, its moment -R_i f_s - m_b (each member
    lists the bond: j's row computes j's side)."""
    kn = ti.cast(cfg.bond_kn, ti.f32 if ti.static(cfg.real == "f32") else ti.f64)  # then k_s, k_r in the precision
    ks = cfg.bond_shear_ratio * kn
    kr = cfg.bond_rot_ratio * kn * R_i * R_j
    m_d = damping.damping_mass(cfg.reduced_mass, m_i, m_j)
    f_n = kn * (rest_length - dist)
    e_s = e_s_old + ks * du_s
    e_m = e_m_old + kr * (omega_i - omega_j) * dt
    f_s = e_s
    m_b = e_m
    if ti.static(cfg.damping != "none"):
        f_n += damping.dashpot_coefficient(cfg.damping, cfg.beta, m_d, kn) * v_n
        f_s += damping.dashpot_coefficient(cfg.damping, cfg.beta, m_d, ks) * v_s
        m_b += damping.dashpot_coefficient(cfg.damping, cfg.beta, damping.damping_mass(cfg.reduced_mass, I_i, I_j),
                                           kr) * w_rel
    return f_n, f_s, -R_i * f_s - m_b, e_s, e_m
