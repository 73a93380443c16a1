"""What x264's "veryfast" preset (media.X264_FAST) saves against its default: a run's PNG frames
encoded into an mp4 by media.Mp4Writer with each preset, interleaved; the encoder's CPU time
(the ffmpeg child's user + system), the wall time and the file's size (benchmarks/NOTES.md,
"Rendering cost").

    python benchmarks/x264_preset.py outputs/case1_spheres/frames [--glob "collapse_*.png"] [--rounds 3]

The frames come from a rendered run (`make demo`, or `taichidem run SCENE --render`).
"""
import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from taichidem import media

PRESETS = (("default (medium)", []), ("veryfast", ["-preset", "veryfast"]))

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("frames", help="a folder of a run's PNG frames")
    ap.add_argument("--glob", default="collapse_*.png")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    imgs = [np.asarray(Image.open(p).convert("RGB")) for p in sorted(Path(args.frames).glob(args.glob))]
    if not imgs:
        raise SystemExit(f"no {args.glob} in {args.frames}")
    print(f"{len(imgs)} frames of {imgs[0].shape[1]} x {imgs[0].shape[0]} px")
    kept = media.X264_FAST
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, preset in PRESETS:
                media.X264_FAST = preset
                path = Path(tmp) / "movie.mp4"
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                t = time.perf_counter()
                with media.Mp4Writer(path, 50) as w:
                    for im in imgs:
                        w.append_data(im)
                wall = time.perf_counter() - t
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
                print(f"round {r + 1} {name:17s} encoder CPU {cpu:.2f} s, wall {wall:.2f} s, "
                      f"{os.path.getsize(path) / 1e3:.0f} kB", flush=True)
    media.X264_FAST = kept
