"""The paper's pour (the fill phase of Case1 and Case2) on the serial and the team kernel path,
side by side in interleaved rounds.

    python benchmarks/pour.py [--cases case1_spheres case2_clusters] [--fill-s 0.5] [--rounds 2]

Each variant runs in its own process: the scene from scenes/, its fill phase's dt ("auto"), then
--fill-s simulated seconds of the pour from the generator's lattice (the grains fall, meet the
floor and each other; the lists are rebuilt often), timed after a first chunk of 500 steps
(compile). Printed: particle-steps per second, neighbour-list rebuilds per step, and the team's
speed over the serial path's (median of the rounds' ratios). Both paths give bit-identical states
(tests/test_dynamics.py), so they do the same work.
"""
import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def child(case: str, path: str, fill_s: float):
    import taichidem as td
    from taichidem import builder
    from taichidem.scene import load_scene

    scene = load_scene(ROOT / "scenes" / f"{case}.toml")
    sim = td.Simulation(scene, kernel_path=path)
    fill = scene.phases[0]
    dt = builder.resolve_dt(scene, sim.bodies, fill.dt)
    sim.step(500, dt=dt)  # compile
    builds = lambda: int(sim.fields.read(["list_builds"])["list_builds"][0])  # noqa: E731
    steps = max(1000, int(fill_s / dt))
    b0, t = builds(), time.perf_counter()
    sim.step(steps, dt=dt)
    rate = sim.config.n * steps / (time.perf_counter() - t)
    print(f"RESULT {rate:.6e} {(builds() - b0) / steps:.4f} {sim.config.n} {steps}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", nargs="+", default=["case1_spheres", "case2_clusters"])
    ap.add_argument("--fill-s", type=float, default=0.5, help="simulated seconds of the pour timed")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args.child[0], args.child[1], float(args.child[2]))
    print(f"the paper's pour, {args.fill_s} s of the fill, {args.rounds} interleaved rounds ({os.cpu_count()} CPUs)")
    rates = {}
    for r in range(args.rounds):
        for case in args.cases:
            for path in ("serial", "team"):
                p = subprocess.run([sys.executable, __file__, "--child", case, path, str(args.fill_s)],
                                   capture_output=True, text=True, check=True)
                rate, builds, n, steps = p.stdout.split("RESULT")[1].split()
                rates.setdefault((case, path), []).append(float(rate))
                print(f"  round {r + 1} {case:>15} {path:>6}: N = {n}, {steps} steps, {float(rate):.3e} ps/s, "
                      f"{float(builds):.3f} rebuilds per step", flush=True)
    for case in args.cases:
        ratios = [t / s for t, s in zip(rates[(case, "team")], rates[(case, "serial")])]
        print(f"{case:>15}: team / serial {np.median(ratios):.2f}x (rounds: {', '.join(f'{x:.2f}' for x in ratios)})")


if __name__ == "__main__":
    main()
