"""Whole-step behaviour: free fall, rest on the floor, the grid against all pairs, momentum,
a small pour, effects compiled away, checkpoints and determinism."""
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import SOIL, R, mass, scene

import taichidem as td
from taichidem.scene import load_scene

SCENES = Path(__file__).parent / "scenes"
FLOOR = {"name": "floor", "point": [0.0, 0.0], "normal": [0.0, 1.0]}


@pytest.mark.parametrize("integrator", ["euler", "verlet"])
def test_free_fall_follows_the_discrete_solution(precision, integrator):
    """No contacts: v_n = v0 - g n dt, y_n = y0 + v0 n dt - g dt^2 n (n + 1) / 2 (leapfrog)."""
    dt, n, g, y0, v0 = 1e-4, 1000, 9.81, 0.0, 0.3
    sc = scene([{"x": 0.0, "y": y0, "vy": v0}], precision=precision, dt=dt, gravity=(0.0, -g),
               domain=((-1, -10), (1, 1)), integrator=integrator)
    sim = td.Simulation(sc)
    sim.step(n)
    y = sim.state()["x"][0, 1]
    exact = y0 + v0 * n * dt - g * dt**2 * n * (n + 1) / 2
    tol = 2e-6 if precision == "f32" else 1e-12
    assert y == pytest.approx(exact, abs=tol * max(1.0, abs(exact)))
    assert sim.time == pytest.approx(n * dt)


@pytest.mark.parametrize("model, factor", [("hertz", 1.0), ("paper", 1.5)])
def test_particle_resting_on_the_floor_has_the_hertz_overlap(precision, model, factor):
    """At rest, the elastic force carries the weight: 4/3 E* sqrt(R) delta^1.5 = m g (Hertz), with
    E* = E / (1 - nu^2) against a rigid floor. The paper's incremental secant scheme integrates to
    2/3 of Hertz, so its overlap is (3/2)^(2/3) times larger (PHYSICS.md)."""
    g = 9.81
    sc = scene([{"x": 0.0, "y": R}], precision=precision, dt=1e-5, gravity=(0.0, -g), walls=[FLOOR],
               contact={"normal": model, "damping": "critical"})
    sim = td.Simulation(sc)
    sim.step(5000)
    E = SOIL["young_modulus"] / (1 - SOIL["poisson_ratio"] ** 2)
    hertz = (3 * mass() * g / (4 * E * math.sqrt(R))) ** (2 / 3)
    overlap = R - sim.state()["x"][0, 1]
    # positions are f64 in both precisions; f32 forces leave about 5e-5 of the overlap
    tol = (2e-4 if precision == "f32" else 1e-6) * hertz
    if model == "paper":  # e_n += K(delta) du sums K at each increment's end: the resting overlap
        tol = max(tol, 0.01 * hertz)  # depends on the loading path and dt (here 0.3 % short)
    assert overlap == pytest.approx(hertz * factor ** (2 / 3), abs=tol)
    assert abs(sim.state()["v"][0, 1]) < 1e-6


def all_pairs(x, r):
    """The exact contact set, by brute force."""
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    i, j = np.nonzero((d < r[:, None] + r[None, :]) & (np.arange(len(r))[:, None] < np.arange(len(r))[None, :]))
    return set(zip(i.tolist(), j.tolist()))


def contact_set_after_one_step(precision, x, r, domain):
    """Particles built at the origin, then moved to x (so some may sit outside the domain)."""
    sc = td.Scene.from_dict({
        "simulation": {"dt": 1e-9, "precision": precision, "gravity": [0.0, 0.0]},
        "contact": {"max_overlap": 1e9},  # random packings overlap at will: the depth guard off
        "domain": {"min": [-domain, -domain], "max": [domain, domain]}, "materials": [SOIL],
        "particles": [{"material": "soil", "x": 0.0, "y": 0.0, "radius": float(c)} for c in r]})
    sim = td.Simulation(sc)
    sim.fields.write({"x": x})
    sim.step(1)
    c = sim.contacts()
    return set(zip(c["i"].tolist(), c["j"].tolist()))


