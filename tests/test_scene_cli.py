"""Scenes: validation, one-line errors naming file, key and fix; the CLI's check and run."""
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import tiny_scene_text

import taichidem as td
from taichidem import builder
from taichidem.cli import main

ROOT = Path(__file__).resolve().parents[1]
GOOD = tiny_scene_text()  # one sphere above the floor, 0.002 s


def write(tmp_path, text, name="tiny.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("case", ["case1_spheres", "case2_clusters"])
def test_paper_scenes_validate_with_table_4_1(case):
    sc = td.load_scene(ROOT / "scenes" / f"{case}.toml")
    assert sc.name == case
    assert sc.simulation.dt == 2e-6 and sc.contact.friction == 0.05  # Table 4.1
    m = sc.materials[0]
    assert (m.young_modulus, m.poisson_ratio) == (4.0e6, 0.28)
    b = builder.build(sc)
    assert 1000 <= b.n <= 3000
    assert b.radius.min() == b.radius.max() == 0.002
    assert b.mass[0] == pytest.approx(0.064e-3, rel=1e-3)  # 0.064 g
    assert (len(b.bonds) > 0) == (case == "case2_clusters")


def test_scene_is_frozen_and_dict_equals_toml(tmp_path):
    import tomllib

    sc = td.load_scene(write(tmp_path, GOOD))
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.simulation.dt = 1.0
    again = td.Scene.from_dict(tomllib.loads(GOOD), source=sc.source)
    assert again == sc


BAD = [
    ("dt = 1e-5", "dt = 1e-5", "dt = 1e-5\ntypo_key = 3", "[simulation].typo_key", "unknown key"),
    ("young_modulus = 4.0e6", "young_modulus = 4.0e6", "young_modulus = -4.0e6", "materials[0].young_modulus", "> 0"),
    ("density = 1909.9", "density = 1909.9", "density = 0.0", "materials[0].density", "> 0"),
    ("radius = 0.002", "radius = 0.002", "radius = -0.002", "particles[0].radius", "> 0"),
    ("radius = 0.002", "radius = 0.002", 'radius = "big"', "particles[0].radius", "a number"),
    ('material = "soil"', 'material = "soil"', 'material = "rock"', "particles[0].material", "unknown material"),
    ("y = 0.01", "y = 0.01", "y = 5.0", "particles[0]", "outside the domain"),
    ("dt = 1e-5", "dt = 1e-5", "dt = 1e-2", "[simulation].dt", "above the critical estimate"),
    ("[domain]", "[domain]", "[domian]\n[domain]", "domian", "unknown section"),
    ('normal = [0.0, 1.0]', 'normal = [0.0, 1.0]', 'normal = [0.0]', "walls[0].normal", "a list of 2"),
]


@pytest.mark.parametrize("anchor, old, new, key, words", BAD, ids=[b[3] for b in BAD])
def test_bad_input_gives_one_line_error_and_exit_2(tmp_path, capsys, anchor, old, new, key, words):
    assert anchor in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "summary.json").write_text("{\"kept\": true}")
    code = main(["run", str(path), "--out", str(out_dir), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and key in err and words in err and "fix:" in err
    assert json.loads((out_dir / "summary.json").read_text()) == {"kept": True}  # nothing overwritten
    assert sorted(p.name for p in out_dir.iterdir()) == ["summary.json"]


@pytest.mark.parametrize("value", ["0", "two", "-1"])
def test_bad_thread_count_gives_one_line_error_and_exit_2(tmp_path, capsys, monkeypatch, value):
    monkeypatch.setenv("TAICHIDEM_THREADS", value)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "summary.json").write_text("{\"kept\": true}")
    code = main(["run", str(write(tmp_path, GOOD)), "--out", str(out_dir), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert "TAICHIDEM_THREADS" in err and repr(value) in err and "fix:" in err
    assert sorted(p.name for p in out_dir.iterdir()) == ["summary.json"]


def test_dt_above_the_estimate_runs_with_force(tmp_path, capsys):
    path = write(tmp_path, GOOD.replace("dt = 1e-5", "dt = 3e-4").replace("duration = 0.002", "duration = 0.0006"))
    assert main(["check", str(path)]) == 2
    assert main(["check", str(path), "--force"]) == 0


def test_check_prints_the_time_step_estimates(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "particles  1" in out and "Rayleigh" in out and "oscillator" in out
    sc = td.load_scene(path)
    dt_r = builder.rayleigh_dt(sc, builder.build(sc))
    assert f"{1e-5 / dt_r:.4f} of Rayleigh" in out
    assert "200 steps" in out  # 0.002 s / 1e-5 s


def test_run_writes_outputs_and_set_overrides(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    out_dir = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out_dir), "--quiet", "--set", "simulation.duration=0.003",
                 "--precision", "f64"]) == 0
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["steps"] == 300 and summary["precision"] == "f64"
    assert (out_dir / "history.csv").read_text().startswith("time_s,phase,kinetic_energy_J")
    sim = td.Simulation.load(out_dir / "final.npz")
    assert sim.time == pytest.approx(0.003) and sim.precision == "f64"
    sim.step(10)  # continues


def test_bad_set_and_bad_toml_are_one_line_errors(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    assert main(["check", str(path), "--set", "nodot=3"]) == 2
    assert main(["check", str(path), "--set", "contact.normal=\"quadratic\""]) == 2
    assert "[contact].normal" in capsys.readouterr().err
    assert main(["check", str(write(tmp_path, "x = [", "broken.toml"))]) == 2
    assert main(["check", str(tmp_path / "missing.toml")]) == 2
    assert main(["frobnicate"]) == 2


def test_console_script_error_has_no_traceback(tmp_path):
    path = write(tmp_path, GOOD.replace("density = 1909.9", "density = -1.0"))
    r = subprocess.run([sys.executable, "-m", "taichidem", "check", str(path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "materials[0].density" in r.stderr


def test_api_run_writes_outputs_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sim = td.Simulation(td.load_scene(write(tmp_path, GOOD)))
    summary = sim.run()
    written = json.loads((tmp_path / "outputs" / "tiny" / "summary.json").read_text())
    assert written["steps"] == summary["steps"] == 200
    assert (tmp_path / "outputs" / "tiny" / "final.npz").exists()


def test_more_bad_input_is_one_line(tmp_path, capsys):
    neg_seed = write(tmp_path, GOOD.replace("dt = 1e-5", "dt = 1e-5\nseed = -1"), "seed.toml")
    assert main(["check", str(neg_seed)]) == 2
    gen = GOOD.split("[[particles]]")[0] + """
[[generators]]
count = 4
radius = 0.002
material = "soil"
region = [[0.0, 0.0], [0.04, 0.04]]
jitter = 5.0
"""
    assert main(["check", str(write(tmp_path, gen, "jitter.toml"))]) == 2
    good = write(tmp_path, GOOD)
    assert main(["check", str(good), "--set", "simulation.dt.x=1"]) == 2
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    assert main(["run", str(good), "--out", str(blocker / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("taichidem: error:") for line in err)
    assert "seed" in err[0] and "jitter" in err[1] and "is a value" in err[2] and "--out" in err[3]
