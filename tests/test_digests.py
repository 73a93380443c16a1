"""The restructuring guard: digests (sha256) of the state after 1000 steps over a matrix of
shape x friction x rotation x integrator x radii x precision x kernel path x normal law (the
exact Hertz law, and the paper's incremental law, whose elastic force is carried history), recorded in
tests/data/digests.npz. A change that keeps the physics keeps every digest; a change that alters
the physics on purpose re-records them (TAICHIDEM_UPDATE_DIGESTS=1) in a commit that says why.

The three kernel paths must give the same digests, and do. The default run takes a strength-2
covering subset of the 384 cells (every combination of any two factors appears), 9 cells, about
a minute; TAICHIDEM_DIGESTS=3 a strength-3 one (any three factors, 20 cells), TAICHIDEM_DIGESTS=all
all 384. Bitwise equality is asserted on the kind of machine
the digests were recorded on (CPU architecture and vector extensions, Taichi version: the
compiled code differs with them); elsewhere the states are compared to rounding-level
tolerances instead."""
import hashlib
import itertools
import os
import platform
from pathlib import Path

import numpy as np
import pytest
import taichi as ti

import taichidem as td
from taichidem.scene import load_scene

HERE = Path(__file__).parent
DATA = HERE / "data" / "digests.npz"
FACTORS = {"shape": ("spheres", "clusters"), "friction": (True, False), "rotation": (True, False),
           "integrator": ("euler", "verlet"), "radii": ("uniform", "mixed"), "precision": ("f32", "f64"),
           "path": ("serial", "team", "parallel"), "normal": ("hertz", "paper")}
STEPS = 1000


def cells():
    return [dict(zip(FACTORS, combo)) for combo in itertools.product(*FACTORS.values())]


def covering(all_cells, strength=3):
    """A greedy covering subset: every value combination of any `strength` factors appears in some
    chosen cell (deterministic: ties go to the earliest cell)."""
    names = list(FACTORS)
    groups = list(itertools.combinations(names, strength))
    todo = {(g, tuple(c[k] for k in g)) for c in all_cells for g in groups}
    chosen = []
    while todo:
        best = max(range(len(all_cells)), key=lambda k: (sum((g, tuple(all_cells[k][n] for n in g)) in todo
                                                            for g in groups), -k))
        chosen.append(best)
        todo -= {(g, tuple(all_cells[best][n] for n in g)) for g in groups}
    return sorted(chosen)


def key(cell) -> str:
    return "-".join(str(cell[k]) for k in FACTORS)


def make_scene(cell):
    raw = load_scene(HERE / "scenes" / "digest_box.toml").raw
    raw["simulation"].update(precision=cell["precision"], integrator=cell["integrator"])
    raw["contact"].update(friction=0.3 if cell["friction"] else 0.0, normal=cell["normal"])
    raw["effects"]["rotation"] = cell["rotation"]
    gen = raw["generators"][0]
    if cell["shape"] == "clusters":
        gen.update(kind="clusters", count=6, shapes=["triangle", "el"])
    if cell["radii"] == "mixed":
        raw["generators"].append({**gen, "kind": "spheres", "count": 6, "radius": 0.003,
                                  "region": [[0.0, 0.045], [0.03, 0.07]]})
        raw["generators"][-1].pop("shapes", None)
    return td.Scene.from_dict(raw)


def final_state(cell) -> dict:
    sim = td.Simulation(make_scene(cell), kernel_path=cell["path"])
    sim.step(STEPS)
    s, c = sim.state(), sim.contacts()
    order = np.lexsort((c["j"], c["i"]))
    return {"x": s["x"], "v": s["v"], "omega": s["omega"], "phi": s["phi"],
            "pairs": np.stack([c["i"], c["j"]], axis=1)[order],
            "forces": np.stack([c["normal_force"], c["shear_force"]], axis=1)[order]}


def digest(state: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(np.ascontiguousarray(state[k]).tobytes())
    return h.hexdigest()


def machine() -> str:
    """What the compiled code depends on: architecture, vector extensions, Taichi's version."""
    flags = set()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    ext = ",".join(f for f in ("sse4_2", "avx", "avx2", "fma", "avx512f") if f in flags)
    return f"{platform.machine()} [{ext}] taichi {'.'.join(map(str, ti.__version__))}"


def recorded():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


ALL = cells()
_WHICH = os.environ.get("TAICHIDEM_DIGESTS", "2")
CHOSEN = range(len(ALL)) if _WHICH == "all" else covering(ALL, 3 if _WHICH == "3" else 2)


@pytest.mark.parametrize("strength, most", [(2, 10), (3, 24)])
def test_the_covering_subsets_cover_every_combination(strength, most):
    chosen = [ALL[k] for k in covering(ALL, strength)]
    for group in itertools.combinations(FACTORS, strength):
        seen = {tuple(c[k] for k in group) for c in chosen}
        assert len(seen) == np.prod([len(FACTORS[k]) for k in group]), group
    assert len(chosen) <= most


def test_the_three_kernel_paths_give_the_same_digests():
    # what every path must give bit for bit (engine.paths): the recorded digests of each cell agree
    # across serial, team and parallel, so a path that drifts cannot be recorded unnoticed
    ref = recorded()
    for cell in ALL:
        if cell["path"] == "serial":
            digests = {str(ref[f"{key({**cell, 'path': p})}/digest"]) for p in FACTORS["path"]}
            assert len(digests) == 1, key(cell)


@pytest.mark.skipif(os.environ.get("TAICHIDEM_UPDATE_DIGESTS") != "1", reason="records the digests")
def test_record_the_digests():
    out = {"machine": np.array(machine())}
    for cell in ALL:
        st = final_state(cell)
        out[f"{key(cell)}/digest"] = np.array(digest(st))
        for k, a in st.items():
            out[f"{key(cell)}/{k}"] = a
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **out)


@pytest.mark.skipif(os.environ.get("TAICHIDEM_UPDATE_DIGESTS") == "1", reason="recording")
@pytest.mark.parametrize("k", CHOSEN, ids=lambda k: key(ALL[k]))
def test_the_state_after_1000_steps_keeps_its_digest(k):
    cell, ref = ALL[k], recorded()
    st = final_state(cell)
    if machine() == str(ref["machine"]):
        assert digest(st) == str(ref[f"{key(cell)}/digest"])
        return
    # another kind of machine: the same contacts, and states equal to rounding (1000 steps grow
    # the rounding differences of another instruction set)
    tol = {"f32": 1e-3, "f64": 1e-8}[cell["precision"]]
    assert np.array_equal(st["pairs"], ref[f"{key(cell)}/pairs"])
    for name in ("x", "v", "omega", "phi", "forces"):
        r = ref[f"{key(cell)}/{name}"]
        np.testing.assert_allclose(st[name], r, rtol=tol, atol=tol * np.abs(r).max(), err_msg=name)
