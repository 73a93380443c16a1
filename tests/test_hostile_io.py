"""A hostile or careless user cannot lose data, escape the output folder or crash a run: earlier
runs are not overwritten, checkpoints belong to their folder and are validated, SIGTERM and SIGHUP
checkpoint like Ctrl-C, write failures are one line and leave no truncated file, and the kernels
stop a run whose contacts go too deep or whose particles gain more energy than the scene holds."""
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import R, longer_guarded, scene
from test_guards import SCENE, _same_run

import taichidem as td
from taichidem.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--quiet", "--set", "phases.0.duration=0.02", "--set", "phases.0.until=\"duration\"",
         "--set", "phases.1.duration=0.02"]


@pytest.fixture
def scene_file(tmp_path):
    p = tmp_path / "guarded.toml"
    p.write_text(SCENE)
    return p


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("taichidem: error:"), err
    return err[0]


def _listing(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# ------------------------------------------------------------------ earlier runs and checkpoints

def test_a_run_into_a_folder_holding_a_run_is_refused_unless_overwrite(scene_file, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(scene_file), "--out", str(out)] + SHORT) == 0
    (out / "checkpoint.npz").write_bytes(b"a stale checkpoint of an earlier run")
    before = _listing(out)
    capsys.readouterr()
    assert main(["run", str(scene_file), "--out", str(out)] + SHORT) == 2
    line = _one_line_error(capsys)
    assert "holds an earlier run" in line and "--overwrite" in line
    assert _listing(out) == before  # nothing touched
    assert main(["run", str(scene_file), "--out", str(out), "--overwrite"] + SHORT) == 0
    assert not (out / "checkpoint.npz").exists()  # the old run's files went first; a finished run keeps none
    assert json.loads((out / "run.json").read_text())["run_id"] != json.loads(before["run.json"])["run_id"]


def test_resume_refuses_a_checkpoint_of_another_run(scene_file, tmp_path, capsys):
    from test_guards import crash_after_checkpoint

    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        with crash_after_checkpoint(1), pytest.raises(RuntimeError):
            main(["run", str(scene_file), "--out", str(out), "--quiet", "--set", "output.checkpoint_every_s=0.01"])
    (b / "checkpoint.npz").write_bytes((a / "checkpoint.npz").read_bytes())  # a's checkpoint in b's folder
    capsys.readouterr()
    assert main(["run", "--resume", str(b), "--quiet"]) == 2
    assert "does not belong to the run in" in _one_line_error(capsys)
    assert not (b / "final.npz").exists()


def test_a_finished_run_has_nothing_to_resume(scene_file, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(scene_file), "--out", str(out)] + SHORT) == 0
    summary = (out / "summary.json").read_bytes()
    capsys.readouterr()
    assert main(["run", "--resume", str(out), "--quiet"]) == 2
    assert "has finished" in _one_line_error(capsys)
    assert (out / "summary.json").read_bytes() == summary


def _broken_checkpoints(good: Path):
    """(what, bytes) pairs: a checkpoint truncated, emptied, or edited in its fields or progress."""
    data = good.read_bytes()
    yield "truncated", data[: len(data) // 2]
    yield "empty", b""
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))

    def edited(**changes):
        import io

        buf = io.BytesIO()
        np.savez(buf, **{**arrays, **changes})
        return buf.getvalue()

    v = arrays["field_v"].copy()
    v[3, 0] = np.nan
    yield "NaN velocity", edited(field_v=v)
    yield "a field missing", _without(arrays, "field_x")
    yield "the wrong shape", edited(field_x=arrays["field_x"][:-1])
    nb = arrays["field_nb_j"].copy()
    nb[0, :] = 10 ** 6
    cnt = arrays["field_nb_count"].copy()
    cnt[0] = nb.shape[1]
    yield "a neighbour out of range", edited(field_nb_j=nb, field_nb_count=cnt)
    # each pair is held once, in its lower index's row: a pair in both rows too (the full lists of
    # a format that was never released, or an edit) is refused, not counted twice
    nb, cnt = arrays["field_nb_j"].copy(), arrays["field_nb_count"].copy()
    for i, j in ((0, 1), (1, 0)):
        nb[i, cnt[i]] = j
        cnt[i] += 1
    yield "a pair in both rows", edited(field_nb_j=nb, field_nb_count=cnt)
    for key, value in (("phase", 7), ("phase", -1), ("done", -5), ("history", [[1, 2]])):
        m = json.loads(json.dumps(meta))
        m["extra"]["protocol"][key] = value
        yield f"progress {key} = {value}", edited(meta=np.array(json.dumps(m)))
    m = json.loads(json.dumps(meta))
    m["dt"] = -1.0
    yield "a negative dt", edited(meta=np.array(json.dumps(m)))


