"""The normal law: the elastic normal force of an ordinary contact (eqs 2.12, 2.28-2.31).

History: the paper's incremental law keeps the elastic force e_n (field c_en) from step to step;
the total forms (hertz, linear) recompute it and keep it only for output.
"""
import numpy as np
import taichi as ti


@ti.func
def contact_radius(R_star, overlap):
    """a = sqrt(R* delta), m (eq 2.29)."""
    return ti.sqrt(R_star * overlap)


@ti.func
def normal_stiffness(model: ti.template(), k_linear: ti.template(), E_star, a):
    """K_n, N/m. paper: the secant K = 4a / (3k) = 4/3 E* a (eq 2.30, 1/k = E*);
    hertz: the tangent dP/d(delta) = 2 E* a; linear: the given stiffness."""
    K = 0.0
    if ti.static(model == "paper"):
        K = 4.0 / 3.0 * E_star * a
    elif ti.static(model == "hertz"):
        K = 2.0 * E_star * a
    else:
        K = k_linear
    return K


@ti.func
def elastic_normal(model: ti.template(), e_n_old, K_n, du_n, E_star, a, overlap):
    """Elastic normal force e_n >= 0, N.
    paper: incremental, e_n <- e_n + K_n du_n (eq 2.12); hertz: P = 4/3 E* a delta (the total
    form of Hertz); linear: K_n delta. Kept >= 0: an ordinary contact carries no tension."""
    e = 0.0
    if ti.static(model == "paper"):
        e = e_n_old + K_n * du_n
    elif ti.static(model == "hertz"):
        e = 4.0 / 3.0 * E_star * a * overlap
    else:
        e = K_n * overlap
    return ti.max(e, 0.0)


def hertz_tangent_stiffness(E_star, R_star, overlap):
    """Host twin: dP/d(delta) = 2 E* a, a = sqrt(R* delta) (N/m), for the time-step estimates
    and the default bond stiffness."""
    return 2.0 * E_star * np.sqrt(R_star * overlap)
