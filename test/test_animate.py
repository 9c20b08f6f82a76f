"""``wmr animate``: a run as a GIF whose frames and size are the options', each frame the run's
own pose, carrot and signals; bad options refused in one line before anything is drawn."""

import numpy as np
import pytest
from PIL import Image

from wmr_control.analysis.animation import AnimationSpec, _wheels, build_animation
from wmr_control.analysis.series import read_csv
from wmr_control.cli.main import main
from wmr_control.model.plant import Pose
from wmr_control.model.robot import RobotParams
from wmr_control.model.visual import footprint


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory):
    """A 3 s circle from wmr simulate (601 samples)."""
    csv = tmp_path_factory.mktemp("anim") / "circle.csv"
    assert main(["simulate", "--trajectory", "circle", "--duration", "3", "--csv", str(csv),
                 "--quiet"]) == 0
    return csv


def test_a_gif_has_the_frames_size_and_pace_asked_for(run_csv, tmp_path, capsys):
    gif = tmp_path / "circle.gif"
    assert main(["animate", str(run_csv), "--out", str(gif), "--fps", "10", "--speed", "2",
                 "--size", "320x240", "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == f"{gif}: 16 frames, 320x240, 10 fps"
    with Image.open(gif) as image:
        assert image.format == "GIF"
        assert image.size == (320, 240)
        assert image.n_frames == 16  # 3 s at 2x and 10 fps: 0, 0.2, ..., 3.0 s
        assert image.info["duration"] == 100  # ms per frame
    assert not list(tmp_path.glob(".*tmp*"))  # written whole, by a rename


def test_start_and_end_pick_the_frames(run_csv, tmp_path, capsys):
    gif = tmp_path / "part.gif"
    assert main(["animate", str(run_csv), "--out", str(gif), "--fps", "20", "--start", "1",
                 "--end", "2", "--size", "200x160", "--quiet"]) == 0
    with Image.open(gif) as image:
        assert image.n_frames == 21 and image.size == (200, 160)


def test_each_frame_is_the_runs_pose_carrot_and_signals_at_its_time(run_csv):
    series = read_csv(run_csv)
    robot = RobotParams()
    spec = AnimationSpec(speed=1.5, fps=10)
    fig, draw, times = build_animation(series, robot, spec)
    assert times == pytest.approx(np.arange(0.0, 3.0 + 1e-9, 0.15))
    ax = fig.axes[0]
    for frame in (0, 7, len(times) - 1):
        artists = draw(frame)
        i = int(np.searchsorted(series["t"], times[frame], side="right")) - 1  # at or before
        pose = Pose(series["x"][i], series["y"][i], series["theta"][i])
        trail, body, wheel_r, wheel_l, carrot, gap = artists[:6]
        assert np.allclose(body.get_xydata(), footprint(robot.chassis, pose))
        for line, outline in zip((wheel_r, wheel_l), _wheels(robot, pose), strict=True):
            assert np.allclose(line.get_xydata(), outline)
        assert carrot.get_xydata().tolist() == [[series["x_ref"][i], series["y_ref"][i]]]
        assert gap.get_xydata().tolist() == [[series["x"][i], series["y"][i]],
                                             [series["x_ref"][i], series["y_ref"][i]]]
        assert np.array_equal(trail.get_xdata(), series["x"][:i + 1])
        e_l = artists[7]
        assert np.array_equal(e_l.get_ydata(), series["e_l"][:i + 1])
    box = ax.get_position()  # a metre is as long across as up (the still background's panel)
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert (x1 - x0) / (box.width * spec.width) == pytest.approx(
        (y1 - y0) / (box.height * spec.height), rel=1e-6)
    import matplotlib.pyplot as plt

    plt.close(fig)


@pytest.mark.parametrize("args, words", [
    (["--fps", "0"], "--fps must be a finite, positive number"),
    (["--fps", "nan"], "--fps must be a finite, positive number"),
    (["--speed", "-1"], "--speed must be a finite, positive number"),
    (["--size", "10x10"], "--size: width must be 64 to 4096 pixels"),
    (["--fps", "0.5"], "--fps from 1 to 60"),
    (["--speed", "1e300"], "--speed at most 1e+06"),
    (["--size", "big"], "--size 'big': expected WIDTHxHEIGHT"),
    (["--start", "2", "--end", "1"], "--start (2 s) must come before --end (1 s)"),
    (["--start", "5"], "is not within the run"),
    (["--fps", "50", "--speed", "0.0001"], "frames: at most 20000"),
    (["--speed", "5e-324"], "frames: at most 20000"),  # a step that rounds to 0
    # what a GIF cannot play or hold
    (["--fps", "8"], "--fps 8: a GIF's frames last whole hundredths"),  # 12.5 cs would be 12
    (["--fps", "60"], "--fps 60: a GIF's frames last whole hundredths"),
    (["--fps", "50", "--speed", "0.01", "--size", "4096x4096"], "held in memory"),
])
def test_bad_options_are_refused_in_one_line(run_csv, tmp_path, capsys, args, words):
    gif = tmp_path / "x.gif"
    assert main(["animate", str(run_csv), "--out", str(gif), *args]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
    assert not gif.exists()


def test_an_mp4_of_odd_size_is_refused_before_ffmpeg_runs(run_csv, tmp_path, capsys,
                                                           monkeypatch):
    from matplotlib.animation import writers

    monkeypatch.setattr(writers, "is_available", lambda name: True)
    monkeypatch.setenv("PATH", str(tmp_path))  # were it run, ffmpeg could not be found
    assert main(["animate", str(run_csv), "--out", str(tmp_path / "x.mp4"), "--size",
                 "321x240"]) == 2
    assert "an MP4 needs an even width and height" in capsys.readouterr().err


def test_an_interrupted_gif_leaves_no_file(run_csv, tmp_path, monkeypatch):
    """Ctrl-C midway: nothing written, not even the frames drawn so far (no temporary file)."""
    from wmr_control.analysis import animation

    real = animation.build_animation

    def interrupted_at_frame_3(*args, **kwargs):
        fig, draw, times = real(*args, **kwargs)

        def draw_until_3(frame):
            if frame == 3:
                raise KeyboardInterrupt
            return draw(frame)
        return fig, draw_until_3, times

    monkeypatch.setattr(animation, "build_animation", interrupted_at_frame_3)
    gif = tmp_path / "x.gif"
    assert main(["animate", str(run_csv), "--out", str(gif), "--quiet"]) == 130
    assert list(tmp_path.iterdir()) == []


def test_an_output_that_is_neither_gif_nor_mp4_is_refused(run_csv, tmp_path, capsys):
    assert main(["animate", str(run_csv), "--out", str(tmp_path / "x.txt")]) == 2
    assert "name a .gif or an .mp4 file" in capsys.readouterr().err


def test_an_mp4_without_ffmpeg_says_so(run_csv, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no ffmpeg on it
    from matplotlib.animation import writers

    monkeypatch.setattr(writers, "is_available", lambda name: False)
    assert main(["animate", str(run_csv), "--out", str(tmp_path / "x.mp4")]) == 2
    assert "needs ffmpeg on the PATH" in capsys.readouterr().err


def test_a_file_that_is_not_a_run_is_refused(tmp_path, capsys):
    bad = tmp_path / "notes.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["animate", str(bad), "--out", str(tmp_path / "x.gif")]) == 2
    assert "not a wmr_control time series" in capsys.readouterr().err
