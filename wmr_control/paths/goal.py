"""A path from the robot's pose to a goal pose that a differential-drive robot following the
carrot can drive (no ROS): RViz's 2D Goal Pose.

A carrot follower cannot reverse and arrives heading the way it last drove. The path is the
shortest Dubins path (arcs of radius ``TURN_RADIUS_M`` and straight lines: Dubins 1957, the
six words LSL, RSR, LSR, RSL, RLR, LRL; Shkel & Lumelsky 2001) from the robot's pose to the
start of a straight approach of ``APPROACH_M`` along the goal's heading, then that approach:
the robot reaches the goal's position with the goal's heading, for a goal ahead, beside,
behind it or at its own position with another heading.
"""

from __future__ import annotations

import math

import numpy as np

from wmr_control.base.spec import ParameterError
from wmr_control.model.plant import Pose
from wmr_control.paths.reference import MAX_EXTENT, Waypoints, path_from_points

TURN_RADIUS_M = 0.5  # m: the arcs' radius (the robot follows them at the carrot's speed)
APPROACH_M = 0.5  # m of straight approach along the goal's heading (aligns the robot)
SPACING_M = 0.02  # m between the waypoints on the arcs
MIN_GOAL_DISTANCE = 1e-3  # m: a goal this close with the same heading is where the robot is

Word = tuple[str, tuple[float, float, float]]  # segment kinds and their lengths / R


def _mod(a: float) -> float:
    return a % (2 * math.pi)


def _words(d: float, a: float, b: float) -> list[Word]:
    """The six Dubins words for normalised distance ``d`` and angles ``a``, ``b`` (lengths in
    units of the radius; a word that does not exist for this geometry is left out)."""
    sa, sb, ca, cb, cab = math.sin(a), math.sin(b), math.cos(a), math.cos(b), math.cos(a - b)
    out: list[Word] = []
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if p2 >= 0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        out.append(("LSL", (_mod(-a + tmp), math.sqrt(p2), _mod(b - tmp))))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if p2 >= 0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        out.append(("RSR", (_mod(a - tmp), math.sqrt(p2), _mod(-b + tmp))))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out.append(("LSR", (_mod(-a + tmp), p, _mod(-_mod(b) + tmp))))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out.append(("RSL", (_mod(a - tmp), p, _mod(b - tmp))))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        p = _mod(2 * math.pi - math.acos(tmp))
        t = _mod(a - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out.append(("RLR", (t, p, _mod(a - b - t + p))))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        p = _mod(2 * math.pi - math.acos(tmp))
        t = _mod(-a + math.atan2(cb - ca, d + sa - sb) + p / 2)
        out.append(("LRL", (t, p, _mod(b - a - t + p))))
    return out


def _trace(start: Pose, word: Word, radius: float, spacing: float) -> np.ndarray:
    """The points of ``word`` driven from ``start`` (the last row is where it ends, with its
    heading in the third column)."""
    x, y, th = start.x, start.y, start.theta
    rows = [(x, y, th)]
    for kind, length in zip(word[0], word[1], strict=True):
        if length * radius < 1e-12:
            continue  # a segment of no length
        # a straight line needs only its end; an arc (at most one turn) its points
        n = 1 if kind == "S" else max(1, math.ceil(length * radius / spacing))
        for _ in range(n):
            step = length / n
            if kind == "S":
                x, y = x + step * radius * math.cos(th), y + step * radius * math.sin(th)
            else:
                turn = step if kind == "L" else -step
                centre_x = x - math.sin(th) * radius * (1 if kind == "L" else -1)
                centre_y = y + math.cos(th) * radius * (1 if kind == "L" else -1)
                th += turn
                x = centre_x + math.sin(th) * radius * (1 if kind == "L" else -1)
                y = centre_y - math.cos(th) * radius * (1 if kind == "L" else -1)
            rows.append((x, y, th))
    return np.array(rows)


def dubins_points(start: Pose, end: Pose, radius: float = TURN_RADIUS_M,
                  spacing: float = SPACING_M) -> np.ndarray:
    """Points of the shortest Dubins path from ``start`` to ``end``: each word is driven out
    and kept only if it ends at ``end`` (so a wrong branch can never be chosen)."""
    dx, dy = end.x - start.x, end.y - start.y
    d = math.hypot(dx, dy) / radius
    phi = math.atan2(dy, dx)
    best = None
    for word in sorted(_words(d, _mod(start.theta - phi), _mod(end.theta - phi)),
                       key=lambda w: sum(w[1])):
        trace = _trace(start, word, radius, spacing)
        x, y, th = trace[-1]
        if (math.hypot(x - end.x, y - end.y) < 1e-6 * max(1.0, radius)
                and abs(math.remainder(th - end.theta, 2 * math.pi)) < 1e-6):
            best = trace
            break
    if best is None:  # cannot happen for a valid geometry: the four CSC/CCC cover every case
        raise ParameterError("no Dubins path found for this goal")
    return best[:, :2]


def goal_path(start: Pose, goal: Pose, speed: float) -> Waypoints:
    """Waypoints from ``start`` to ``goal``: the Dubins path, then the straight approach."""
    for name, pose in (("goal", goal), ("robot", start)):
        if not max(abs(pose.x), abs(pose.y)) <= MAX_EXTENT:
            raise ParameterError(f"{name} ({pose.x:.3g}, {pose.y:.3g}) m is beyond "
                                 f"{MAX_EXTENT:g} m of the origin")
    distance = math.hypot(goal.x - start.x, goal.y - start.y)
    if distance < MIN_GOAL_DISTANCE and abs(math.remainder(goal.theta - start.theta,
                                                           2 * math.pi)) < 1e-3:
        raise ParameterError(f"goal is {distance:.3g} m from the robot, with its heading: "
                             "nothing to drive")
    c, s = math.cos(goal.theta), math.sin(goal.theta)
    approach = Pose(goal.x - APPROACH_M * c, goal.y - APPROACH_M * s, goal.theta)
    points = np.vstack([dubins_points(start, approach), [goal.x, goal.y]])
    keep = np.r_[True, np.hypot(*np.diff(points, axis=0).T) > 1e-9]  # consecutive points differ
    return path_from_points(points[keep], speed)
