"""Contact laws as small pure Taichi functions (PHYSICS.md, eqs 2.10-2.32).

Each law takes the pair's scalars and returns forces; none reads a field, so a unit test can call
them on two particles with no grid. The static arguments (`model`, `mode`, ...) are Python
values fixed when a Simulation is built: `ti.static` compiles away the branches a scene does not use.

Sign conventions: the normal n points from i to j, the tangent is t = (-n_y, n_x); an approach
(compression) is positive; the force on i is -f_n n - f_s t, on j +f_n n + f_s t.
"""
import functools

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
def coulomb(e_s, d_s, mu, f_n):
    """Shear force with the Coulomb limit |f_s| <= mu f_n (eqs 2.19-2.21; Cundall and Strack 1979,
    Geotechnique 29:47). e_s: the elastic (spring) part after this step's increment, d_s: the
    dashpot part. When the trial force e_s + d_s exceeds the limit the contact slides: the force is
    the limit with the sign of the trial force, f_s = sign(e_s + d_s) mu f_n, so it always opposes
    the way the contact is being driven, and the spring keeps its elastic value clipped to the
    limit, e_s <- clamp(e_s, -mu f_n, mu f_n). The clip never stores more than the slip put in,
    and the part of f_s beyond the spring (f_s - e_s) has the sign of the slip velocity, so a
    sliding contact does no more work on the particles than its spring releases: it never creates
    energy. (Capping with the sign of e_s alone lets a dashpot-dominated reversal slide with
    friction pointing along the slip.) Returns (f_s, e_s)."""
    f_s = e_s + d_s
    limit = mu * f_n
    if ti.abs(f_s) > limit:
        f_s = ti.math.sign(f_s) * limit
        e_s = ti.math.clamp(e_s, -limit, limit)
    return ti.Vector([f_s, e_s])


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
    impact. With the tension cut-off the impact ends earlier and rebounds faster (at e = 0.3,
    linear: 0.40 instead of 0.30), so beta is found by bisection on the impact with the cut-off."""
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
