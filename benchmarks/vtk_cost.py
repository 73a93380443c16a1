"""What writing the VTK series costs against stepping, side by side in one run: a segment of the
paper's Case2 collapse (its particles, its dt = 2e-6 s, a frame every 1/50 s of simulated time),
each frame's stepping and its VTK writing (state and contacts read back, three pieces and
series.pvd written) timed in turn.

    TAICHIDEM_THREADS=1 python benchmarks/vtk_cost.py [--state RUN/initial.npz] [--frames 10]

--state: start from a settled mass (the initial.npz of a Case2 run); without it the scene's fill
phase runs first (about a minute). The collapse then starts as the protocol does: the side walls
removed, the collapse phase's dt. docs/performance.md has the figures.
"""
import argparse
import tempfile
import time

import numpy as np

import taichidem as td
from taichidem import builder
from taichidem.vtk_output import Series

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--scene", default=str(ROOT / "scenes" / "case2_clusters.toml"))
    p.add_argument("--state", help="a settled state to start the collapse from (a run's initial.npz)")
    p.add_argument("--frames", type=int, default=10, help="frames of the collapse to time")
    a = p.parse_args()
    scene = td.load_scene(a.scene)
    fill, collapse = scene.phases[0], scene.phases[1]
    if a.state:
        sim = td.Simulation.load(a.state)
    else:
        sim = td.Simulation(scene)
        sim.dt = builder.resolve_dt(scene, sim.bodies, fill.dt)
        sim.step(round(fill.duration / sim.dt))
    sim.remove_walls(collapse.remove_walls)
    sim.dt = builder.resolve_dt(scene, sim.bodies, collapse.dt)
    o = scene.output
    with tempfile.TemporaryDirectory() as d:
        vtk = Series(sim, d, o)
        vtk.start(sim.state())  # frame 0, now
        step_s, write_s, contacts = [], [], []
        for _ in range(a.frames):
            n = vtk.steps_to_next(sim.dt)
            t0 = time.perf_counter()
            sim.step(n)
            t1 = time.perf_counter()
            w0 = vtk.write_time_s
            vtk.maybe_frame()
            step_s.append(t1 - t0)
            write_s.append(vtk.write_time_s - w0)
            contacts.append(len(sim.contacts()["i"]))
        size = sum(f.stat().st_size for f in vtk.dir.iterdir()) / vtk.frames
    step, write = np.array(step_s), np.array(write_s)
    print(f"taichidem {td.__version__}, {scene.name}: {sim.config.n} particles, dt = {sim.dt:g} s, "
          f"fps = {o.fps:g} ({round(1 / o.fps / sim.dt)} steps a frame), {sim.path} path, "
          f"{td.simulation.cpu_threads()} thread(s)")
    print(f"{a.frames} frames from t = {vtk.times[1]:.3f} s to {vtk.times[-1]:.3f} s, "
          f"{min(contacts)}-{max(contacts)} contacts and bonds a frame, {size / 1e3:.0f} kB a frame on disk")
    print(f"stepping  {step.sum():8.2f} s  ({step.mean():.3f} s a frame)")
    print(f"VTK       {write.sum():8.3f} s  ({write.mean() * 1e3:.1f} ms a frame, max {write.max() * 1e3:.1f} ms)")
    print(f"VTK / stepping = {write.sum() / step.sum():.2%} (the limit: 10 %)")


if __name__ == "__main__":
    main()
