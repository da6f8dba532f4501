"""Top-view animation of a swim (GIF through Pillow, MP4 through ffmpeg).

    import mubot_jax as mj
    from mubot_jax.presentation.animation import animate
    traj = mj.simulate(model, gait, options=opts)
    animate(model, gait, traj, "swim.gif")

Each frame shows the chain from above (head, body segments and peduncle as thick dark lines, the
caudal fin in orange, joints as dots), the centre-of-mass trail, the time and the running speed
(COM displacement over the last gait period).  The camera follows the centre of mass.

Frame timing.  A GIF stores each frame's delay in whole centiseconds, and browsers show a delay
under 20 ms as 100 ms; matplotlib's own Pillow writer writes ``int(1000 / fps)`` ms, which Pillow
truncates to centiseconds, so a real-time rate a hair above 25 fps (1/0.039999… s) became 30-ms
frames and the movie played 1.33× fast.  Here every GIF frame gets its own delay
(:func:`gif_durations`): frame i ends at ``round(i · 100 / fps)`` cs, so the movie's clock is never
more than 5 ms off the requested rate (25, 50, 20, 10 fps: equal delays, exactly), and a GIF shows
at most :data:`GIF_MAX_FPS` frames a second: a faster rate keeps every k-th sample so that the
movie still plays at the requested speed.  MP4 stores the rate itself (up to 100 frames/s).

MP4 needs an ffmpeg: the one on PATH (or matplotlib's ``animation.ffmpeg_path``), else the binary
of the optional ``imageio-ffmpeg`` package (``pip install "mubot-jax[movie]"``), pointed to only
for the duration of the save (matplotlib's global settings are left as they were).
"""

from __future__ import annotations

import math
import os
import shutil

import numpy as np

from ..io import atomic_write_with

BODY_COLOUR = "#1f3b73"
FIN_COLOUR = "#f28e2b"
TRAIL_COLOUR = "#59a14f"


#: the most frames a second a GIF shows: delays are whole centiseconds and browsers show delays
#: under 20 ms as 100 ms
GIF_MAX_FPS = 50.0
#: the most frames a second an MP4 is written at
MP4_MAX_FPS = 100.0


def gif_durations(n_frames: int, fps: float) -> list:
    """Per-frame delays (ms, multiples of 10) of an ``n_frames`` GIF at ``fps``: frame i ends at
    ``round(i · 100 / fps)`` centiseconds, so the running time never drifts more than 5 ms from
    ``i / fps`` (equal delays when 1000/fps is a multiple of 10 ms)."""
    ends = np.round(np.arange(1, n_frames + 1) * 100.0 / float(fps))
    return [int(d) * 10 for d in np.diff(ends, prepend=0.0)]


def ffmpeg_path() -> str | None:
    """The ffmpeg an .mp4 is written with: matplotlib's ``animation.ffmpeg_path`` when it is found
    (``ffmpeg`` on PATH by default), else the binary of the optional ``imageio-ffmpeg`` package,
    else None."""
    import matplotlib

    exe = shutil.which(str(matplotlib.rcParams["animation.ffmpeg_path"]))
    if exe:
        return exe
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:  # the package without its binary
        return None


def _gif_writer(fps: float):
    """A Pillow GIF writer that gives each frame its delay from :func:`gif_durations`."""
    from io import BytesIO

    from matplotlib import animation as manim
    from PIL import Image

    class GifWriter(manim.AbstractMovieWriter):
        def setup(self, fig, outfile, dpi=None):
            super().setup(fig, outfile, dpi=dpi)
            self.frames = []

        def grab_frame(self, **savefig_kwargs):
            buf = BytesIO()
            self.fig.savefig(buf, **{**savefig_kwargs, "format": "rgba", "dpi": self.dpi})
            im = Image.frombuffer("RGBA", self.frame_size, buf.getbuffer(), "raw", "RGBA", 0, 1)
            self.frames.append(im if im.getextrema()[3][0] < 255 else im.convert("RGB"))

        def finish(self):
            self.frames[0].save(self.outfile, save_all=True, append_images=self.frames[1:],
                                duration=gif_durations(len(self.frames), self.fps), loop=0)

    return GifWriter(fps=fps)


