"""Reference paths: analytic velocities, the experiments' timing, waypoints."""

import math

import numpy as np
import pytest

from wmr_control.base.spec import ParameterError, numeric_fields, spec_of
from wmr_control.paths.reference import (
    MAX_POLYLINE_POINTS,
    PATHS,
    Lemniscate,
    Mixed,
    Waypoints,
    check_path_keys,
    make_path,
    path_from_points,
)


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


# Durations, peaks and bounded work -----------------------------------------------------------

@pytest.mark.parametrize("name, overrides, duration", [
    ("circle", {"circle.radius": 3.0}, 2 * math.pi * 3.0 / 0.5),
    ("circle", {"circle.speed": 1.0}, 2 * math.pi * 2.0 / 1.0),
    ("square", {"square.side": 2.0, "square.speed": 1.0}, 8.0),
    ("lemniscate", {"lemniscate.period": 30.0}, 240.0),
    ("mixed", {"mixed.period": 10.0}, 20.0),
])
def test_duration_comes_from_the_paths_own_fields(name, overrides, duration):
    path = make_path(name, overrides)
    assert path.duration == pytest.approx(duration) and path.default_duration == path.duration
    if name != "mixed":  # closed paths end where they started: one lap, eight cycles
        end = path.sample(path.duration)
        assert (end.x, end.y) == pytest.approx((0.0, 0.0), abs=1e-9)


@pytest.mark.parametrize("name, overrides", [
    ("line", {}), ("circle", {"circle.radius": 0.3, "circle.speed": 2.0}), ("square", {}),
    ("mixed", {}), ("mixed", {"mixed.sharpness": 0.5, "mixed.period": 7.0}), ("lemniscate", {}),
    ("lemniscate", {"lemniscate.size": 7.0, "lemniscate.period": 9.0}),
])
def test_peak_speed_and_acceleration_are_the_sampled_maxima(name, overrides):
    path = make_path(name, overrides)
    h = 1e-5
    times = np.linspace(0.0, min(path.duration, 100.0), 20001)
    speeds = np.array([path.sample(t).speed for t in times])
    assert speeds.max() <= path.peak_speed * (1 + 1e-12)
    assert speeds.max() >= path.peak_speed * (1 - 1e-3)
    corners = path.corner_times(path.duration)
    acc = [0.0]
    for t in times[1:-1]:
        if len(corners) and np.min(np.abs(corners - t)) < 2 * h:
            continue
        a, b = path.sample(t - h), path.sample(t + h)
        acc.append(math.hypot((b.vx - a.vx) / (2 * h), (b.vy - a.vy) / (2 * h)))
    assert max(acc) <= path.peak_acceleration * (1 + 1e-4) + 1e-6
    assert max(acc) >= path.peak_acceleration * (1 - 1e-3)


@pytest.mark.parametrize("name, overrides, words", [
    ("lemniscate", {"lemniscate.period": 1.5}, "peak speed"),
    ("circle", {"circle.speed": 10.0, "circle.radius": 0.5}, "peak acceleration"),
    ("mixed", {"mixed.sharpness": 0.9999, "mixed.period": 5.0}, "peak acceleration"),
    ("mixed", {"mixed.amplitude": 1000.0, "mixed.period": 100.0}, "peak speed"),
    ("lemniscate", {"lemniscate.period": 1e-300}, "lemniscate.period"),
    ("circle", {"circle.speed": 1e300}, "circle.speed"),
    ("lemniscate", {"lemniscate.size": 1e300}, "lemniscate.size"),
])
def test_carrots_beyond_any_robot_are_refused(name, overrides, words):
    with pytest.raises(ParameterError, match=words):
        make_path(name, overrides)


def _path_ends():
    from wmr_control.paths.reference import PATHS

    for name, cls in PATHS.items():
        for f in numeric_fields(cls):
            spec = spec_of(f)
            lo = math.nextafter(spec.minimum, math.inf) if spec.min_exclusive else spec.minimum
            hi = math.nextafter(spec.maximum, -math.inf) if spec.max_exclusive else spec.maximum
            for value in (lo, hi):
                yield pytest.param(name, cls.key(f.name), value, id=f"{cls.key(f.name)}={value:g}")


@pytest.mark.parametrize("name, key, value", list(_path_ends()))
def test_each_path_parameter_at_its_ends_gives_finite_bounded_work(name, key, value):
    try:
        path = make_path(name, {key: value})
    except ParameterError as exc:  # an end the cross-checks refuse alone: it says why
        assert "peak" in str(exc)
        return
    for t in np.linspace(0.0, path.duration, 50):
        p = path.sample(t)
        assert all(math.isfinite(v) for v in p)
    line = path.polyline(path.duration)
    assert 2 <= len(line) <= MAX_POLYLINE_POINTS and np.all(np.isfinite(line))
    assert math.isfinite(path.max_speed(path.duration))


