"""Particle-steps per second of the pour and the collapse, at several N (paper material, f32).

    python benchmarks/speed.py [--sizes 1000 4000 16000] [--arch cpu] [--precision f32]

For each N: a square column of N spheres (R = 2 mm, Table 4.1) on a near-touching lattice in a box
as wide as it is tall. "pour": the first steps from the lattice (falling, first contacts) at the
fill's dt ("auto"); then the column settles (not timed); "collapse": steps right after the side
walls go, at the paper's dt = 2e-6 s. Compile time is excluded (a warm-up step runs first).
"""
import argparse
import math
import platform
import time

import numpy as np

import taichidem as td
from taichidem import builder

PAPER = {"name": "soil", "density": 1909.9, "young_modulus": 4.0e6, "poisson_ratio": 0.28}


def box_scene(name: str, width: float, height: float, generator: dict, simulation: dict,
              side: float = 1.5, top: float = 1.2) -> dict:
    """A width x height (m) column of the paper's material and law in a box (floor, left and right
    walls); the domain reaches side x width beyond each wall and top x height up."""
    return {
        "name": name,
        "simulation": simulation,
        "domain": {"min": [-side * width, -0.01], "max": [(1 + side) * width, top * height]},
        "contact": {"normal": "paper", "damping": "critical", "friction": 0.05},
        "materials": [PAPER],
        "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1]},
                  {"name": "left", "point": [0, 0], "normal": [1, 0]},
                  {"name": "right", "point": [width, 0], "normal": [-1, 0]}],
        "generators": [dict(generator, material="soil", region=[[0, 0], [width, height]])],
    }


def column_scene(n: int, precision: str, R: float = 0.002, spacing: float = 1.02) -> dict:
    cols = math.ceil(math.sqrt(n))
    width = cols * 2 * R * spacing * 1.0001
    height = math.ceil(n / cols) * 2 * R * spacing * 1.0001
    return box_scene(f"bench_{n}", width, height,
                     {"kind": "spheres", "count": n, "radius": R, "spacing": spacing, "jitter": 0.3},
                     {"dt": 2e-6, "precision": precision, "seed": 1})


def settle(sim, dt: float):
    """Step until the fastest particle is below 0.02 m/s, at most 40 000 steps of dt."""
    for _ in range(40):
        sim.step(1000, dt=dt)
        if np.linalg.norm(sim.state()["v"], axis=1).max() < 0.02:
            break


def timed(sim, steps, dt):
    t = time.perf_counter()
    sim.step(steps, dt=dt)
    return sim.config.n * steps / (time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000])
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--precision", default="f32")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--mode", choices=["auto", "serial", "team", "parallel"], default="auto",
                    help="kernel path: by N (auto), or forced")
    args = ap.parse_args()
    print(f"taichidem {td.__version__}, taichi {__import__('taichi').__version__},"
          f" {platform.processor() or platform.machine()}, arch={args.arch}, {args.precision}")
    print(f"{'N':>7} {'mode':>8} {'pour ps/s':>11} {'collapse ps/s':>14} {'contacts/particle':>18}")
    for n in args.sizes:
        scene = td.Scene.from_dict(column_scene(n, args.precision))
        sim = td.Simulation(scene, arch=args.arch, kernel_path=None if args.mode == "auto" else args.mode)
        dt_fill = builder.resolve_dt(scene, sim.bodies, "auto")
        sim.step(1, dt=dt_fill)  # compile
        pour = timed(sim, args.steps, dt_fill)
        settle(sim, dt_fill)  # untimed: at most 40 000 steps of dt_fill (0.6 s)
        sim.remove_walls(["left", "right"])
        collapse = timed(sim, args.steps, 2e-6)
        z = 2 * len(sim.contacts()["i"]) / n
        mode = sim.path
        print(f"{n:>7} {mode:>8} {pour:>11.3e} {collapse:>14.3e} {z:>18.2f}", flush=True)


if __name__ == "__main__":
    main()
