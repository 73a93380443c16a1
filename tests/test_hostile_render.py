"""Rendering against hostile input: frames too large for the renderer or the codec, movies that
cannot be encoded, files written under their final name only when complete."""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import SOIL

import taichidem as td
from taichidem import media, render
from taichidem.scene import SceneError

ROOT = Path(__file__).resolve().parents[1]

# a column 0.1 m wide and 10 m tall, filmed whole (the default view, the domain): at the default
# 1280 px width the frame would be 1280 x 128000 px, which crashed the process in lavapipe
TALL_TOML = """
[simulation]
dt = 1e-5
duration = 0.001
[domain]
min = [0.0, 0.0]
max = [0.1, 10.0]
[[materials]]
name = "soil"
density = 1909.9
young_modulus = 4e6
poisson_ratio = 0.28
[[particles]]
x = 0.05
y = 0.05
radius = 0.002
material = "soil"
[output]
render = true
"""


def one_line(stderr):
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("[Taichi]")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr[-3000:]
    return lines[0]


def tall_scene(view=None, width_px=1280, height_m=10.0):
    d = {"simulation": {"dt": 1e-5, "duration": 0.001},
         "domain": {"min": [0.0, 0.0], "max": [0.1, height_m]}, "materials": [SOIL],
         "particles": [{"x": 0.05, "y": 0.05, "radius": 0.002, "material": "soil"}],
         "output": {"render": True, "width_px": width_px, **({"view": view} if view else {})}}
    return td.Scene.from_dict(d, source="tall.toml")


# ---------------------------------------------------------------- the bounds, without Vulkan
def test_a_tall_default_view_names_width_px_and_a_width_that_fits():
    sc = tall_scene(height_m=1.0)  # 10 x as tall as wide: 1280 x 12800 px
    with pytest.raises(SceneError) as e:
        render.check_frame_size(sc)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("tall.toml: [output].width_px:") and "1280 x 12800 px" in msg
    assert "the domain (the default view)" in msg and "[output] view" in msg
    wmax = render.largest_width(((0.0, 0.0), (0.1, 1.0)))
    assert f"width_px <= {wmax}" in msg
    # the width it offers fits, and 16 px more does not
    assert render.size_problem(render.frame_size(((0.0, 0.0), (0.1, 1.0)), wmax)[0]) == ""
    assert render.size_problem(render.frame_size(((0.0, 0.0), (0.1, 1.0)), wmax + 16)[0])
    render.check_frame_size(tall_scene(height_m=1.0, width_px=wmax))  # no error


def test_a_view_too_tall_for_any_width_names_the_view():
    sc = tall_scene(height_m=20.0)  # 200 x as tall as wide: even 64 px wide is 12800 px tall
    with pytest.raises(SceneError) as e:
        render.check_frame_size(sc)
    msg = str(e.value)
    assert msg.startswith("tall.toml: [output].view:") and "at most 128 times as tall as wide" in msg
    # a view of the bottom of the column fits
    render.check_frame_size(tall_scene(view=[[0.0, 0.0], [0.1, 0.1]], height_m=20.0))


def test_the_pixel_count_is_bounded_too():
    # a square view at the widest width: 8192 x 8192 px, each side within bounds, 67 Mpx in all
    sc = tall_scene(view=[[0.0, 0.0], [0.1, 0.1]], width_px=8192)
    with pytest.raises(SceneError, match=r"\[output\]\.width_px: .*8192 x 8192 px frame: 67\.1 Mpx, at most 35\.7 Mpx; "
                       r"fix: set \[output\] width_px <= 5968$"):
        render.check_frame_size(sc)
    assert render.size_problem((8192, 4352)) == "" and render.size_problem((8192, 16)) == ""
    assert render.size_problem((16, 8208)) and render.size_problem((8208, 16))


def test_the_renderer_refuses_a_tall_frame_before_it_opens_a_window():
    sim = td.Simulation(tall_scene())
    with pytest.raises(SceneError, match=r"\[output\]\.width_px: .*1280 x 128000 px"):
        render.Renderer(sim)


# ---------------------------------------------------------------- movies
def frames(n, w=64, h=48):
    rng = np.random.default_rng(3)
    return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


def test_a_movie_that_cannot_be_encoded_is_a_one_line_error_not_an_empty_file(tmp_path):
    # libx264 refuses a side over 16384 px; one frame of it gave a 0-byte movie and no error
    path = tmp_path / "m.mp4"
    w = media.mp4_writer(path, 25.0)
    with pytest.raises(media.RenderError) as e:
        w.append_data(np.full((16, 16400, 3), 255, dtype=np.uint8))
        w.close()
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg and "16400 x 16 px" in msg and "fix:" in msg
    assert "invalid width x height" in msg  # ffmpeg's own reason, not its whole log
    assert not path.exists() and not list(tmp_path.iterdir())  # no movie, no partial file left
    assert render.RenderError is media.RenderError  # what the CLI and the scripts catch


