"""`taichidem study accuracy --quick` as a smoke test: the orders of the errors it finds."""
import csv

import numpy as np
import pytest

from taichidem import study
from taichidem.cli import main


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The CLI's quick study, through the sweep runner (a Dask LocalCluster, a process per job): its
    output folder."""
    out = tmp_path_factory.mktemp("study")
    assert main(["study", "accuracy", "--quick", "--out", str(out)]) == 0
    for name in ("accuracy.csv", "accuracy.md", "accuracy.png"):
        assert (out / name).stat().st_size > 0
    return out


@pytest.fixture(scope="module")
def rows(quick):
    with open(quick / "accuracy.csv", newline="") as fh:
        return [{k: (v if k in ("normal", "integrator", "precision") else float(v)) for k, v in r.items()}
                for r in csv.DictReader(fh)]


@pytest.fixture
def in_process(monkeypatch):
    """study.sweep's jobs called one after another in this process, their arguments and results
    through JSON as the runner passes them: the same rows without a cluster and a Python process
    (and a Taichi start) per job. The runner itself is run by `quick` above and tests/test_sweep.py."""
    import importlib
    import json

    from taichidem import runner

    def run_jobs(jobs, on_done, *args, **kwargs):
        for job in jobs:
            module, name = job["func"].split(":")
            result = getattr(importlib.import_module(module), name)(**json.loads(json.dumps(job["kwargs"])))
            on_done(job, {"status": "ok", "result": json.loads(json.dumps(result))})

    monkeypatch.setattr(runner, "run_jobs", run_jobs)


def pick(rows, **kw):
    return sorted((r for r in rows if all(r[k] == v for k, v in kw.items())), key=lambda r: r["dt_fraction"])


def test_f64_at_the_smallest_dt_matches_theory(rows):
    r = pick(rows, normal="hertz", precision="f64")[0]
    for k in ("impact_overlap_error", "impact_force_error", "impact_time_error", "impact_rebound_error",
              "column_overlap_error"):
        assert r[k] < 1e-3, k


def test_error_falls_as_dt_falls(rows):
    for normal in ("paper", "hertz"):
        errs = [r["impact_force_error"] for r in pick(rows, normal=normal, precision="f64")]
        assert errs == sorted(errs) and errs[0] < errs[-1] / 10  # smallest dt first


def test_the_paper_secant_scheme_is_hertz_with_two_thirds_the_modulus(rows):
    # peak force against Hertz at the smallest dt: (2/3)^(2/5) - 1 = -0.150
    r = pick(rows, normal="paper", precision="f64")[0]
    assert r["impact_force_vs_hertz"] == pytest.approx((2 / 3) ** 0.4 - 1, abs=2e-3)
    assert abs(pick(rows, normal="hertz", precision="f64")[0]["impact_force_vs_hertz"]) < 1e-3


def test_collapse_errors_against_an_independent_finest_f64_run(quick, rows):
    # the sweep's collapse errors, recomputed from runs made here: the finest-dt f64 run of a law
    # (the reference) and its coarsest; a sweep that took another reference (the f32 run, the
    # coarsest dt, another law's) or another formula gives other numbers (the collapse is chaotic:
    # their errors are not small). Both runs start from the sweep's own settled state (study.settle,
    # saved by its settle job), as its groups do: settling again here would give the same state.
    from taichidem.simulation import init_taichi

    plan = study.QUICK
    init_taichi("cpu", "f64")
    with np.load(quick / "jobs" / "settled_hertz.npz") as z:
        settled = dict(z)
    coll = study._Collapse(study._collapse_scene("hertz", "euler", "f64", plan["count"]), settled, plan["duration"])
    fine, coarse = (coll.run(f * coll.crit) for f in (min(plan["fractions"]), max(plan["fractions"])))
    row = pick(rows, normal="hertz", precision="f64")[-1]  # the coarsest dt
    assert row["dt_fraction"] == max(plan["fractions"])
    height = abs(coarse["height"] - fine["height"]) / fine["height"]
    runout = abs(coarse["runout"] - fine["runout"]) / max(abs(fine["runout"]), study.R)
    position = float(np.sqrt(np.mean(np.sum((coarse["x"] - fine["x"]) ** 2, axis=1)))) / study.R
    assert position > 1e-3  # the premise: the two runs differ, so the check can tell references apart
    assert row["collapse_height_error"] == pytest.approx(height, rel=1e-9, abs=1e-15)
    assert row["collapse_runout_error"] == pytest.approx(runout, rel=1e-9, abs=1e-15)
    assert row["collapse_position_error_R"] == pytest.approx(position, rel=1e-9)


def test_pareto_front():
    assert study.pareto([(1, 5), (2, 1), (3, 3), (0.5, 10)]) == [0, 1, 3]


def test_a_scene_gives_its_material_and_size(in_process):
    # ten times stiffer, half the size: the geometry follows the radius, theory still matches
    from taichidem.scene import Scene

    sc = Scene.from_dict({"materials": [{"name": "rock", "density": 2600.0, "young_modulus": 4.0e7,
                                         "poisson_ratio": 0.25}],
                          "contact": {"friction": 0.3},
                          "generators": [{"count": 10, "radius": 0.001, "material": "rock",
                                          "region": [[0.0, 0.0], [0.05, 0.05]]}]})
    spec = study.specimen(sc)
    assert spec.radius == 0.001 and spec.soil["young_modulus"] == 4.0e7 and spec.friction == 0.3
    # fine dt 0.053 x critical: its errors (about 5e-6) are far inside 1e-3 already, and its impact
    # and column take a sixth of the steps of 0.008's (the impact steps one launch at a time)
    plan = {"fractions": (0.053, 0.25), "precisions": ("f64",), "integrators": ("euler",), "normals": ("hertz",),
            "count": 12, "duration": 0.01}
    rows = study.sweep(plan, progress=lambda line: None, scene=sc)
    fine, coarse = rows
    assert fine["impact_force_error"] < 1e-3 and fine["column_overlap_error"] < 1e-3
    assert fine["impact_force_error"] < coarse["impact_force_error"]
    assert study.PAPER.radius == study.R == 0.002  # the paper's specimen untouched: nothing was swapped


def test_a_scene_of_clumps_with_rolling_resistance_is_studied_as_such(in_process):
    """The collapse carries the scene's grains and rolling resistance (its critical dt knows them:
    a clump's mass, the rolling spring), and the finer dt still comes closer to the reference."""
    from taichidem.scene import Scene

    sc = Scene.from_dict({"materials": [{"name": "soil", "density": 1909.9, "young_modulus": 4.0e6,
                                         "poisson_ratio": 0.28}],
                          "contact": {"friction": 0.5, "rolling_friction": 0.2},
                          "generators": [{"kind": "clumps", "count": 4, "radius": 0.002, "material": "soil",
                                          "shapes": ["el", "triangle"], "region": [[0.0, 0.0], [0.1, 0.1]]}]})
    spec = study.specimen(sc)
    assert (spec.grains, spec.shapes, spec.rolling_friction) == ("clumps", ("el", "triangle"), 0.2)
    coll = study._collapse_scene("hertz", "euler", "f64", 24, spec)
    assert coll.generators[0].kind == "clumps" and coll.contact.rolling_friction == 0.2
    plan = {"fractions": (0.02, 0.1, 1.0), "precisions": ("f64",), "integrators": ("euler",), "normals": ("hertz",),
            "count": 24, "duration": 0.02}
    rows = study.sweep(plan, progress=lambda line: None, scene=sc)
    assert rows[0]["collapse_position_error_R"] == 0  # the reference itself
    assert rows[1]["collapse_position_error_R"] < rows[2]["collapse_position_error_R"]
