"""Guards on every run: checkpoints and --resume (bit-identical), Ctrl-C, determinism, fuzzed
scene input."""
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import SOIL, longer_guarded
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import taichidem as td
from taichidem.cli import main

ROOT = Path(__file__).resolve().parents[1]

SCENE = (ROOT / "tests" / "scenes" / "guarded.toml").read_text()  # the guarded run, as a user writes it


def _fields(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files if k.startswith("field_")}


def _same_run(a: Path, b: Path):
    fa, fb = _fields(a / "final.npz"), _fields(b / "final.npz")
    assert fa.keys() == fb.keys()
    for k in fa:
        assert np.array_equal(fa[k], fb[k]), k
    assert (a / "history.csv").read_text() == (b / "history.csv").read_text()


@contextlib.contextmanager
def crash_after_checkpoint(n: int):
    """Within the block, a run raises RuntimeError("simulated crash") right after writing its
    n-th checkpoint (as a crash would, with that checkpoint on disk)."""
    from taichidem import protocol

    real = protocol._Run.checkpoint
    calls = {"n": 0}

    def checkpoint_then_crash(self):
        real(self)
        calls["n"] += 1
        if calls["n"] == n:
            raise RuntimeError("simulated crash")

    protocol._Run.checkpoint = checkpoint_then_crash
    try:
        yield
    finally:
        protocol._Run.checkpoint = real


