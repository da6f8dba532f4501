"""Top-view animation of a swim (GIF through Pillow, MP4 through ffmpeg).

    import mubot_jax as mj
    from mubot_jax.study.animation import animate
    traj = mj.simulate(model, gait, options=opts)
    animate(model, gait, traj, "swim.gif")

Each frame shows the chain from above (head, body segments and peduncle as thick dark lines, the
caudal fin in orange, joints as dots), the centre-of-mass trail, the time and the running speed
(COM displacement over the last gait period).  The camera follows the centre of mass.
"""

from __future__ import annotations

import os

import numpy as np

BODY_COLOUR = "#1f3b73"
FIN_COLOUR = "#f28e2b"
TRAIL_COLOUR = "#59a14f"


def movie_writer(path: str, fps: float):
    """The matplotlib movie writer for ``path``'s suffix (.gif: Pillow, .mp4: ffmpeg); ValueError otherwise."""
    from matplotlib import animation as manim

    ext = os.path.splitext(path)[1].lower()
    if ext == ".gif":
        return manim.PillowWriter(fps=fps)
    if ext == ".mp4":
        if not manim.writers.is_available("ffmpeg"):
            raise ValueError("writing .mp4 needs ffmpeg on PATH (not found); install ffmpeg or write a .gif")
        return manim.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    raise ValueError(f"animation path must end in .gif or .mp4, got {path!r}")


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


#: frame rates a movie can hold: GIF stores frame durations in 10-ms units in 16 bits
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
      fps: frames per second of the file (default: real time, 1 / sample spacing).
      frequency: gait frequency (Hz), sets the running-speed averaging period (default 1 s).
      body_length: BL (m) for the camera's field of view and BL/s (default: chain length at t=0).
      title: a line of text at the top.
      speed: the reward (m/s) to print as well, if known.
      progress: show a tqdm bar over frames.
    Returns the path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib import animation as manim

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
    if fps is None:  # real time, as far as a movie can show it
        fps = float(np.clip(1.0 / (t[1] - t[0]), *FPS_RANGE)) if n > 1 else 25.0
    fps = check_fps(fps)
    dpi = check_dpi(dpi, size)
    writer = movie_writer(path, fps)  # fail early (ffmpeg missing, bad suffix) before drawing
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

    anim = manim.FuncAnimation(fig, draw, frames=n, blit=False, repeat=False)
    bar = tqdm(total=n, desc=f"rendering {os.path.basename(path)}", unit="frame", disable=not progress)
    # written under a temp name beside the target and renamed when complete, like every results
    # file: an interrupted or failed render never leaves a truncated movie under the real name
    folder, name = os.path.split(os.path.abspath(path))
    tmp = os.path.join(folder, f".{name}.{os.getpid()}.partial{os.path.splitext(name)[1]}")
    try:
        anim.save(tmp, writer=writer, dpi=dpi, progress_callback=lambda i, total: bar.update(1))
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not exc.filename:
            raise OSError(exc.errno, exc.strerror or str(exc), path) from exc
        raise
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
      title: optional title (default: NoA and gait frequency).
    Raises:
      ValueError: bad suffix, or .mp4 without ffmpeg.
    """
    from ..physics.diagnostics import link_geometry

    points = np.asarray(link_geometry(model, traj))
    if title is None:
        title = f"μBot NoA {model.noa}, f = {float(gait.frequency):.3g} Hz"
    return render(np.asarray(traj.t), points, np.asarray(traj.com), path, fps=fps,
                  frequency=float(gait.frequency), body_length=float(model.body_length), title=title,
                  speed=speed, progress=progress, dpi=dpi)
