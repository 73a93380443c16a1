"""Particle-steps per second and memory per particle from N = 1e3 to 1e6 (paper material, f32).

    python benchmarks/scaling.py [--sizes 1000 10000 100000 1000000] [--arch cpu|cuda|vulkan]

Each N: the square column of `speed.py` (R = 2 mm, a square lattice as wide as it is tall, here
touching: spacing 1, no jitter), squeezed by 1 % towards its bottom-left corner so that every
particle starts in contact with its 4 lattice neighbours at once, whatever N (a dense state like
a settled one, about 4 contacts per particle, without the 1e5 steps a tall column takes to
settle; under the paper's incremental law the initial overlaps carry no force, eq 2.28, so
nothing is flung apart). The paper's law at dt = "auto"; 50 steps (compile) are not timed, then
`--steps-budget / N` steps are (at least 100). Memory: the bytes of
all Taichi fields (state and its backup, model data, neighbour slots, cell grid) / N, and the
process's resident set after the run / N (Python and Taichi included); then, for each N, the
fields' bytes per particle by kind (engine.layout's table): the neighbour slots' state (partner,
touch flag, contact history) with its backup, the slots' per-step scratch, the per-particle state
with its backup, model data and scratch, and the cell grid. The kernel path (serial,
team or parallel) is the one the Simulation chooses for N, unless `--mode` names one.
"""
import argparse
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed import column_scene  # noqa: E402

import taichidem as td  # noqa: E402
from taichidem.engine import layout  # noqa: E402


def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize()


KINDS = (("slot state + backup", "state", ("ns",)), ("slot scratch", "scratch", ("ns",)),
         ("particle state + backup", "state", ("n",)), ("particle model", "model", ("n",)),
         ("particle scratch", "scratch", ("n",)), ("cell grid", "scratch", ("cells", "blocks")))


def field_kinds(cfg) -> list:
    """(kind, bytes per particle) of the fields, by role and shape (engine.layout)."""
    fields = layout.fields(cfg)
    return [(name, sum(layout.nbytes(fd, cfg) for fd in fields if fd.role == role and fd.shape in shapes) / cfg.n)
            for name, role, shapes in KINDS]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000, 1000000])
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--precision", default="f32")
    ap.add_argument("--steps-budget", type=float, default=4e7, help="particle-steps timed per N")
    ap.add_argument("--mode", choices=["auto", "serial", "team", "parallel"], default="auto",
                    help="kernel path: by N (auto), or forced")
    args = ap.parse_args()
    print(f"taichidem {td.__version__}, taichi {'.'.join(map(str, __import__('taichi').__version__))}, "
          f"{platform.machine()}, arch={args.arch}, {args.precision}")
    print(f"{'N':>8} {'path':>8} {'steps':>6} {'ps/s':>10} {'contacts/particle':>18} {'field B/particle':>17} "
          f"{'RSS B/particle':>15} {'build s':>8}")
    breakdown = []
    for n in args.sizes:
        t = time.perf_counter()
        d = column_scene(n, args.precision, spacing=1.0)
        d["simulation"]["dt"] = "auto"
        d["generators"][0]["jitter"] = 0.0
        sim = td.Simulation(td.Scene.from_dict(d), arch=args.arch,
                            kernel_path=None if args.mode == "auto" else args.mode)
        x = sim.state()["x"]
        x = x.min(axis=0) + 0.99 * (x - x.min(axis=0))  # every lattice neighbour overlaps by 1 % of 2R
        sim.fields.write({"x": x, "x_ref": x, "rebuild": np.ones(1, dtype=np.int32)})
        sim.step(50)  # compile
        build = time.perf_counter() - t
        steps = max(100, int(args.steps_budget / n))
        t = time.perf_counter()
        sim.step(steps)
        rate = n * steps / (time.perf_counter() - t)
        z = 2 * len(sim.contacts()["i"]) / n
        path = sim.path
        print(f"{n:>8} {path:>8} {steps:>6} {rate:>10.3e} {z:>18.2f} {sim.fields.nbytes / n:>17.0f} "
              f"{rss_bytes() / n:>15.0f} {build:>8.1f}", flush=True)
        breakdown.append((n, sim.config.slots, field_kinds(sim.config)))
        sim.fields.destroy()
        del sim
    print("field bytes per particle by kind:")
    for n, slots, kinds in breakdown:
        print(f"{n:>8} ({slots} slots): " + ", ".join(f"{name} {b:.0f}" for name, b in kinds))


if __name__ == "__main__":
    main()
