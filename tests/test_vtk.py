"""VTK output (taichidem.vtk_output): series.pvd and the vtk/ pieces, read back with VTK's own
XML reader and compared with Simulation.state() and contacts() at the same simulated time
(exactly: f64 arrays are written as Float64); the frames fall on the movies' schedule; the wall
set changes when a phase removes a wall; a resumed run continues the series as an uninterrupted
one wrote it; `--vtk` on the command line; a bad [output] vtk is a one-line error."""
import json
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import SOIL, R, tiny_scene_text

import taichidem as td
from taichidem import builder, protocol
from taichidem.cli import main
from taichidem.render import layer_bands

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402

FPS = 100.0  # frames per simulated second: a frame every 1000 steps of dt = 1e-5 s
_RUNS = {}


def tri(x, y, k, **kw):
    """A bonded triangle of three touching members (cluster k), its base at height y."""
    h = R * 3 ** 0.5
    return [{"x": x - R, "y": y, "cluster": k, **kw}, {"x": x + R, "y": y, "cluster": k, **kw},
            {"x": x, "y": y + h, "cluster": k, **kw}]


def clusters_dict(**output):
    """Two triangles of breakable bonds, one resting on the floor, one thrown down at it (its bonds
    break at the impact), and two spheres against the left wall, which the second phase removes."""
    ps = tri(-0.008, R, 0) + tri(0.008, 0.004, 1, vy=-2.0) + [{"x": -0.018 + R, "y": R},
                                                              {"x": -0.018 + R, "y": 3.01 * R}]
    return {"name": "vtk_clusters",
            "simulation": {"dt": 1e-5, "precision": "f64", "gravity": [0, -9.81]},
            "domain": {"min": [-0.05, -0.01], "max": [0.05, 0.1]},
            "contact": {"normal": "paper", "damping": "critical", "friction": 0.5},
            "bonds": {"tensile_strength": 3.0, "shear_strength": 3.0},  # Pa: the impact breaks them
            "materials": [SOIL],
            "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1]},
                      {"name": "left", "point": [-0.018, 0], "normal": [1, 0]},
                      {"name": "right", "point": [0.02, 0], "normal": [-1, 0]}],
            "particles": [{"material": "soil", "radius": R, **p} for p in ps],
            "phases": [{"name": "fill", "duration": 0.02}, {"name": "collapse", "remove_walls": ["left"],
                                                             "duration": 0.04}],
            "output": {"fps": FPS, "render_from": "start", "vtk": True, "layers": 3, **output}}


def clumps_dict():
    """Rigid clumps poured into a box, then its right wall removed; frames from the initial state."""
    return {"name": "vtk_clumps",
            "simulation": {"dt": 1e-5, "precision": "f64", "gravity": [0, -9.81], "seed": 3},
            "domain": {"min": [-0.06, -0.01], "max": [0.06, 0.12]},
            "contact": {"normal": "paper", "friction": 0.4},
            "materials": [SOIL],
            "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1]},
                      {"name": "left", "point": [-0.03, 0], "normal": [1, 0]},
                      {"name": "right", "point": [0.03, 0], "normal": [-1, 0]}],
            "generators": [{"kind": "clumps", "count": 8, "radius": R, "material": "soil",
                            "region": [[-0.03, 0.0], [0.03, 0.03]], "shapes": ["triangle", "el", "pair"]},
                           {"kind": "spheres", "count": 6, "radius": R, "material": "soil",
                            "region": [[-0.03, 0.035], [0.03, 0.05]]}],
            "phases": [{"name": "fill", "duration": 0.03, "initial_state": True},
                       {"name": "collapse", "remove_walls": ["right"], "duration": 0.02}],
            "output": {"fps": FPS, "vtk": True}}


def run(make, tmp_path_factory):
    """The scene make() run once with vtk on (Simulation, summary, folder), shared by the tests."""
    if make not in _RUNS:
        sim = td.Simulation(td.Scene.from_dict(make()))
        out = tmp_path_factory.mktemp(make.__name__)
        _RUNS[make] = sim, sim.run(out), out
    return _RUNS[make]


