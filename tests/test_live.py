"""Scene scripts: the key handling of the live window, the window itself under a virtual display
(Xvfb + xdotool, where installed), and the headless path rendering to files."""
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

import taichidem as td
from taichidem import live

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scenes"))
from small_collapse import make_scene  # noqa: E402


def test_handle_key_pause_walls_skeleton_save_quit():
    sim = td.Simulation(make_scene("clusters", 4))
    state = live.LiveState()
    saved = []
    assert live.side_walls(sim) == ["left", "right"]
    assert live.handle_key(" ", sim, state, None) == "paused" and state.paused
    assert live.handle_key(" ", sim, state, None) == "resumed" and not state.paused
    fill_dt = sim.dt
    assert live.handle_key("w", sim, state, None) == "removed left, right"
    assert sim.walls_on() == {"floor": True, "left": False, "right": False}
    assert sim.dt == td.builder.resolve_dt(sim.scene, sim.bodies, sim.scene.phases[1].dt) and fill_dt > 0
    assert live.handle_key("w", sim, state, None) == ""  # nothing left to remove
    assert live.handle_key("k", sim, state, None) == "skeleton on" and state.skeleton
    assert live.handle_key("s", sim, state, lambda: saved.append(1) or "f.png") == "saved f.png" and saved
    assert live.handle_key("x", sim, state, None) == ""
    assert live.handle_key("Escape", sim, state, None) == "quit" and state.quit


@pytest.mark.skipif(not (shutil.which("Xvfb") and shutil.which("xdotool")), reason="needs Xvfb and xdotool")
def test_live_window_answers_keys(tmp_path, vulkan):
    display = ":87"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "1280x800x24"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    env = {**os.environ, "DISPLAY": display}
    try:
        time.sleep(1.0)
        script = (f"import sys; sys.path.insert(0, {str(ROOT / 'scenes')!r})\n"
                  "from small_collapse import make_scene\nimport taichidem as td\nfrom taichidem.live import run_live\n"
                  "sim = td.Simulation(make_scene('clusters', 20))\n"
                  f"run_live(sim, {str(tmp_path)!r}, frame_interval_s=0.002, max_time_s=30.0)\n"
                  "print('walls', sim.walls_on())\n")
        p = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
        win = ""
        for _ in range(120):  # the window appears once Taichi has started
            win = subprocess.run(["xdotool", "search", "--name", "taichidem"], env=env, capture_output=True,
                                 text=True).stdout.split()
            if win or p.poll() is not None:
                break
            time.sleep(0.5)
        assert win, "no window appeared"
        subprocess.run(["xdotool", "windowfocus", win[0]], env=env)
        time.sleep(1.0)
        for key in ("s", "w", "Escape"):
            subprocess.run(["xdotool", "key", key], env=env)
            time.sleep(1.0)
        out, _ = p.communicate(timeout=60)
    finally:
        xvfb.terminate()
    assert "saved" in out and "removed left, right" in out and "quit" in out, out
    assert "'left': False" in out
    assert (tmp_path / "live_0000.png").stat().st_size > 0


def test_scene_script_headless_renders_files(tmp_path, vulkan):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([sys.executable, str(ROOT / "scenes" / "small_collapse.py"), "--count", "6", "--no-show",
                        "--out", str(tmp_path)], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    for name in ("collapse.mp4", "skeleton.mp4", "initial.png", "final.png", "skeleton.png", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