@pytest.mark.parametrize("seed", [0, 1])
def test_grid_finds_exactly_the_all_pairs_contacts(precision, seed):
    """Random dense packings with radii from 0.5 to 2 mm: the neighbour lists find every
    touching pair, and no other."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.0005, 0.002, 300)
    x = rng.uniform(-0.03, 0.03, (300, 2))
    found = contact_set_after_one_step(precision, x, r, domain=0.035)
    assert found == all_pairs(x, r)
    assert len(found) > 100


def test_grid_is_exact_for_particles_outside_the_domain(precision):
    """Particles beyond the grid are clamped to its edge cells: slower, still exact."""
    rng = np.random.default_rng(3)
    r = rng.uniform(0.001, 0.002, 200)
    x = rng.uniform(-0.02, 0.02, (200, 2))
    found = contact_set_after_one_step(precision, x, r, domain=0.005)
    assert found == all_pairs(x, r)
    assert len(found) > 20


@pytest.mark.parametrize("friction", [0.0, 0.4])
def test_collision_conserves_momentum(precision, friction):
    """An oblique collision of unequal, spinning particles: linear momentum is kept to rounding.
    Angular momentum too without friction; with friction the paper's lever arm R_i (eqs 2.23-2.27,
    not the distance to the contact point, R_i - delta/2) leaves a torque f_s delta per contact,
    so there it is kept to the order of delta / R."""
    parts = [{"x": 0.0, "y": 0.0, "vx": 0.3, "vy": 0.05, "omega": 20.0, "radius": 0.002},
             {"x": 0.0034, "y": 0.0012, "vx": -0.2, "vy": 0.0, "omega": -5.0, "radius": 0.0012}]
    sc = td.Scene.from_dict({
        "simulation": {"dt": 1e-6, "precision": precision, "gravity": [0.0, 0.0]},
        "domain": {"min": [-0.05, -0.05], "max": [0.05, 0.05]},
        "contact": {"normal": "hertz", "damping": "critical", "friction": friction},
        "materials": [SOIL], "particles": [{"material": "soil", **p} for p in parts]})
    sim = td.Simulation(sc)

    def momenta():
        s = sim.state()
        m, x, v = s["mass"], s["x"], s["v"]
        p = (m[:, None] * v).sum(axis=0)
        L = (m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])).sum() + (sim.bodies.inertia * s["omega"]).sum()
        return p, L

    p0, L0 = momenta()
    touched = False
    for _ in range(40):
        sim.step(50)
        touched |= len(sim.contacts()["i"]) > 0
    p1, L1 = momenta()
    assert touched
    tol = 1e-6 if precision == "f32" else 1e-13
    assert np.abs(p1 - p0).max() < tol * mass() * 0.3
    L_scale = mass() * 0.3 * R + sim.bodies.inertia[0] * 20.0
    # f32: x x v carries the rounding of positions (1e-7 relative) over 2 000 steps
    assert abs(L1 - L0) < ((2e-5 if precision == "f32" else 1e-12) if friction == 0 else 2e-3) * L_scale


def pour_scene(precision="f32", kind="spheres", count=60, **extra):
    """tests/scenes/pour_collapse.toml with this precision, kind and count; `extra` replaces whole
    sections."""
    d = load_scene(SCENES / "pour_collapse.toml").raw
    d["simulation"]["precision"] = precision
    d["generators"][0].update(kind=kind, count=count)
    return td.Scene.from_dict({**d, **extra})


def replay(sim, start):
    """sim back at its first state, as study._Problem.reset does: its kernels are compiled, so a
    second run costs its steps only (a new Simulation of the scene reloads them, seconds per path)."""
    sim.fields.write(start)
    sim.time, sim.steps, sim.step_wall_s = 0.0, 0, 0.0


def once_per_runtime(cache, key, make):
    """make() once per Taichi runtime: a Simulation dies with the runtime it was built in, and a
    test that re-initialises Taichi (another precision or thread count) and comes back gets a new
    runtime with the same settings, so the entry keeps the runtime object itself."""
    from taichi.lang import impl

    if key not in cache or cache[key][0] is not impl.get_runtime():
        value = make()
        cache[key] = (impl.get_runtime(), value)
    return cache[key][1]


_SEEDED = {}


def seeded(kind, path):
    """The f64 pour (seed 3, dt auto: 40 spheres or 14 clusters) on a kernel path, at its first
    state: built once per Taichi runtime, replayed for each use."""
    from taichidem.simulation import init_taichi

    def make():
        sc = pour_scene(kind=kind, count=40 if kind == "spheres" else 14,
                        simulation={"dt": "auto", "precision": "f64", "seed": 3})
        sim = td.Simulation(sc, kernel_path=path)
        return sim, sim.fields.to_numpy()

    init_taichi("cpu", "f64")
    sim, start = once_per_runtime(_SEEDED, (kind, path), make)
    replay(sim, start)
    return sim


@pytest.mark.parametrize("kind", ["spheres", "clusters"])
def test_small_pour_comes_to_rest_in_the_box(kind, tmp_path):
    sim = td.Simulation(pour_scene(kind=kind, count=60 if kind == "spheres" else 20))
    summary = sim.run(tmp_path)
    hist = np.genfromtxt(tmp_path / "history.csv", delimiter=",", names=True, dtype=None, encoding=None)
    fill = hist[hist["phase"] == "fill"]
    assert fill["time_s"][-1] < 1.5 - 1e-9  # came to rest before the cap
    assert fill["max_speed_m_s"][-1] < 0.01
    init = np.load(tmp_path / "initial.npz")  # the initial state: inside the box, not overlapping much
    sim0 = td.Simulation.load(tmp_path / "initial.npz")
    s = sim0.state()
    assert (s["x"][:, 0] - s["radius"] > -0.02 * R).all() and (s["x"][:, 0] + s["radius"] < 0.04 + 0.02 * R).all()
    assert (s["x"][:, 1] - s["radius"] > -0.05 * R).all()
    c = sim0.contacts()
    assert c["overlap"][~c["bonded"]].max() < 0.05 * R
    assert init is not None and summary["final_height_m"] <= summary["initial_height_m"] + 1e-6
    for key in ("particles", "clusters", "steps", "simulated_time_s", "wall_time_s", "particle_steps_per_s",
                "final_height_m", "runout_m", "coordination_number", "contacts", "mean_normal_force_N",
                "max_normal_force_N", "kinetic_energy_J", "precision", "arch", "dt_s"):
        assert key in summary, key
    if kind == "clusters":
        assert summary["clusters"] == 20 and summary["bonds"] > 20
        assert hist["bonds_in_tension"][1] == 0  # free fall: no bond pulls (rounding is not tension)


def test_spheres_only_scene_allocates_no_bond_field():
    sim = td.Simulation(pour_scene(count=10))
    assert not sim.config.bonds
    assert not any(name.startswith("b_") for name in sim.fields.names)
    assert not hasattr(sim.fields, "b_j")
    clusters = td.Simulation(pour_scene(kind="clusters", count=4))
    assert clusters.config.bonds and hasattr(clusters.fields, "b_j")
    no_bonds = td.Simulation(pour_scene(kind="clusters", count=4, effects={"bonds": False}))
    assert not hasattr(no_bonds.fields, "b_j")
    verlet = "acc" in sim.fields.names
    assert not verlet


def test_rotation_off_keeps_particles_from_spinning():
    sc = scene([{"x": 0.0, "y": R * 0.99, "vx": 0.5}], dt=1e-5, gravity=(0, -9.81), walls=[FLOOR],
               effects={"rotation": False})
    sim = td.Simulation(sc)
    sim.step(2000)
    assert np.all(sim.state()["omega"] == 0.0)
    assert sim.state()["v"][0, 0] < 0.5  # friction still slows it


def test_checkpoint_continues_bit_identically(tmp_path):
    sc = pour_scene(count=40)
    a = td.Simulation(sc)
    a.step(3000)
    a.save(tmp_path / "mid.npz")
    a.step(3000)
    b = td.Simulation.load(tmp_path / "mid.npz")
    assert b.time == pytest.approx(a.time - 3000 * a.dt)
    b.step(3000)
    assert np.array_equal(a.state()["x"], b.state()["x"])
    assert np.array_equal(a.state()["omega"], b.state()["omega"])
    assert b.steps == a.steps


@pytest.mark.parametrize("kind", ["spheres", "clusters"])
def test_same_scene_same_result_on_each_kernel_path(kind):
    """Each path is deterministic, and the three give bit-identical results: all compute each pair
    once and add the shares in the same order (serial: as the rows go; team and parallel:
    gathered). The pour rebuilds its lists many times, so the rebuild is covered too."""
    runs = {}
    for path in ("serial", "team", "parallel", "serial", "team", "parallel"):
        sim = seeded(kind, path)  # the second time the same Simulation from the same first state
        sim.step(4000)
        assert int(sim.fields.read(["list_builds"])["list_builds"][0]) > 5
        x = sim.state()["x"]
        if path in runs:
            assert np.array_equal(runs[path], x)
        runs[path] = x
    assert np.array_equal(runs["serial"], runs["team"])
    assert np.array_equal(runs["serial"], runs["parallel"])


def test_kernel_path_by_particle_count(monkeypatch):
    from taichidem.simulation import TEAM_FROM, cpu_threads

    small = td.Simulation(pour_scene(count=40))
    assert small.path == "serial"
    wide = [{"kind": "spheres", "count": TEAM_FROM, "radius": R, "material": "soil",
             "region": [[0, 0], [0.2, 0.2]], "spacing": 1.0}]
    big = td.Simulation(pour_scene(count=TEAM_FROM, generators=wide,
                                   domain={"min": [-0.01, -0.01], "max": [0.21, 0.22]}, walls=[FLOOR], phases=[]))
    assert big.path == ("team" if cpu_threads() >= 2 else "serial")
    monkeypatch.setenv("TAICHIDEM_THREADS", "1")  # one thread: no team
    one = td.Simulation(big.scene)
    assert cpu_threads() == 1 and one.path == "serial"
    monkeypatch.delenv("TAICHIDEM_THREADS")
    with pytest.raises(ValueError, match="kernel_path 'threads'"):
        td.Simulation(pour_scene(count=40), kernel_path="threads")


def test_team_whose_threads_never_meet_falls_back_to_one_launch_per_step():
    """A team kernel built for one thread more than Taichi runs waits in vain at its first barrier,
    gives up, and the chunk is redone on the per-step path: a warning, and the serial path's
    result. The failure comes mid-run, with contacts, so the discarded chunk's scratch (each
    pair's force, the flags) must not leak into the redo."""
    import dataclasses

    from taichidem.engine import make_kernels
    from taichidem.simulation import cpu_threads

    ref = seeded("spheres", "serial")
    ref.step(3600)
    ref_x = ref.state()["x"]
    sim = td.Simulation(ref.scene, kernel_path="team")  # its own: its kernels are replaced below
    sim.step(3000)
    assert len(sim.contacts()["i"]) > 20  # the pile has formed
    sim.kernels = make_kernels(dataclasses.replace(sim.config, team=cpu_threads() + 1), sim.fields)
    with pytest.warns(UserWarning, match="did not all start"):
        sim.step(600)
    assert sim.path == "parallel"
    assert np.array_equal(ref_x, sim.state()["x"])


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_parallel_path_on_vulkan_matches_the_cpu(vulkan, precision):
    """The GPU path (one launch per step, atomics in the incoming lists) on Taichi's Vulkan
    backend, lavapipe here (Vulkan on the CPU: no GPU is lent to these machines), gives the CPU's
    result: bit-identical in f64, within 1e-9 m in f32 (the backends' f32 arithmetic differs in
    the last bits: benchmarks/NOTES.md, "Test margins")."""
    sc = pour_scene(count=40, simulation={"dt": "auto", "precision": precision, "seed": 3})
    runs = {}
    for arch in ("cpu", "vulkan", "cpu"):  # back to the CPU: the tests after this one run there
        sim = td.Simulation(sc, arch=arch)
        sim.step(3000)
        runs.setdefault(arch, sim.state()["x"])
        if arch == "vulkan":
            assert sim.path == "parallel"
    if precision == "f64":
        assert np.array_equal(runs["cpu"], runs["vulkan"])
    else:
        assert np.abs(runs["cpu"] - runs["vulkan"]).max() < 1e-9


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_no_field_overwrites_another_on_vulkan(vulkan, precision):
    """Writing any field leaves every other unchanged (Taichi's Vulkan backend lets an 8-byte
    field overlap the last 4-byte element when their count is odd; engine.fields pads it): an odd
    number of particles and of walls, on the GPU path and back on the CPU."""
    sc = pour_scene(precision=precision, count=41)
    for arch in ("vulkan", "cpu"):
        sim = td.Simulation(sc, arch=arch)
        for name in sim.fields.names:
            before = sim.fields.to_numpy()
            dtype, shape = sim.fields.layout[name]
            sim.fields.write({name: np.full(shape, 7 if dtype == np.int32 else 0.123456789)})
            after = sim.fields.to_numpy()
            assert [k for k in after if k != name and not np.array_equal(before[k], after[k])] == [], name
            sim.fields.write({name: before[name]})


