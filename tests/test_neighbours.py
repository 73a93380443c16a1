"""The neighbour search with unequal radii (engine/neighbours.py, builder.grid): one grid of cells
2 R_max + skin, or two (fine cells for the grains up to R_cut, coarse ones for the few larger)
when a few grains are much larger. Either way the lists hold exactly the pairs within
R_i + R_j + skin, the kernel paths agree bit for bit, and a scene's results depend on which grid
found its pairs only through the order of the sums."""
import math

import numpy as np
import pytest
from conftest import SOIL
from test_digests import ALL, make_scene

import taichidem as td
from taichidem import builder
from taichidem.scene import SceneError

R = 0.001
N = 300
STEPS = 300
RATIOS = (1, 2, 5, 20)


def packing(case: str):
    """(centres, radii, velocities) of N grains at random, overlapping at will. "spread": four
    patches side by side, radii uniform in [R, ratio R] for each of RATIOS (one grid: the large
    grains are many). "boulder": a boulder of 100 R (particle 150, so that it both owns pairs and
    is listed by lower indices), two grains of 20 R and two of 5 R (together under
    builder.LARGE_FRACTION: two grids) among grains of radii uniform in [R, 1.5 R], 15 % of them
    in a ring just outside the boulder, the rest in a disk beside it."""
    rng = np.random.default_rng(sum(map(ord, case)))
    if case == "spread":
        k = N // len(RATIOS)
        radii = np.concatenate([rng.uniform(R, r * R, k) for r in RATIOS])
        side = [math.sqrt(np.sum(math.pi * radii[p * k:(p + 1) * k] ** 2) / 0.8)
                for p in range(len(RATIOS))]
        x = np.concatenate([rng.uniform(0, s, (k, 2)) + (sum(side[:p]), 0.0) for p, s in enumerate(side)])
    else:
        radii = rng.uniform(R, 1.5 * R, N)
        radii[150], radii[[10, 290]], radii[[20, 280]] = 100 * R, 20 * R, 5 * R
        ang = rng.uniform(0, 2 * math.pi, N)
        dist = np.where(rng.random(N) < 0.15, rng.uniform(99 * R, 104 * R, N), rng.uniform(0, 40 * R, N))
        x = dist[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1) + (150 * R, 0.0)
        x[150] = (0.0, 0.0)
        x[[10, 290, 20, 280]] = [(150 * R, 60 * R), (150 * R, -60 * R), (112 * R, 35 * R), (190 * R, 0.0)]
    v = rng.normal(0.0, 0.5, (N, 2))
    return x + 0.5, radii, v


def scene(case: str) -> td.Scene:
    x, radii, v = packing(case)
    return td.Scene.from_dict({
        "name": f"nb_{case}",
        "simulation": {"dt": "auto", "precision": "f64", "gravity": [0.0, -9.81]},
        # the paper's incremental law: the random initial overlaps carry no force
        "contact": {"normal": "paper", "friction": 0.3, "max_overlap": 1e9},
        "domain": {"min": (x.min(axis=0) - radii.max()).tolist(), "max": (x.max(axis=0) + radii.max()).tolist()},
        "materials": [SOIL],
        "walls": [{"name": "floor", "point": [0.0, float(np.median(x[:, 1]))], "normal": [0.0, 1.0]},
                  {"name": "left", "point": [float(np.median(x[:, 0])), 0.0], "normal": [1.0, 0.0]}],
        "particles": [{"x": float(p[0]), "y": float(p[1]), "vx": float(u[0]), "vy": float(u[1]),
                       "radius": float(r), "material": "soil"} for p, r, u in zip(x, radii, v)]})


def listed(sim) -> set:
    """The (i, j) of every listed pair and wall (j = -1 - wall)."""
    f = sim.fields.read(["nb_count", "nb_j"])
    rows, cols = np.nonzero(np.arange(sim.config.slots)[None, :] < f["nb_count"][:, None])
    return set(zip(rows.tolist(), f["nb_j"][rows, cols].tolist()))


