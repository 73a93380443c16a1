"""The basal condition as a scene choice: a wall's own friction, fixed grains, a bed lining a wall."""
import math

import numpy as np
import pytest
from conftest import SOIL, R, e_star_pair, mass

import taichidem as td
from taichidem import builder
from taichidem.cli import main

G = 9.81


def floor_scene(particles, wall_friction=0.4, contact_friction=0.05, generators=(), rotation=False, dt=1e-6):
    d = {"simulation": {"dt": dt, "precision": "f64"},
         "domain": {"min": [-0.05, -0.01], "max": [0.05, 0.05]},
         "contact": {"normal": "hertz", "friction": contact_friction},
         "effects": {"rotation": rotation},
         "materials": [SOIL],
         "walls": [{"name": "floor", "point": [0.0, 0.0], "normal": [0.0, 1.0], "friction": wall_friction},
                   {"name": "left", "point": [-0.04, 0.0], "normal": [1.0, 0.0]}],
         "particles": [{"radius": R, "material": "soil", **p} for p in particles]}
    if generators:
        d["generators"] = list(generators)
    return td.Scene.from_dict(d)


@pytest.mark.parametrize("mu_wall", [0.0, 0.4, 0.8])
def test_a_block_slides_on_a_floor_with_the_floors_own_friction(mu_wall):
    # rotation off: a sliding particle is a block; on the floor its deceleration is mu_wall g exactly,
    # whatever the particles' [contact] friction (0.05)
    sim = td.Simulation(floor_scene([{"x": 0.0, "y": 0.999 * R}], wall_friction=mu_wall))
    sim.step(20000)  # settle on the floor: f_n = m g
    v = sim.state()["v"]
    sim.fields.write({"v": np.array([[0.2, v[0, 1]]])})
    sim.step(1)
    v0 = sim.state()["v"][0, 0]
    sim.step(5000)
    v1 = sim.state()["v"][0, 0]
    assert (v0 - v1) / (5000 * 1e-6) == pytest.approx(mu_wall * G, rel=1e-9, abs=1e-9)
    c = sim.contacts()
    assert c["j"][0] == -1 and abs(c["shear_force"][0]) == pytest.approx(mu_wall * c["normal_force"][0], rel=1e-12,
                                                                            abs=1e-15)


