"""The compiled nearest-vertex and nearest-segment search (analysis.nearest) against brute
force over every item: the metrics' cross-track and along-path lag rest on it."""

import math

import numpy as np
import pytest

from wmr_control.analysis import nearest
from wmr_control.analysis.metrics import cross_track_distances


def brute_segment_distances(polyline: np.ndarray, points: np.ndarray, extended: bool
                            ) -> np.ndarray:
    """Every segment (and the two tangent lines up to EXTENSION_M), plain numpy."""
    a, b = polyline[:-1], polyline[1:]
    out = []
    for p in points:
        ab = b - a
        s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        d = np.hypot(*(p - (a + s[:, None] * ab)).T).min()
        if extended:
            for (u, v, lo, hi) in ((a[0], b[0], -np.inf, 0.0), (a[-1], b[-1], 1.0, np.inf)):
                w = v - u
                reach = nearest.EXTENSION_M / math.hypot(*w)
                t = min(max(np.dot(p - u, w) / np.dot(w, w), max(lo, -reach)), min(hi, 1 + reach))
                d = min(d, math.hypot(*(p - (u + t * w))))
        out.append(d)
    return np.array(out)


def random_walk(rng: np.random.Generator, n: int, step: float) -> np.ndarray:
    return np.ascontiguousarray(np.cumsum(rng.normal(size=(n, 2)) * step, axis=0))


@pytest.mark.parametrize("step", [1e-3, 0.05, 1.0])
def test_segment_distances_are_the_nearest_of_every_segment(step):
    """Dense and sparse polylines, points near them and far off (the grid and the tree)."""
    rng = np.random.default_rng(int(step * 1000) + 3)
    for _ in range(20):
        poly = random_walk(rng, int(rng.integers(2, 300)), step)
        pts = np.ascontiguousarray(poly[rng.integers(0, len(poly), 150)]
                                   + rng.normal(size=(150, 2)) * step * rng.choice([0.1, 3, 50]))
        for extended in (True, False):
            got = nearest.segment_distances(poly, pts, extended)
            assert got == pytest.approx(brute_segment_distances(poly, pts, extended),
                                        abs=1e-12, rel=1e-12)


def test_a_two_vertex_path_is_measured_against_its_line_past_both_ends():
    """One long segment: its first segment is its last; a point past the end, more than a
    metre from the start, is measured against the tangent line there (a review found the
    line skipped for want of the right end vertex)."""
    rng = np.random.default_rng(13)
    for _ in range(50):
        a = rng.normal(size=2) * 5
        poly = np.ascontiguousarray([a, a + rng.normal(size=2) * rng.choice([0.5, 10, 100])])
        t = rng.uniform(-0.5, 1.5, 40)
        pts = np.ascontiguousarray(poly[0] + t[:, None] * (poly[1] - poly[0])
                                   + rng.normal(size=(40, 2)) * 0.3)
        got = nearest.segment_distances(poly, pts, True)
        assert got == pytest.approx(brute_segment_distances(poly, pts, True), abs=1e-12)
    poly = np.ascontiguousarray([[0.0, 0.0], [10.0, 0.0]])
    assert nearest.segment_distances(poly, np.ascontiguousarray([[10.5, 0.3]]), True)[0] == (
        pytest.approx(0.3))


def test_a_step_too_short_to_square_is_dropped_like_a_repeated_vertex():
    """1e-300 m: its squared length underflows to 0 (a ZeroDivisionError in the kernel, found
    by a hostile pass); it carries no direction, as a repeated vertex does not."""
    path = np.array([[0.0, 0.0], [1e-300, 0.0], [1.0, 0.0]])
    assert cross_track_distances(path, np.array([[0.5, 0.5]]))[0] == pytest.approx(0.5)
    assert math.isnan(cross_track_distances(np.array([[0.0, 0.0], [5e-324, 0.0]]),
                                            np.array([[0.5, 0.5]]))[0])


def test_a_path_that_is_not_finite_is_refused():
    with pytest.raises(ValueError, match="finite"):
        cross_track_distances(np.array([[0.0, 0.0], [math.nan, 1.0]]), np.zeros((1, 2)))


def test_a_path_driven_eight_times_over_itself():
    """Laps that coincide (the lemniscate's eight cycles): many near-equal candidates."""
    t = np.linspace(0, 8 * 2 * np.pi, 20000)
    poly = np.ascontiguousarray(np.column_stack([np.sin(t), np.sin(t) * np.cos(t)]))
    rng = np.random.default_rng(5)
    pts = np.ascontiguousarray(poly[rng.integers(0, len(poly), 400)]
                               + rng.normal(size=(400, 2)) * 0.01)
    got = nearest.segment_distances(poly, pts, True)
    assert got == pytest.approx(brute_segment_distances(poly, pts, True), abs=1e-12)


def test_points_that_are_not_finite_get_nan_and_the_rest_is_unchanged():
    poly = np.ascontiguousarray([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]])
    pts = np.ascontiguousarray([[0.5, 0.3], [math.nan, 0.0], [0.5, math.inf], [1.5, -0.2]])
    got = nearest.segment_distances(poly, pts, True)
    assert math.isnan(got[1]) and math.isnan(got[2])
    assert got[[0, 3]] == pytest.approx(brute_segment_distances(poly, pts[[0, 3]], True))


def test_cross_track_of_a_closed_polyline_has_no_tangent_lines():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    outside = np.array([[-0.5, -0.5]])  # behind the start along the first side's line
    assert cross_track_distances(square, outside)[0] == pytest.approx(math.sqrt(0.5))
    open_path = square[:-1]
    assert cross_track_distances(open_path, outside)[0] == pytest.approx(0.5)


def brute_windowed(trace: np.ndarray, robot: np.ndarray, window: int, crowd: int) -> list[int]:
    out = []
    for k, p in enumerate(robot):
        d = np.hypot(*(trace - p).T) ** 2
        lo = max(k - window, 0)
        j = lo + int(np.argmin(d[lo:k + 1]))
        outside = np.concatenate([d[:lo], d[k + 1:]])
        out.append(k if np.count_nonzero(outside < d[j]) >= crowd else j)
    return out


def test_the_windowed_nearest_vertex_and_the_crowd_rule():
    """The nearest trace vertex of the last ``window`` samples; the sample itself where
    ``crowd`` vertices from outside the window are nearer (a crossing, a later lap)."""
    rng = np.random.default_rng(11)
    t = np.linspace(0, 3 * 2 * np.pi, 3000)
    trace = np.ascontiguousarray(np.column_stack([np.cos(t), np.sin(2 * t) / 2]))
    lag = 40
    robot = np.ascontiguousarray(np.roll(trace, lag, axis=0) + rng.normal(size=trace.shape)
                                 * rng.choice([0.001, 0.05, 0.5], size=(len(t), 1)))
    for window, crowd in ((100, 16), (100, 10**9), (5, 3)):
        got = nearest.windowed_nearest(trace, robot, window, crowd)
        expected = brute_windowed(trace, robot, window, crowd)
        assert got.tolist() == expected
    crowded = nearest.windowed_nearest(trace, robot, 100, 16)
    assert (crowded == np.arange(len(t))).any()  # the rule did apply somewhere