def brute_force(sim) -> set:
    """What the lists must hold, O(N^2), at the positions they were built from (x_ref): every i < j
    within R_i + R_j + skin and every wall within R_i + skin (the kernels' arithmetic, in f64)."""
    x, R_, skin = sim.fields.read(["x_ref"])["x_ref"], sim.bodies.radius, sim.config.skin
    d = x[None, :, :] - x[:, None, :]
    reach = R_[:, None] + R_[None, :] + skin
    i, j = np.nonzero((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] < reach * reach)
                      & (np.arange(len(R_))[:, None] < np.arange(len(R_))[None, :]))
    pairs = set(zip(i.tolist(), j.tolist()))
    for w in range(len(sim.bodies.wall_names)):
        near = (x - sim.bodies.wall_point[w]) @ sim.bodies.wall_normal[w] < R_ + skin
        pairs |= {(int(k), -1 - w) for k in np.flatnonzero(near)}
    return pairs


_RUNS = {}
# the spread's 20 R grains list dozens: rows rebuilt in place (past UNROLLED_SLOTS); the boulder's
# row and incoming list fit 24 slots: rows copied (two grids on either kind of row rebuild)
SLOTS = {"spread": 64, "boulder": 24}


def run(case: str, path: str) -> dict:
    """The lists of the first build, then STEPS steps: the lists and pairs of the last build, the
    state; once per case and path. The boulder scene's grains near the domain's right edge are
    moved beyond it first (the grids clamp them to their edge cells)."""
    if (case, path) not in _RUNS:
        sim = td.Simulation(scene(case), kernel_path=path, slots=SLOTS[case])
        if case == "boulder":
            x = sim.state()["x"]
            beyond = x[:, 0] > sim.scene.domain.max[0] - 0.13
            x[beyond, 0] += 0.15
            sim.fields.write({"x": x, "x_ref": x})
        sim.step(1)
        out = {"sim": sim, "first": (listed(sim), brute_force(sim)), "nbytes": sim.fields.nbytes}
        builds = int(sim.fields.read(["list_builds"])["list_builds"][0])
        sim.step(STEPS)
        out["builds"] = int(sim.fields.read(["list_builds"])["list_builds"][0]) - builds
        out["last"] = (listed(sim), brute_force(sim))
        out["state"] = sim.fields.read(sim.fields.state_names)
        _RUNS[(case, path)] = out
    return _RUNS[(case, path)]


@pytest.mark.parametrize("path", ["serial", "team", "parallel"])
@pytest.mark.parametrize("case", ["spread", "boulder"])
def test_the_lists_hold_exactly_the_pairs_within_reach(case, path):
    r = run(case, path)
    cfg = r["sim"].config
    assert bool(cfg.coarse_shape) == (case == "boulder") and cfg.slots == SLOTS[case]  # what the case is for
    for got, want in (r["first"], r["last"]):
        assert got == want
        assert sum(j >= 0 for _, j in want) > N  # dense: more pairs than grains
        if case == "boulder":  # the boulder in both its row and its partners' rows
            assert sum(j >= 0 for i, j in want if i == 150) >= 3 and sum(j == 150 for _, j in want) >= 3
    assert r["builds"] >= 3  # the lists were rebuilt on the way, history carried


@pytest.mark.parametrize("case", ["spread", "boulder"])
def test_the_three_kernel_paths_agree_bit_for_bit(case):
    ref = run(case, "serial")["state"]
    for path in ("team", "parallel"):
        got = run(case, path)["state"]
        for k in ("x", "v", "omega", "phi", "nb_count", "nb_j", "c_touch", "c_en", "c_es", "list_builds"):
            assert np.array_equal(ref[k], got[k]), (path, k)


def contact_table(sim) -> dict:
    c = sim.contacts()
    order = np.lexsort((c["j"], c["i"]))
    return {k: v[order] for k, v in c.items()}


