"""Hard cases stay stable, each against a stated bound that could fail (docs/guards.md)."""
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import SOIL, R, e_star_pair

import taichidem as td
from taichidem import builder
from taichidem.scene import load_scene
from taichidem.simulation import InstabilityError

SCENES = Path(__file__).parent / "scenes"

G = 9.81


def pile(dt="auto", normal="paper", count=60, precision="f64", **extra):
    """count paper spheres poured into a 2 cm box from a lattice (10 particles wide):
    tests/scenes/stability_pile.toml."""
    d = load_scene(SCENES / "stability_pile.toml").raw
    d["simulation"].update(dt=dt, precision=precision)
    d["contact"]["normal"] = normal
    d["generators"][0]["count"] = count
    for k, v in extra.items():
        d.setdefault(k, {}).update(v)
    return td.Scene.from_dict(d)


def margin(case, what, value, bound):
    """Print a measured margin (pytest -s shows them: the hard-case table of docs/guards.md)."""
    print(f"\nmargin | {case} | {what} | {value:.3g} | bound {bound:.3g}")


def energy(sim, st=None):
    """Kinetic + gravitational potential energy, J (elastic energy, >= 0, not included)."""
    st = sim.state() if st is None else st
    return sim.kinetic_energy(st) + float(np.sum(st["mass"] * G * st["x"][:, 1]))


def hertz_energy(sim) -> float:
    """Elastic energy of Hertz contacts, 8/15 E* sqrt(R*) overlap^(5/2) (force 4/3 E* sqrt(R*) d^(3/2)),
    for equal paper particles: pairs (E* of the pair, R* = R/2) and walls (E* = E/(1-nu^2), R* = R)."""
    c = sim.contacts()
    ov = np.maximum(c["overlap"], 0.0)
    pair = c["j"] >= 0
    e_wall = 1.0 / ((1 - SOIL["poisson_ratio"] ** 2) / SOIL["young_modulus"])
    return float(np.sum(8 / 15 * e_star_pair() * math.sqrt(R / 2) * ov[pair] ** 2.5)
                 + np.sum(8 / 15 * e_wall * math.sqrt(R) * ov[~pair] ** 2.5))


# ------------------------------------------------------------------ time step near the limit

@pytest.mark.parametrize("normal", ["paper", "hertz"])
@pytest.mark.parametrize("fraction", [0.5, 0.9])
def test_dt_near_the_critical_estimate_is_stable_and_energy_bounded(normal, fraction):
    crit = builder.critical_dt(pile(), builder.build(pile()))
    sim = td.Simulation(pile(fraction * crit, normal))
    e0 = energy(sim)
    highest = e0
    for _ in range(80):  # 0.4 s: the pour lands and settles (a top particle may roll until 0.26 s)
        sim.step(round(0.005 / sim.dt))
        highest = max(highest, energy(sim))
    margin(f"dt {fraction} x critical ({normal})", "energy rise / E0", (highest - e0) / abs(e0), 1e-6)
    assert highest <= e0 + 1e-6 * abs(e0)  # energy never rises (damped, no work done)
    assert sim.kinetic_energy() < 1e-3 * abs(e0)  # and it is lost, not stored in an oscillation


@pytest.mark.parametrize("fraction", [3.0, 10.0])
def test_dt_far_above_the_estimate_is_caught_naming_step_and_particle(fraction, tmp_path):
    crit = builder.critical_dt(pile(), builder.build(pile()))
    sim = td.Simulation(pile(fraction * crit, "hertz"))
    with pytest.raises(InstabilityError) as e:
        sim.run(tmp_path)
    err = e.value
    assert (f"step {err.step}" in str(err) and f"particle {err.particle}" in str(err)
            and "critical estimate" in err.cause)
    assert "last_good.npz" in str(err)
    good = td.Simulation.load(tmp_path / "last_good.npz")  # the state just before: finite, continuable
    assert good.steps == err.step - 1
    assert np.isfinite(good.state()["v"]).all()