def _without(arrays, name):
    import io

    buf = io.BytesIO()
    np.savez(buf, **{k: a for k, a in arrays.items() if k != name})
    return buf.getvalue()


def test_broken_checkpoints_are_refused_in_one_line(scene_file, tmp_path, capsys):
    from test_guards import crash_after_checkpoint

    out = tmp_path / "o"
    with crash_after_checkpoint(1), pytest.raises(RuntimeError):
        main(["run", str(scene_file), "--out", str(out), "--quiet", "--set", "output.checkpoint_every_s=0.01"])
    good = tmp_path / "good.npz"
    good.write_bytes((out / "checkpoint.npz").read_bytes())
    kinds = 0
    for what, data in _broken_checkpoints(good):
        (out / "checkpoint.npz").write_bytes(data)
        capsys.readouterr()
        assert main(["run", "--resume", str(out), "--quiet"]) == 2, what
        line = _one_line_error(capsys)
        assert "checkpoint" in line, (what, line)
        assert not (out / "final.npz").exists() and not (out / "summary.json").exists(), what
        kinds += 1
    assert kinds == 12
    (out / "checkpoint.npz").write_bytes(good.read_bytes())  # the real one still resumes
    assert main(["run", "--resume", str(out), "--quiet"]) == 0


# ------------------------------------------------------------------ signals

