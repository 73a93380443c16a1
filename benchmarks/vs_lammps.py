"""taichidem against LAMMPS on the same scene, side by side in one run.

    python benchmarks/vs_lammps.py [--sizes 1000 16000] [--ranks 1 2] [--settle-steps 20000]
                                   [--collapse-steps 10000] [--arch cpu] [--out outputs/vs_lammps]

The scene (both codes): N spheres (R = 2 mm, the paper's material, Table 4.1) on a jittered square
lattice as wide as it is tall, in a box (floor, left and right walls); exact Hertz normal force
(LAMMPS `hertz/material`), a restitution dashpot e = 0.5 (`tsuji`, its coefficient matched to
taichidem's dashpot), Mindlin shear spring with Coulomb friction mu = 0.3 (`mindlin/force`),
gravity, velocity Verlet, the same dt ("auto": 0.25 of taichidem's critical estimate) and the
same neighbour skin (0.25 R). Two timed segments: "settle" (walls on, from the lattice) and
"collapse" (left and right walls removed). The deck is written by `taichidem.export.lammps_deck`
(what `taichidem export lammps` writes), from the very positions taichidem starts from.

Rates are particle-steps per second: N x steps / the stepping wall time (LAMMPS: its "Loop time";
taichidem: `Simulation.step` after one compile step). The physics cross-check compares, from
the final positions of both codes computed the same way (numpy): after settling, the column height
(99th percentile of y + R), the coordination number (particle pairs closer than R_i + R_j) and the
mean overlap; after the collapse, the front (largest x), the mean height and the coordination
number. Tolerances: settled, 2 % for the height and 10 % for the coordination number and the mean
overlap (set by the weight and the Hertz law); collapsing, 15 % for the front, 10 % for the mean
height and 20 % for the coordination number, and the mean overlap only reported (in a flowing
mass it is set by the collisions of the moment). A granular collapse is chaotic grain by grain
(the two codes differ in rounding, summation order and LAMMPS's sliding rule), so only the mass's
measures can agree.
"""
import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed import column_scene  # noqa: E402

import taichidem as td  # noqa: E402
from taichidem import builder  # noqa: E402
from taichidem.export import lammps_deck, read_dump  # noqa: E402

# relative tolerances per (segment, measure); None: reported only
TOL = {("settle", "height_m"): 0.02, ("settle", "coordination"): 0.10, ("settle", "mean_overlap_m"): 0.10,
       ("collapse", "front_m"): 0.15, ("collapse", "mean_height_m"): 0.10, ("collapse", "coordination"): 0.20,
       ("collapse", "mean_overlap_m"): None}


def bench_scene(n: int, precision: str) -> td.Scene:
    d = column_scene(n, precision)
    d["name"] = f"vs_lammps_{n}"
    d["simulation"].update(dt="auto", integrator="verlet")
    d["contact"] = {"normal": "hertz", "damping": "restitution", "restitution": 0.5, "friction": 0.3,
                    "damping_mass": "reduced"}
    return td.Scene.from_dict(d)


def measures(x, radius, walls_on: bool) -> dict:
    """Measures of the mass from positions alone (the same function for both codes)."""
    ov = []
    for a in range(0, len(x), 1000):  # all pairs in blocks of rows (numpy; N is at most tens of thousands)
        d = np.linalg.norm(x[a:a + 1000, None, :] - x[None, :, :], axis=2)
        o = radius[a:a + 1000, None] + radius[None, :] - d
        i, j = np.nonzero(o > -radius.max())
        keep = j > i + a
        ov.append(o[i[keep], j[keep]])
    ov = np.concatenate(ov)
    touching = ov > 0
    out = {"coordination": 2 * int(touching.sum()) / len(x),
           "mean_overlap_m": float(ov[touching].mean()) if touching.any() else 0.0}
    if walls_on:
        out["height_m"] = float(np.percentile(x[:, 1] + radius, 99))
    else:
        out["front_m"] = float(x[:, 0].max())
        out["mean_height_m"] = float(x[:, 1].mean())
    return out