def test_cli_reports_the_blowup_in_one_line_and_exit_1(tmp_path, capsys):
    from taichidem.cli import main

    crit = builder.critical_dt(pile(), builder.build(pile()))
    import tomli_w

    path = tmp_path / "pile.toml"  # the scene goes through TOML, as a user's would
    path.write_text(tomli_w.dumps(pile(10 * crit, "hertz").raw))
    rc = main(["run", str(path), "--force", "--quiet", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    # stopped by whichever guard fires first: NaN/Inf, the energy bound, or a contact too deep
    assert rc == 1 and len(err) == 1 and "likely cause" in err[0] and "critical estimate" in err[0]
    assert any(w in err[0] for w in ("non-finite at step", "more kinetic energy than the whole scene holds at step",
                                      "too deep at step"))


# ------------------------------------------------------------------ heavy initial overlap

def overlapped_pairs(normal, fractions=(0.2, 0.3, 0.4, 0.5)):
    """Pairs whose centres are (2 - 2 f) R apart: overlapped by f of a diameter, in a closed box."""
    ps = []
    for k, f in enumerate(fractions):
        y = -0.03 + 0.02 * k
        ps += [{"x": -(1 - f) * R, "y": y}, {"x": (1 - f) * R, "y": y}]
    walls = [{"name": "floor", "point": [0, -0.045], "normal": [0, 1]},
             {"name": "top", "point": [0, 0.045], "normal": [0, -1]},
             {"name": "left", "point": [-0.045, 0], "normal": [1, 0]},
             {"name": "right", "point": [0.045, 0], "normal": [-1, 0]}]
    return td.Scene.from_dict({"simulation": {"dt": "auto", "precision": "f64", "gravity": [0.0, 0.0]},
                               "domain": {"min": [-0.05, -0.05], "max": [0.05, 0.05]},
                               # overlapped on purpose: the depth guard off
                               "contact": {"normal": normal, "friction": 0.05, "max_overlap": 1e9},
                               "materials": [SOIL], "walls": walls,
                               "particles": [{"material": "soil", "radius": R, **p} for p in ps]})


def test_heavy_initial_overlap_separates_within_the_stored_energy():
    fractions = (0.2, 0.3, 0.4, 0.5)
    sim = td.Simulation(overlapped_pairs("hertz", fractions))
    # the most kinetic energy the overlaps (2 f R each) can release: their Hertz energy
    stored = sum(8 / 15 * e_star_pair() * math.sqrt(R / 2) * (2 * f * R) ** 2.5 for f in fractions)
    highest = 0.0
    for _ in range(100):  # 0.05 s
        sim.step(max(1, round(5e-4 / sim.dt)))
        st = sim.state()
        assert np.isfinite(st["v"]).all()
        highest = max(highest, sim.kinetic_energy(st))
        assert np.all(np.abs(st["x"]) < 0.05)  # none leaves the domain (the box holds them)
    margin("heavy overlap (hertz)", "max kinetic / stored elastic energy", highest / stored, 1.0)
    assert 0.01 * stored < highest <= stored  # they do fly apart, with no more than was stored
    c = sim.contacts()
    assert not np.any((c["j"] >= 0) & (c["overlap"] > 0.2 * R))  # separated


def test_heavy_initial_overlap_under_the_incremental_law_stays_quiet():
    # the paper's law builds the elastic force from the overlap's increments since first contact
    # (eq 2.28), so a pair generated overlapped starts at zero force: it neither explodes nor pushes
    sim = td.Simulation(overlapped_pairs("paper"))
    sim.step(round(0.01 / sim.dt))
    assert sim.kinetic_energy() < 1e-12


# ------------------------------------------------------------------ a boulder on a bed

def test_boulder_1000_times_heavier_does_not_tunnel_through_the_bed():
    # dropped from rest 5 mm above a 4-layer bed of paper spheres: 1000 x the mass on a few contacts
    # squeezes them (E = 4 MPa is soft) but must never push one through
    big = 10 * R  # 10 x the radius: 1000 x the mass (tests/scenes/boulder_on_bed.toml)
    sc = load_scene(SCENES / "boulder_on_bed.toml")
    b = builder.build(sc)
    assert b.mass.max() / b.mass.min() == pytest.approx(1000)
    # dt from the smallest particle: the lightest mode (the bed's spheres) sets it
    small_only = sc.with_overrides(["particles.0.radius=0.002"])
    assert builder.resolve_dt(sc, b, None) == pytest.approx(
        builder.resolve_dt(small_only, builder.build(small_only), None))
    sim = td.Simulation(sc)
    boulder = int(np.argmax(b.radius))
    deepest = 0.0
    for _ in range(60):  # 0.3 s: falls, lands, settles into the bed
        sim.step(round(0.005 / sim.dt))
        st, c = sim.state(), sim.contacts()
        assert np.isfinite(st["x"]).all()
        mine = (c["i"] == boulder) | (c["j"] == boulder)
        if mine.any():
            deepest = max(deepest, float(c["overlap"][mine].max()))
        assert st["x"][boulder, 1] - big > -0.5 * R  # never through the floor
    margin("boulder on a bed", "deepest overlap / R_small", deepest / R, 1.0)
    assert deepest < R  # no bed particle's centre ever inside the boulder
    st = sim.state()
    bottom = float(st["x"][boulder, 1]) - big
    # it sinks into the loose bed, pushing the spheres aside (granular, not numerical: with
    # mu = 0.3 it reaches within 0.1 R of the floor), but never through the floor itself, and it
    # pushes no bed sphere through the floor either
    # at most its own resting overlap with the floor (Hertz under its weight at 2/3 E*: 0.055 R)
    margin("boulder on a bed", "its bottom above the floor at rest / R_small", bottom / R, -0.1)
    assert bottom > -0.1 * R
    bed = np.arange(len(b.radius)) != boulder
    assert np.all(st["x"][bed, 1] > 0.5 * R)
    assert sim.kinetic_energy() < b.mass[boulder] * G * 0.03  # no more energy than the drop gave


# ------------------------------------------------------------------ stiff bonds

def test_stiff_bonds_keep_the_clusters_shape():
    sc = pile(count=12).with_overrides(['generators.0.kind="clusters"'])
    k_default = builder.default_bond_stiffness(sc, builder.build(sc))  # the contact's stiffness (Hertz tangent)
    sc = sc.with_overrides([f"bonds.stiffness={100 * k_default}"])
    sim = td.Simulation(sc)
    b = sim.bodies
    assert sim.config.bond_kn == pytest.approx(100 * k_default)
    worst = 0.0
    for _ in range(40):  # 0.2 s: they fall, hit the floor and each other, settle
        sim.step(round(0.005 / sim.dt))
        x = sim.state()["x"]
        L = np.linalg.norm(x[b.bonds[:, 1]] - x[b.bonds[:, 0]], axis=1)
        worst = max(worst, float(np.max(np.abs(L - b.bond_length) / b.bond_length)))
    margin("stiff bonds (100 x)", "max bond strain", worst, 1e-3)
    assert np.isfinite(worst) and worst < 1e-3  # bond lengths within 0.1 %


# ------------------------------------------------------------------ a fast impact

@pytest.mark.parametrize("normal", ["hertz", "paper"])
def test_10_m_s_impact_on_a_wall_does_not_tunnel(normal):
    v = 10.0  # m/s
    sc = td.Scene.from_dict({
        "simulation": {"dt": "auto", "precision": "f64", "gravity": [0.0, 0.0]},
        "domain": {"min": [-0.02, -0.02], "max": [0.02, 0.05]},
        "contact": {"normal": normal, "damping": "none", "friction": 0.0}, "materials": [SOIL],
        "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1]}],
        "particles": [{"x": 0.0, "y": 0.004, "radius": R, "material": "soil", "vy": -v}]})
    sim = td.Simulation(sc)
    lowest = 1.0
    for _ in range(round(2e-3 / sim.dt)):
        sim.step(1)
        lowest = min(lowest, float(sim.state()["x"][0, 1]))
    vy = float(sim.state()["v"][0, 1])
    margin(f"10 m/s impact ({normal})", "max overlap / R", (R - lowest) / R, 1.0)
    assert lowest > 0.0  # the centre never crossed the wall
    assert vy > 0.5 * v  # it bounced back
    if normal == "hertz":  # Hertz theory: d_max = (15 m v^2 / (16 E* sqrt(R)))^(2/5), E* of the wall
        e_wall = SOIL["young_modulus"] / (1 - SOIL["poisson_ratio"] ** 2)
        m = sim.bodies.mass[0]
        d_max = (15 * m * v * v / (16 * e_wall * math.sqrt(R))) ** 0.4
        assert R - lowest == pytest.approx(d_max, rel=0.03)
        assert vy == pytest.approx(v, rel=0.01)  # elastic: the speed comes back


# ------------------------------------------------------------------ no creep at rest

@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_settled_pile_does_not_creep(precision):
    sim = td.Simulation(pile(precision=precision))
    peak = 0.0
    for _ in range(200):  # settle (at most 1 s)
        sim.step(round(0.005 / sim.dt))
        peak = max(peak, sim.kinetic_energy())
        if np.linalg.norm(sim.state()["v"], axis=1).max() < 1e-4:
            break
    x0 = sim.state()["x"]
    e_rest, v_rest = [], []
    for _ in range(20):  # then 1 s at rest
        sim.step(round(0.05 / sim.dt))
        st = sim.state()
        e_rest.append(sim.kinetic_energy(st))
        v_rest.append(float(np.linalg.norm(st["v"], axis=1).max()))
    drift = float(np.max(np.linalg.norm(sim.state()["x"] - x0, axis=1)))
    margin(f"pile at rest ({precision})", "drift in 1 s / R", drift / R, 0.01)
    margin(f"pile at rest ({precision})", "largest speed at rest (m/s)", max(v_rest), 1e-5)
    margin(f"pile at rest ({precision})", "kinetic energy, last 0.5 s / the pour's peak", max(e_rest[10:]) / peak, 1e-4)
    assert drift < 0.01 * R  # positions drift less than 1 % of a radius in 1 s
    assert max(v_rest) < 1e-5  # no particle creeps (m/s)
    # kinetic energy decays and stays down (a "rattler" that kept spinning at 4.7 rad/s in f32 was
    # the Coulomb slider pushing along the slip; with the slider fixed none is left)
    assert max(e_rest[10:]) < 1e-4 * peak
    # not growing, beyond rounding: each step's gravity increment g dt is rounded to the precision's
    # epsilon, so the velocities may walk by up to eps g dt a step; `floor` is the kinetic energy
    # of every particle moving at that bound after the second's steps (against the energies measured:
    # benchmarks/NOTES.md, "Test margins")
    steps = round(1.0 / sim.dt)
    eps = float(np.finfo(np.float32 if precision == "f32" else np.float64).eps)
    floor = 0.5 * float(np.sum(st["mass"])) * (eps * G * sim.dt * steps) ** 2
    assert e_rest[-1] <= 1.0001 * e_rest[0] + floor


# ------------------------------------------------------------------ energy accounting

def gas(precision, damping=False, friction=False, seed=3):
    """30 particles with random velocities in a closed box, no gravity."""
    rng = np.random.default_rng(seed)
    xs = [(-0.02 + 0.01 * (k % 5), -0.02 + 0.01 * (k // 5)) for k in range(30)]
    ps = [{"x": x, "y": y, "vx": float(rng.normal(0, 0.3)), "vy": float(rng.normal(0, 0.3)), "material": "soil",
           "radius": R} for x, y in xs]
    walls = [{"name": n, "point": p, "normal": q} for n, p, q in
             (("floor", [0, -0.03], [0, 1]), ("top", [0, 0.04], [0, -1]), ("left", [-0.03, 0], [1, 0]),
              ("right", [0.03, 0], [-1, 0]))]
    return td.Scene.from_dict({
        "simulation": {"dt": "auto", "precision": precision, "gravity": [0.0, 0.0]},
        "domain": {"min": [-0.05, -0.05], "max": [0.05, 0.05]},
        "contact": {"normal": "hertz", "friction": 0.3}, "effects": {"damping": damping, "friction": friction},
        "materials": [SOIL], "walls": walls, "particles": ps})


@pytest.mark.parametrize("precision,tol", [("f32", 5e-3), ("f64", 5e-3)])
def test_closed_elastic_system_conserves_energy(precision, tol):
    # at dt = 0.02 of the critical estimate: the integrator's error over a collision shrinks with dt
    sc = gas(precision)
    crit = builder.critical_dt(sc, builder.build(sc))
    sim = td.Simulation(sc.with_overrides([f"simulation.dt={0.02 * crit}"]))
    e0 = sim.kinetic_energy() + hertz_energy(sim)
    worst, contacts = 0.0, 0
    for _ in range(200):  # 0.2 s: every particle hits others and the walls many times
        sim.step(round(1e-3 / sim.dt))
        e = sim.kinetic_energy() + hertz_energy(sim)
        worst = max(worst, abs(e - e0) / e0)
        contacts += len(sim.contacts()["i"])
    margin(f"elastic gas ({precision})", "max |E - E0| / E0", worst, tol)
    assert contacts > 20  # the premise: collisions happened
    assert worst < tol


def test_with_damping_and_friction_energy_never_rises():
    sim = td.Simulation(gas("f64", damping=True, friction=True))
    e0 = lowest = sim.kinetic_energy() + hertz_energy(sim)
    for _ in range(200):
        sim.step(round(1e-3 / sim.dt))
        e = sim.kinetic_energy() + hertz_energy(sim)
        assert e <= lowest * (1 + 1e-3)  # never above what it had, beyond the integrator's ripple
        lowest = min(lowest, e)
    assert e < 0.9 * e0  # and it is dissipated
