"""Reference paths: analytic velocities, the experiments' timing, waypoints."""

import math

import numpy as np
import pytest

from wmr_control.params import ParameterError
from wmr_control.paths import PATHS, Lemniscate, Mixed, make_path, path_from_points


@pytest.mark.parametrize("name", sorted(PATHS))
def test_velocity_is_the_derivative_of_position(name):
    path = make_path(name)
    corners = path.corner_times(path.default_duration)
    h = 1e-5
    for t in np.linspace(0.013, path.default_duration - 0.013, 97):
        if len(corners) and np.min(np.abs(corners - t)) < 2 * h:
            continue
        a, b, p = path.sample(t - h), path.sample(t + h), path.sample(t)
        assert ((b.x - a.x) / (2 * h), (b.y - a.y) / (2 * h)) == pytest.approx(
            (p.vx, p.vy), abs=1e-6), t
        turn = math.remainder(b.heading - a.heading, math.tau) / (2 * h)
        assert turn == pytest.approx(p.omega, abs=1e-4), t


@pytest.mark.parametrize("name", sorted(PATHS))
def test_paths_start_at_the_origin(name):
    start = make_path(name).sample(0.0)
    assert (start.x, start.y) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_lemniscate_is_eight_cycles_in_360_s():
    path = Lemniscate()
    assert path.default_duration == 360.0
    assert 360.0 / path.period == 8
    end = path.sample(360.0)
    assert (end.x, end.y) == pytest.approx((0.0, 0.0), abs=1e-12)
    # a figure eight: crosses the origin twice per cycle, with both lobes
    xs = np.array([path.sample(t).x for t in np.linspace(0, 45, 1000)])
    assert xs.max() == pytest.approx(path.size, rel=1e-4) and xs.min() == pytest.approx(
        -path.size, rel=1e-4)


def curvature(path, t, h=1e-4):
    a, p, b = path.sample(t - h), path.sample(t), path.sample(t + h)
    ax, ay = (b.vx - a.vx) / (2 * h), (b.vy - a.vy) / (2 * h)
    return abs(p.vx * ay - p.vy * ax) / math.hypot(p.vx, p.vy) ** 3


def test_mixed_path_is_sharpest_near_5_15_25_35_s():
    path = Mixed()
    times = np.linspace(0.0, 40.0, 4001)
    kappa = np.array([curvature(path, t) for t in times])
    peaks = [times[i] for i in range(1, len(times) - 1)
             if kappa[i] > kappa[i - 1] and kappa[i] >= kappa[i + 1] and kappa[i] > 1.0]
    assert peaks == pytest.approx([5.0, 15.0, 25.0, 35.0], abs=0.02)
    # smooth sections in between: the flanks are nearly straight
    assert curvature(path, 10.0) < 0.05 * curvature(path, 5.0)
    # but the sharp turns stay drivable for the default robot (radius > b/2)
    assert 1 / kappa.max() > 0.25


def test_square_has_sharp_corners_at_constant_speed():
    path = make_path("square")
    corners = path.corner_times(path.default_duration)
    assert corners.tolist() == pytest.approx([0.0, 8.0, 16.0, 24.0, 32.0])
    before, after = path.sample(8.0 - 1e-6), path.sample(8.0 + 1e-6)
    assert (before.vx, before.vy) == pytest.approx((0.5, 0.0))
    assert (after.vx, after.vy) == pytest.approx((0.0, 0.5))
    assert all(math.hypot(p.vx, p.vy) == pytest.approx(0.5)
               for p in map(path.sample, np.linspace(0.1, 31.9, 50)))


def test_waypoints_constant_speed_and_hold_at_the_end():
    path = path_from_points([(0, 0), (3, 4), (3, 0)], speed=1.0)
    assert path.duration == pytest.approx(9.0)
    mid = path.sample(2.5)
    assert (mid.x, mid.y) == pytest.approx((1.5, 2.0))
    assert math.hypot(mid.vx, mid.vy) == pytest.approx(1.0)
    end = path.sample(20.0)
    assert (end.x, end.y, end.vx, end.vy) == (3.0, 0.0, 0.0, 0.0)


def test_polyline_is_fine_and_on_the_path():
    path = make_path("circle")
    line = path.polyline(path.default_duration)
    steps = np.hypot(*np.diff(line, axis=0).T)
    assert steps.max() <= 0.0051
    radius = np.hypot(line[:, 0], line[:, 1] - path.radius)
    assert radius == pytest.approx(path.radius, abs=1e-12)


def test_make_path_errors():
    with pytest.raises(ParameterError, match="unknown trajectory"):
        make_path("spiral")
    with pytest.raises(ParameterError, match="circle.radius"):
        make_path("circle", {"circle.radius": -1})
    with pytest.raises(ParameterError, match="unknown parameter"):
        make_path("circle", {"circle.side": 2})
    assert make_path("circle", {"circle.radius": 3}).radius == 3.0
    with pytest.raises(ParameterError, match="differ"):
        path_from_points([(0, 0), (0, 0)], 1.0)