def test_frame_sink_close_raises_when_its_movie_fails(tmp_path):
    sink = media.FrameSink(tmp_path, "collapse", 25.0, keep_frames=False, gif=True)
    with pytest.raises(render.RenderError, match="collapse.mp4: the 16400 x 16 px movie could not be encoded"):
        sink.add(np.full((16, 16400, 3), 255, dtype=np.uint8))
        sink.close()
    assert not (tmp_path / "collapse.mp4").exists()


def test_a_movie_is_under_its_name_only_once_complete(tmp_path):
    path = tmp_path / "m.mp4"
    w = media.mp4_writer(path, 25.0)
    for f in frames(5):
        w.append_data(f)
    time.sleep(0.5)  # ffmpeg has opened its output by now
    assert not path.exists()  # a crash now leaves no truncated m.mp4
    w.close()
    assert path.stat().st_size > 0 and [p.name for p in tmp_path.iterdir()] == ["m.mp4"]
    got = media.read_movie(path)
    assert len(got) == 5 and got[0].shape == (48, 64, 3)
    w.close()  # a second close does nothing


def test_an_interrupted_movie_keeps_the_old_file(tmp_path):
    path = tmp_path / "m.mp4"
    with media.mp4_writer(path, 25.0) as w:
        for f in frames(3):
            w.append_data(f)
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="boom"):
        with media.mp4_writer(path, 25.0) as w:
            for f in frames(2):
                w.append_data(f)
            time.sleep(0.5)  # ffmpeg has opened its output by now
            raise RuntimeError("boom")
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["m.mp4"]


def test_compare_stacks_two_tall_movies_into_one_that_encodes(tmp_path):
    # two runs' movies 8208 px tall: stacked, 16468 px, past what libx264 takes; shrunk to fit
    paths = []
    for k in range(2):
        paths.append(tmp_path / f"{k}.mp4")
        with media.mp4_writer(paths[-1], 25.0) as w:
            for f in frames(2, w=64, h=8208):
                w.append_data(f)
    n = media.stack_movies(paths, ["a", "b"], tmp_path / "both.mp4", 25.0)
    got = media.read_movie(tmp_path / "both.mp4")
    assert n == 2 and len(got) == 2
    h, w = got[0].shape[:2]
    assert h <= 8192 and h % 16 == 0 and w % 16 == 0 and h > 4000


def test_png_and_gif_leave_no_partial_files(tmp_path):
    from PIL import Image

    f = frames(2)
    media.save_png(tmp_path / "a.png", f[0])
    media.write_gif(tmp_path / "a.gif", f, 0.1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "a.png"]
    assert np.array_equal(np.asarray(Image.open(tmp_path / "a.png")), f[0])
    assert Image.open(tmp_path / "a.gif").n_frames == 2


def test_resume_reencodes_from_the_png_frames(tmp_path):
    # a run interrupted after 3 frames, resumed: the movie holds the 3 from disk and the new 2
    f = frames(5)
    sink = media.FrameSink(tmp_path, "collapse", 25.0)
    for x in f[:3]:
        sink.add(x)
    sink.close()
    sink = media.FrameSink(tmp_path, "collapse", 25.0, resume=3)
    for x in f[3:]:
        sink.add(x)
    assert len(media.read_movie(tmp_path / "collapse.mp4")) == 3  # the old movie stays until the new is done
    sink.close()
    assert len(media.read_movie(tmp_path / "collapse.mp4")) == 5
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [f"collapse_{k:05d}.png" for k in range(5)]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# ---------------------------------------------------------------- end to end (Vulkan)
def test_cli_tall_domain_is_one_line_exit_2_with_no_movies(tmp_path, vulkan):
    sc = tmp_path / "tall.toml"
    sc.write_text(TALL_TOML)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "taichidem", "run", str(sc), "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    line = one_line(p.stderr)
    assert "tall.toml: [output].width_px:" in line and "1280 x 128000 px" in line and "fix:" in line
    assert not list(out.glob("*.mp4")) and not list(out.glob("*.png"))


def test_cli_tall_domain_writes_nothing(tmp_path, vulkan):
    sc = tmp_path / "tall.toml"
    sc.write_text(TALL_TOML)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "taichidem", "run", str(sc), "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and not out.exists()


def test_scene_script_tall_frame_is_one_line_and_writes_nothing(tmp_path, vulkan):
    out = tmp_path / "out"
    script = ("import sys\nimport taichidem as td\nfrom taichidem.live import main\n"
              f"sc = td.load_scene({str(tmp_path / 'tall.toml')!r})\n"
              "sys.exit(main(sc))\n")
    (tmp_path / "tall.toml").write_text(TALL_TOML)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([sys.executable, "-c", script, "--no-show", "--out", str(out)], env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 2, p.stderr[-3000:]
    assert "[output].width_px:" in one_line(p.stderr)
    assert not out.exists()