def test_the_walls_friction_defaults_to_the_contacts():
    sc = td.Scene.from_dict({**floor_scene([{"x": 0.0, "y": R}]).raw,
                             "walls": [{"name": "floor", "point": [0.0, 0.0], "normal": [0.0, 1.0]}]})
    assert builder.build(sc).wall_friction.tolist() == [0.05]
    with pytest.raises(td.SceneError, match="friction"):
        td.Scene.from_dict({**sc.raw, "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1], "friction": -1}]})


def test_a_grain_rests_on_two_fixed_grains_at_the_hertz_height():
    # two fixed grains touching, a free one dropped onto the gap: it comes to rest centred, its two
    # contacts at 30 degrees from the vertical each carrying m g / (2 cos 30) (Hertz: the overlap
    # (3 F / (4 E* sqrt(R*)))^(2/3)), and the fixed grains never move at all. Frictionless grains:
    # with friction the shear springs loaded while settling make the rest state path-dependent
    fixed = [{"x": -R, "y": 0.02, "fixed": True}, {"x": R, "y": 0.02, "fixed": True}]
    sim = td.Simulation(floor_scene(fixed + [{"x": 0.0, "y": 0.02 + math.sqrt(3) * R + 1e-4}], dt=2e-6,
                                    rotation=True, contact_friction=0.0))
    x0 = sim.state()["x"][:2].copy()
    sim.step(150000)  # 0.3 s
    st = sim.state()
    assert np.array_equal(st["x"][:2], x0) and not st["v"][:2].any() and not st["omega"][:2].any()
    F = mass() * G / (2 * math.cos(math.pi / 6))
    delta = (3 * F / (4 * e_star_pair() * math.sqrt(R / 2))) ** (2 / 3)
    height = math.sqrt((2 * R - delta) ** 2 - R ** 2)
    assert st["x"][2, 0] == pytest.approx(0.0, abs=1e-9)
    assert st["x"][2, 1] - 0.02 == pytest.approx(height, rel=1e-6)
    assert np.abs(st["v"][2]).max() < 1e-7


def test_a_bed_lines_a_wall_with_fixed_touching_grains(tmp_path):
    gen = {"count": 10, "radius": R, "material": "soil", "region": [[-0.02, 0.0], [0.03, 0.01]], "lining": "floor",
           "spacing": 1.0}
    sc = floor_scene([{"x": 0.0, "y": 0.01}], generators=[gen])
    b = builder.build(sc)
    bed = np.flatnonzero(b.fixed)
    assert len(bed) == 10 and not b.fixed[0]
    x = b.x[bed]
    assert np.allclose(x[:, 1], R) and np.allclose(np.diff(x[:, 0]), 2 * R) and x[0, 0] == pytest.approx(-0.02 + R)
    # an inclined wall: centres R from it, along it
    incl = td.Scene.from_dict({**sc.raw, "walls": [{"name": "floor", "point": [0.0, 0.0], "normal": [-0.5, 1.0]}],
                               "generators": [dict(gen, region=[[0.0, 0.0], [0.04, 0.02]], count=5)]})
    bi = builder.build(incl)
    n = np.array([-0.5, 1.0]) / math.hypot(-0.5, 1.0)
    xi = bi.x[bi.fixed]
    assert np.allclose(xi @ n, R) and np.allclose(np.linalg.norm(np.diff(xi, axis=0), axis=1), 2 * R)
    # too many for the region: one line naming the count
    with pytest.raises(td.SceneError, match="count.*do not fit.*12 fit"):
        builder.build(td.Scene.from_dict({**sc.raw, "generators": [dict(gen, count=13)]}))
    with pytest.raises(td.SceneError, match="lining.*unknown wall"):
        td.Scene.from_dict({**sc.raw, "generators": [dict(gen, lining="roof")]})
    # in a run the bed never moves and is not part of the mass: the summary's figures are the free grain's
    s = td.Simulation(sc).run(tmp_path / "o")
    assert s["particles"] == 1 and s["fixed_particles"] == 10
    assert s["final_height_m"] < 2 * R + 2 * R * 1.01 and s["final_height_m"] > 2 * R


def test_a_bed_may_run_behind_a_wall_that_holds_the_free_grains():
    # a bed along the whole floor reaches behind the box's side wall (left, at x = -0.04): the bed is
    # boundary, so no wall acts on it (none of its grains is listed against a wall), while a free
    # grain thrown at that wall still bounces off it
    gen = {"count": 24, "radius": R, "material": "soil", "region": [[-0.05, 0.0], [0.05, 0.01]], "lining": "floor",
           "spacing": 1.0}
    sc = floor_scene([{"x": -0.035, "y": 3 * R, "vx": -0.3}], generators=[gen])
    b = builder.build(sc)
    assert (b.x[b.fixed, 0] < -0.04).sum() >= 2  # grains behind the wall, built without complaint
    sim = td.Simulation(sc)
    bed = np.flatnonzero(b.fixed)
    hit_wall = False
    for _ in range(60):
        sim.step(1000)
        c = sim.contacts()
        assert not np.isin(c["i"][c["j"] < 0], bed).any()
        hit_wall |= bool(((c["i"] == 0) & (c["j"] == -2)).any())
    st = sim.state()
    assert hit_wall and st["x"][0, 0] > -0.04 + R * 0.9  # it hit the wall and stayed in front of it
    assert np.array_equal(st["x"][bed], b.x[bed])  # the bed never moved


def test_check_and_the_lammps_deck_carry_the_basal_condition(tmp_path, capsys):
    gen = {"count": 4, "radius": R, "material": "soil", "region": [[-0.02, 0.0], [0.0, 0.01]], "lining": "floor"}
    sc = floor_scene([{"x": 0.01, "y": 0.01}], generators=[gen], rotation=True)
    from taichidem.export import lammps_deck

    info = lammps_deck(sc, tmp_path / "deck")
    deck = info["deck"].read_text()
    floor = [ln for ln in deck.splitlines() if ln.startswith("fix wall_floor_")][0]
    left = [ln for ln in deck.splitlines() if ln.startswith("fix wall_left_")][0]
    assert " 0.4 " in floor.split("tangential")[1] and " 0.05 " in left.split("tangential")[1]
    assert "group fixed id 2:5" in deck and "fix integrate moving" in deck and "fix gravity moving" in deck
    path = tmp_path / "basal.toml"
    import tomli_w

    path.write_text(tomli_w.dumps(sc.raw))
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "fixed 4" in out and "friction   particles 0.05; floor 0.4, left 0.05" in out


# ------------------------------------------------------------------ at rest, the main mass

def test_components_match_a_union_find(np_rng):
    from taichidem.protocol import components

    for n, e in ((1, 0), (50, 30), (300, 280), (300, 900)):
        i, j = np_rng.integers(0, n, e), np_rng.integers(0, n, e)
        parent = list(range(n))

        def root(a, parent=parent):
            while parent[a] != a:
                a = parent[a]
            return a

        for a, b in zip(i.tolist(), j.tolist()):
            ra, rb = root(a), root(b)
            parent[max(ra, rb)] = min(ra, rb)
        want = np.array([min(k for k in range(n) if root(k) == root(m)) for m in range(n)])
        assert np.array_equal(components(n, i, j), want)


def test_a_spinning_particle_is_not_at_rest():
    from taichidem.protocol import at_rest

    st = {"v": np.zeros((3, 2)), "omega": np.array([0.0, 4.0, -6.0]), "radius": np.full(3, R)}
    assert at_rest(st, 0.01).tolist() == [True, True, False]  # 4 rad/s x 2 mm = 8 mm/s; 12 mm/s


def test_a_grain_rolling_away_alone_does_not_hold_the_mass_at_rest(tmp_path):
    # a triangular cluster at rest on the floor (three bonded members: the main mass; loose spheres
    # would roll apart, with no rolling resistance) and a sphere rolling away at 0.1 m/s on its own:
    # with rest_of = "main_mass" the phase ends at once, the loner reported as moving outside the
    # main mass, the main mass's runout its own
    row = [{"x": -R, "y": R, "cluster": 0}, {"x": R, "y": R, "cluster": 0},
           {"x": 0.0, "y": R + math.sqrt(3) * R, "cluster": 0}]
    loner = {"x": 0.02, "y": R, "vx": 0.1, "omega": -0.1 / R}
    sc = floor_scene(row + [loner], wall_friction=0.5, rotation=True, dt=2e-6)
    raw = dict(sc.raw, phases=[{"name": "settle", "duration": 0.02},
                               {"name": "run", "until": "rest", "duration": 0.5, "rest_of": "main_mass",
                                "rest_speed": 0.01}])
    s = td.Simulation(td.Scene.from_dict(raw)).run(tmp_path / "main")
    assert s["simulated_time_s"] < 0.1  # ended long before the 0.52 s cap
    assert s["main_mass_particles"] == 3 and s["moving_outside_main_mass"] == 1 and s["main_mass_at_rest"]
    assert s["runout_main_m"] < s["runout_front_m"]
    # every particle's rest (the default): the loner keeps the phase going to its cap
    raw["phases"][1]["rest_of"] = "all"
    s = td.Simulation(td.Scene.from_dict(raw)).run(tmp_path / "all")
    assert s["simulated_time_s"] == pytest.approx(0.52, abs=1e-5) and s["moving_particles"] == 1


# ------------------------------------------------------------------ the paper's comparison

def _summary(**kw):
    base = {"particles": 2000, "clusters": 0, "initial_height_m": 0.2, "final_height_m": 0.03, "runout_m": 0.1,
            "runout_p95_m": 1.4, "runout_front_m": 2.0, "coordination_number": 3.5, "contacts": 3500,
            "mean_normal_force_N": 8e-4, "moving_particles": 1900}
    return {**base, **kw}


def test_the_comparison_checks_each_finding_of_the_paper():
    from taichidem.cli import compare_runs

    a = _summary()
    b = _summary(clusters=545, final_height_m=0.07, runout_p95_m=0.3, coordination_number=1.5, contacts=1500,
                 mean_normal_force_N=5e-3, moving_particles=10, base_particles=60, base_particles_in_tension=31)
    text, checks = compare_runs(a, b, "spheres", "clusters", b_probe_tension_N=2e-3)
    assert all(ok for _, ok in checks) and len(checks) == 6 and "NO" not in text
    assert "31 of its 60 bottom particles" in text and "not the bottom-centre probe's (least 2.00e-03 N)" in text
    # each finding can fail on its own
    for change, which in ((dict(moving_particles=21), 0), (dict(final_height_m=0.059), 1),
                          (dict(runout_p95_m=0.71), 2), (dict(coordination_number=3.6), 3),
                          (dict(mean_normal_force_N=7e-4), 4), (dict(contacts=3600), 4),
                          (dict(base_particles_in_tension=30), 5)):
        _, checks = compare_runs(a, {**b, **change}, "spheres", "clusters")
        assert [ok for _, ok in checks] == [k != which for k in range(6)], change


@pytest.mark.parametrize("bonded", [True, False])
def test_the_base_observer_finds_the_tension_a_loaded_cluster_carries(bonded):
    # a triangle cluster standing on a frictionless floor: the top member's weight spreads the two
    # bottom members, which only their bond holds together. At rest, statics (whatever the bond's
    # normal/shear stiffness split, which makes the frame indeterminate), with a the side bond's
    # angle (about 60 degrees): on the top member 2 (f_n sin a + f_s cos a) = m g, and on a bottom
    # member the bottom bond's tension balances the side bond's horizontal push,
    # -f_bottom = f_n cos a - |f_s| sin a > 0. Unbonded, the same three spheres have no bond to
    # pull: the base reports none in tension.
    from taichidem.protocol import run_protocol

    cl = 0 if bonded else -1
    parts = [{"x": -R, "y": R, "cluster": cl}, {"x": R, "y": R, "cluster": cl},
             {"x": 0.0, "y": R + math.sqrt(3) * R, "cluster": cl}]
    sc = floor_scene(parts, wall_friction=0.0, contact_friction=0.0, rotation=True, dt=2e-6)
    sim = td.Simulation(td.Scene.from_dict({**sc.raw, "phases": [{"name": "settle", "duration": 0.3}]}))
    s = run_protocol(sim)
    assert s["base_particles"] == 2
    if not bonded:
        assert s["base_particles_in_tension"] == 0
        return
    c = sim.contacts()
    mg = mass() * G
    side = c["bonded"] & (c["j"] == 2)
    bottom = c["bonded"] & (c["j"] == 1)
    fn, fs = c["normal_force"][side], np.abs(c["shear_force"][side])
    x = sim.state()["x"]  # the side bond's angle, about 60 degrees (the overlaps shift it)
    sin_a, cos_a = (x[2] - x[0])[::-1] / np.linalg.norm(x[2] - x[0])
    assert 2 * (fn[0] * sin_a + fs[0] * cos_a) == pytest.approx(mg, rel=1e-4)  # at rest to ~1e-5 by 0.3 s
    assert -c["normal_force"][bottom][0] == pytest.approx(fn[0] * cos_a - fs[0] * sin_a, rel=1e-4)
    assert c["normal_force"][bottom][0] < -1e-3 * mg
    assert s["base_particles_in_tension"] == 2