def series(out):
    """The .pvd's frames: [(time, {part name: path})], in file order."""
    frames = {}
    for ds in ET.parse(out / "series.pvd").getroot().iter("DataSet"):
        frames.setdefault(float(ds.get("timestep")), {})[ds.get("name")] = out / ds.get("file")
    return list(frames.items())


def read(path):
    """A VTU piece through VTK's reader: points (n, 3), point data, cell data, connectivity (m, k)."""
    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(path))
    r.Update()
    g = r.GetOutput()
    assert r.GetErrorCode() == 0 and g.GetNumberOfPoints() >= 0

    def arrays(d):
        return {d.GetArrayName(k): vtk_to_numpy(d.GetArray(k)) for k in range(d.GetNumberOfArrays())}

    pts = vtk_to_numpy(g.GetPoints().GetData()) if g.GetNumberOfPoints() else np.zeros((0, 3))
    conn = vtk_to_numpy(g.GetCells().GetConnectivityArray()) if g.GetNumberOfCells() else np.zeros(0, int)
    return pts, arrays(g.GetPointData()), arrays(g.GetCellData()), conn


def check_particles(path, sim, layer):
    pts, pd, _, conn = read(path)
    st, b = sim.state(), sim.bodies
    assert np.array_equal(pts[:, :2], st["x"]) and not pts[:, 2].any()
    assert np.array_equal(conn, np.arange(b.n))  # one vertex per particle, in index order
    assert np.array_equal(pd["velocity"][:, :2], st["v"]) and not pd["velocity"][:, 2].any()
    assert np.array_equal(pd["speed"], np.linalg.norm(st["v"], axis=1))
    for key, want in (("radius", st["radius"]), ("spin", st["omega"]), ("cluster", st["cluster"]),
                      ("clump", st["clump"]), ("material", b.material), ("fixed", b.fixed), ("layer", layer)):
        assert np.array_equal(pd[key], want), key
    assert pd["radius"].dtype == np.float64 and pd["cluster"].dtype == np.int32


def check_contacts(path, sim):
    pts, _, cd, conn = read(path)
    st, c, b = sim.state(), sim.contacts(), sim.bodies
    x, i, j = st["x"], c["i"], c["j"]
    assert len(conn) == 2 * len(i) and len(i) > 0
    a, e = pts[conn[0::2], :2], pts[conn[1::2], :2]
    assert np.array_equal(a, x[i])
    pp = j >= 0
    assert np.array_equal(e[pp], x[j[pp]])
    w = -1 - j[~pp]  # a wall contact ends on the wall, below the centre along the wall's normal
    n = b.wall_normal[w]
    np.testing.assert_allclose(np.einsum("ij,ij->i", e[~pp] - b.wall_point[w], n), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.cross(x[i[~pp]] - e[~pp], n), 0.0, atol=1e-15)
    for key in ("normal_force", "shear_force", "bonded", "i", "j"):
        assert np.array_equal(cd[key], c[key]), key
    broken = np.nan_to_num(c["b_broken"]) == 1 if "b_broken" in c else np.zeros(len(i), bool)
    assert np.array_equal(cd["broken"], broken)
    return cd


def walls_of(path, sim):
    """The walls in a walls piece (their indices), each checked: a segment of its line ending on
    the domain's edges."""
    pts, _, cd, conn = read(path)
    b, (x0, y0), (x1, y1) = sim.bodies, sim.scene.domain.min, sim.scene.domain.max
    for k, w in enumerate(cd["wall"]):
        for p in pts[conn[2 * k:2 * k + 2], :2]:
            assert abs(np.dot(p - b.wall_point[w], b.wall_normal[w])) < 1e-12
            assert min(abs(p[0] - x0), abs(p[0] - x1), abs(p[1] - y0), abs(p[1] - y1)) < 1e-12
            assert x0 - 1e-12 <= p[0] <= x1 + 1e-12 and y0 - 1e-12 <= p[1] <= y1 + 1e-12
    return cd["wall"].tolist()


# ------------------------------------------------------------------ values, frames, walls

