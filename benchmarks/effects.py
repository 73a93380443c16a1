"""What each effect costs: particle-steps per second with it on and off, side by side in one run.

    python benchmarks/effects.py [--clusters 1000] [--steps 3000] [--no-protocol]
        [--kernel-path serial|team|parallel]

Stepping (`Simulation.step`, compile excluded): a column of clusters of the paper's material
(Case2's generator, its shapes) is poured for 4 000 steps at dt = "auto"; from that one state each
variant (the scene with one effect switched off, `[effects]`) runs --steps steps at the same dt.
A switched-off effect compiles away (`ti.static` on the frozen Config: no kernel code, no field),
so "off" measures what the effect costs; "bonds on, no clusters" is a spheres-only scene with
`bonds = true` against `false`: an effect a scene does not use costs nothing. The physics beyond
the paper, each against the same scene without it: rolling resistance (mu_r = 0.1) on a pile of
spheres, breakable bonds (strengths no stress reaches: the test's cost) on the clusters, and rigid
clumps against bonded clusters of the same shapes (each from its own pour, at the clusters' dt;
the dt = "auto" each gets is printed too).

Each row: --rounds pairs (on, off) measured back to back, medians (the VM's speed swings within
minutes: benchmarks/NOTES.md). Protocol (`Simulation.run`: particles x steps / the run's whole wall
time): 2 000 spheres, 0.05 s of
collapse at the paper's dt, with the history probes (a row every 1e-3 s: kinetic energy,
contacts, the probe particle's forces) against one row per 1 s, and with rendering (two movies at
50 frames per simulated s, needs Vulkan) against without.
"""
import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed import box_scene, column_scene  # noqa: E402

import taichidem as td  # noqa: E402


def cluster_scene(count: int) -> dict:
    R = 0.002
    pitch = 2 * 3.6 * R * 1.05  # (a bit more than) the bounding circle of the largest shape, spacing 1.05
    cols = max(4, int(math.sqrt(count)))
    width, height = cols * pitch * 1.001, math.ceil(count / cols) * pitch * 1.001
    return box_scene("effects_clusters", width, height,
                     {"kind": "clusters", "count": count, "radius": R, "spacing": 1.05},
                     {"dt": "auto", "seed": 1}, side=2.0, top=1.3)


KERNEL_PATH = None  # --kernel-path: None lets each Simulation choose by its particle count


def simulation(scene) -> td.Simulation:
    return td.Simulation(scene, kernel_path=KERNEL_PATH)


def with_effects(d: dict, **effects) -> td.Scene:
    d = dict(d, effects=dict(d.get("effects", {}), **effects))
    return td.Scene.from_dict(d)


def load_state(npz):
    import json  # noqa: PLC0415

    with np.load(npz) as z:
        arrays = {k[len("field_"):]: z[k] for k in z.files if k.startswith("field_")}
        dt = json.loads(str(z["meta"]))["dt"]
    arrays["rebuild"] = np.ones(1, dtype=np.int32)  # lists for each variant's rules (bonds off: members meet)
    return arrays, dt


def rate(sim, state, steps):
    """Steps `sim` from `state` (arrays, dt): particle-steps per second."""
    arrays, dt = state
    sim.fields.write(arrays)
    sim.step(1, dt=dt)
    t = time.perf_counter()
    sim.step(steps, dt=dt)
    return sim.config.n * steps / (time.perf_counter() - t)


def interleaved(make_on, make_off, measure, rounds):
    """Median over rounds of on and off measured back to back, and the median of their ratios:
    this VM's speed swings within minutes, so only neighbours in time compare (benchmarks/NOTES.md,
    "Whole-step figures on the team path", effects.py)."""
    on_sim, off_sim = make_on(), make_off()
    ons, offs = [], []
    for _ in range(rounds):
        ons.append(measure(on_sim))
        offs.append(measure(off_sim))
    ratio = float(np.median([b / a for a, b in zip(ons, offs)]))
    return float(np.median(ons)), float(np.median(offs)), ratio


def stepping_rows(count, steps, rounds, tmp):
    base = cluster_scene(count)
    sim = simulation(td.Scene.from_dict(base))
    sim.step(4000)
    sim.save(Path(tmp) / "poured.npz")
    state = load_state(Path(tmp) / "poured.npz")
    n = sim.config.n
    rows = []
    for eff in ("friction", "rotation", "damping", "bonds"):
        on, off, ratio = interleaved(lambda: simulation(td.Scene.from_dict(base)),
                                     lambda eff=eff: simulation(with_effects(base, **{eff: False})),
                                     lambda s: rate(s, state, steps), rounds)
        rows.append((f"{eff} ({n} particles in {count} clusters)", on, off, ratio))
    # an effect the scene does not use: bonds in a spheres-only scene (the same compiled kernels)
    sph = column_scene(4 * count, "f32")
    sph["simulation"]["dt"] = "auto"
    s2 = simulation(td.Scene.from_dict(sph))
    s2.step(4000)
    s2.save(Path(tmp) / "spheres.npz")
    st2 = load_state(Path(tmp) / "spheres.npz")
    on, off, ratio = interleaved(lambda: simulation(with_effects(sph, bonds=True)),
                                 lambda: simulation(with_effects(sph, bonds=False)),
                                 lambda s: rate(s, st2, steps), rounds)
    rows.append((f"bonds on, no clusters ({4 * count} spheres)", on, off, ratio))
    return rows


