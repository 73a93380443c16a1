"""Pictures out of frames: PNG sequences, mp4 movies, GIF previews, and the side-by-side figures
and probe charts of `taichidem compare`. Nothing Taichi here: frames are uint8 (H, W, 3) arrays.
"""
from __future__ import annotations

import csv
import os
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np

from .errors import RenderError

GIF_WIDTH_PX = 480
# x264's "veryfast" preset: less CPU than the default (CPU the encoder takes from the simulation on
# a 2-core machine) for files as small with these flat-coloured frames (benchmarks/NOTES.md,
# "Rendering cost")
X264_FAST = ["-preset", "veryfast"]
X264_CRF = 15  # imageio's quality 7 of 10, what the movies were made with before
GIF_MAX_FRAMES = 60
# libx264 refuses a side over 16384 px ("invalid width x height"); the renderer keeps frames far
# below (render.MAX_SIDE_PX); `compare` stacks two frames, which it shrinks to fit (`fit_movie`)
X264_MAX_SIDE_PX = 16384
# H.264's largest level (6.2) holds 139264 macroblocks of 16 x 16 px a frame (8192 x 4352): what
# players decode; the renderer's pixel bound (render.MAX_PIXELS), and the stacked movies'
H264_MAX_PIXELS = 139264 * 256


def _partial(path: Path) -> Path:
    """Where `path` is written before it is complete (renamed to `path` then): a crash never leaves
    a truncated file under the final name. The same pattern as protocol.write_atomic's."""
    return path.with_name(f".{path.name}.tmp")


class Mp4Writer:
    """H.264 mp4 (libx264, yuv420p, `movie_fps` frames per second of playback) through ffmpeg
    (imageio-ffmpeg's binary), written to a hidden partial file and renamed to `path` by `close()`.
    ffmpeg's messages are kept, not printed: a movie that cannot be encoded (ffmpeg fails, or an
    empty file) is a RenderError of one line, never an empty file and exit 0."""

    def __init__(self, path, fps: float):
        self.path = Path(path)
        self.tmp = _partial(self.path)
        self.fps = fps
        self.size = None
        self.frames = 0
        self._p = None
        self._log = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def _open(self, w: int, h: int):
        import imageio_ffmpeg

        self.size = (w, h)
        fps = Fraction(self.fps).limit_denominator()
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{w}x{h}",
               "-pix_fmt", "rgb24", "-r", str(fps), "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p",
               "-crf", str(X264_CRF), "-v", "error", *X264_FAST, "-f", "mp4", str(self.tmp)]
        self._log = tempfile.TemporaryFile()
        # its own process group: a Ctrl-C in the terminal reaches us (who checkpoint and then close
        # the movie), not ffmpeg, so the movie is finished up to its last frame
        self._p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log,
                                   process_group=0)

    def append_data(self, rgb: np.ndarray):
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        h, w = rgb.shape[:2]
        pad = ((0, (-h) % 16), (0, (-w) % 16), (0, 0))  # a codec's macroblocks: white margins
        if any(p[1] for p in pad):
            rgb = np.pad(rgb, pad, constant_values=255)
            h, w = rgb.shape[:2]
        if self._p is None:
            self._open(w, h)
        elif (w, h) != self.size:
            self.abort()
            raise RenderError(f"{self.path}: a frame of {w} x {h} px in a movie of {self.size[0]} x {self.size[1]} px; "
                              f"fix: give every frame the movie's size")
        try:
            self._p.stdin.write(memoryview(rgb).cast("B"))
        except OSError:  # ffmpeg has stopped (a broken pipe): say why it did
            self._p.stdin = None
            self._fail()
        self.frames += 1

    def _ffmpeg_said(self) -> str:
        """ffmpeg's first error line (its messages, one line)."""
        self._log.seek(0)
        lines = [ln.strip() for ln in self._log.read().decode(errors="replace").splitlines() if ln.strip()]
        first = next((ln for ln in lines if "invalid" in ln.lower() or "error" in ln.lower()),
                     lines[0] if lines else "")
        return " ".join(first.split())[:300]

    def _fail(self, why: str = ""):
        rc = self._stop()
        said = self._ffmpeg_said() or why or f"exit status {rc}"
        self._cleanup()
        w, h = self.size
        raise RenderError(f"{self.path}: the {w} x {h} px movie could not be encoded (ffmpeg: {said}); fix: keep "
                          f"each side of the frame <= {X264_MAX_SIDE_PX} px ([output] width_px and view) and free "
                          f"disk space (the PNG frames, where kept, are under frames/)")

    def _stop(self) -> int:
        p = self._p
        if p.stdin is not None:
            try:
                p.stdin.close()
            except OSError:
                pass
        return p.wait()

    def _cleanup(self):
        self._p = None
        if self._log is not None:
            self._log.close()
            self._log = None
        self.tmp.unlink(missing_ok=True)

    def close(self):
        """Finish the movie and rename it to its name (no frames: no file); a second call does nothing."""
        if self._p is None:
            return
        rc = self._stop()
        if rc != 0:
            self._fail(f"exit status {rc}")
        if not self.tmp.exists() or self.tmp.stat().st_size == 0:
            self._fail("an empty file")
        os.replace(self.tmp, self.path)
        self._cleanup()

    def abort(self):
        """Stop without a movie (the partial file removed); what was under the final name stays."""
        if self._p is not None:
            self._stop()
            self._cleanup()


