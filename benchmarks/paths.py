"""The kernel paths side by side from the same states, in interleaved rounds, and what a
neighbour-list rebuild costs on each.

    python benchmarks/paths.py [--n 16000] [--steps 2000] [--rounds 2] [--out outputs/paths]
        [--paths serial team parallel] [--rebuild-cost]

Two states of an N-sphere column, saved once as checkpoints in --out: "hertz", the scene of
`vs_lammps.py` settled for 10 000 steps, and "paper", the column of `speed.py` (the paper's law)
settled until at rest; both with the side walls just removed, so what is timed is the start of
a collapse. Each variant loads a checkpoint in its own process, runs 200 steps (compile), then
times --steps steps: particle-steps per second and neighbour-list rebuilds per step. Variants:
serial, team with 1 thread (TAICHIDEM_THREADS=1: the two-pass overhead), team with every CPU,
parallel (one launch per step). All give bit-identical results (tests/test_dynamics.py).

--rebuild-cost: each path also runs with the lists rebuilt at every step (the rebuild test's
threshold set to zero, the lists' reach unchanged, so the same lists, only rebuilt more often).
With t the time of a step as it runs (r rebuilds per step) and t_every that of the run rebuilt at
every step (r_every rebuilds per step, measured: 1), a rebuild costs t_r = (t_every - t) /
(r_every - r) and a step without one t_f = t - r t_r; printed: t_r / t_f, the rebuild's cost in
force steps (LAMMPS: about 0.35, docs/performance.md). On the team and parallel paths a rebuild
includes the incoming lists posted and sorted and, on the team, the barriers of the sort.
"""
import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

VARIANTS = (("serial", "serial", None), ("team-1-thread", "team", "1"), ("team", "team", None),
            ("parallel", "parallel", None))


def make_states(n: int, out: Path) -> dict:
    from speed import column_scene, settle
    from vs_lammps import bench_scene

    import taichidem as td
    from taichidem import builder

    paths = {"hertz": out / f"hertz_{n}.npz", "paper": out / f"paper_{n}.npz"}
    if not paths["hertz"].exists():
        sim = td.Simulation(bench_scene(n, "f32"))
        sim.step(10000)
        sim.remove_walls(["left", "right"])
        sim.save(paths["hertz"])
    if not paths["paper"].exists():
        scene = td.Scene.from_dict(column_scene(n, "f32"))
        sim = td.Simulation(scene)
        dt_fill = builder.resolve_dt(scene, sim.bodies, "auto")
        settle(sim, dt_fill)
        sim.remove_walls(["left", "right"])
        sim.dt = 2e-6  # the paper's
        sim.save(paths["paper"])
    return paths


def child(checkpoint: str, kernel_path: str, steps: int, every: bool = False):
    import dataclasses

    import taichidem as td
    from taichidem.engine import integrate

    if every:  # the rebuild test with a zero threshold: any motion at all rebuilds the lists
        make = integrate.make
        integrate.make = lambda cfg, f: make(dataclasses.replace(cfg, skin=0.0), f)

    sim = td.Simulation.load(checkpoint, kernel_path=kernel_path)
    sim.step(200)
    builds = lambda: int(sim.fields.read(["list_builds"])["list_builds"][0])  # noqa: E731
    b0, t = builds(), time.perf_counter()
    sim.step(steps)
    rate = sim.config.n * steps / (time.perf_counter() - t)
    print(f"RESULT {rate:.6e} {(builds() - b0) / steps:.4f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default="outputs/paths")
    ap.add_argument("--paths", nargs="+", choices=[v[0] for v in VARIANTS],
                    default=[v[0] for v in VARIANTS], help="the variants to run")
    ap.add_argument("--rebuild-cost", action="store_true", help="also run each with a rebuild at every step")
    ap.add_argument("--child", nargs=4, metavar=("CHECKPOINT", "PATH", "STEPS", "EVERY"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args.child[0], args.child[1], int(args.child[2]), args.child[3] == "1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    states = make_states(args.n, out)
    print(f"N = {args.n}, {args.steps} steps from each state, {args.rounds} interleaved rounds, ps/s "
          f"({os.cpu_count()} CPUs)")
    variants = [v for v in VARIANTS if v[0] in args.paths]
    modes = (False, True) if args.rebuild_cost else (False,)
    rows = {}
    for r in range(args.rounds):
        for state, ck in states.items():
            for name, kernel_path, threads in variants:
                for every in modes:
                    env = dict(os.environ)
                    env.pop("TAICHIDEM_THREADS", None)
                    if threads:
                        env["TAICHIDEM_THREADS"] = threads
                    p = subprocess.run([sys.executable, __file__, "--child", str(ck), kernel_path, str(args.steps),
                                        str(int(every))], env=env, capture_output=True, text=True, check=True)
                    rate, builds = map(float, p.stdout.split("RESULT")[1].split())
                    rows.setdefault((state, name, every), []).append((rate, builds))
                    print(f"  round {r + 1} {state:>5} {name:>13}{' rebuilt every step' if every else '':>20}: "
                          f"{rate:.3e} ps/s, {builds:.3f} rebuilds per step", flush=True)
    print(f"{'state':>6} {'path':>13} {'median ps/s':>12} {'/ serial':>9}"
          + (f" {'rebuild / force step':>21}" if args.rebuild_cost else ""))
    for state in states:
        base = np.median([x[0] for x in rows.get((state, "serial", False), [(np.nan, 0)])])
        for name, _, _ in variants:
            m = np.median([x[0] for x in rows[(state, name, False)]])
            line = f"{state:>6} {name:>13} {m:>12.3e} {m / base:>8.2f}x"
            if args.rebuild_cost:  # per round (each round's pair ran back to back), then the median
                costs = []
                for (rate, r), (rate_every, r_every) in zip(rows[(state, name, False)], rows[(state, name, True)]):
                    t, t_every = 1.0 / rate, 1.0 / rate_every
                    t_r = (t_every - t) / (r_every - r)
                    costs.append(t_r / (t - r * t_r))
                line += f" {np.median(costs):>21.2f}  (rounds: {', '.join(f'{c:.2f}' for c in costs)})"
            print(line)


if __name__ == "__main__":
    main()
