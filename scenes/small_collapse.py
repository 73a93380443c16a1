"""A small collapse built through the Python API: a box of spheres or clusters settles, then its
side walls go. With a display (or --show) it opens a live window (space pauses, w removes the side
walls, s saves a frame, k shows the contact skeleton, Esc quits); headless (or --no-show) it runs
the two phases and renders collapse.mp4, skeleton.mp4 and stills into outputs/small_collapse_<kind>/.

    python scenes/small_collapse.py [--kind clusters|spheres] [--count 150] [--show | --no-show] [--out DIR]
                                    [--overwrite] [--duration S]

(--duration caps each phase at S s: a quick look; a second run into the same folder needs --overwrite.)

Smaller and coarser in time than the paper's cases (dt = "auto", 0.25 of the critical step, in both
phases) so that it runs in about a minute on a laptop's CPU.
"""
import argparse
import math
import sys

import numpy as np

import taichidem as td
from taichidem.live import main

SOIL = {"name": "soil", "density": 1909.9, "young_modulus": 4.0e6, "poisson_ratio": 0.28}  # paper Table 4.1


RADIUS = 0.002  # m, paper Table 4.1
SPACING = 1.1


def pour_height(kind: str, count: int, width_m: float) -> float:
    """The height of a region `width_m` wide that holds `count` grains on the builder's lattice
    (builder._pour: a pitch of SPACING x the diameter of the largest grain's bounding circle)."""
    from taichidem.builder import shape_members
    from taichidem.scene import Generator

    reach = max(float(np.linalg.norm(shape_members(s), axis=1).max()) for s in Generator().shapes)
    pitch = 2 * SPACING * RADIUS * ((reach if kind == "clusters" else 0.0) + 1)
    cols = max(1, int(width_m // pitch))
    return (math.ceil(count / cols) + 0.5) * pitch


def make_scene(kind: str = "clusters", count: int = 150, width_m: float = 0.08) -> td.Scene:
    # the pour region is as tall as the count needs (a fixed 0.4 m held 125 of the default 150
    # clusters); the grains fall from rest and settle in the first phase
    n = 3 * count if kind == "spheres" else count  # about as many particles as the clusters have
    top = max(0.4, pour_height(kind, n, width_m))
    grains = {"kind": kind, "count": n, "radius": RADIUS, "material": "soil",
              "region": [[0.0, 0.0], [width_m, top]], "spacing": SPACING, "jitter": 0.5}
    return td.Scene.from_dict({
        "simulation": {"dt": "auto", "seed": 2},
        "domain": {"min": [-1.0, -0.01], "max": [1.0 + width_m, top + 0.05]},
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
    # the scene is made inside main: a count it cannot pour is a one-line error (exit 2), as on the
    # command line; --help lists --kind and --count with main's options
    sys.exit(main(lambda: make_scene(args.kind, args.count), rest, parents=[p]))