def movie_writer(path: str, fps: float):
    """The matplotlib movie writer for ``path``'s suffix (.gif: Pillow with per-frame delays, .mp4:
    ffmpeg); ValueError for another suffix, or an .mp4 without any ffmpeg."""
    from matplotlib import animation as manim

    ext = os.path.splitext(path)[1].lower()
    if ext == ".gif":
        return _gif_writer(fps)
    if ext == ".mp4":
        if ffmpeg_path() is None:
            raise ValueError("writing .mp4 needs ffmpeg (not found on PATH, and imageio-ffmpeg is not installed); "
                             "install ffmpeg, or pip install 'mubot-jax[movie]', or write a .gif")
        return manim.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    raise ValueError(f"animation path must end in .gif or .mp4, got {path!r}")


def frame_plan(t, path, fps: float | None = None) -> tuple:
    """``(stride, file_fps)`` of a movie of samples ``t`` at ``path``: ``fps`` samples a second of
    movie (default: real time), shown as every ``stride``-th sample at ``file_fps`` frames a second
    (at most :data:`GIF_MAX_FPS` for a GIF, :data:`MP4_MAX_FPS` for an MP4)."""
    t = np.asarray(t, dtype=float)
    if fps is None:  # real time
        rate = 1.0 / (t[1] - t[0]) if len(t) > 1 else 25.0
        rate = max(rate, FPS_RANGE[0])
    else:
        rate = check_fps(fps)
    top = GIF_MAX_FPS if os.path.splitext(str(path))[1].lower() == ".gif" else MP4_MAX_FPS
    stride = max(1, math.ceil(rate / top - 1e-9))
    return stride, rate / stride


def swim_title(noa, hm=None, stiffness=None, frequency=None, source=None) -> str:
    """The title of a swim's movie: ``μBot NoA 4, HM-3, stiffness H, f = 2 Hz (source)``; ``hm`` or
    ``stiffness`` empty or None: custom."""
    parts = [f"μBot NoA {int(noa)}", str(hm) if hm else "custom C_a/C_p",
             f"stiffness {stiffness}" if stiffness not in (None, "") else "custom stiffness"]
    if frequency is not None:
        parts.append(f"f = {float(frequency):.3g} Hz")
    return ", ".join(parts) + (f" ({source})" if source else "")


def model_labels(model) -> tuple:
    """``(hm, stiffness)`` labels of ``model`` when it is one of Table I's presets (HM by C_a, C_p;
    stiffness by K̂b under Eq. 13 as written), else ``""`` for the one that is not."""
    from ..study.cases import HYDRO_PRESETS, STIFFNESS_PRESETS_NMM

    ca, cp = float(model.ca), float(model.cp)
    hm = next((k for k, (a, p) in HYDRO_PRESETS.items() if abs(a - ca) < 1e-9 and abs(p - cp) < 1e-9), "")
    try:
        k_hat = float(model.normalized_stiffness_nmm)
    except (TypeError, ValueError):
        k_hat = float("nan")
    st = next((k for k, v in STIFFNESS_PRESETS_NMM.items() if abs(v - k_hat) <= 1e-6 * v), "")
    return hm, st


def running_speed(t, com, period: float) -> np.ndarray:
    """COM speed (m/s) averaged over the last ``period`` s at every sample (shorter at the start)."""
    t = np.asarray(t, dtype=float)
    com = np.asarray(com, dtype=float)
    out = np.zeros(len(t))
    for i in range(1, len(t)):
        j = int(np.searchsorted(t, t[i] - period, side="left"))
        j = min(j, i - 1)
        out[i] = np.linalg.norm(com[i] - com[j]) / max(t[i] - t[j], 1e-12)
    return out


#: sample rates (samples a second of movie) one can ask for; a GIF shows at most GIF_MAX_FPS frames
#: a second of them (see the module's "Frame timing")
FPS_RANGE = (0.1, 100.0)
#: the largest frame side in pixels (a 6 in × 4 in figure at 1000 dpi)
MAX_FRAME_PIXELS = 6000