@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_checkpoint_like_ctrl_c(scene_file, tmp_path, sig, longer_guarded_whole):
    scene_file.write_text(longer_guarded(scene_file.read_text()))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = [sys.executable, "-m", "taichidem", "run", "--quiet"]
    p = subprocess.Popen(run + [str(scene_file), "--out", str(tmp_path / "cut")], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for _ in range(3000):  # signal during the collapse, as soon as the initial state is written
        if (tmp_path / "cut" / "initial.npz").exists() or p.poll() is not None:
            break
        time.sleep(0.02)
    # frozen while the signal arrives, so that it lands in the collapse however busy the cores are
    # (the collapse has about a second of work left; a fixed sleep raced it on a loaded machine)
    p.send_signal(signal.SIGSTOP)
    p.send_signal(sig)
    p.send_signal(signal.SIGCONT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + sig, err
    assert signal.Signals(sig).name in err and "resume with: taichidem run --resume" in err
    assert "Traceback" not in err
    assert (tmp_path / "cut" / "checkpoint.npz").exists() and not (tmp_path / "cut" / "final.npz").exists()
    r = subprocess.run(run + ["--resume", str(tmp_path / "cut")], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    _same_run(longer_guarded_whole, tmp_path / "cut")


# ------------------------------------------------------------------ write failures

def test_an_unwritable_output_folder_is_one_line_before_running(scene_file, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    assert main(["run", str(scene_file), "--out", str(blocker)] + SHORT) == 2
    assert "is a file" in _one_line_error(capsys)
    assert blocker.read_text() == "not a folder"
    # a folder that cannot be written (root ignores permission bits: /proc refuses everyone)
    assert main(["run", str(scene_file), "--out", "/proc/taichidem_out"] + SHORT) == 2
    assert "--out" in _one_line_error(capsys)


def test_a_full_disk_leaves_no_truncated_output_and_one_line(scene_file, tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    real = Path.write_text

    def disk_full(self, data, *a, **kw):
        if self.name == ".summary.json.tmp":
            real(self, data[:10], *a, **kw)  # a partial write, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, data, *a, **kw)

    monkeypatch.setattr(Path, "write_text", disk_full)
    assert main(["run", str(scene_file), "--out", str(out)] + SHORT) == 2
    line = _one_line_error(capsys)
    assert "No space left on device" in line and "kept" in line
    assert not (out / "summary.json").exists()  # never a 0-byte or half summary
    assert not any(p.name.endswith(".tmp") for p in out.iterdir())
    assert (out / "final.npz").exists() and (out / "history.csv").stat().st_size > 0


# ------------------------------------------------------------------ compare

def test_compare_errors_are_one_line(scene_file, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(scene_file), "--out", str(out)] + SHORT) == 0
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    capsys.readouterr()
    assert main(["compare", str(out), str(out), "--out", str(blocker)]) == 2
    assert "--out" in _one_line_error(capsys)
    partial = tmp_path / "partial"
    partial.mkdir()
    summary = json.loads((out / "summary.json").read_text())
    del summary["runout_p95_m"]
    (partial / "summary.json").write_text(json.dumps(summary))
    assert main(["compare", str(out), str(partial), "--out", str(tmp_path / "c")]) == 2
    assert "runout_p95_m" in _one_line_error(capsys)
    (partial / "summary.json").write_text("[1, 2]")
    assert main(["compare", str(out), str(partial), "--out", str(tmp_path / "c")]) == 2
    _one_line_error(capsys)


# ------------------------------------------------------------------ refusals come before the folder

def _subprocess_run(args, env_extra, quiet=True):
    env = {**os.environ, "PYTHONPATH": str(ROOT), **env_extra}
    return subprocess.run([sys.executable, "-m", "taichidem", "run"] + (["--quiet"] if quiet else []) + args,
                          env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("threads", ["0", "100000", "two"])
def test_a_bad_thread_count_is_refused_before_the_folder(scene_file, tmp_path, threads):
    out = tmp_path / "o"
    t0 = time.perf_counter()
    r = _subprocess_run([str(scene_file), "--out", str(out)], {"TAICHIDEM_THREADS": threads})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "TAICHIDEM_THREADS" in r.stderr and not out.exists()
    assert time.perf_counter() - t0 < 60


def test_the_grid_refusal_comes_before_the_folder(scene_file, tmp_path, capsys):
    out = tmp_path / "o"
    huge = ["--set", "domain.min=[-5000.0, -5000.0]", "--set", "domain.max=[5000.0, 5000.0]",
            "--set", "generators.0.region=[[0.0, 0.0], [0.02, 0.19]]"]
    assert main(["run", str(scene_file), "--out", str(out), "--quiet"] + huge) == 2
    assert "grid cells" in _one_line_error(capsys) and not out.exists()


def test_the_progress_bar_gives_no_warning(tmp_path):
    # the paper's Case1, shortened: its phases' steps overshoot their durations by a fraction of dt
    r = _subprocess_run([str(ROOT / "scenes" / "case1_spheres.toml"), "--out", str(tmp_path / "o"), "--no-render",
                         "--set", "phases.0.duration=0.01", "--set", "phases.1.duration=0.01"], {}, quiet=False)
    assert r.returncode == 0, r.stderr
    assert "Warning" not in r.stderr and "clamping" not in r.stderr, r.stderr


# ------------------------------------------------------------------ the kernels' guards

@pytest.mark.parametrize("path", ["serial", "team", "parallel"])
def test_a_contact_too_deep_stops_the_run_before_particles_pass_through(path):
    # 100 m/s each way at a fixed dt: 0.4 mm of approach per step, R* = 1 mm
    sc = scene([{"x": 0.0, "y": 0.0, "vx": 100.0}, {"x": 3 * R, "y": 0.0, "vx": -100.0}], dt=2e-6)
    sim = td.Simulation(sc, kernel_path=path)
    with pytest.raises(td.simulation.InstabilityError) as e:
        sim.step(100)
    assert "too deep" in str(e.value) and "pass through" in e.value.cause
    x = sim.state()["x"]
    assert x[0, 0] < x[1, 0]  # still in order: stopped before they tunnel
    c = sim.contacts()
    assert len(c["i"]) == 1 and c["overlap"][0] > 0.5 * R / 2  # the state kept is the deep one


def test_the_blowup_guard_stops_at_the_scenes_energy_bound(scene_file, tmp_path):
    # dt 20 x the critical estimate: the guard must stop the run while every particle's kinetic
    # energy is still below the bound (the old guard let speeds reach 1e15 m/s)
    from taichidem import builder

    sc = td.load_scene(scene_file)
    crit = builder.critical_dt(sc, builder.build(sc))
    out = tmp_path / "o"
    rc = main(["run", str(scene_file), "--quiet", "--out", str(out), "--force",
               "--set", f"phases.0.dt={20 * crit}", "--set", 'contact.normal="hertz"'])
    assert rc == 1
    good = td.Simulation.load(out / "last_good.npz")
    s = good.state()
    ke = 0.5 * s["mass"] * np.sum(s["v"] ** 2, axis=1) + 0.5 * good.bodies.inertia * s["omega"] ** 2
    assert np.isfinite(s["x"]).all() and ke.max() < good.kinetic_energy_bound(good.time)
    (x0, y0), (x1, y1) = sc.domain.min, sc.domain.max
    assert np.abs(s["x"]).max() < 100 * max(x1 - x0, y1 - y0)  # nowhere near 5e7 m