def mp4_writer(path, fps: float) -> Mp4Writer:
    """An H.264 mp4 writer at fps frames per second of playback (`append_data`, `close`)."""
    return Mp4Writer(path, fps)


def save_png(path, rgb):
    """A PNG through a partial file and a rename: a crash leaves the old file or none, never a
    truncated one (a resumed run re-encodes its movies from the PNG frames)."""
    from PIL import Image

    path = Path(path)
    tmp = _partial(path)
    try:
        Image.fromarray(rgb).save(tmp, format="PNG", compress_level=1)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class FrameSink:
    """One stream of frames to `<name>.mp4` (libx264, `movie_fps` frames per second of playback),
    optionally `frames/<name>_00000.png`... and a small `<name>.gif` preview. Each file is written
    under a partial name and renamed when complete (the movie at `close()`)."""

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
        """Finish the movie (a RenderError of one line if it cannot be encoded) and the GIF."""
        try:
            self._writer.close()
        finally:
            if self.gif and self._small:
                step = max(1, -(-len(self._small) // GIF_MAX_FRAMES))  # ceil: at most GIF_MAX_FRAMES frames
                write_gif(self.out / f"{self.name}.gif", self._small[::step] + [self._small[-1]], step / self.fps)
                self._small = []


def write_gif(path, frames, seconds_per_frame: float):
    from PIL import Image

    path = Path(path)
    tmp = _partial(path)
    ims = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames]
    try:
        ims[0].save(tmp, format="GIF", save_all=True, append_images=ims[1:], duration=int(1000 * seconds_per_frame),
                    loop=0, optimize=True)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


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


def fit_movie(rgb) -> np.ndarray:
    """rgb, shrunk (if need be) to a movie frame: each side <= X264_MAX_SIDE_PX / 2 and at most
    H264_MAX_PIXELS, both sides multiples of 16 (two tall frames stacked would not encode)."""
    from PIL import Image

    h, w = rgb.shape[:2]
    scale = min(1.0, X264_MAX_SIDE_PX / 2 / max(w, h), (H264_MAX_PIXELS / (w * h)) ** 0.5)
    if scale >= 1.0:
        return rgb
    size = (max(16, 16 * int(w * scale / 16)), max(16, 16 * int(h * scale / 16)))
    return np.asarray(Image.fromarray(rgb).resize(size, Image.BILINEAR, reducing_gap=2.0))


def stack_movies(paths, labels, out_path, fps: float, gif_path=None):
    """One movie of several, frame by frame; a shorter one holds its last frame. gif_path: also a
    small GIF preview."""
    movies = [read_movie(p) for p in paths]
    n = max(len(m) for m in movies)
    step = max(1, -(-n // GIF_MAX_FRAMES))
    small = []
    with mp4_writer(out_path, fps) as w:
        for k in range(n):
            frame = fit_movie(stack([m[min(k, len(m) - 1)] for m in movies], labels))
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
    smallest of its contact and bond forces at each history row, and the smallest on any particle
    of the base (the bottom layer the probe is one of); below zero is tension."""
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
        if "base_min_normal_force_N" in h and np.isfinite(h["base_min_normal_force_N"][keep]).any():
            ax.plot(t, h["base_min_normal_force_N"][keep], lw=0.6, color="#7a7a7a", alpha=0.8, zorder=1,
                    label="smallest on any base particle")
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