def check_fps(fps) -> float:
    """``fps`` as a float within :data:`FPS_RANGE`, or ``ValueError`` saying the range."""
    lo, hi = FPS_RANGE
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.number)) or not lo <= fps <= hi:
        raise ValueError(f"fps must be a number of frames per second in {lo:g}..{hi:g}, got {fps!r}")
    return float(fps)


def check_dpi(dpi, size=(6.0, 4.0)) -> int:
    """``dpi`` as an int giving frames of at least 60 and at most :data:`MAX_FRAME_PIXELS` pixels
    a side, or ``ValueError`` saying the range."""
    lo, hi = 10, int(MAX_FRAME_PIXELS // max(size))
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or not lo <= dpi <= hi:
        raise ValueError(f"dpi must be an integer in {lo}..{hi} (frames of at most {MAX_FRAME_PIXELS} px a side), "
                         f"got {dpi!r}")
    return int(dpi)


def render(t, points, com, path, *, fps: float | None = None, frequency: float | None = None,
           body_length: float | None = None, title: str | None = None, speed: float | None = None,
           progress: bool = True, dpi: int = 100, size=(6.0, 4.0)) -> str:
    """Render arrays to ``path`` (.gif or .mp4); the array form of :func:`animate`.

    Args:
      t: (T,) sample times, s.
      points: (T, NoA+3, 2) world polyline, head tip first, fin tip last (m).
      com: (T, 2) centre of mass (m).
      fps: samples shown per second of movie (default: real time, 1 / sample spacing); above
        :data:`GIF_MAX_FPS` (GIF) or :data:`MP4_MAX_FPS` (MP4) every k-th sample becomes a frame, so
        that the movie keeps that speed.  GIF frame delays: :func:`gif_durations`.
      frequency: gait frequency (Hz), sets the running-speed averaging period (default 1 s).
      body_length: BL (m) for the camera's field of view and BL/s (default: chain length at t=0).
      title: a line of text at the top.
      speed: the reward (m/s) to print as well, if known.
      progress: show a tqdm bar over frames.
    Returns the path.
    """
    import matplotlib
    from matplotlib import animation as manim
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if progress:  # tqdm.auto warns in notebooks without ipywidgets even when disabled
        from tqdm.auto import tqdm
    else:
        from tqdm import tqdm

    t = np.asarray(t, dtype=float)
    points = np.asarray(points, dtype=float)
    com = np.asarray(com, dtype=float)
    n = len(t)
    if (t.ndim != 1 or n < 1 or points.ndim != 3 or points.shape[0] != n or points.shape[1] < 3
            or points.shape[2] != 2 or com.shape != (n, 2)):
        raise ValueError(f"animation needs t (T,), points (T, >=3, 2) and com (T, 2) with T >= 1; got "
                         f"{t.shape}, {points.shape}, {com.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise ValueError("animation needs finite, increasing sample times t")
    stride, file_fps = frame_plan(t, path, fps)
    dpi = check_dpi(dpi, size)
    writer = movie_writer(path, file_fps)  # fail early (ffmpeg missing, bad suffix) before drawing
    frames = range(0, n, stride)
    if body_length is None:
        body_length = float(np.sum(np.linalg.norm(np.diff(points[0], axis=0), axis=-1)))
    if not (np.isfinite(body_length) and body_length > 0):
        raise ValueError(f"body_length must be a finite length > 0 m, got {body_length!r}")
    period = 1.0 / frequency if frequency else 1.0
    vel = running_speed(t, com, period)
    finite = np.isfinite(points).all(axis=(1, 2)) & np.isfinite(com).all(axis=1)

    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.grid(True, alpha=0.3)
    half_w = 0.8 * body_length * 100
    half_h = half_w * size[1] / size[0]
    (trail,) = ax.plot([], [], "-", color=TRAIL_COLOUR, lw=1.5, label="centre of mass")
    (body,) = ax.plot([], [], "-", color=BODY_COLOUR, lw=6, solid_capstyle="round", label="body")
    (fin,) = ax.plot([], [], "-", color=FIN_COLOUR, lw=4, solid_capstyle="butt", label="caudal fin")
    (joints,) = ax.plot([], [], "o", color="white", mec=BODY_COLOUR, ms=3.5)
    (dot,) = ax.plot([], [], "+", color=TRAIL_COLOUR, ms=8)
    ax.legend(loc="lower right", fontsize=7)
    text = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=8, family="monospace")
    if title:
        fig.suptitle(title, fontsize=9)

    def draw(i):
        k = i if finite[i] else int(np.flatnonzero(finite[: i + 1])[-1]) if finite[: i + 1].any() else 0
        p = points[k] * 100
        c = com[k] * 100
        body.set_data(p[:-1, 0], p[:-1, 1])
        fin.set_data(p[-2:, 0], p[-2:, 1])
        joints.set_data(p[1:-1, 0], p[1:-1, 1])
        trail.set_data(com[: k + 1, 0] * 100, com[: k + 1, 1] * 100)
        dot.set_data([c[0]], [c[1]])
        if np.all(np.isfinite(c)):
            ax.set_xlim(c[0] - half_w, c[0] + half_w)
            ax.set_ylim(c[1] - half_h, c[1] + half_h)
        lines = [f"t = {t[i]:6.2f} s", f"v = {100 * vel[i]:6.2f} cm/s = {vel[i] / body_length:5.3f} BL/s"]
        if speed is not None:
            lines.append(f"reward {100 * speed:.2f} cm/s = {speed / body_length:.3f} BL/s")
        if not finite[i]:
            lines.append("diverged (non-finite state)")
        text.set_text("\n".join(lines))
        return body, fin, joints, trail, dot, text

    anim = manim.FuncAnimation(fig, draw, frames=frames, blit=False, repeat=False, cache_frame_data=False)
    bar = tqdm(total=len(frames), desc=f"rendering {os.path.basename(path)}", unit="frame", disable=not progress)
    # an .mp4's ffmpeg (PATH or imageio-ffmpeg) is named for this save only: no global rc change
    rc = {"animation.ffmpeg_path": ffmpeg_path()} if isinstance(writer, manim.FFMpegWriter) else {}

    def save(tmp):
        with matplotlib.rc_context(rc):
            anim.save(tmp, writer=writer, dpi=dpi, progress_callback=lambda i, total: bar.update(1))

    # written under a temp name beside the target and renamed when complete, like every results
    # file (io's temp naming: an interrupted render's leftover is cleared by clear_stale_temp_files):
    # an interrupted or failed render never leaves a truncated movie under the real name
    try:
        atomic_write_with(path, save)
    finally:
        bar.close()
    return path


def animate(model, gait, traj, path, fps: float | None = None, progress: bool = True, *,
            speed: float | None = None, title: str | None = None, dpi: int = 100) -> str:
    """Render a simulated swim to ``path`` (.gif via Pillow, .mp4 via ffmpeg); returns the path.

    Args:
      model, gait: what was simulated (``gait.frequency`` sets the running-speed period).
      traj: a :class:`mubot_jax.Trajectory` from :func:`mubot_jax.simulate` (one swimmer).
      fps: frames per second (default: real time; one frame per stored sample).
      progress: tqdm progress bar over frames.
      speed: optional reward (m/s) to show.
      title: optional title (default: :func:`swim_title` — NoA, HM, stiffness, gait frequency).
    Raises:
      ValueError: bad suffix, or .mp4 without ffmpeg (neither on PATH nor imageio-ffmpeg).
    """
    from ..physics.diagnostics import link_geometry

    points = np.asarray(link_geometry(model, traj))
    if title is None:
        title = swim_title(model.noa, *model_labels(model), frequency=float(gait.frequency))
    return render(np.asarray(traj.t), points, np.asarray(traj.com), path, fps=fps,
                  frequency=float(gait.frequency), body_length=float(model.body_length), title=title,
                  speed=speed, progress=progress, dpi=dpi)
