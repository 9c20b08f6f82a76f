"""The corner strategy (issue 12): the carrot slows where the path turns fast."""

import math

import numpy as np
import pytest

from wmr_control.paths.clock import CornerParams, CornerSchedule, carrot_at
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop, run_metrics

BOUND = 0.031  # m: half the best baseline's 62 mm (pure pursuit) on the square
CORNERS = {"corner.min_radius": 1.0}


def square_max_cross_track(keys: dict) -> tuple[float, float]:
    path = make_path("square")
    config = loop_config(keys)
    extra = (CornerSchedule(path, config.corner, path.duration).extra_time(path.duration)
             if config.corner.min_radius else 0.0)
    m = run_metrics(run_closed_loop(path, config, path.duration + extra).series, config)
    return m["cross_track_max_m"], extra


@pytest.mark.parametrize("law", [{}, {"fbl.chord_goal": 1}])
def test_slowing_at_corners_keeps_the_square_within_half_the_best_baseline(law):
    without, _ = square_max_cross_track(law)
    assert without > BOUND  # without slowing, every corner overshoots (41 mm; 100 mm before
    # the catch-up was bounded, fbl.catch_up_share)
    with_corners, extra = square_max_cross_track({**law, **CORNERS})
    assert with_corners <= BOUND
    assert 0.0 < extra < 10.0  # what it costs: about 6.3 s over the 32 s lap


def test_the_carrot_keeps_its_speed_on_gentle_curves_and_slows_on_tight_ones():
    """On a circle the share is min(1, R / min_radius)."""
    path = make_path("circle", {"circle.radius": 2.0})
    slow = CornerSchedule(path, CornerParams(min_radius=4.0), path.duration)
    same = CornerSchedule(path, CornerParams(min_radius=1.0), path.duration)
    for tau in (1.0, 10.0, 20.0):
        assert carrot_at(path, tau, tau, 0.0, 0.0, slow).speed == pytest.approx(0.25, rel=0.01)
        assert carrot_at(path, tau, tau, 0.0, 0.0, same).speed == pytest.approx(0.5)
    # on a straight line nothing changes at all
    line = make_path("line")
    none = CornerSchedule(line, CornerParams(min_radius=1.0), line.duration)
    assert carrot_at(line, 3.0, 3.0, 0.1, 1.0, none) == carrot_at(line, 3.0, 3.0, 0.1, 1.0)


def test_a_corners_slowdown_is_continuous_and_bounded():
    path = make_path("square")
    params = CornerParams(min_radius=1.0)
    schedule = CornerSchedule(path, params, path.duration)
    speeds = np.array([carrot_at(path, t, t, 0.0, 0.0, schedule).speed
                       for t in np.arange(0.0, 12.0, 0.005)])
    assert speeds.min() == pytest.approx(params.min_share * 0.5, rel=1e-6)  # at the corner
    # no step in the carrot's speed: at most a tenth of the 0.4 m/s slowdown per 5 ms sample
    assert np.max(np.abs(np.diff(speeds))) < 0.04
    assert not math.isclose(speeds.max(), speeds.min())
