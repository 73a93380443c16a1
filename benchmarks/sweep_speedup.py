"""What a second Dask worker buys: the same sweep on 1 worker and on 2, side by side.

    python benchmarks/sweep_speedup.py [SCENE] [--workers 1 2] [--set KEY=VALUE ...] [--keep DIR]

Runs `taichidem sweep SCENE` (its [sweep] table; default the 6-run small collapse) into a fresh
temporary folder once per worker count, in turn, and prints the wall times and the speed-up over
the first. Each run is its own process at one thread, so on a machine of N cores up to N workers
should scale, less the per-run process start (Python, Taichi's import and its kernel cache) and
the runs' unequal lengths (the last run of a sweep can leave a worker idle). --keep DIR keeps
the last sweep's folder (its sweep.csv and runs) in DIR.
"""
import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scene", nargs="?", default=str(ROOT / "scenes" / "small_collapse.toml"))
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--set", action="append", default=[], help="a scene override for every run")
    p.add_argument("--keep", help="copy the last sweep's folder here")
    args = p.parse_args()
    times = {}
    for n in args.workers:
        with tempfile.TemporaryDirectory() as out:
            cmd = [sys.executable, "-m", "taichidem", "sweep", args.scene, "--workers", str(n), "--out", out,
                   "--quiet", *(a for s in args.set for a in ("--set", s))]
            t0 = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True)
            times[n] = time.perf_counter() - t0
            if done.returncode:
                sys.exit(f"sweep failed ({done.returncode}): {done.stderr.strip().splitlines()[-1]}")
            print(f"{n} worker{'s' if n > 1 else ' '}: {times[n]:7.1f} s   {done.stdout.strip().splitlines()[-1]}")
            if args.keep and n == args.workers[-1]:
                shutil.copytree(out, args.keep, dirs_exist_ok=True)
    first = args.workers[0]
    for n in args.workers[1:]:
        print(f"speed-up of {n} workers over {first}: {times[first] / times[n]:.2f}x")


if __name__ == "__main__":
    main()
