"""The dashpot of a contact or bond: its coefficient eta (eq 2.32, or from a coefficient of
restitution) and the pair's dashpot mass. No history."""
import functools

import numpy as np
import taichi as ti


@ti.func
def dashpot_coefficient(mode: ti.template(), beta: ti.template(), mass, K):
    """eta, N s/m. critical: 2 sqrt(m K) (eq 2.32); restitution: beta sqrt(m K) with beta from the
    coefficient of restitution (see `restitution_beta`); none: 0."""
    eta = 0.0
    if ti.static(mode == "critical"):
        eta = 2.0 * ti.sqrt(mass * K)
    elif ti.static(mode == "restitution"):
        eta = beta * ti.sqrt(mass * K)
    return eta


@ti.func
def damping_mass(reduced: ti.template(), m_i, m_j):
    """The dashpot's mass (or moment of inertia): the paper's particle mass, generalised
    symmetrically to the harmonic mean 2 m_i m_j / (m_i + m_j) (= m for equal particles), or the
    reduced mass m_i m_j / (m_i + m_j) ([contact] reduced_mass)."""
    m = m_i * m_j / (m_i + m_j)
    if ti.static(not reduced):
        m = 2.0 * m
    return m


def dashpot_coefficient_host(mode: str, beta: float, mass, K):
    """Host twin of `dashpot_coefficient` (numpy), for the time-step estimates."""
    return {"critical": 2.0 * np.sqrt(mass * K), "restitution": beta * np.sqrt(mass * K)}.get(mode, 0.0)


def _rebound(beta: float, hertzian: bool, dt: float = 2e-3) -> float:
    """Coefficient of restitution of a head-on impact, dimensionless (m = k = approach speed = 1):
    x'' = -x^p - beta x^q x' with the tension cut-off (the force never pulls), p, q = 1, 0 (linear)
    or 3/2, 1/4 (Hertzian dashpot). RK4; the impact ends when the force reaches zero or x < 0."""
    p, q = (1.5, 0.25) if hertzian else (1.0, 0.0)

    def acc(x, v):
        xp = max(x, 0.0)
        return min(-(xp**p) - beta * xp**q * v, 0.0)

    x, v = 0.0, 1.0
    for _ in range(100000):
        k1x, k1v = v, acc(x, v)
        k2x, k2v = v + 0.5 * dt * k1v, acc(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
        k3x, k3v = v + 0.5 * dt * k2v, acc(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
        k4x, k4v = v + dt * k3v, acc(x + dt * k3x, v + dt * k3v)
        x += dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v += dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if x <= 0.0 or (v < 0.0 and acc(x, v) == 0.0):
            return -v
    return -v


@functools.lru_cache(maxsize=None)
def restitution_beta(normal: str, e: float) -> float:
    """The dashpot factor beta in eta = beta sqrt(m* K) that gives a coefficient of restitution e
    in a head-on impact, K the secant stiffness of the force law (linear: k; Hertzian: k_H delta^1/2,
    so eta = beta sqrt(m* k_H) delta^1/4, the Tsuji / Antypov-Elliott dashpot; its e does not
    depend on the impact speed).

    The closed forms (linear: beta = 2 zeta, zeta = -ln e / sqrt(pi^2 + ln^2 e); Hertzian:
    beta = sqrt(5) (-ln e) / sqrt(pi^2 + ln^2 e)) assume the dashpot may pull at the end of the
    impact. With the tension cut-off the impact ends earlier and rebounds faster (benchmarks/NOTES.md,
    "Restitution with the tension cut-off"), so beta is found by bisection on the impact with the cut-off."""
    if e >= 1.0:
        return 0.0
    hertzian = normal != "linear"
    lo, hi = 0.0, 1.0
    while _rebound(hi, hertzian) > e:
        hi *= 2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _rebound(mid, hertzian) > e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def stiffness_factor(damping: str, normal: str) -> float:
    """The fraction of K_n a dashpot is computed on: under "restitution", beta is calibrated on the
    secant stiffness of the force law, which is 2/3 of K_n for both Hertzian models (paper: 2/3
    Hertz force; hertz: K_n is the tangent); 1 otherwise."""
    return 2.0 / 3.0 if (damping == "restitution" and normal != "linear") else 1.0
