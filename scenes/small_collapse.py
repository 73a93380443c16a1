"""A small collapse built through the Python API: a box of spheres or clusters settles, then its
side walls go. With a display (or --show) it opens a live window (space pauses, w removes the side
walls, s saves a frame, k shows the contact skeleton, Esc quits); headless (or --no-show) it runs
the two phases and renders collapse.mp4, skeleton.mp4 and stills into outputs/small_collapse_<kind>/.

    python scenes/small_collapse.py [--kind clusters|spheres] [--count 150] [--show | --no-show] [--out DIR]

Smaller and coarser in time than the paper's cases (dt = "auto", 0.25 of the critical step, in both
phases) so that it runs in about a minute on a laptop's CPU.
"""
import argparse
import sys

import taichidem as td
from taichidem.live import main

SOIL = {"name": "soil", "density": 1909.9, "young_modulus": 4.0e6, "poisson_ratio": 0.28}  # paper Table 4.1


def make_scene(kind: str = "clusters", count: int = 150, width_m: float = 0.08) -> td.Scene:
    grains = {"kind": kind, "count": count, "radius": 0.002, "material": "soil",
              "region": [[0.0, 0.0], [width_m, 0.4]], "spacing": 1.1, "jitter": 0.5}
    if kind == "spheres":
        grains["count"] = 3 * count  # about as many particles as the clusters have
    return td.Scene.from_dict({
        "simulation": {"dt": "auto", "seed": 2},
        "domain": {"min": [-1.0, -0.01], "max": [1.0 + width_m, 0.45]},
        "contact": {"normal": "paper", "damping": "critical", "friction": 0.05},
        "materials": [SOIL],
        "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1]},
                  {"name": "left", "point": [0, 0], "normal": [1, 0]},
                  {"name": "right", "point": [width_m, 0], "normal": [-1, 0]}],
        "generators": [grains],
        "phases": [{"name": "fill", "until": "rest", "duration": 1.0, "initial_state": True},
                   {"name": "collapse", "remove_walls": ["left", "right"], "until": "rest", "duration": 1.0}],
        "output": {"render": True, "fps": 50, "view": [[-0.3, -0.01], [0.38, 0.15]], "width_px": 960},
    }, name=f"small_collapse_{kind}")


if __name__ == "__main__":
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--kind", choices=["spheres", "clusters"], default="clusters")
    p.add_argument("--count", type=int, default=150, help="clusters (spheres: 3x as many)")
    args, rest = p.parse_known_args()
    sys.exit(main(make_scene(args.kind, args.count), rest))