def run_taichidem(scene, settle, collapse, arch):
    """In a child process: this process never starts Taichi, whose idle worker threads would
    otherwise take CPU from LAMMPS (benchmarks/NOTES.md, "Against LAMMPS", the pitfalls)."""
    import multiprocessing as mp  # noqa: PLC0415

    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(_taichidem_child, (scene.raw, scene.name, settle, collapse, arch))


def _taichidem_child(raw, name, settle, collapse, arch):
    scene = td.Scene.from_dict(raw, name=name)
    sim = td.Simulation(scene, arch=arch)
    n = sim.config.n
    sim.step(1)  # compile (not timed)
    t = time.perf_counter()
    sim.step(settle - 1)
    t_settle = time.perf_counter() - t
    st = sim.state()
    m1 = measures(st["x"], st["radius"], True)
    sim.remove_walls(["left", "right"])
    sim.step(1)
    t = time.perf_counter()
    sim.step(collapse - 1)
    t_coll = time.perf_counter() - t
    st = sim.state()
    m2 = measures(st["x"], st["radius"], False)
    return {"settle_ps_s": n * (settle - 1) / t_settle, "collapse_ps_s": n * (collapse - 1) / t_coll,
            "settle": m1, "collapse": m2, "mode": sim.path}


def run_lammps(scene, settle, collapse, ranks, work: Path):
    """Write the deck (settle, then remove the side walls and collapse) and run it on `ranks`."""
    b = builder.build(scene)
    dt = builder.resolve_dt(scene, b, None)
    info = lammps_deck(scene, work, bodies=b, dt=dt, steps=settle, dump_final="settled.dump")
    deck = info["deck"].read_text().splitlines()
    k = next(i for i, ln in enumerate(deck) if ln.startswith("write_dump"))
    deck[k + 1:k + 1] = [f"unfix wall_{w}_1" for w in ("left", "right")] + [
        f"run {collapse}", "write_dump all custom collapsed.dump id type radius x y vx vy omegaz modify sort id"]
    info["deck"].write_text("\n".join(deck) + "\n")
    cmd = ["lmp", "-in", info["deck"].name, "-log", "log.lammps", "-screen", "none", "-nocite"]
    if ranks > 1:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(ranks)] + cmd
    env = dict(os.environ, OMP_NUM_THREADS="1")
    res = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    log = (work / "log.lammps").read_text() if (work / "log.lammps").exists() else ""
    if res.returncode != 0:
        raise RuntimeError(f"lmp failed ({res.returncode}): {res.stdout[-2000:]} {res.stderr[-2000:]} {log[-2000:]}")
    loops = [float(m) for m in re.findall(r"Loop time of ([0-9.eE+-]+) on", log)]
    n = b.n
    s1, s2 = read_dump(work / "settled.dump"), read_dump(work / "collapsed.dump")
    lost = n - len(s2["x"])
    m1 = measures(np.c_[s1["x"], s1["y"]], s1["radius"], True)
    m2 = measures(np.c_[s2["x"], s2["y"]], s2["radius"], False)
    return {"settle_ps_s": n * settle / loops[0], "collapse_ps_s": n * collapse / loops[1],
            "settle": m1, "collapse": m2, "lost": lost}


