"""RViz's 2D Goal Pose as a path (wmr_control.paths.goal): a Dubins path then a straight approach,
driven by the closed loop to the goal's position and heading."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmr_control.base.spec import ParameterError
from wmr_control.model.plant import Pose
from wmr_control.paths.goal import APPROACH_M, TURN_RADIUS_M, dubins_points, goal_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop

coordinate = st.floats(-5.0, 5.0)
angle = st.floats(-math.pi, math.pi)


@settings(max_examples=200, deadline=None)
@given(coordinate, coordinate, angle, coordinate, coordinate, angle)
def test_a_dubins_path_joins_any_two_poses_with_arcs_no_tighter_than_the_radius(x0, y0, a, x1,
                                                                                y1, b):
    if math.hypot(x1 - x0, y1 - y0) < 1e-3 and abs(math.remainder(b - a, 2 * math.pi)) < 1e-3:
        return  # the same pose: nothing to drive (goal_path refuses it)
    points = dubins_points(Pose(x0, y0, a), Pose(x1, y1, b))
    assert points[0] == pytest.approx([x0, y0])
    assert points[-1] == pytest.approx([x1, y1], abs=1e-6)
    d = np.diff(points, axis=0)
    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-9]
    headings = np.arctan2(d[:, 1], d[:, 0])
    # the direction at the end is the goal's (the last chord of an arc is off by half a step)
    assert abs(math.remainder(headings[-1] - b, 2 * math.pi)) <= 0.5 * 0.02 / TURN_RADIUS_M + 1e-6
    # turning: between consecutive chords the heading changes by at most their mean length / R
    turns = np.abs(np.angle(np.exp(1j * np.diff(headings))))
    lengths = np.hypot(d[:, 0], d[:, 1])
    assert np.all(turns <= (lengths[:-1] + lengths[1:]) / 2 / TURN_RADIUS_M * 1.01 + 1e-9)


@pytest.mark.parametrize("goal", [(1.5, 1.0, math.pi / 2), (-1.0, 0.0, math.pi),
                                  (0.3, 0.0, math.pi), (0.0, 0.0, math.pi / 2),
                                  (2.0, -1.0, -2.5)])
def test_the_robot_ends_at_the_goal_with_its_heading(goal):
    """The whole closed loop (dynamic plant, the paper's FBL and PID): the robot stops rho
    (5 cm) short of the goal along its heading, the heading within 0.05 rad."""
    gx, gy, gth = goal
    path = goal_path(Pose(0.0, 0.0, 0.0), Pose(gx, gy, gth), 0.5)
    s = run_closed_loop(path, loop_config({}), path.duration + 4.0).series
    x, y, th = s["x"][-1], s["y"][-1], s["theta"][-1]
    rho = loop_config({}).fbl.rho
    assert math.hypot(x - (gx - rho * math.cos(gth)), y - (gy - rho * math.sin(gth))) < 0.01
    assert abs(math.remainder(th - gth, 2 * math.pi)) < 0.05


def test_the_path_ends_with_the_straight_approach():
    path = goal_path(Pose(0.0, 0.0, 0.0), Pose(2.0, 1.0, 0.3), 0.5)
    end, before = np.array(path.points[-1]), np.array(path.points[-2])
    assert end == pytest.approx([2.0, 1.0])
    assert np.hypot(*(end - before)) == pytest.approx(APPROACH_M)
    assert math.atan2(*(end - before)[::-1]) == pytest.approx(0.3)


def test_a_goal_where_the_robot_is_with_its_heading_is_refused():
    with pytest.raises(ParameterError, match="nothing to drive"):
        goal_path(Pose(1.0, 1.0, 0.5), Pose(1.0, 1.0, 0.5), 0.5)
    assert goal_path(Pose(1.0, 1.0, 0.5), Pose(1.0, 1.0, 2.0), 0.5).duration > 0  # a turn


def test_a_goal_far_away_is_cheap_and_one_beyond_the_bounds_refused():
    path = goal_path(Pose(0.0, 0.0, 0.0), Pose(9e5, -9e5, 2.0), 0.5)
    assert len(path.points) < 500  # straight lines need no points between their ends
    with pytest.raises(ParameterError, match="beyond"):
        goal_path(Pose(0.0, 0.0, 0.0), Pose(1e300, 0.0, 0.0), 0.5)
