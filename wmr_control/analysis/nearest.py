"""Nearest vertices and segments of a polyline, compiled: exact answers for every sample of a
run in one pass (``metrics.cross_track_distances``, ``metrics.along_path``).

A path is an ordered polyline, so runs of ``LEAF`` consecutive items (vertices, or segments)
make tight boxes without sorting. The boxes are indexed twice: in a uniform grid (cells about
a box's size: a robot near its path looks at a few cells) and in a complete binary tree in an
array (node ``v``'s children ``2v`` and ``2v + 1``, leaves ``P .. 2P - 1``: for a robot far from
its path, where the grid would need many cells). A query starts from the previous sample's
answer or the next two items (a robot moves little in a control step, so one of them is nearly
final), then looks only into boxes that could hold something nearer. Every item is a candidate
(in a window of indices where asked): not the few a k-nearest-neighbour search returns. Among
items exactly as near, the one found first is kept: which one that is depends on where the
query starts (seen on integer grids, never on a run's own numbers).
"""

from __future__ import annotations

import math

import numpy as np

from wmr_control.base.jit import kernel

LEAF = 8  # items per box
GRID_CELLS = 1 << 20  # about this many grid cells at most (1025 x 1025)
QUERY_CELLS = 36  # a query needing more cells than this walks the tree instead
EXTENSION_M = 1.0  # m: how far the tangent lines reach behind the start and past the end