def test_one_grid_or_two_the_same_contacts_and_history(monkeypatch):
    """From one state of the boulder scene, a rebuild and a step with two grids (the old rows
    copied, 24 slots) and with one (the rows rebuilt in place, 64 slots): the same pairs listed in
    another order, every contact's history and forces the same to the last bit (a pair's law sees
    only the pair), the positions the same to rounding (each grain's forces summed in another order)."""
    two = run("boulder", "serial")["sim"]
    monkeypatch.setattr(builder, "TWO_GRIDS_FROM", math.inf)
    one = td.Simulation(two.scene, slots=64)
    assert not one.config.coarse_shape and two.config.coarse_shape
    one.fields.write(two.fields.read(two.fields.state_names))
    for sim in (one, two):
        sim.fields.write({"rebuild": np.ones(1, dtype=np.int32)})
        sim.step(1)
    a, b = contact_table(one), contact_table(two)
    assert len(a["i"]) > N
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    rows = [{i: tuple(f["nb_j"][i, :f["nb_count"][i]]) for i in range(N)} for f in
            (sim.fields.read(["nb_count", "nb_j"]) for sim in (one, two))]
    assert rows[0] != rows[1] and {i: set(r) for i, r in rows[0].items()} == {i: set(r) for i, r in rows[1].items()}
    sa, sb = one.state(), two.state()
    for k in ("x", "v", "omega"):
        np.testing.assert_allclose(sb[k], sa[k], rtol=1e-12, atol=1e-12 * np.abs(sa[k]).max())


def test_the_digest_scenes_keep_one_grid():
    """tests/test_digests.py's mixed radii (6 grains of 3 mm among 2 mm ones: a spread of 1.5, and
    far more than LARGE_FRACTION at the largest radius) stay on the one grid they were recorded on."""
    for cell in ALL:
        if cell["radii"] == "mixed" and cell["path"] == "serial" and cell["rotation"] and cell["friction"]:
            sc = make_scene(cell)
            g = builder.grid(sc, builder.build(sc).radius)
            assert g.coarse_shape == () and g.r_cut == 0.003


def test_the_grid_cells_count_both_grids_and_stay_under_the_cap(monkeypatch):
    sc = scene("boulder")
    b = builder.build(sc)
    g = builder.grid(sc, b.radius)
    assert g.coarse_shape and g.cells == np.prod(g.shape) + np.prod(g.coarse_shape)
    assert R < g.r_cut <= 1.5 * R and g.cell < 4 * R < 200 * R < g.coarse_cell
    # the estimate from the counts alone is no smaller
    assert builder.grid_cells_at_most(sc, float(b.radius.min()), 100 * R) >= g.cells
    # the fields: the cells of both grids (engine.layout), as field_bytes counts them
    r = run("boulder", "serial")
    cfg = r["sim"].config
    assert r["nbytes"] == builder.field_bytes(cfg.n, cfg.slots, cfg.bond_slots, cfg.n_walls, int(g.cells),
                                              cfg.real, cfg.serial, cfg.friction, cfg.integrator == "verlet")
    # two grids over the cap: one grid, as before
    monkeypatch.setattr(builder, "GRID_MAX_CELLS", int(g.cells) - 1)
    one = builder.grid(sc, b.radius)
    assert one.coarse_shape == () and one.r_cut == 100 * R
    builder.check_grid(sc, b)
    # not even one grid fits: refused, naming the domain
    monkeypatch.setattr(builder, "GRID_MAX_CELLS", int(one.cells) - 1)
    with pytest.raises(SceneError, match=r"\[domain\].*grid cells"):
        builder.check_grid(sc, b)


def test_a_domain_far_too_large_is_refused_with_two_grids():
    raw = scene("boulder").raw
    raw["domain"] = {"min": [-5000.0, -5000.0], "max": [5000.0, 5000.0]}
    sc = td.Scene.from_dict(raw)
    with pytest.raises(SceneError, match="grid cells"):
        builder.check_grid(sc, builder.build(sc))


def test_a_grid_of_millions_of_cells_sorts_alike_on_every_path():
    """The parallel cell sort's blocks over a grid of more than 1.7e6 cells (where b x cells,
    a block's first cell times the block count, passes 2^31: a block's bounds must be formed
    without it): the same lists and state on the three paths."""
    raw = scene("spread").raw
    raw["domain"] = {"min": [-30.0, -30.0], "max": [30.0, 30.0]}
    sc = td.Scene.from_dict(raw)
    assert builder.grid(sc, builder.build(sc).radius).cells > 1.7e6
    states = {}
    for path in ("serial", "team", "parallel"):
        sim = td.Simulation(sc, kernel_path=path, slots=SLOTS["spread"])
        sim.step(50)
        assert listed(sim) == brute_force(sim)
        states[path] = sim.fields.read(["x", "v", "nb_j", "nb_count"])
    for path in ("team", "parallel"):
        for k, ref in states["serial"].items():
            assert np.array_equal(ref, states[path][k]), (path, k)
