"""Particle-steps per second and memory per particle from N = 1e3 to 1e6 (paper material, f32).

    python benchmarks/scaling.py [--sizes 1000 10000 100000 1000000] [--arch cpu|cuda|vulkan]

Each N: the square column of `speed.py` (R = 2 mm, a jittered near-touching lattice in a box as
wide as it is tall), the paper's law at dt = "auto"; the first 200 steps (falling onto first
contacts) are not timed, then `--steps-budget / N` steps are (at least 100). Memory: the bytes of
all Taichi fields (state and its backup, model data, neighbour slots, cell grid) / N, and the
process's resident set after the run / N (Python and Taichi included). The kernel path (serial or
parallel) is the one the Simulation chooses for N.
"""
import argparse
import platform
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import taichidem as td  # noqa: E402
from speed import column_scene  # noqa: E402


def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000, 1000000])
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--precision", default="f32")
    ap.add_argument("--steps-budget", type=float, default=4e7, help="particle-steps timed per N")
    args = ap.parse_args()
    print(f"taichidem {td.__version__}, taichi {'.'.join(map(str, __import__('taichi').__version__))}, "
          f"{platform.machine()}, arch={args.arch}, {args.precision}")
    print(f"{'N':>8} {'path':>8} {'steps':>6} {'ps/s':>10} {'contacts/particle':>18} {'field B/particle':>17} "
          f"{'RSS B/particle':>15} {'build s':>8}")
    for n in args.sizes:
        t = time.perf_counter()
        scene = td.Scene.from_dict(column_scene(n, args.precision))
        scene = scene.with_overrides(['simulation.dt="auto"'])
        sim = td.Simulation(scene, arch=args.arch)
        sim.step(200)  # compile and first contacts
        build = time.perf_counter() - t
        steps = max(100, int(args.steps_budget / n))
        t = time.perf_counter()
        sim.step(steps)
        rate = n * steps / (time.perf_counter() - t)
        z = 2 * len(sim.contacts()["i"]) / n
        path = "serial" if sim.config.serial else "parallel"
        print(f"{n:>8} {path:>8} {steps:>6} {rate:>10.3e} {z:>18.2f} {sim.fields.nbytes / n:>17.0f} "
              f"{rss_bytes() / n:>15.0f} {build:>8.1f}", flush=True)
        sim.fields.destroy()
        del sim


if __name__ == "__main__":
    main()