@kernel("(f8[:, ::1], i8)")
def box_tree(points: np.ndarray, items: int) -> tuple[np.ndarray, np.ndarray]:
    """The boxes over ``items`` consecutive items of ``points``: vertex ``i`` (``items = n``)
    or the segment from vertex ``i`` to ``i + 1`` (``items = n - 1``). Returns (boxes, spans):
    ``boxes[v]`` = (x_min, y_min, x_max, y_max) of node ``v``, ``spans[v]`` its first and last
    item; ``len(boxes) = 2P``, ``P`` a power of two; empty boxes are (inf, inf, -inf, -inf)."""
    leaves = max((items + LEAF - 1) // LEAF, 1)
    size = 1
    while size < leaves:
        size *= 2
    boxes = np.empty((2 * size, 4))
    boxes[:, 0] = np.inf
    boxes[:, 1] = np.inf
    boxes[:, 2] = -np.inf
    boxes[:, 3] = -np.inf
    spans = np.empty((2 * size, 2), dtype=np.int64)
    step = len(points) - items  # 1: a segment reaches the next vertex
    for b in range(size):
        v = size + b
        spans[v, 0] = b * LEAF
        spans[v, 1] = min((b + 1) * LEAF, items) - 1  # below the first: an empty leaf
        for i in range(b * LEAF, min((b + 1) * LEAF, items)):
            for j in (i, i + step):
                x, y = points[j, 0], points[j, 1]
                boxes[v, 0] = min(boxes[v, 0], x)
                boxes[v, 1] = min(boxes[v, 1], y)
                boxes[v, 2] = max(boxes[v, 2], x)
                boxes[v, 3] = max(boxes[v, 3], y)
    for v in range(size - 1, 0, -1):
        a, c = 2 * v, 2 * v + 1
        boxes[v, 0] = min(boxes[a, 0], boxes[c, 0])
        boxes[v, 1] = min(boxes[a, 1], boxes[c, 1])
        boxes[v, 2] = max(boxes[a, 2], boxes[c, 2])
        boxes[v, 3] = max(boxes[a, 3], boxes[c, 3])
        spans[v, 0] = spans[a, 0]
        spans[v, 1] = max(spans[a, 1], spans[c, 1])
    return boxes, spans


@kernel("(f8[::1], f8[:, ::1], i8)", inline=True)
def _box_cells(meta: np.ndarray, boxes: np.ndarray, v: int) -> tuple[int, int, int, int]:
    """The grid cells (cx0, cx1, cy0, cy1) that box ``v`` overlaps (none for an empty box)."""
    if boxes[v, 0] > boxes[v, 2]:
        return 0, -1, 0, -1
    x0, y0, h, nx, ny = meta[0], meta[1], meta[2], int(meta[3]), int(meta[4])
    return (int((boxes[v, 0] - x0) / h), min(int((boxes[v, 2] - x0) / h), nx - 1),
            int((boxes[v, 1] - y0) / h), min(int((boxes[v, 3] - y0) / h), ny - 1))


@kernel("(f8[:, ::1],)")
def box_grid(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tree's leaf boxes in a uniform grid: (meta, starts, members), ``meta`` = (x0, y0,
    cell size, columns, rows); the leaves overlapping cell ``c`` (row-major) are
    ``members[starts[c]:starts[c + 1]]``. A cell's side is twice a leaf box's mean extent
    (at most ``sqrt(GRID_CELLS) + 1`` cells a side)."""
    size = len(boxes) // 2
    x0, y0, x1, y1 = boxes[1, 0], boxes[1, 1], boxes[1, 2], boxes[1, 3]
    extent, used = 0.0, 0
    for v in range(size, 2 * size):
        if boxes[v, 0] <= boxes[v, 2]:
            extent += max(boxes[v, 2] - boxes[v, 0], boxes[v, 3] - boxes[v, 1])
            used += 1
    width, height = x1 - x0, y1 - y0
    h = max(2 * extent / max(used, 1), max(width, height) / math.sqrt(GRID_CELLS),
            1e-9 * (1.0 + max(abs(x0), abs(x1), abs(y0), abs(y1))))
    nx, ny = int(width / h) + 1, int(height / h) + 1
    meta = np.array([x0, y0, h, float(nx), float(ny)])
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    for v in range(size, 2 * size):  # count
        cx0, cx1, cy0, cy1 = _box_cells(meta, boxes, v)
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                starts[cy * nx + cx + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    members = np.empty(starts[nx * ny], dtype=np.int64)
    at = starts[:-1].copy()
    for v in range(size, 2 * size):  # place
        cx0, cx1, cy0, cy1 = _box_cells(meta, boxes, v)
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                members[at[cy * nx + cx]] = v
                at[cy * nx + cx] += 1
    return meta, starts, members


@kernel("(f8[::1], f8, f8, f8)", inline=True)
def _cell_range(meta: np.ndarray, x: float, y: float, r: float
                ) -> tuple[bool, int, int, int, int]:
    """(few, cx0, cx1, cy0, cy1): the grid cells that a square of half-side ``r`` around (x, y)
    overlaps (cx0 > cx1 for none), ``few`` unless that is more than ``QUERY_CELLS``."""
    x0, y0, h, nx, ny = meta[0], meta[1], meta[2], meta[3], meta[4]
    fx0, fx1 = (x - r - x0) / h, (x + r - x0) / h
    fy0, fy1 = (y - r - y0) / h, (y + r - y0) / h
    if not (fx1 >= 0.0 and fx0 < nx and fy1 >= 0.0 and fy0 < ny):  # off the grid, or NaN
        return True, 0, -1, 0, -1
    fx0, fx1 = max(fx0, 0.0), min(fx1, nx - 1.0)
    fy0, fy1 = max(fy0, 0.0), min(fy1, ny - 1.0)
    if (fx1 - fx0 + 2.0) * (fy1 - fy0 + 2.0) > QUERY_CELLS:
        return False, 0, -1, 0, -1
    return True, int(fx0), int(fx1), int(fy0), int(fy1)


@kernel("(f8[:, ::1], i8, f8, f8)", inline=True)
def _box_distance2(boxes: np.ndarray, v: int, x: float, y: float) -> float:
    """Squared distance from (x, y) to box ``v`` (inf for an empty box)."""
    if boxes[v, 0] > boxes[v, 2]:
        return math.inf
    dx = max(boxes[v, 0] - x, 0.0, x - boxes[v, 2])
    dy = max(boxes[v, 1] - y, 0.0, y - boxes[v, 3])
    return dx * dx + dy * dy


@kernel("(f8, f8, f8, f8, f8, f8, f8, f8)", inline=True)
def segment_foot(ax: float, ay: float, bx: float, by: float, x: float, y: float, lo: float,
                 hi: float) -> tuple[float, float]:
    """The foot of (x, y) on the line through a and b, its parameter clipped to [lo, hi] in
    units of b - a: (foot_x, foot_y)."""
    abx, aby = bx - ax, by - ay
    s = ((x - ax) * abx + (y - ay) * aby) / (abx * abx + aby * aby)
    s = min(max(s, lo), hi)
    return ax + s * abx, ay + s * aby


@kernel("(f8[:, ::1], i8, i8, f8, f8)", inline=True)
def _item_distance2(points: np.ndarray, segments: int, i: int, x: float, y: float) -> float:
    """Squared distance from (x, y) to item ``i``: vertex ``i``, or (``segments``) the segment
    from vertex ``i`` to ``i + 1``."""
    if segments:
        fx, fy = segment_foot(points[i, 0], points[i, 1], points[i + 1, 0], points[i + 1, 1],
                              x, y, 0.0, 1.0)
        return (x - fx) * (x - fx) + (y - fy) * (y - fy)
    return (points[i, 0] - x) ** 2 + (points[i, 1] - y) ** 2


@kernel("(f8[:, ::1], i8, i8, f8, f8, i8)", inline=True)
def _first_bound(points: np.ndarray, segments: int, i: int, x: float, y: float, last: int
              ) -> tuple[float, int]:
    """The nearest of items ``i``, ``i + 1`` and ``i + 2`` (up to ``last``) and its squared
    distance: the previous sample's answer or the next ones along the path, where a robot
    that follows it is found a step later (a tight first bound: fewer boxes to look into)."""
    best, best_i = _item_distance2(points, segments, i, x, y), i
    for j in range(i + 1, min(i + 3, last + 1)):
        d = _item_distance2(points, segments, j, x, y)
        if d < best:
            best, best_i = d, j
    return best, best_i


@kernel("(f8[:, ::1], i8, f8[:, ::1], i8[:, ::1], i8, f8, f8, f8, i8, i8, i8)", inline=True)
def _scan_leaf(points: np.ndarray, segments: int, boxes: np.ndarray, spans: np.ndarray, v: int,
               x: float, y: float, best: float, best_i: int, lo: int, hi: int
               ) -> tuple[float, int]:
    """The nearest item of leaf ``v`` within ``lo..hi`` if nearer than ``best``."""
    if _box_distance2(boxes, v, x, y) < best:
        for i in range(max(spans[v, 0], lo), min(spans[v, 1], hi) + 1):
            d = _item_distance2(points, segments, i, x, y)
            if d < best:
                best, best_i = d, i
    return best, best_i


@kernel("(f8[:, ::1], i8, f8[:, ::1], i8[:, ::1], f8, f8, f8, i8, i8, i8, i8[::1], f8[::1])")
def _tree_nearest(points: np.ndarray, segments: int, boxes: np.ndarray, spans: np.ndarray,
                  x: float, y: float, best: float, best_i: int, lo: int, hi: int,
                  stack: np.ndarray, near: np.ndarray) -> tuple[float, int]:
    """:func:`nearest` by the tree (``stack`` and ``near``: room for its walk)."""
    size = len(boxes) // 2
    top = 0
    stack[0] = 1
    near[0] = _box_distance2(boxes, 1, x, y)
    while top >= 0:
        v, dv = stack[top], near[top]
        top -= 1
        if dv >= best or spans[v, 1] < lo or spans[v, 0] > hi:
            continue
        if v >= size:
            best, best_i = _scan_leaf(points, segments, boxes, spans, v, x, y, best, best_i,
                                      lo, hi)
            continue
        a, c = 2 * v, 2 * v + 1
        da, dc = _box_distance2(boxes, a, x, y), _box_distance2(boxes, c, x, y)
        if da <= dc:  # the farther child below the nearer one
            a, c, da, dc = c, a, dc, da
        if da < best:
            top += 1
            stack[top], near[top] = a, da
        if dc < best:
            top += 1
            stack[top], near[top] = c, dc
    return best, best_i


@kernel("(f8[:, ::1], i8, f8[:, ::1], i8[:, ::1], f8[::1], i8[::1], i8[::1], f8, f8, f8, i8, "
        "i8, i8, i8[::1], f8[::1])", inline=True)
def nearest(points: np.ndarray, segments: int, boxes: np.ndarray, spans: np.ndarray,
            meta: np.ndarray, starts: np.ndarray, members: np.ndarray, x: float, y: float,
            best: float, best_i: int, lo: int, hi: int, stack: np.ndarray, near: np.ndarray
            ) -> tuple[float, int]:
    """The item (vertex, or segment if ``segments``) among ``lo..hi`` nearest (x, y), if one is
    nearer than ``best`` (squared; item ``best_i``): (its squared distance, the item)."""
    few, cx0, cx1, cy0, cy1 = _cell_range(meta, x, y, math.sqrt(best))
    if not few:
        return _tree_nearest(points, segments, boxes, spans, x, y, best, best_i, lo, hi,
                             stack, near)
    nx = int(meta[3])
    for cy in range(cy0, cy1 + 1):
        for cx in range(cx0, cx1 + 1):
            c = cy * nx + cx
            for m in range(starts[c], starts[c + 1]):
                v = members[m]
                if spans[v, 1] >= lo and spans[v, 0] <= hi:
                    best, best_i = _scan_leaf(points, segments, boxes, spans, v, x, y, best,
                                              best_i, lo, hi)
    return best, best_i


@kernel("(f8[:, ::1], f8[:, ::1], b1)")
def segment_distances(polyline: np.ndarray, points: np.ndarray, extended: bool) -> np.ndarray:
    """Distance from each of ``points`` (m, 2) to the nearest segment of ``polyline`` (n >= 2
    vertices, none repeated); ``extended``: the first segment reaches up to ``EXTENSION_M``
    behind the start and the last past the end, as lines (``metrics.cross_track_distances``).
    A point that is not finite gets NaN."""
    n = len(polyline)
    boxes, spans = box_tree(polyline, n - 1)
    meta, starts, members = box_grid(boxes)
    stack, near = np.empty(128, dtype=np.int64), np.empty(128)
    out = np.empty(len(points))
    i = 0
    for k in range(len(points)):
        x, y = points[k, 0], points[k, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            out[k] = math.nan
            continue
        best2, i = _first_bound(polyline, 1, i, x, y, n - 2)
        _, i = nearest(polyline, 1, boxes, spans, meta, starts, members, x, y, best2, i, 0,
                       n - 2, stack, near)
        fx, fy = segment_foot(polyline[i, 0], polyline[i, 1], polyline[i + 1, 0],
                              polyline[i + 1, 1], x, y, 0.0, 1.0)
        best = math.hypot(x - fx, y - fy)
        if extended:  # (segment start, its end, the end vertex, the parameter's range)
            for a, b, end, lo, hi in ((0, 1, 0, -math.inf, 0.0),
                                      (n - 2, n - 1, n - 1, 1.0, math.inf)):
                ax, ay, bx, by = polyline[a, 0], polyline[a, 1], polyline[b, 0], polyline[b, 1]
                if ((x - polyline[end, 0]) ** 2 + (y - polyline[end, 1]) ** 2
                        > (best + EXTENSION_M) ** 2):
                    continue  # the line's piece lies within EXTENSION_M of the end
                reach = EXTENSION_M / math.hypot(bx - ax, by - ay)
                fx, fy = segment_foot(ax, ay, bx, by, x, y, max(lo, -reach),
                                      min(hi, 1.0 + reach))
                best = min(best, math.hypot(x - fx, y - fy))
        out[k] = best
    return out


@kernel("(f8[:, ::1], i8[:, ::1], i8, f8, f8, f8, i8, i8)", inline=True)
def _count_leaf(points: np.ndarray, spans: np.ndarray, v: int, x: float, y: float,
                limit: float, lo: int, hi: int) -> int:
    """How many vertices of leaf ``v`` outside ``lo..hi`` lie nearer (x, y) than ``limit``."""
    count = 0
    for i in range(spans[v, 0], spans[v, 1] + 1):
        if (i < lo or i > hi) and _item_distance2(points, 0, i, x, y) < limit:
            count += 1
    return count


@kernel("(f8[:, ::1], f8[:, ::1], i8[:, ::1], f8[::1], i8[::1], i8[::1], f8, f8, f8, i8, i8, "
        "i8, i8[::1])")
def _count_nearer(points: np.ndarray, boxes: np.ndarray, spans: np.ndarray, meta: np.ndarray,
                  starts: np.ndarray, members: np.ndarray, x: float, y: float, limit: float,
                  lo: int, hi: int, enough: int, stack: np.ndarray) -> int:
    """How many vertices outside ``lo..hi`` lie nearer (x, y) than ``limit`` (squared), counted
    up to ``enough``."""
    count = 0
    few, cx0, cx1, cy0, cy1 = _cell_range(meta, x, y, math.sqrt(limit))
    if few:
        nx = int(meta[3])
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                c = cy * nx + cx
                for m in range(starts[c], starts[c + 1]):
                    v = members[m]
                    bx0, _, by0, _ = _box_cells(meta, boxes, v)
                    # a box in several of these cells: counted in the first one only
                    if (max(bx0, cx0) != cx or max(by0, cy0) != cy
                            or (spans[v, 0] >= lo and spans[v, 1] <= hi)
                            or _box_distance2(boxes, v, x, y) >= limit):
                        continue
                    count += _count_leaf(points, spans, v, x, y, limit, lo, hi)
                    if count >= enough:
                        return enough
        return count
    size = len(boxes) // 2
    top = 0
    stack[0] = 1
    while top >= 0 and count < enough:
        v = stack[top]
        top -= 1
        if (_box_distance2(boxes, v, x, y) >= limit
                or (spans[v, 0] >= lo and spans[v, 1] <= hi)):
            continue
        if v >= size:
            count += _count_leaf(points, spans, v, x, y, limit, lo, hi)
            continue
        stack[top + 1] = 2 * v
        stack[top + 2] = 2 * v + 1
        top += 2
    return min(count, enough)


@kernel("(f8[:, ::1], f8[:, ::1], i8, i8)")
def windowed_nearest(trace: np.ndarray, robot: np.ndarray, window: int, crowd: int
                     ) -> np.ndarray:
    """For each sample ``k``, the trace vertex nearest ``robot[k]`` among vertices
    ``k - window .. k``; ``k`` itself where ``crowd`` or more vertices outside that window are
    nearer still, or the robot's position is not finite (``metrics.along_path``: what its
    ``crowd``-nearest search found)."""
    n = len(trace)
    boxes, spans = box_tree(trace, n)
    meta, starts, members = box_grid(boxes)
    stack, near = np.empty(128, dtype=np.int64), np.empty(128)
    out = np.empty(n, dtype=np.int64)
    i = 0
    for k in range(n):
        x, y = robot[k, 0], robot[k, 1]
        lo = max(k - window, 0)
        i = min(max(i, lo), k)
        if not (math.isfinite(x) and math.isfinite(y)):
            out[k] = k
            continue
        d, i = _first_bound(trace, 0, i, x, y, k)
        d, i = nearest(trace, 0, boxes, spans, meta, starts, members, x, y, d, i, lo, k, stack,
                       near)
        out[k] = i
        if crowd <= n - (k - lo + 1) and _count_nearer(
                trace, boxes, spans, meta, starts, members, x, y, d, lo, k, crowd,
                stack) >= crowd:
            out[k] = k
    return out
