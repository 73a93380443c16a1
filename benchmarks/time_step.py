"""Two checks behind dt = "auto" (builder.impact_dt, IMPACT_RESOLUTION; benchmarks/NOTES.md,
"Impact resolution"):

    python benchmarks/time_step.py

1. The energy an undamped rebound gains under the paper's incremental law: one paper sphere onto
   a wall at 10 m/s, no damping, no friction, f64, with dt set so that one step's approach v dt is
   0.1, 0.05 and 0.025 of the impact's largest overlap (builder.impact_overlap), against the
   estimate 0.8 v dt / delta.
2. What taking a fall over the domain's height as the impact speed would cost: the critical
   estimate of the paper's scenes as they are, and with v = sqrt(2 g H) on the walls and twice it
   between pairs.
"""
import math

import taichidem as td
from taichidem import builder

SOIL = {"name": "soil", "density": 1909.9, "young_modulus": 4.0e6, "poisson_ratio": 0.28}
R, V = 0.002, 10.0  # m, m/s


def rebound_gain(fraction: float) -> tuple:
    d = {"simulation": {"dt": 1e-6, "precision": "f64", "gravity": [0, 0]},
         "domain": {"min": [-0.05, -0.05], "max": [0.05, 0.05]},
         "contact": {"normal": "paper", "damping": "none", "friction": 0.0, "max_overlap": 1.0},
         "materials": [SOIL], "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1]}],
         "particles": [{"x": 0.0, "y": 1.001 * R, "vy": -V, "radius": R, "material": "soil"}]}
    sc = td.Scene.from_dict(d)
    b = builder.build(sc)
    delta = builder.impact_overlap(float(b.mass[0]), 1.0 / float(b.compliance[0]), R, V, "paper")
    dt = fraction * delta / V
    sim = td.Simulation(sc.with_overrides([f"simulation.dt={dt!r}"]))
    e0 = sim.kinetic_energy()
    sim.step(round(5e-4 / sim.dt))  # the impact is over
    return dt, sim.kinetic_energy() / e0 - 1


def fall_estimate(path: str) -> tuple:
    sc = td.load_scene(path)
    b = builder.build(sc)
    height = sc.domain.max[1] - sc.domain.min[1]
    v = math.sqrt(2 * 9.81 * height)
    as_is = builder.critical_dt(sc, b)
    real = builder.impact_speeds
    builder.impact_speeds = lambda scene, bodies: {"v0": v, "pair": 2 * v, "wall": v}
    try:
        fall = builder.critical_dt(sc, b)
    finally:
        builder.impact_speeds = real
    return height, v, as_is, fall


if __name__ == "__main__":
    print("| v dt / delta | dt (s) | energy gained | 0.8 v dt / delta |")
    print("| --- | --- | --- | --- |")
    for f in (0.1, 0.05, 0.025):
        dt, gain = rebound_gain(f)
        print(f"| {f} | {dt:.3g} | {gain:+.2%} | {0.8 * f:.1%} |", flush=True)
    print("\n| scene | domain height (m) | fall speed (m/s) | estimate as is (s) | with the fall (s) | ratio |")
    print("| --- | --- | --- | --- | --- | --- |")
    for case in ("case1_spheres", "case2_clusters"):
        h, v, as_is, fall = fall_estimate(f"scenes/{case}.toml")
        print(f"| {case} | {h:.3g} | {v:.3g} | {as_is:.3g} | {fall:.3g} | {as_is / fall:.2f}x |", flush=True)