def agree(a: dict, b: dict) -> list:
    rows = []
    for seg in ("settle", "collapse"):
        for key, va in a[seg].items():
            vb = b[seg][key]
            tol = TOL.get((seg, key))
            rel = abs(va - vb) / max(abs(vb), 1e-30)
            rows.append((seg, key, va, vb, rel, tol, tol is None or rel <= tol))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 16000])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="LAMMPS MPI ranks to run (each)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (taichidem, LAMMPS per rank count)")
    ap.add_argument("--settle-steps", type=int, default=20000)
    ap.add_argument("--collapse-steps", type=int, default=10000)
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--precision", default="f32")
    ap.add_argument("--out", default="outputs/vs_lammps")
    args = ap.parse_args()
    have_lmp = shutil.which("lmp") is not None
    print(f"taichidem {td.__version__} (taichi {'.'.join(map(str, __import__('taichi').__version__))}, "
          f"arch={args.arch}, {args.precision}) vs LAMMPS "
          f"{'(lmp found)' if have_lmp else '(lmp not found: apt-get install lammps)'}; "
          f"{platform.machine()}, {os.cpu_count()} cores")
    results = []
    for n in args.sizes:
        scene = bench_scene(n, args.precision)
        dt = builder.resolve_dt(scene, builder.build(scene), None)
        print(f"\nN = {n}: dt = {dt:.3g} s, settle {args.settle_steps} steps, collapse {args.collapse_steps} "
              f"steps, {args.rounds} interleaved rounds")
        rounds = []
        for r in range(args.rounds):
            ours = run_taichidem(scene, args.settle_steps, args.collapse_steps, args.arch)
            row = {"taichidem": ours, "lammps": {}}
            line = (f"  round {r + 1}: taichidem ({ours['mode']}) {ours['settle_ps_s']:.3e}"
                    f" / {ours['collapse_ps_s']:.3e}")
            if have_lmp:
                for k in args.ranks:
                    lam = run_lammps(scene, args.settle_steps, args.collapse_steps, k,
                                     Path(args.out) / f"n{n}_ranks{k}")
                    row["lammps"][k] = lam
                    line += (f"; LAMMPS {k} rank{'s' if k > 1 else ''} {lam['settle_ps_s']:.3e}"
                             f" / {lam['collapse_ps_s']:.3e}")
                    if lam["lost"]:
                        line += f" ({lam['lost']} lost)"
            print(line + "  (settle / collapse ps/s)", flush=True)
            rounds.append(row)
        med = lambda xs: float(np.median(xs))  # noqa: E731
        summary = {"n": n, "dt_s": dt, "rounds": rounds,
                   "taichidem": {seg: med([r["taichidem"][f"{seg}_ps_s"] for r in rounds])
                                 for seg in ("settle", "collapse")}}
        print(f"  median  taichidem: settle {summary['taichidem']['settle']:.3e},"
              f" collapse {summary['taichidem']['collapse']:.3e} ps/s")
        if have_lmp:
            summary["lammps"] = {}
            for k in args.ranks:
                lam = {seg: med([r["lammps"][k][f"{seg}_ps_s"] for r in rounds]) for seg in ("settle", "collapse")}
                ratio = {seg: med([r["taichidem"][f"{seg}_ps_s"] / r["lammps"][k][f"{seg}_ps_s"] for r in rounds])
                         for seg in ("settle", "collapse")}
                summary["lammps"][k] = {"rate": lam, "ratio": ratio}
                print(f"  median  LAMMPS {k} rank{'s' if k > 1 else ''}: settle {lam['settle']:.3e}, collapse "
                      f"{lam['collapse']:.3e} ps/s; taichidem / LAMMPS (median of the rounds' ratios): settle "
                      f"{ratio['settle']:.2f}x, collapse {ratio['collapse']:.2f}x")
            ours, ref = rounds[0]["taichidem"], rounds[0]["lammps"][args.ranks[0]]
            print(f"  cross-check, round 1 (taichidem vs LAMMPS {args.ranks[0]}"
                  f" rank{'s' if args.ranks[0] > 1 else ''}):")
            checks = agree(ours, ref)
            for seg, key, va, vb, rel, tol, ok in checks:
                lim = f"tol {tol:.0%}" if tol else "reported"
                print(f"    {seg:9s} {key:15s} {va:.4g} vs {vb:.4g}  ({rel:.1%}, {lim}) {'ok' if ok else 'DIFFERS'}")
            summary["agree"] = all(c[-1] for c in checks)
        results.append(summary)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "vs_lammps.json").write_text(json.dumps(results, indent=1, default=str))


if __name__ == "__main__":
    main()