def test_polyline_never_exceeds_its_cap():
    plan = path_from_points([(0, 0), (1e5, 0)], speed=0.5)  # the carrot node's 700 MB plan
    line = plan.polyline(plan.duration, 0.02)
    assert len(line) <= MAX_POLYLINE_POINTS
    assert line[0].tolist() == [0.0, 0.0] and line[-1].tolist() == [1e5, 0.0]
    assert np.max(np.diff(line[:, 0])) <= 2 * 1e5 / MAX_POLYLINE_POINTS  # spacing grew
    many = path_from_points([(k % 2, k) for k in range(50_000)], speed=1.0)
    assert len(many.polyline(many.duration, max_points=1000)) <= 1000
    lem = make_path("lemniscate", {"lemniscate.period": 1e6})  # 8e6 s, 4e4 m of path
    assert len(lem.polyline(lem.duration)) <= MAX_POLYLINE_POINTS


@pytest.mark.parametrize("points, words", [
    ([(0, 0), (1e308, 1e308)], "beyond"),
    ([(0, 0), (float("inf"), 0)], "finite"),
    ([(0, 0), (0, 1e6 + 1)], "beyond"),
    ([(0, 0), (1e6, 0), (-1e6, 0)] * 3, "long"),
    ([(0, 0), ("a", 0)], "not a number"),
    ([(0, 0), (1, 2, 3)], "pair"),
])
def test_waypoints_are_bounded(points, words):
    with pytest.raises(ParameterError, match=words):
        path_from_points(points, 1.0) if not any(isinstance(c, str) or len(p) != 2
                                                 for p in points for c in p) else (
            Waypoints(points=tuple(points)))


def test_other_trajectories_keys_are_checked():
    check_path_keys({"line.speed": 0.3, "circle.radius": 3.0})
    with pytest.raises(ParameterError, match="circle.radius"):
        check_path_keys({"line.speed": 0.3, "circle.radius": -5})


def test_mixed_turn_radius_at_the_peaks_is_what_its_source_says():
    """v^2 / |a_y| at a peak from central differences of the sampled velocity (not the
    closed form the class uses) is 0.30 m at the defaults, as sharpness's source text says."""
    path, dt = Mixed(), 1e-5
    t = path.period / 4
    ay = (path.sample(t + dt).vy - path.sample(t - dt).vy) / (2 * dt)
    radius = path.sample(t).vx ** 2 / abs(ay)
    assert radius == pytest.approx(0.30, abs=0.005)
    source = spec_of({f.name: f for f in numeric_fields(Mixed)}["sharpness"]).source
    assert f"{radius:.2f} m" in source


def test_square_builds_its_polygon_once(monkeypatch):
    import wmr_control.paths.reference as paths

    built = []

    class Counting(paths.Waypoints):
        def __post_init__(self):
            built.append(1)
            super().__post_init__()

    monkeypatch.setattr(paths, "Waypoints", Counting)
    square = make_path("square", {"square.side": 2.0})
    points = [square.sample(t) for t in np.linspace(0.0, square.duration, 50)]
    assert len(built) == 1
    assert (points[-1].x, points[-1].y) == pytest.approx((0.0, 0.0), abs=1e-9)


@pytest.mark.parametrize("name", [*PATHS, "waypoints"])
def test_sampling_many_times_at_once_gives_each_sample(name):
    """The batch loop's carrot (Path.sample_many, path_clock.carrots_at with the start ramp and
    the corner slow-down) equals the node's, one sample at a time, bit for bit."""
    from wmr_control.paths.clock import CornerParams, CornerSchedule, carrot_at, carrots_at

    path = (Waypoints(points=((0, 0), (1, 0), (1, 2), (-1, 1))) if name == "waypoints"
            else make_path(name))
    times = np.linspace(0.0, 1.2 * path.duration, 997)
    one_by_one = np.array([path.sample(float(t))[1:] for t in times])
    np.testing.assert_array_equal(path.sample_many(times), one_by_one)
    corners = CornerSchedule(path, CornerParams(min_radius=1.0), path.duration)
    for schedule in (None, corners):
        expected = np.array([carrot_at(path, t, t, 0.3, 2.0, schedule)[1:] for t in times])
        np.testing.assert_array_equal(carrots_at(path, times, 0.3, 2.0, schedule), expected)
