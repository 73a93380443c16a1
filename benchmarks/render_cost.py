"""What rendering costs: each scene's protocol run with rendering off and on, interleaved: the
wall-time ratio, and the added time outside stepping (benchmarks/NOTES.md has the figures).

    python benchmarks/render_cost.py [--scenes scenes/case1_spheres.toml ...] [--repeat 2] [--full]

By default each phase is cut to 0.5 s of simulated time (the collapse renders at the scene's fps
either way, so the overhead per simulated second is the same); --full runs the scenes as they are.
"""
import argparse
import tempfile
import time

import taichidem as td


def one(scene, render: bool) -> dict:
    sim = td.Simulation(scene)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = sim.run(d, render=render)
        s["wall_s"] = time.perf_counter() - t0  # movies closed included
    return s


def outside(s) -> float:
    """Wall time not spent stepping: rendering does its work there. Comparing it, on against off,
    takes out the stepping's own run-to-run noise (benchmarks/NOTES.md, "Rendering cost")."""
    return s["wall_s"] - s["step_wall_time_s"]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--scenes", nargs="+", default=["scenes/case1_spheres.toml", "scenes/case2_clusters.toml"])
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--full", action="store_true")
    a = p.parse_args()
    print(f"taichidem {td.__version__}; fastest of {a.repeat} runs each, off and on interleaved")
    print(f"{'scene':>16} {'frames':>6} {'off s':>7} {'on s':>7} {'render s':>8} {'added':>6} "
          f"{'stepping off s':>14} {'stepping on s':>13} {'added outside stepping':>22}")
    for path in a.scenes:
        scene = td.load_scene(path)
        if not a.full:
            scene = scene.with_overrides([f"phases.{k}.duration=0.5" for k in range(len(scene.phases))])
        best = {False: None, True: None}
        for _ in range(a.repeat):
            for render in (False, True):
                s = one(scene, render)
                if best[render] is None or s["wall_s"] < best[render]["wall_s"]:
                    best[render] = s
        off, on = best[False], best[True]
        print(f"{scene.name:>16} {on['frames']:>6d} {off['wall_s']:>7.1f} {on['wall_s']:>7.1f} "
              f"{on['render_time_s']:>8.1f} {on['wall_s'] / off['wall_s'] - 1:>6.1%} "
              f"{off['step_wall_time_s']:>14.1f} {on['step_wall_time_s']:>13.1f} "
              f"{outside(on) - outside(off):>15.1f} s {(outside(on) - outside(off)) / off['wall_s']:>5.1%}",
              flush=True)


if __name__ == "__main__":
    main()