def poured(d: dict, tmp, name: str):
    """A Simulation of scene dict d after 4 000 steps of its pour, and that state (to restart from)."""
    sim = simulation(td.Scene.from_dict(d))
    sim.step(4000)
    sim.save(Path(tmp) / f"{name}.npz")
    return load_state(Path(tmp) / f"{name}.npz")


def new_physics_rows(count, steps, rounds, tmp):
    """Rolling resistance (mu_r = 0.1, against the same scene without it) on a pile of 4 x count
    spheres, and breakable bonds (strengths of 1e30 Pa, so that none breaks: the test's cost alone)
    on the clusters, each from one poured state."""
    sph = column_scene(4 * count, "f32")
    sph["simulation"]["dt"] = "auto"
    rolling = dict(sph, contact=dict(sph["contact"], rolling_friction=0.1))
    st = poured(sph, tmp, "spheres_r")
    on, off, ratio = interleaved(lambda: simulation(td.Scene.from_dict(rolling)),
                                 lambda: simulation(td.Scene.from_dict(sph)),
                                 lambda s: rate(s, st, steps), rounds)
    rows = [(f"rolling resistance, mu_r = 0.1 ({4 * count} spheres)", on, off, ratio)]
    clusters = cluster_scene(count)
    breakable = dict(clusters, bonds={"tensile_strength": 1e30, "shear_strength": 1e30})
    st = poured(clusters, tmp, "clusters_b")
    on, off, ratio = interleaved(lambda: simulation(td.Scene.from_dict(breakable)),
                                 lambda: simulation(td.Scene.from_dict(clusters)),
                                 lambda s: rate(s, st, steps), rounds)
    n = simulation(td.Scene.from_dict(clusters)).config.n
    rows.append((f"breakable bonds, none breaking ({n} particles in {count} clusters)", on, off, ratio))
    return rows


def representation_rows(count, steps, rounds, tmp):
    """Clumps against bonded clusters of the same shapes (the same pour, seed and count): stepping
    at the clusters' dt ("on" = clumps, "off" = clusters, so the last column is what clumps cost
    over clusters), and the dt = "auto" each gets."""
    clusters = cluster_scene(count)
    clumps = dict(clusters, generators=[dict(clusters["generators"][0], kind="clumps")])
    st_cl, st_ck = poured(clusters, tmp, "clusters"), poured(clumps, tmp, "clumps")
    dt = st_cl[1]
    on, off, ratio = interleaved(lambda: simulation(td.Scene.from_dict(clumps)),
                                 lambda: simulation(td.Scene.from_dict(clusters)),
                                 lambda s: rate(s, (st_ck[0] if s.config.clumps else st_cl[0], dt), steps), rounds)
    n = simulation(td.Scene.from_dict(clumps)).config.n
    return [(f"clumps (on) vs bonded clusters (off), {n} particles in {count} grains, the same dt; "
             f"dt auto {st_ck[1]:.3g} s vs {st_cl[1]:.3g} s", on, off, ratio)]


def protocol_rows(rounds, tmp):
    d = column_scene(2000, "f32")
    d["phases"] = [{"name": "collapse", "remove_walls": ["left", "right"], "duration": 0.05,
                    "initial_state": True}]
    counter = iter(range(10 ** 6))

    def run(output):
        sc = td.Scene.from_dict(dict(d, output=dict({"checkpoint_every_wall_s": 1e6}, **output)))
        s = simulation(sc).run(Path(tmp) / f"run_{next(counter)}", render=output.get("render", False))
        return s["particles"] * s["steps"] / s["wall_time_s"]  # the whole run, not just stepping

    rows = []
    run({"history_interval": 1e-3})  # compile once (not counted)
    on, off, ratio = interleaved(lambda: {"history_interval": 1e-3}, lambda: {"history_interval": 1.0}, run, rounds)
    rows.append(("history probes (a row every 1e-3 s vs every 1 s), 2 000 spheres", on, off, ratio))
    try:
        from taichidem.render import check_vulkan  # noqa: PLC0415

        check_vulkan()
        run({"render": True})
        on, off, ratio = interleaved(lambda: {"render": True}, lambda: {}, run, rounds)
        rows.append(("rendering (2 movies, 50 frames per simulated s), 2 000 spheres", on, off, ratio))
    except Exception as e:  # noqa: BLE001
        print(f"(rendering row skipped: {e})")
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clusters", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=5, help="on/off pairs measured back to back")
    ap.add_argument("--no-protocol", action="store_true")
    ap.add_argument("--kernel-path", choices=["serial", "team", "parallel"],
                    help="every Simulation on this path (default: each chooses by its particle count)")
    args = ap.parse_args()
    global KERNEL_PATH
    KERNEL_PATH = args.kernel_path
    with tempfile.TemporaryDirectory() as tmp:
        rows = stepping_rows(args.clusters, args.steps, args.rounds, tmp)
        rows += new_physics_rows(args.clusters, args.steps, args.rounds, tmp)
        rows += representation_rows(args.clusters, args.steps, args.rounds, tmp)
        if not args.no_protocol:
            rows += protocol_rows(args.rounds, tmp)
    print(f"medians of {args.rounds} back-to-back on/off pairs, kernel path: {args.kernel_path or 'by N'}")
    print("| effect | on (ps/s) | off (ps/s) | what the effect costs: median of off / on, - 1 |")
    print("| --- | --- | --- | --- |")
    for name, on, off, ratio in rows:
        print(f"| {name} | {on:.3e} | {off:.3e} | {ratio - 1:+.0%} |")


if __name__ == "__main__":
    main()
