"""Pictures out of frames: PNG sequences, mp4 movies, GIF previews, and the side-by-side figures
and probe charts of `taichidem compare`. Nothing Taichi here: frames are uint8 (H, W, 3) arrays.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

GIF_WIDTH_PX = 480
# x264's "veryfast" preset: about a third of the default's CPU, which on a 2-core machine the
# encoder takes from the simulation; the files are as small for these flat-coloured frames
X264_FAST = ["-preset", "veryfast"]
GIF_MAX_FRAMES = 60


def mp4_writer(path, fps: float):
    """An H.264 mp4 writer (imageio-ffmpeg) at fps frames per second of playback."""
    import imageio.v2 as imageio

    return imageio.get_writer(path, fps=fps, codec="libx264", quality=7, pixelformat="yuv420p",
                              macro_block_size=16, ffmpeg_log_level="error", output_params=X264_FAST)


def save_png(path, rgb):
    from PIL import Image

    Image.fromarray(rgb).save(path, compress_level=1)


class FrameSink:
    """One stream of frames to `<name>.mp4` (libx264, `movie_fps` frames per second of playback),
    optionally `frames/<name>_00000.png`... and a small `<name>.gif` preview."""

    def __init__(self, out_dir, name: str, movie_fps: float, keep_frames: bool = True, gif: bool = False,
                 resume: int = 0):
        """resume: a resumed run's movie starts with the first `resume` PNG frames already on disk
        (those there are: with frames = false, it starts afresh at the resume point)."""
        self.out, self.name, self.fps = Path(out_dir), name, movie_fps
        self.keep_frames, self.gif = keep_frames, gif
        if keep_frames:
            (self.out / "frames").mkdir(parents=True, exist_ok=True)
        self.count = 0
        self._small = []
        self._writer = mp4_writer(self.out / f"{name}.mp4", movie_fps)
        if resume:
            from PIL import Image

            for k in range(resume):
                png = self._png(k)
                if png.exists():
                    self._encode(np.asarray(Image.open(png).convert("RGB")))
            self.count = resume

    def _png(self, k):
        return self.out / "frames" / f"{self.name}_{k:05d}.png"

    def add(self, rgb: np.ndarray):
        self._encode(rgb)
        if self.keep_frames:
            save_png(self._png(self.count), rgb)
        self.count += 1

    def _encode(self, rgb):
        self._writer.append_data(rgb)
        if self.gif:
            self._small.append(_shrink(rgb, GIF_WIDTH_PX))

    def close(self):
        self._writer.close()
        if self.gif and self._small:
            step = max(1, -(-len(self._small) // GIF_MAX_FRAMES))  # ceil: at most GIF_MAX_FRAMES frames
            write_gif(self.out / f"{self.name}.gif", self._small[::step] + [self._small[-1]], step / self.fps)


def write_gif(path, frames, seconds_per_frame: float):
    from PIL import Image

    ims = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames]
    ims[0].save(path, save_all=True, append_images=ims[1:], duration=int(1000 * seconds_per_frame), loop=0,
                optimize=True)


def _shrink(rgb, width):
    from PIL import Image

    h, w = rgb.shape[:2]
    if w <= width:
        return rgb
    return np.asarray(Image.fromarray(rgb).resize((width, max(1, round(h * width / w))), Image.BILINEAR,
                                                  reducing_gap=2.0))


def read_movie(path) -> list:
    import imageio.v2 as imageio

    with imageio.get_reader(path) as r:
        return [np.asarray(f) for f in r]


def _label(rgb, text):
    """A white strip above the picture with its label."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = rgb.shape[:2]
    font = ImageFont.load_default(size=18)
    im = Image.new("RGB", (w, h + 26), (255, 255, 255))
    im.paste(Image.fromarray(rgb), (0, 26))
    ImageDraw.Draw(im).text((w // 2, 4), text, fill=(0, 0, 0), font=font, anchor="ma")
    return np.asarray(im)


def stack(pictures, labels) -> np.ndarray:
    """Pictures one above the other (wide frames, as the paper's are), each labelled, padded to the
    widest; the height is a multiple of 16 (for video)."""
    rows = [_label(p, t) for p, t in zip(pictures, labels)]
    w = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, w - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    out = np.concatenate(rows, axis=0)
    pad = (-out.shape[0]) % 16
    return np.pad(out, ((0, pad), (0, (-w) % 16), (0, 0)), constant_values=255)


def stack_images(paths, labels, out_path):
    from PIL import Image

    save_png(out_path, stack([np.asarray(Image.open(p).convert("RGB")) for p in paths], labels))


def stack_movies(paths, labels, out_path, fps: float, gif_path=None):
    """One movie of several, frame by frame; a shorter one holds its last frame. gif_path: also a
    small GIF preview."""
    movies = [read_movie(p) for p in paths]
    n = max(len(m) for m in movies)
    step = max(1, -(-n // GIF_MAX_FRAMES))
    small = []
    with mp4_writer(out_path, fps) as w:
        for k in range(n):
            frame = stack([m[min(k, len(m) - 1)] for m in movies], labels)
            w.append_data(frame)
            if gif_path is not None and (k % step == 0 or k == n - 1):
                small.append(_shrink(frame, 2 * GIF_WIDTH_PX))
    if gif_path is not None:
        write_gif(gif_path, small, step / fps)
    return n


def read_history(path) -> dict:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    return {k: (v if k == "phase" else np.array(v, dtype=float)) for k, v in cols.items()}


def probe_chart(histories, labels, out_path, start_times=None):
    """The paper's figs 4.6/4.7: the normal contact forces on the probe particle (bottom centre of
    the initial mass) against time, one panel per run, on a shared force axis. The largest and the
    smallest of its contact and bond forces at each history row; below zero is tension."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(histories), 1, figsize=(8, 2.6 * len(histories)), sharex=True, sharey=True,
                             squeeze=False)
    for ax, h, label, t0 in zip(axes[:, 0], histories, labels, start_times or [0.0] * len(histories)):
        keep = np.isfinite(h["probe_max_normal_force_N"])
        t = h["time_s"][keep] - t0
        ax.plot(t, h["probe_max_normal_force_N"][keep], lw=0.8, color="#c01a1a", label="largest")
        ax.plot(t, h["probe_min_normal_force_N"][keep], lw=0.8, color="#1a4dd8", label="smallest (< 0: tension)")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title(label, fontsize=10)
        ax.set_ylabel("normal force (N)")
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time since the initial state (s)" if start_times else "time (s)")
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)


SNAPSHOT_TIMES_S = (0.0, 0.1, 0.2, 0.4, 0.8)  # after the initial state, for the collapse figure


def snapshot_strip(run_dirs, labels, fps: float, out_path, times=SNAPSHOT_TIMES_S, width_px: int = 640) -> bool:
    """The paper's figs 4.3/4.4: frames of each run at a few times after the initial state, one
    column per run, one row per time (the last frame where a run ended earlier)."""
    from PIL import Image

    columns = []
    for d, label in zip(run_dirs, labels):
        frames = sorted((Path(d) / "frames").glob("collapse_*.png"))
        if not frames:
            return False
        picks = sorted({min(round(t * fps), len(frames) - 1) for t in times})  # a run that ended: its last
        rows = [_shrink(np.asarray(Image.open(frames[k]).convert("RGB")), width_px) for k in picks]
        columns.append(stack(rows, [f"{label}, initial state + {k / fps:g} s" for k in picks]))
    h = max(c.shape[0] for c in columns)
    columns = [np.pad(c, ((0, h - c.shape[0]), (0, 8), (0, 0)), constant_values=255) for c in columns]
    save_png(out_path, np.concatenate(columns, axis=1))
    return True


def compare_figures(run_dirs, labels, out_dir, fps: float, movie_fps: float, start_times) -> list:
    """The side-by-side pictures of `taichidem compare` from what two runs left; returns
    (file, what) for each written, and (None, why) for each that could not be made."""
    out = Path(out_dir)
    done = []
    for still, name, what in (("initial.png", "comparison_initial.png", "initial states (fig 4.2)"),
                              ("final.png", "comparison_final.png", "final states"),
                              ("skeleton.png", "comparison_skeleton.png", "contact skeletons at the end (fig 4.5)")):
        paths = [Path(d) / still for d in run_dirs]
        if all(p.exists() for p in paths):
            stack_images(paths, labels, out / name)
            done.append((out / name, what))
        else:
            done.append((None, f"{what}: no {still} in both runs (run them with --render)"))
    movies = [Path(d) / "collapse.mp4" for d in run_dirs]
    if all(p.exists() for p in movies):
        stack_movies(movies, labels, out / "comparison.mp4", movie_fps, gif_path=out / "comparison.gif")
        done.append((out / "comparison.mp4", "the collapse side by side (figs 4.3/4.4), and comparison.gif"))
    else:
        done.append((None, "comparison.mp4: no collapse.mp4 in both runs (run them with --render)"))
    if snapshot_strip(run_dirs, labels, fps, out / "comparison_collapse.png"):
        done.append((out / "comparison_collapse.png", "the collapse at a few times (figs 4.3/4.4)"))
    hist = [Path(d) / "history.csv" for d in run_dirs]
    if all(p.exists() for p in hist):
        probe_chart([read_history(p) for p in hist], labels, out / "comparison_probe_forces.png", start_times)
        done.append((out / "comparison_probe_forces.png", "normal force on the bottom probe particle (figs 4.6/4.7)"))
    return done