def test_the_last_frame_is_the_final_state_exactly(tmp_path_factory):
    sim, summary, out = run(clusters_dict, tmp_path_factory)
    frames = series(out)
    t, parts = frames[-1]
    assert t == sim.time and set(parts) == {"particles", "contacts", "walls"}
    b = sim.bodies
    layer = layer_bands({"x": b.x, "radius": b.radius, "cluster": b.cluster}, 3, builder.grain_ids(b))
    assert len(set(layer.tolist())) == 2  # the built state's bands (render_from = "start"), as the renderer's
    check_particles(parts["particles"], sim, layer)
    cd = check_contacts(parts["contacts"], sim)
    # the thrown triangle's three bonds broke, the resting one's held; walls touch the spheres
    assert cd["broken"].sum() == 3 == summary["bonds_broken"] and (cd["bonded"] & ~cd["broken"]).sum() == 3
    assert (cd["j"] < 0).sum() >= 3
    assert summary["vtk_frames"] == len(frames) and summary["vtk_time_s"] > 0


def test_frames_fall_on_the_movies_schedule_and_the_walls_change_with_the_phase(tmp_path_factory):
    sim, _, out = run(clusters_dict, tmp_path_factory)
    frames = series(out)
    times = np.array([t for t, _ in frames])
    # every 1/fps s from the start, each at the first step at or after its time (dt = 1e-5 s)
    np.testing.assert_allclose(times, np.arange(len(times)) / FPS, atol=0.5e-5)
    assert len(times) == 7
    walls = [walls_of(p["walls"], sim) for _, p in frames]
    assert walls[:3] == [[0, 1, 2]] * 3 and walls[3:] == [[0, 2]] * 4  # "left" removed at t = 0.02 s
    assert len({p["walls"] for _, p in frames}) == 2  # written when the set changed, not every frame
    assert sorted(f.name for f in (out / "vtk").iterdir()) == sorted(
        [f"{k}_{n:05d}.vtu" for k in ("particles", "contacts") for n in range(7)] + ["walls_00000.vtu",
                                                                                     "walls_00003.vtu"])
    assert "0 floor, 1 left, 2 right" in (out / "series.pvd").read_text()


def test_rendering_or_not_the_frames_are_the_movies(vulkan, tmp_path):
    """With rendering on, the movies and the VTK series have the same frames (render.FrameClock)."""
    sim = td.Simulation(td.Scene.from_dict(clusters_dict(render=True, width_px=320, skeleton=False)))
    s = sim.run(tmp_path)
    assert s["frames"] == s["vtk_frames"] == len(series(tmp_path)) == 7
    assert len(list((tmp_path / "frames").glob("collapse_*.png"))) == 7


def test_clumps_and_frames_from_the_initial_state(tmp_path_factory):
    sim, summary, out = run(clumps_dict, tmp_path_factory)
    frames = series(out)
    assert frames[0][0] == summary["initial_time_s"] and frames[-1][0] == sim.time
    b = sim.bodies
    with np.load(out / "initial.npz") as z:
        x0 = z["field_x"]
    layer = layer_bands({"x": x0, "radius": b.radius, "cluster": b.cluster}, 8, builder.grain_ids(b))
    check_particles(frames[-1][1]["particles"], sim, layer)
    _, pd, _, _ = read(frames[-1][1]["particles"])
    assert (pd["clump"] >= 0).sum() > 8 and set(pd["clump"][pd["clump"] >= 0].tolist()) == set(range(8))
    assert (pd["cluster"] == -1).all()
    cd = check_contacts(frames[-1][1]["contacts"], sim)
    assert not cd["bonded"].any() and not cd["broken"].any()
    assert walls_of(frames[0][1]["walls"], sim) == [0, 1, 2] and walls_of(frames[-1][1]["walls"], sim) == [0, 1]


