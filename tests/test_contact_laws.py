"""Two-particle forces against hand computations of PHYSICS.md's laws, in f32 and f64."""
import math

import numpy as np
import pytest
from conftest import R, e_star_pair, mass, mindlin, rtol, scene

import taichidem as td
from taichidem.physics.damping import restitution_beta

DT = 1e-6
OVERLAP = 2e-5  # m, 1 % of R
U = 0.05  # m/s, each particle's approach speed


def head_on(precision, contact, u=U, overlap=OVERLAP, ut=0.0, **kw):
    """i at the origin moving +x (and +y at ut), j at 2R - overlap moving -x. One step."""
    sc = scene([{"x": 0.0, "y": 0.0, "vx": u, "vy": ut}, {"x": 2 * R - overlap, "y": 0.0, "vx": -u}],
               precision=precision, dt=DT, contact=contact, **kw)
    sim = td.Simulation(sc)
    sim.step(1)
    return sim, sim.contacts()


def hand_normal(model, damping, overlap=OVERLAP, v_n=2 * U, k_linear=500.0, e=0.5):
    """f_n of the first step of a new contact (e_n starts at 0), from PHYSICS.md."""
    Es, Rs, m = e_star_pair(), R / 2, mass()
    a = math.sqrt(Rs * overlap)
    if model == "paper":
        K = 4 / 3 * Es * a
        e_n = K * v_n * DT  # incremental from zero history
        K_sec = 2 / 3 * K
    elif model == "hertz":
        K = 2 * Es * a
        e_n = 4 / 3 * Es * math.sqrt(Rs) * overlap**1.5
        K_sec = 2 / 3 * K
    else:
        K = k_linear
        e_n = K * overlap
        K_sec = K
    if damping == "critical":
        eta = 2 * math.sqrt(m * K)  # the particle mass (equal particles)
    elif damping == "restitution":
        eta = restitution_beta(model, e) * math.sqrt(m / 2 * K_sec)  # reduced mass, secant stiffness
    else:
        eta = 0.0
    return max(e_n + eta * v_n, 0.0), K


@pytest.mark.parametrize("model", ["paper", "hertz", "linear"])
@pytest.mark.parametrize("damping", ["critical", "restitution", "none"])
def test_normal_force_matches_hand_computation(precision, model, damping):
    contact = {"normal": model, "damping": damping, "stiffness": 500.0, "restitution": 0.5}
    if damping == "restitution":
        contact["damping_mass"] = "reduced"
    sim, c = head_on(precision, contact)
    expected, _ = hand_normal(model, damping)
    assert len(c["i"]) == 1 and not c["bonded"][0]
    assert c["normal_force"][0] == pytest.approx(expected, rel=rtol(precision))
    # Newton's third law and a = F / m on both particles
    v = sim.state()["v"]
    assert v[0, 0] == pytest.approx(U - expected / mass() * DT, rel=rtol(precision))
    assert v[1, 0] == pytest.approx(-(U - expected / mass() * DT), rel=rtol(precision))


def test_shear_force_below_the_coulomb_limit_is_the_spring_and_dashpot(precision):
    ut = 1e-4  # m/s, slow sliding: stays elastic
    sim, c = head_on(precision, {"normal": "hertz", "friction": 0.5}, ut=ut)
    f_n, K_n = hand_normal("hertz", "critical")
    K_s = mindlin() * K_n
    expected = K_s * ut * DT + 2 * math.sqrt(mass() * K_s) * ut
    assert expected < 0.5 * f_n
    assert c["shear_force"][0] == pytest.approx(expected, rel=rtol(precision))


def test_coulomb_limit_caps_the_shear_force(precision):
    mu = 0.3
    sim, c = head_on(precision, {"normal": "hertz", "friction": mu}, ut=0.5)
    f_n = c["normal_force"][0]
    assert abs(c["shear_force"][0]) == pytest.approx(mu * f_n, rel=rtol(precision))
    # sliding on: still at the limit, never above
    for _ in range(5):
        sim.step(1)
        c = sim.contacts()
        assert abs(c["shear_force"][0]) <= mu * c["normal_force"][0] * (1 + rtol(precision))


def test_no_friction_effect_means_no_shear_and_no_shear_fields(precision):
    sim, c = head_on(precision, {"normal": "hertz"}, ut=0.5, effects={"friction": False})
    assert c["shear_force"][0] == 0.0
    assert "c_es" not in sim.fields.names and "c_fs" not in sim.fields.names


@pytest.mark.parametrize("model", ["paper", "hertz"])
def test_tension_cut_off(precision, model):
    """Overlapping but separating fast: the dashpot would pull, the cut-off gives zero force."""
    sim, c = head_on(precision, {"normal": model, "damping": "critical"}, u=-1.0)
    assert c["normal_force"][0] == 0.0
    v = sim.state()["v"]
    assert v[0, 0] == pytest.approx(-1.0, rel=rtol(precision))  # no attraction at all


def bonded_pair(precision, vi, vj, wi=0.0, wj=0.0, **kw):
    sc = scene([{"x": 0.0, "y": 0.0, "vx": vi[0], "vy": vi[1], "omega": wi, "cluster": 0},
                {"x": 2 * R, "y": 0.0, "vx": vj[0], "vy": vj[1], "omega": wj, "cluster": 0}],
               precision=precision, dt=DT, **kw)
    return td.Simulation(sc)


