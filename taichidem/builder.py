"""Builder: Scene -> plain numpy arrays (particles, clusters, bonds, walls). Nothing Taichi here.

Also the time-step estimates (PHYSICS.md, "Time step") and the default bond stiffness, which
depend only on the built bodies.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene import Scene, SceneError

# Cluster templates: member centres in units of the member radius R, members touching (distance 2R).
# Chosen to stand for angular soil grains of 2 to 4 members; the paper gives no shapes.
_S3 = math.sqrt(3.0)
SHAPE_OFFSETS = {
    "pair": [(-1.0, 0.0), (1.0, 0.0)],
    "triangle": [(-1.0, -1.0 / _S3), (1.0, -1.0 / _S3), (0.0, 2.0 / _S3)],
    "line3": [(-2.0, 0.0), (0.0, 0.0), (2.0, 0.0)],
    "diamond": [(-1.0, 0.0), (1.0, 0.0), (0.0, _S3), (0.0, -_S3)],
    "el": [(-2.0, 0.0), (0.0, 0.0), (2.0, 0.0), (2.0, 2.0)],
}


def shape_members(shape: str) -> np.ndarray:
    """Member offsets of a cluster shape, centred on their centroid, in units of R."""
    off = np.array(SHAPE_OFFSETS[shape], dtype=np.float64)
    return off - off.mean(axis=0)


@dataclass
class Bodies:
    """Everything the simulation needs about the bodies, as float64/int32 numpy arrays."""

    x: np.ndarray  # (N, 2) m
    v: np.ndarray  # (N, 2) m/s
    omega: np.ndarray  # (N,) rad/s
    phi: np.ndarray  # (N,) rad
    radius: np.ndarray  # (N,) m
    mass: np.ndarray  # (N,) kg
    inertia: np.ndarray  # (N,) kg m^2
    material: np.ndarray  # (N,) int32
    compliance: np.ndarray  # (N,) (1 - nu^2) / E, 1/Pa
    shear_ratio: np.ndarray  # (N,) Mindlin 2(1-nu)/(2-nu) of the particle's material
    cluster: np.ndarray  # (N,) int32, -1 for a lone particle
    bonds: np.ndarray  # (B, 2) int32 pairs i < j
    bond_length: np.ndarray  # (B,) m, the rest distance
    wall_point: np.ndarray  # (W, 2) m
    wall_normal: np.ndarray  # (W, 2) unit
    wall_names: tuple

    @property
    def n(self) -> int:
        return len(self.radius)


def build(scene: Scene) -> Bodies:
    """Make the bodies of a scene: explicit particles first, then each generator in order."""
    rng = np.random.default_rng(scene.simulation.seed)
    xs, vs, rs, mats, clus, phis = [], [], [], [], [], []
    next_cluster = 0
    explicit_ids = {}
    for p in scene.particles:
        xs.append((p.x, p.y)); vs.append((p.vx, p.vy)); rs.append(p.radius)
        mats.append(scene.material_index(p.material)); phis.append(0.0)
        if p.cluster >= 0:
            explicit_ids.setdefault(p.cluster, len(explicit_ids))
            clus.append(explicit_ids[p.cluster])
        else:
            clus.append(-1)
    next_cluster = len(explicit_ids)
    omegas = [p.omega for p in scene.particles]
    for k, g in enumerate(scene.generators):
        gx, gv, gr, gc, gphi = _pour(g, rng, scene.source, f"generators[{k}]", next_cluster)
        xs += list(map(tuple, gx)); vs += list(map(tuple, gv)); rs += list(gr)
        clus += list(gc); phis += list(gphi); omegas += [0.0] * len(gr)
        mats += [scene.material_index(g.material)] * len(gr)
        if len(gc) and gc.max() >= 0:
            next_cluster = int(gc.max()) + 1

    x = np.array(xs, dtype=np.float64).reshape(-1, 2)
    radius = np.array(rs, dtype=np.float64)
    material = np.array(mats, dtype=np.int32)
    dens = np.array([m.density for m in scene.materials])[material]
    E = np.array([m.young_modulus for m in scene.materials])[material]
    nu = np.array([m.poisson_ratio for m in scene.materials])[material]
    # Mass of a sphere (the paper's 0.064 g at R = 2 mm is a sphere of about 1910 kg/m^3).
    mass = 4.0 / 3.0 * math.pi * radius**3 * dens
    inertia = (0.4 if scene.simulation.inertia == "sphere" else 0.5) * mass * radius**2
    cluster = np.array(clus, dtype=np.int32)
    bonds, lengths = _bonds(x, radius, cluster)
    if scene.walls:
        wp = np.array([w.point for w in scene.walls], dtype=np.float64)
        wn = np.array([w.normal for w in scene.walls], dtype=np.float64)
        wn /= np.linalg.norm(wn, axis=1, keepdims=True)
    else:
        wp = np.zeros((0, 2)); wn = np.zeros((0, 2))
    return Bodies(
        x=x, v=np.array(vs, dtype=np.float64).reshape(-1, 2), omega=np.array(omegas, dtype=np.float64),
        phi=np.array(phis, dtype=np.float64), radius=radius, mass=mass, inertia=inertia,
        material=material, compliance=(1 - nu**2) / E, shear_ratio=2 * (1 - nu) / (2 - nu),
        cluster=cluster, bonds=bonds, bond_length=lengths,
        wall_point=wp, wall_normal=wn, wall_names=tuple(w.name for w in scene.walls))


def _bonds(x, radius, cluster, tol=1e-6):
    """Bond every pair of members of one cluster whose surfaces touch (gap <= tol * (R_i + R_j))."""
    pairs, lengths = [], []
    for c in np.unique(cluster[cluster >= 0]):
        ids = np.flatnonzero(cluster == c)
        for a in range(len(ids)):
            for b in range(a + 1, len(ids)):
                i, j = ids[a], ids[b]
                d = float(np.linalg.norm(x[j] - x[i]))
                if d <= (radius[i] + radius[j]) * (1 + tol):
                    pairs.append((i, j)); lengths.append(d)
    return np.array(pairs, dtype=np.int32).reshape(-1, 2), np.array(lengths, dtype=np.float64)


def _pour(g, rng, source, where, first_cluster):
    """Grains on a jittered square lattice in g.region, filled row by row from the bottom, at rest.

    The lattice pitch is spacing x the diameter of the largest grain's bounding circle, so no two
    grains overlap; each cluster gets a random orientation. Returns x, v, radius, cluster, phi.
    """
    R = g.radius
    shapes = [shape_members(s) for s in g.shapes] if g.kind == "clusters" else [np.zeros((1, 2))]
    bound = max(float(np.linalg.norm(s, axis=1).max()) for s in shapes) * R + R
    pitch = 2 * bound * g.spacing
    (x0, y0), (x1, y1) = g.region
    cols = int((x1 - x0) // pitch)
    rows = int((y1 - y0) // pitch)
    if cols < 1 or cols * rows < g.count:
        need = math.ceil(g.count / max(cols, 1)) * pitch
        raise SceneError(source, f"{where}.region", f"holds {max(cols, 0) * max(rows, 0)} grains at pitch "
                         f"{pitch:.4g} m, {g.count} asked", f"make it at least {pitch:.4g} m wide and "
                         f"{need:.4g} m tall, or lower count")
    free = pitch / 2 - bound
    xs, rs, cl, phis = [], [], [], []
    for k in range(g.count):
        r, c = divmod(k, cols)
        centre = np.array([x0 + (c + 0.5) * pitch, y0 + (r + 0.5) * pitch])
        centre += rng.uniform(-1, 1, 2) * g.jitter * free
        if g.kind == "spheres":
            xs.append(centre); rs.append(R); cl.append(-1); phis.append(0.0)
            continue
        shape = shapes[rng.integers(len(shapes))]
        theta = rng.uniform(0, 2 * math.pi)
        rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        for off in shape:
            xs.append(centre + rot @ off * R); rs.append(R); cl.append(first_cluster + k); phis.append(theta)
    xs = np.array(xs)
    v = rng.normal(0, 1, xs.shape) * g.speed if g.speed > 0 else np.zeros_like(xs)
    if g.kind == "clusters" and g.speed > 0:  # one velocity per cluster, so bonds start unstressed
        cl_arr = np.array(cl)
        v = v[np.searchsorted(cl_arr, cl_arr)]
    return xs, v, np.array(rs), np.array(cl, dtype=np.int32), np.array(phis)


# --------------------------------------------------------------------------------------------
# Stiffness and time-step estimates (PHYSICS.md "Stiffness", "Clusters", "Time step")
# --------------------------------------------------------------------------------------------


def hertz_tangent_stiffness(E_star, R_star, overlap):
    """dP/d(delta) = 2 E* a, a = sqrt(R* delta) (N/m)."""
    return 2.0 * E_star * np.sqrt(R_star * overlap)


def default_bond_stiffness(scene: Scene, b: Bodies) -> float:
    """Bond normal stiffness, N/m: [bonds] stiffness, or the contact's Hertz tangent stiffness of
    two equal members at overlap = reference_overlap x R* (the paper gives no bond stiffness)."""
    if scene.bonds.stiffness is not None:
        return scene.bonds.stiffness
    if len(b.bonds) == 0:
        return 0.0
    i, j = b.bonds[:, 0], b.bonds[:, 1]
    E_star = 1.0 / (b.compliance[i] + b.compliance[j])
    R_star = b.radius[i] * b.radius[j] / (b.radius[i] + b.radius[j])
    return float(np.max(hertz_tangent_stiffness(E_star, R_star, scene.bonds.reference_overlap * R_star)))


def rayleigh_dt(scene: Scene, b: Bodies) -> float:
    """dt_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu)); the smallest over particles."""
    best = math.inf
    for k, m in enumerate(scene.materials):
        sel = b.material == k
        if not sel.any():
            continue
        G = m.young_modulus / (2 * (1 + m.poisson_ratio))
        R = float(b.radius[sel].min())
        best = min(best, math.pi * R * math.sqrt(m.density / G) / (0.1631 * m.poisson_ratio + 0.8766))
    return best


def stable_dt(m: float, K: float, eta: float = 0.0) -> float:
    """The stability limit of the explicit (semi-implicit Euler) step for one mass-spring-dashpot
    mode, 2/omega (sqrt(1 + zeta^2) - zeta) with omega = sqrt(K/m), zeta = eta / (2 sqrt(m K))
    (the central-difference limit with damping, Belytschko et al., Nonlinear Finite Elements,
    eq 6.3.34): a critically damped mode (zeta = 1) is stable only to 0.41 of the undamped 2/omega."""
    zeta = eta / (2.0 * math.sqrt(m * K))
    return 2.0 * math.sqrt(m / K) * (math.sqrt(1.0 + zeta * zeta) - zeta)


def oscillator_dt(scene: Scene, b: Bodies) -> float:
    """dt_c = the smallest `stable_dt` over the stiffest modes, each with the dashpot the contact
    law gives it (PHYSICS.md "Time step"; the undamped limit is 2 sqrt(m / K)):
    - normal: the lightest particle on a rigid wall (m = m_i, E* = 1/compliance, R* = R_i) and two
      lightest particles (m = m_i/2, E* = 1/(2 compliance), R* = R_i/2), at the expected overlap,
      or the linear stiffness;
    - shear with rotation: K_s against m_t = 1 / (1/m_i + R_i^2/I_i), the contact point's mass;
    - bonds (if any): normal (m_i m_j / (m_i + m_j)), shear (1 / sum(1/m + R^2/I)) and rotation
      (I_i I_j / (I_i + I_j), K_rot)."""
    c, fx = scene.contact, scene.effects
    k = int(np.argmin(b.mass))
    m, R, I, comp = b.mass[k], b.radius[k], b.inertia[k], b.compliance[k]
    damping = c.damping if fx.damping else "none"
    if damping == "restitution":
        from .laws import restitution_beta

        beta = restitution_beta(c.normal, c.restitution)
    else:
        beta = 0.0

    def eta(m_d, K):  # laws.dashpot_coefficient
        return {"critical": 2.0 * math.sqrt(m_d * K), "restitution": beta * math.sqrt(m_d * K)}.get(damping, 0.0)

    def K_normal(E_star, R_star):
        if c.normal == "linear":
            return c.stiffness
        return float(hertz_tangent_stiffness(E_star, R_star, scene.simulation.expected_overlap * R_star))

    ratio = c.shear_ratio if c.shear_ratio is not None else float(b.shear_ratio.max())
    rot = fx.rotation
    m_pair_d = m / 2 if c.reduced_mass else m  # kernels.damping_mass for equal particles
    t_mass = 1.0 / (1.0 / m + (R * R / I if rot else 0.0))  # the contact point's mass
    modes = []  # (mass, stiffness, dashpot)
    for m_eff, K, m_d in ((m, K_normal(1.0 / comp, R), m), (m / 2, K_normal(0.5 / comp, R / 2), m_pair_d)):
        modes.append((m_eff, K, eta(m_d, K)))
        if fx.friction:  # eta_s = sqrt(K_s / K_n) eta_n
            modes.append((t_mass * m_eff / m, ratio * K, math.sqrt(ratio) * eta(m_d, K)))
    if len(b.bonds) and fx.bonds:
        kb = default_bond_stiffness(scene, b)
        i, j = b.bonds[:, 0], b.bonds[:, 1]
        sr = scene.bonds.shear_ratio if scene.bonds.shear_ratio is not None else ratio
        inv_t = 1 / b.mass[i] + 1 / b.mass[j] + (b.radius[i] ** 2 / b.inertia[i] + b.radius[j] ** 2 / b.inertia[j]
                                                 if rot else 0.0)
        m_red = float(np.min(b.mass[i] * b.mass[j] / (b.mass[i] + b.mass[j])))
        m_bd = m_red if c.reduced_mass else 2 * m_red
        modes += [(m_red, kb, eta(m_bd, kb)), (float(np.min(1.0 / inv_t)), sr * kb, eta(m_bd, sr * kb))]
        if rot:
            kr = scene.bonds.rotational_ratio * kb * b.radius[i] * b.radius[j]
            Ired = b.inertia[i] * b.inertia[j] / (b.inertia[i] + b.inertia[j])
            I_d = Ired if c.reduced_mass else 2 * Ired
            kr_min = float(np.max(kr))
            modes.append((float(np.min(Ired)), kr_min, eta(float(np.min(I_d)), kr_min)))
    return min(stable_dt(mm, kk, ee) for mm, kk, ee in modes if kk > 0)


def critical_dt(scene: Scene, b: Bodies) -> float:
    return min(rayleigh_dt(scene, b), oscillator_dt(scene, b))


def resolve_dt(scene: Scene, b: Bodies, dt) -> float:
    """A phase's or the scene's dt in seconds ("auto": dt_safety x the critical estimate)."""
    if dt is None:
        dt = scene.simulation.dt
    if dt == "auto":
        return scene.simulation.dt_safety * critical_dt(scene, b)
    return float(dt)