def test_vtk_off_writes_nothing_and_loads_no_module(tmp_path):
    import subprocess
    import sys

    d = clusters_dict(vtk=False)
    d["phases"] = [{"name": "a", "duration": 0.001}]
    code = ("import json, sys, taichidem as td\n"
            f"td.Simulation(td.Scene.from_dict(json.loads({json.dumps(d)!r}))).run({str(tmp_path / 'o')!r})\n"
            "print('taichidem.vtk_output' in sys.modules, 'meshio' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "PYTHONPATH": str(Path(td.__file__).parents[1])})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-2:] == ["False", "False"]
    assert not (tmp_path / "o" / "series.pvd").exists() and not (tmp_path / "o" / "vtk").exists()


# ------------------------------------------------------------------ resume, CLI, bad input

def test_a_resumed_run_continues_the_series_bit_for_bit(tmp_path_factory, tmp_path, monkeypatch):
    """Stopped after its second checkpoint (t = 0.06 s) with the first (t = 0.03 s) put back, the
    series on disk has frames past the checkpoint; resumed, it is the uninterrupted run's, file for
    file (the frames after the checkpoint still point to the walls file of t = 0.03 s)."""
    _, _, ref = run(clusters_dict, tmp_path_factory)
    scene = td.Scene.from_dict(clusters_dict(checkpoint_every_s=0.03))
    out = tmp_path / "cut"
    real, calls = protocol._Run.checkpoint, []

    def checkpoint(self):
        real(self)
        calls.append(self.sim.time)
        if len(calls) == 1:
            shutil.copy(out / "checkpoint.npz", tmp_path / "first.npz")
        else:
            raise RuntimeError("simulated crash")

    monkeypatch.setattr(protocol._Run, "checkpoint", checkpoint)
    with pytest.raises(RuntimeError):
        td.Simulation(scene).run(out)
    monkeypatch.setattr(protocol._Run, "checkpoint", real)
    assert calls == pytest.approx([0.03, 0.06]) and len(series(out)) == 7  # past the first's frame 3
    for _, parts in series(out):  # what the stopped run's series lists is there, whole
        for path in parts.values():
            read(path)
    shutil.copy(tmp_path / "first.npz", out / "checkpoint.npz")
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert (out / "series.pvd").read_bytes() == (ref / "series.pvd").read_bytes()
    mine, theirs = sorted((out / "vtk").iterdir()), sorted((ref / "vtk").iterdir())
    assert [p.name for p in mine] == [p.name for p in theirs]
    for a, b in zip(mine, theirs):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert json.loads((out / "summary.json").read_text())["vtk_frames"] == 7


@pytest.mark.parametrize("vtk_state", [{"times": [0.0]}, {"times": [0.0], "walls_of": [1], "next_time": 0.01},
                                       {"times": [0.0], "walls_of": [0], "next_time": "soon"}, []])
def test_a_checkpoint_with_a_broken_vtk_series_is_refused(vtk_state):
    scene = td.Scene.from_dict(clusters_dict())
    with pytest.raises(td.SceneError, match="VTK series") as e:
        protocol.check_progress(scene, {"phase": 0, "vtk": vtk_state}, "c.npz", 8, 1e-5)
    assert "\n" not in str(e.value)
    protocol.check_progress(scene, {"phase": 0, "vtk": {"times": [0.0], "walls_of": [0], "next_time": 0.01}},
                            "c.npz", 8, 1e-5)


TINY = tiny_scene_text(0.03)


def test_the_vtk_flag_and_overwrite(tmp_path, capsys):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "o"
    assert main(["run", str(f), "--out", str(out), "--quiet", "--vtk"]) == 0
    frames = series(out)
    assert [t for t, _ in frames] == pytest.approx([0.0, 0.02], abs=1e-9)  # fps = 50 by default
    _, pd, _, _ = read(frames[-1][1]["particles"])
    assert pd["speed"][0] > 0.1  # falling
    keep = out / "vtk" / "notes.txt"  # not a run's file: --overwrite keeps it
    keep.write_text("mine")
    assert main(["run", str(f), "--out", str(out), "--quiet", "--overwrite"]) == 0
    assert not (out / "series.pvd").exists() and [p.name for p in (out / "vtk").iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("value", ["1", '"yes"', "[true]"])
def test_a_bad_vtk_key_is_one_line(tmp_path, capsys, value):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    assert main(["check", str(f), "--set", f"output.vtk={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("taichidem: error:") and "fix:" in err, err
    assert "[output].vtk" in err and "true or false" in err, err