def test_bond_carries_tension(precision):
    u = 0.01
    sim = bonded_pair(precision, (-u, 0), (u, 0), bonds={"stiffness": 800.0})
    assert sim.config.bonds
    sim.step(1)
    c = sim.contacts()
    assert c["bonded"].tolist() == [True]
    eta = 2 * math.sqrt(mass() * 800.0)  # critical, particle mass
    assert c["normal_force"][0] == pytest.approx(-eta * 2 * u, rel=rtol(precision))  # tension
    # the bond holds: the pair stops separating and comes back, stretched far less than R
    stretch = []
    for _ in range(200):
        sim.step(20)
        x = sim.state()["x"]
        stretch.append(np.linalg.norm(x[1] - x[0]) - 2 * R)
    assert max(stretch) < 0.01 * R
    assert sim.contacts()["normal_force"].min() < 0 or abs(stretch[-1]) < 1e-3 * R


def test_rigid_rotation_of_a_bonded_pair_gives_no_shear_and_no_moment(precision):
    omega = 5.0  # rad/s about the pair's midpoint (R, 0)
    sim = bonded_pair(precision, (0, -R * omega), (0, R * omega), omega, omega, bonds={"stiffness": 800.0},
                      effects={"damping": False})
    sim.step(1)
    c = sim.contacts()
    assert abs(c["shear_force"][0]) < 1e-9 * 800.0 * R
    # an unequal spin of the same size does load the shear spring
    sim2 = bonded_pair(precision, (0, -R * omega), (0, R * omega), omega, -omega, bonds={"stiffness": 800.0},
                       effects={"damping": False})
    sim2.step(1)
    assert abs(sim2.contacts()["shear_force"][0]) > 1e3 * max(abs(c["shear_force"][0]), 1e-30)


def test_rigid_rotation_of_a_touching_pair_gives_almost_no_shear(precision):
    """du_s = (du_i - du_j).t + R_i dphi_i + R_j dphi_j vanishes for a rigid rotation of two
    touching disks; at overlap delta it is omega delta dt (the lever arm is R, not R - delta/2)."""
    omega, ov = 5.0, 1e-7
    a = (2 * R - ov) / 2
    sc = scene([{"x": -a, "y": 0.0, "vy": -a * omega, "omega": omega},
                {"x": a, "y": 0.0, "vy": a * omega, "omega": omega}], precision=precision, dt=DT,
               contact={"normal": "hertz", "damping": "none", "friction": 1.0})
    sim = td.Simulation(sc)
    sim.step(1)
    c = sim.contacts()
    K_s = mindlin() * 2 * e_star_pair() * math.sqrt(R / 2 * ov)
    # f32: the overlap of 1e-7 m is rsum - dist at 4 mm, about 1 % of an f32 ulp's worth
    assert abs(c["shear_force"][0]) == pytest.approx(K_s * omega * ov * DT, rel=1e-6 if precision == "f64" else 3e-2)


@pytest.mark.parametrize("model", ["linear", "hertz"])
@pytest.mark.parametrize("e", [0.3, 0.8])
def test_restitution_damping_achieves_the_coefficient(model, e):
    """A head-on impact with damping = "restitution" rebounds at e (linear: exact theory;
    Hertz: Antypov and Elliott's relation, which is exact for the Hertzian dashpot)."""
    u = 0.1
    sc = scene([{"x": 0.0, "y": 0.0, "vx": u}, {"x": 2 * R + 1e-6, "y": 0.0, "vx": -u}], dt=1e-7,
               contact={"normal": model, "damping": "restitution", "restitution": e, "stiffness": 500.0,
                        "damping_mass": "reduced"}, effects={"friction": False})
    sim = td.Simulation(sc)
    sim.step(20000)  # 2 ms: the contact lasts well under 1 ms
    assert len(sim.contacts()["i"]) == 0 or sim.contacts()["normal_force"].max() == 0
    v = sim.state()["v"]
    achieved = (v[1, 0] - v[0, 0]) / (2 * u)
    assert achieved == pytest.approx(e, rel=0.03)


def test_walls_use_the_same_law_with_a_rigid_partner(precision):
    """A particle pressed into the floor at overlap delta: Hertz with E* = E / (1 - nu^2), R* = R."""
    ov = 2e-5
    sc = scene([{"x": 0.0, "y": R - ov, "vy": 0.0}], precision=precision, dt=DT,
               walls=[{"name": "floor", "point": [0, 0], "normal": [0, 1]}],
               contact={"normal": "hertz", "damping": "none"})
    sim = td.Simulation(sc)
    sim.step(1)
    c = sim.contacts()
    E = 4.0e6 / (1 - 0.28**2)
    assert c["j"].tolist() == [-1]
    assert c["normal_force"][0] == pytest.approx(4 / 3 * E * math.sqrt(R) * ov**1.5, rel=rtol(precision))


def test_an_opening_contact_forgets_its_history(precision):
    """Pressed, sliding, then pulled apart: while touching the springs carry history; once the
    overlap is gone (the pair still in each other's neighbour list) e_n and e_s are zero."""
    sim, c = head_on(precision, {"normal": "paper", "friction": 0.5}, u=0.02, ut=0.01)
    sim.step(20)
    f = sim.fields.read(["c_touch", "c_en", "c_es"])
    assert f["c_touch"][0, 0] == 1 and f["c_en"][0, 0] > 0.0 and f["c_es"][0, 0] != 0.0
    sim.fields.write({"v": np.array([[-0.02, 0.0], [0.02, 0.0]])})  # now pull apart
    sim.step(2000)  # 8e-5 m apart against about 2e-5 m of overlap: open
    f = sim.fields.read(["nb_count", "c_touch", "c_en", "c_es"])
    assert f["nb_count"][0] == 1  # still listed (within the skin)
    assert (f["c_touch"][0, 0], f["c_en"][0, 0], f["c_es"][0, 0]) == (0, 0.0, 0.0)
    assert len(sim.contacts()["i"]) == 0