def test_checkpoint_moves_between_kernel_paths(tmp_path):
    """A checkpoint of the serial path continues on the team and parallel paths and back, bit-identically."""
    a = seeded("spheres", "serial")
    a.step(3000)
    a.save(tmp_path / "a.npz")
    b = td.Simulation.load(tmp_path / "a.npz", kernel_path="team")
    c0, c1 = a.contacts(), b.contacts()
    assert sorted(zip(c0["i"], c0["j"])) == sorted(zip(c1["i"], c1["j"]))
    b.save(tmp_path / "b.npz")
    c = td.Simulation.load(tmp_path / "b.npz", kernel_path="parallel")
    c.save(tmp_path / "c.npz")
    d = td.Simulation.load(tmp_path / "c.npz", kernel_path="serial")
    for sim in (a, b, c, d):
        sim.step(2000)
    for sim in (b, c, d):
        assert np.array_equal(a.state()["x"], sim.state()["x"])


@pytest.mark.parametrize("path", ["serial", "team", "parallel"])
def test_overflowing_neighbour_slots_regrow_and_redo(path):
    """Start with 2 slots per particle: the first chunk overflows, is redone with more room, and
    gives exactly what a run with room from the start gives, on each kernel path."""
    sc = pour_scene(count=40)
    small = td.Simulation(sc, slots=2, kernel_path=path)
    small.step(3000)
    assert small.path == path
    assert small.regrows >= 1 and small.config.slots > 2
    assert np.array_equal(small.state()["x"], roomy_pour_after_3000_steps())


_ROOMY = {}


def roomy_pour_after_3000_steps():
    """The positions of the f32 pour of 40 run 3000 steps with 16 slots from the start (serial),
    the same for each path's case: run once (per Taichi runtime, with the threads of the case)."""
    from taichidem.simulation import init_taichi

    def make():
        big = td.Simulation(pour_scene(count=40), slots=16, kernel_path="serial")
        big.step(3000)
        return big.state()["x"]

    init_taichi("cpu", "f32")
    return once_per_runtime(_ROOMY, "x", make)


def test_slow_particle_far_from_the_origin_moves_in_f32():
    """At x = 3 m one f32 ulp is 2.4e-7 m: a step of 0.05 m/s x 2e-6 s (1e-7 m) would round to
    nothing. Positions are float64 in both precisions, so the drift is v t."""
    sc = scene([{"x": 3.0, "y": 0.0, "vx": 0.05}], precision="f32", dt=2e-6, domain=((-4, -1), (4, 1)))
    sim = td.Simulation(sc)
    sim.step(10000)
    assert sim.state()["x"][0, 0] - 3.0 == pytest.approx(0.05 * 0.02, rel=1e-6)
