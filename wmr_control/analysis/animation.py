"""A run as a moving picture (``wmr animate``): the robot's footprint and wheels on the path,
the carrot and the segment to it, the trail, and the paper's signals drawn in step below.

Input is a run's time series (``analysis.series.COLUMNS``: a CSV of ``wmr simulate`` /
``bringup`` or a bag's); output a GIF (Pillow) or an MP4 (ffmpeg, where it is on the PATH).
Frames are taken at ``speed / fps`` simulated seconds apart from ``start`` to ``end``: the
animation plays the run ``speed`` times faster than it happened.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from wmr_control.base.spec import ParameterError
from wmr_control.model.plant import Pose
from wmr_control.model.robot import RobotParams
from wmr_control.model.visual import footprint

FORMATS = ("gif", "mp4")
DPI = 100  # pixels per figure inch: --size is in pixels
MAX_FRAMES = 20_000  # a bound on one animation's work (about 15 minutes at 20 fps)
MAX_PIXELS = 4096  # per side
MAX_GIF_PIXELS = 400_000_000  # frames x width x height of a GIF: Pillow holds every frame (RGB)
# until the file is written, 1.2 GB at this bound
FPS_RANGE = (1.0, 60.0)
MAX_SPEED = 1e6  # simulated seconds per second shown
WHEEL_WIDTH_M = 0.05  # how wide a wheel is drawn


@dataclass(frozen=True)
class AnimationSpec:
    """What to draw: playback ``speed`` (simulated s per shown s), ``fps``, the span
    ``[start, end]`` of the run's time (None: its own ends) and the size in pixels."""

    speed: float = 1.0
    fps: float = 20.0
    start: float | None = None
    end: float | None = None
    width: int = 800
    height: int = 600

    def __post_init__(self) -> None:
        for name in ("speed", "fps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"--{name} must be a finite, positive number, got {value}")
        low, high = FPS_RANGE
        if not low <= self.fps <= high:
            raise ParameterError(f"--fps from {low:g} to {high:g}, got {self.fps:g}")
        if self.speed > MAX_SPEED:
            raise ParameterError(f"--speed at most {MAX_SPEED:g}, got {self.speed:g}")
        for name in ("start", "end"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ParameterError(f"--{name} must be a finite time in seconds, got {value}")
        if self.start is not None and self.end is not None and not self.start < self.end:
            raise ParameterError(f"--start ({self.start:g} s) must come before --end "
                                 f"({self.end:g} s)")
        for name in ("width", "height"):
            value = getattr(self, name)
            if not 64 <= value <= MAX_PIXELS:
                raise ParameterError(f"--size: {name} must be 64 to {MAX_PIXELS} pixels, got "
                                     f"{value}")

    def frame_times(self, t: np.ndarray) -> np.ndarray:
        """The run times of the frames, ``speed / fps`` apart from start to end (both within
        the run); ParameterError for a span outside the run or too many frames."""
        first, last = float(t[0]), float(t[-1])
        start = first if self.start is None else self.start
        end = last if self.end is None else self.end
        if not first <= start < end <= last:
            raise ParameterError(f"--start/--end: {start:g} to {end:g} s is not within the run "
                                 f"({first:g} to {last:g} s), or empty")
        step = self.speed / self.fps  # finite and positive: both are bounded
        frames = (end - start) / step if step > 0 else math.inf
        if not frames < MAX_FRAMES:
            raise ParameterError(f"{frames + 1:.3g} frames: at most {MAX_FRAMES} (a higher "
                                 "--speed, a lower --fps or a shorter --start/--end)")
        count = int(math.floor(frames + 1e-9)) + 1
        return start + step * np.arange(count)

    def check_format(self, fmt: str, frames: int) -> None:
        """What a format cannot take: a GIF's frame delays are whole hundredths of a second
        (another --fps would play at the wrong speed) and its frames are all held in memory
        while it is written; an MP4 (h264, yuv420p) needs an even width and height."""
        if fmt == "gif":
            hundredths = 100.0 / self.fps
            if abs(hundredths - round(hundredths)) > 1e-9 or round(hundredths) < 2:
                raise ParameterError(
                    f"--fps {self.fps:g}: a GIF's frames last whole hundredths of a second, so "
                    "its fps is 100 / N for N >= 2 (50, 25, 20, 12.5, 10, 5, 4, 2, 1, ...); "
                    "an .mp4 takes any")
            pixels = frames * self.width * self.height
            if pixels > MAX_GIF_PIXELS:
                raise ParameterError(
                    f"a GIF of {frames} frames of {self.width}x{self.height} is {pixels:.3g} "
                    f"pixels, held in memory while written: at most {MAX_GIF_PIXELS:.3g} (a "
                    "higher --speed, a lower --fps, a smaller --size, --start/--end, or .mp4)")
        elif fmt == "mp4" and (self.width % 2 or self.height % 2):
            raise ParameterError(f"--size {self.width}x{self.height}: an MP4 needs an even "
                                 "width and height")


def _wheels(robot: RobotParams, pose: Pose) -> list[np.ndarray]:
    """Each wheel's outline (its radius ahead and behind the axle, ``WHEEL_WIDTH_M`` wide)."""
    c = robot.chassis
    r, half = c.wheel_radius, c.track_width / 2
    w = WHEEL_WIDTH_M / 2
    cos, sin = math.cos(pose.theta), math.sin(pose.theta)
    outlines = []
    for side in (1.0, -1.0):
        y = side * half
        corners = [(r, y + w), (-r, y + w), (-r, y - w), (r, y - w), (r, y + w)]
        outlines.append(np.array([(pose.x + cos * px - sin * py, pose.y + sin * px + cos * py)
                                  for px, py in corners]))
    return outlines


SIGNALS = (("e_l", ("e_l",), "m"), ("e_theta", ("e_theta",), "rad"),
           ("voltages", ("u_r", "u_l"), "V"))


def _background(series: Mapping[str, np.ndarray], robot: RobotParams, t: np.ndarray,
                times: np.ndarray, first: int, last: int, spec: AnimationSpec, title: str
                ) -> tuple[np.ndarray, list[tuple[Any, tuple[float, float], tuple[float, float]]]]:
    """What does not move, drawn once: (its pixels, each panel's (position, x limits, y
    limits)). The path, the axes and their labels, and each signal over the samples the frames
    show (``first`` to ``last``), faint."""
    import matplotlib.pyplot as plt

    x, y = np.asarray(series["x"], float), np.asarray(series["y"], float)
    x_ref, y_ref = np.asarray(series["x_ref"], float), np.asarray(series["y_ref"], float)
    fig = plt.figure(figsize=(spec.width / DPI, spec.height / DPI), dpi=DPI)
    grid = fig.add_gridspec(len(SIGNALS) + 3, 1, hspace=0.9)
    ax = fig.add_subplot(grid[:3, 0])
    shown = np.zeros(len(t), dtype=bool)  # the samples the frames draw, first to last
    shown[first:last + 1] = True
    path_ok = np.isfinite(x_ref) & np.isfinite(y_ref)
    ax.plot(x_ref[path_ok], y_ref[path_ok], color="red", lw=1.0, label="path (carrot)")
    ax.plot([], [], color="blue", lw=0.8, label="robot (R)")
    ax.plot([], [], "o", color="orange", ms=5, label="carrot")
    margin = robot.chassis.length
    xs = np.concatenate([x[shown], x_ref[shown & path_ok]])
    ys = np.concatenate([y[shown], y_ref[shown & path_ok]])
    xs, ys = xs[np.isfinite(xs)], ys[np.isfinite(ys)]
    if not (len(xs) and len(ys)):
        plt.close(fig)
        raise ParameterError("the span to animate has no finite pose to draw")
    ax.set_xlim(xs.min() - margin, xs.max() + margin)
    ax.set_ylim(ys.min() - margin, ys.max() + margin)
    ax.set_aspect("equal", adjustable="box")  # the panel shrinks to keep metres square
    ax.tick_params(labelsize=7)
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=6, loc="upper right")
    panels = [ax]
    for k, (name, keys, unit) in enumerate(SIGNALS):
        sax = fig.add_subplot(grid[3 + k, 0])
        for key, color in zip(keys, ("tab:blue", "tab:green"), strict=False):
            values = np.asarray(series[key], dtype=float)
            sax.plot(t[shown], values[shown], color=color, lw=0.4, alpha=0.3)
        sax.set_xlim(times[0], max(times[-1], times[0] + 1e-9))
        sax.set_ylabel(f"{name} [{unit}]", fontsize=6)
        sax.tick_params(labelsize=6)
        panels.append(sax)
    fig.canvas.draw()  # fixes the equal-aspect limits and the layout
    pixels = np.asarray(fig.canvas.buffer_rgba()).copy()
    layout = [(p.get_position(), p.get_xlim(), p.get_ylim()) for p in panels]
    plt.close(fig)
    return pixels, layout


def build_animation(series: Mapping[str, np.ndarray], robot: RobotParams, spec: AnimationSpec,
                    title: str = "") -> tuple[Any, Callable[[int], list[Any]], np.ndarray]:
    """(figure, ``draw(frame)`` updating its artists, frame times) of the run; nothing is
    written. The figure is the still background as one image (:func:`_background`: its text
    is drawn once, not per frame) under transparent panels at the same places and limits that
    hold what moves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(series["t"], dtype=float)
    times = spec.frame_times(t)
    index = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
    x, y, theta = (np.asarray(series[k], dtype=float) for k in ("x", "y", "theta"))
    x_ref, y_ref = np.asarray(series["x_ref"], float), np.asarray(series["y_ref"], float)
    path_ok = np.isfinite(x_ref) & np.isfinite(y_ref)
    pixels, layout = _background(series, robot, t, times, int(index[0]), int(index[-1]), spec,
                                 title)

    fig = plt.figure(figsize=(spec.width / DPI, spec.height / DPI), dpi=DPI)
    fig.figimage(pixels, xo=0, yo=0, origin="upper", zorder=-1)  # under the panels
    panels = []
    for position, xlim, ylim in layout:
        panel = fig.add_axes(position)
        panel.set_xlim(*xlim)
        panel.set_ylim(*ylim)
        panel.set_axis_off()
        panels.append(panel)
    ax = panels[0]
    (trail,) = ax.plot([], [], color="blue", lw=0.8)
    (body,) = ax.plot([], [], color="black", lw=1.0)
    wheels = [ax.plot([], [], color="dimgray", lw=2.0)[0] for _ in range(2)]
    (carrot,) = ax.plot([], [], "o", color="orange", ms=5)
    (gap,) = ax.plot([], [], "--", color="orange", lw=0.8)
    clock = ax.text(0.01, 0.02, "", transform=ax.transAxes, fontsize=7)
    traces = []
    for panel, (_, keys, _) in zip(panels[1:], SIGNALS, strict=True):
        for key, color in zip(keys, ("tab:blue", "tab:green"), strict=False):
            traces.append((panel.plot([], [], color=color, lw=0.9)[0],
                           np.asarray(series[key], dtype=float)))
    start_index = int(index[0])

    def draw(frame: int) -> list[Any]:
        i = int(index[frame])
        pose = Pose(float(x[i]), float(y[i]), float(theta[i]))
        trail.set_data(x[start_index:i + 1], y[start_index:i + 1])
        outline = np.array(footprint(robot.chassis, pose))
        body.set_data(outline[:, 0], outline[:, 1])
        for artist, wheel in zip(wheels, _wheels(robot, pose), strict=True):
            artist.set_data(wheel[:, 0], wheel[:, 1])
        if path_ok[i]:
            carrot.set_data([x_ref[i]], [y_ref[i]])
            gap.set_data([x[i], x_ref[i]], [y[i], y_ref[i]])
        else:  # no carrot at this sample (an open-loop run): none shown
            carrot.set_data([], [])
            gap.set_data([], [])
        clock.set_text(f"t = {t[i]:.2f} s")
        for line, values in traces:
            line.set_data(t[start_index:i + 1], values[start_index:i + 1])
        return [trail, body, *wheels, carrot, gap, clock, *(line for line, _ in traces)]

    return fig, draw, times


def ffmpeg_available() -> bool:
    from matplotlib.animation import writers

    return writers.is_available("ffmpeg")


def write_animation(series: Mapping[str, np.ndarray], robot: RobotParams, spec: AnimationSpec,
                    out: str | FilePath, fmt: str, title: str = "",
                    progress: Callable[[int, int], None] | None = None) -> int:
    """Write the run to ``out`` as ``fmt`` ("gif" or "mp4"); the number of frames. The writer
    is driven frame by frame and finished only when every frame is in: an error or a Ctrl-C
    midway writes nothing (and stops ffmpeg); ffmpeg failing is an OSError naming it."""
    import subprocess

    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, PillowWriter

    if fmt not in FORMATS:
        raise ParameterError(f"animation format {fmt!r}: gif or mp4")
    if fmt == "mp4" and not ffmpeg_available():
        raise ParameterError("an MP4 needs ffmpeg on the PATH (none found): write a .gif")
    spec.check_format(fmt, len(spec.frame_times(np.asarray(series["t"], dtype=float))))
    fig, draw, times = build_animation(series, robot, spec, title)
    writer = PillowWriter(fps=spec.fps) if fmt == "gif" else FFMpegWriter(fps=spec.fps)
    done = False
    try:
        writer.setup(fig, str(out), dpi=DPI)
        for frame in range(len(times)):
            draw(frame)
            writer.grab_frame()
            if progress is not None:
                progress(frame, len(times))
        done = True
        writer.finish()
    except subprocess.CalledProcessError as exc:
        raise OSError(f"ffmpeg failed (exit status {exc.returncode})") from None
    finally:
        proc = getattr(writer, "_proc", None)
        if not done and proc is not None:  # ffmpeg of an unfinished MP4: stopped, not waited on
            proc.kill()
            proc.wait()
        plt.close(fig)
    return len(times)