@pytest.fixture
def scene_file(tmp_path):
    p = tmp_path / "guarded.toml"
    p.write_text(SCENE)
    return p


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The guarded run, uninterrupted (in this process): the output folder."""
    tmp = tmp_path_factory.mktemp("guarded")
    (tmp / "guarded.toml").write_text(SCENE)
    assert main(["run", str(tmp / "guarded.toml"), "--quiet", "--out", str(tmp / "whole")]) == 0
    return tmp / "whole"


def test_same_scene_twice_gives_identical_final_states(whole, scene_file, tmp_path):
    assert main(["run", str(scene_file), "--quiet", "--out", str(tmp_path / "again")]) == 0
    _same_run(whole, tmp_path / "again")


def test_resume_from_a_checkpoint_is_bit_identical(whole, scene_file, tmp_path):
    # the same run, checkpointing every 0.1 s of simulated time and cut off after the third
    with crash_after_checkpoint(3), pytest.raises(RuntimeError, match="simulated crash"):
        main(["run", str(scene_file), "--quiet", "--out", str(tmp_path / "cut"),
              "--set", "output.checkpoint_every_s=0.1"])
    assert not (tmp_path / "cut" / "final.npz").exists()
    saved = td.Simulation.load(tmp_path / "cut" / "checkpoint.npz")
    assert 0.25 < saved.time < 0.35  # mid-run (the fill ends at rest, before 0.3 s)
    assert main(["run", "--resume", str(tmp_path / "cut"), "--quiet"]) == 0
    assert json.loads((tmp_path / "cut" / "summary.json").read_text())["resumed"] is True
    _same_run(whole, tmp_path / "cut")


def test_ctrl_c_writes_a_checkpoint_and_resume_finishes_identically(scene_file, tmp_path, longer_guarded_whole):
    scene_file.write_text(longer_guarded(scene_file.read_text()))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = [sys.executable, "-m", "taichidem", "run", "--quiet"]
    p = subprocess.Popen(run + [str(scene_file), "--out", str(tmp_path / "cut")], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for _ in range(3000):  # interrupt during the collapse, as soon as the initial state is written
        if (tmp_path / "cut" / "initial.npz").exists() or p.poll() is not None:
            break
        time.sleep(0.02)
    # frozen while the signal arrives, so that it lands in the collapse however fast or busy the
    # cores are (as tests/test_hostile_io.py does for SIGTERM and SIGHUP: a fixed sleep after the
    # initial state raced the collapse's end, about a second of work, and lost: exit -2)
    p.send_signal(signal.SIGSTOP)
    p.send_signal(signal.SIGINT)
    p.send_signal(signal.SIGCONT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "resume with: taichidem run --resume" in err and "Traceback" not in err
    assert (tmp_path / "cut" / "checkpoint.npz").exists() and not (tmp_path / "cut" / "final.npz").exists()
    r = subprocess.run(run + ["--resume", str(tmp_path / "cut")], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    _same_run(longer_guarded_whole, tmp_path / "cut")


def test_resume_errors_are_one_line(tmp_path, capsys):
    assert main(["run", "--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "checkpoint.npz" in err[0] and "does not exist" in err[0]
    assert main(["run"]) == 2
    assert "SCENE" in capsys.readouterr().err


def test_blowup_keeps_the_last_checkpoint(tmp_path, scene_file):
    # a checkpoint written first, then a dt far too large: the checkpoint stays as it was
    from taichidem import builder

    sc = td.load_scene(scene_file)
    crit = builder.critical_dt(sc, builder.build(sc))
    out = tmp_path / "o"
    rc = main(["run", str(scene_file), "--quiet", "--out", str(out), "--force",
               "--set", "output.checkpoint_every_s=0.05",
               "--set", f"phases.1.dt={20 * crit}", "--set", 'contact.normal="hertz"'])
    assert rc == 1
    ck = td.Simulation.load(out / "checkpoint.npz")
    good = td.Simulation.load(out / "last_good.npz")
    assert ck.time < good.time and np.isfinite(good.state()["x"]).all()
    assert "protocol" in ck.loaded_extra and "protocol" not in good.loaded_extra  # only the checkpoint resumes


# ------------------------------------------------------------------ fuzzed scene input

VALID = {
    "simulation": {"dt": 1e-5, "duration": 0.001},
    "domain": {"min": [-0.05, -0.05], "max": [0.05, 0.05]},
    "materials": [dict(SOIL)],
    "walls": [{"name": "floor", "point": [0.0, -0.04], "normal": [0.0, 1.0]}],
    "particles": [{"x": 0.0, "y": 0.0, "radius": 0.002, "material": "soil"}],
    "generators": [{"count": 3, "radius": 0.002, "material": "soil", "region": [[-0.02, -0.02], [0.02, 0.02]]}],
    "phases": [{"name": "a", "duration": 0.001}],
    "output": {"fps": 50.0},
}

junk = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                 st.lists(st.floats(-1e3, 1e3), max_size=3),
                 st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


def _paths(d, prefix=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


PATHS = list(_paths(VALID))


@st.composite
def malformed(draw):
    import copy

    d = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        node = d
        try:
            for p in path[:-1]:
                node = node[p]
            action = draw(st.sampled_from(["replace", "delete", "add"]))
            if action == "replace":
                node[path[-1]] = draw(junk)
            elif action == "delete" and isinstance(node, dict):
                del node[path[-1]]
            elif isinstance(node, dict):
                node[draw(st.text(min_size=1, max_size=6))] = draw(junk)
        except (KeyError, IndexError, TypeError):
            pass
    return d


def _to_toml(d) -> str:
    import tomli_w

    return tomli_w.dumps(d)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(d=malformed())
def test_fuzzed_scenes_give_a_clean_error_or_pass(d, tmp_path, capsys):
    path = tmp_path / "fuzz.toml"
    try:
        text = _to_toml(d)
    except (TypeError, ValueError):
        return  # not expressible in TOML (None, NaN keys...): a dict scene instead
    path.write_text(text)
    rc = main(["check", str(path)])
    out = capsys.readouterr()
    assert rc in (0, 2)
    if rc == 2:
        lines = out.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("taichidem: error:")


@settings(max_examples=150, deadline=None)
@given(d=malformed())
def test_fuzzed_dict_scenes_raise_only_scene_errors(d):
    try:
        sc = td.Scene.from_dict(d)
        td.builder.build(sc)
    except td.SceneError as e:
        assert "\n" not in str(e)


def test_resume_with_rendering_gives_the_same_movie(scene_file, tmp_path, vulkan):
    from taichidem.media import read_movie

    args = ["--quiet", "--render", "--set", "output.width_px=160", "--set", "output.fps=20"]
    assert main(["run", str(scene_file), "--out", str(tmp_path / "whole")] + args) == 0
    with crash_after_checkpoint(4), pytest.raises(RuntimeError, match="simulated crash"):
        main(["run", str(scene_file), "--out", str(tmp_path / "cut"), "--set", "output.checkpoint_every_s=0.1"]
             + args)
    assert td.Simulation.load(tmp_path / "cut" / "checkpoint.npz").time > 0.35  # cut during the collapse
    assert main(["run", "--resume", str(tmp_path / "cut"), "--quiet"]) == 0
    _same_run(tmp_path / "whole", tmp_path / "cut")
    a, b = (read_movie(tmp_path / d / "collapse.mp4") for d in ("whole", "cut"))
    assert len(a) == len(b) > 4
    frames = sorted(p.name for p in (tmp_path / "whole" / "frames").glob("collapse_*.png"))
    assert frames == sorted(p.name for p in (tmp_path / "cut" / "frames").glob("collapse_*.png"))
    for name in frames:  # the same pictures, colours included
        assert (tmp_path / "whole" / "frames" / name).read_bytes() == (tmp_path / "cut" / "frames" / name).read_bytes()
