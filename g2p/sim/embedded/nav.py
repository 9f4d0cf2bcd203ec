"""Navigation on an embedded scene: navigable grid, geodesics, collisions, greedy follower.

* Navigable: floor cells whose centre is farther than ``agent_radius`` from any non-floor
  cell (signed distance from scikit-fmm), restricted to the largest connected region.
* Geodesic distance to a goal: fast marching (scikit-fmm) from the goal's cell over the
  navigable cells, cached per goal cell; ``inf`` where the goal is unreachable. The follower
  asks for a field cut at a reach a little beyond the agent (exact below it, :meth:`NavGrid.field`)
  and falls back to the whole grid's when it needs more.
* Motion: MOVE_FORWARD is checked in small sub-steps; a blocked move slides along the wall
  (the axis-aligned component that stays navigable), as habitat-sim's sliding does, and
  reports a collision.
* Follower (habitat's ShortestPathFollower, greedy): the best heading is the direction, on
  a circle of one forward step, with the lowest geodesic distance; turn toward it until
  within half a turn angle, then move forward.

What runs once per low-level action (the follower, the move, snapping, the path's descent)
is compiled with numba; each kernel is the numpy definition above, action for action
(``tests/test_embedded_sim.py`` holds the numpy references and compares them).
"""
from __future__ import annotations

from collections import OrderedDict

import numba
import numpy as np
import skfmm

from g2p.labels import Action
from g2p.sim.embedded.scene import FLOOR, Scene
from g2p.sim.protocol import FollowerStep


class NavGrid:
    def __init__(self, scene: Scene, agent_radius: float = 0.1, cache_size: int = 64) -> None:
        self.scene, self.cell, self.agent_radius = scene, scene.cell, agent_radius
        free = scene.labels == FLOOR
        phi = np.where(free, 1.0, -1.0)
        clearance = skfmm.distance(np.pad(phi, 1, constant_values=-1.0), dx=self.cell)[1:-1, 1:-1]
        # fmm puts the boundary half a cell inside an obstacle: centre distance to the obstacle edge
        nav = free & (clearance - self.cell / 2 > agent_radius)
        self.navigable = _largest_component(nav)
        self._fields: OrderedDict[tuple[int, int], tuple[np.ndarray, float]] = OrderedDict()  # field, reach
        self._cache_size = cache_size

    # --- queries ----------------------------------------------------------------------------
    def _cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        iz, ix = self.scene.cell_of(points)
        nz, nx = self.navigable.shape
        inside = (iz >= 0) & (iz < nz) & (ix >= 0) & (ix < nx)
        # np.minimum / np.maximum: np.clip's wrapper costs ~20 us a call, and this is called per step
        return np.minimum(np.maximum(iz, 0), nz - 1), np.minimum(np.maximum(ix, 0), nx - 1), inside

    def is_navigable(self, points: np.ndarray) -> np.ndarray:
        iz, ix, inside = self._cells(points)
        return inside & self.navigable[iz, ix]

    def snap_point(self, point: np.ndarray) -> np.ndarray:
        """The centre of the navigable cell nearest to ``point`` (y set to the floor, 0)."""
        q = np.asarray(point, dtype=np.float64)
        iz, ix = _nearest_cell(self.navigable, self.cell, float(q[0]), float(q[2]))
        if iz < 0:
            raise ValueError(f"scene {self.scene.scene_id} has no navigable cell to snap to")
        return np.array([(ix + 0.5) * self.cell, 0.0, (iz + 0.5) * self.cell])

    def field(self, goal: np.ndarray, reach: float = np.inf) -> np.ndarray:
        """Geodesic distance (metres) from every cell to the goal's cell; inf off the grid.

        With a finite ``reach`` the march runs in a window around the goal and stops at that
        distance: the values below ``reach`` are exactly the whole grid's (fast marching accepts
        cells in increasing distance, and a path shorter than ``reach`` stays in the window), the
        rest are inf. A follower tracking a nearby waypoint needs no more (~2 ms against ~9 ms)."""
        iz, ix, inside = self._cells(np.asarray(goal, dtype=np.float64))
        key = (int(iz), int(ix))
        if key in self._fields and self._fields[key][1] >= reach:
            self._fields.move_to_end(key)
            return self._fields[key][0]
        out = np.full(self.navigable.shape, np.inf)
        if inside and self.navigable[key]:
            if np.isfinite(reach):
                m = int(np.ceil(reach / self.cell)) + 3
                box = np.s_[max(key[0] - m, 0):key[0] + m + 1, max(key[1] - m, 0):key[1] + m + 1]
            else:
                box = np.s_[:, :]
            phi = np.ones(self.navigable.shape)
            phi[key] = -1.0
            # skfmm reads its inputs' memory as C-contiguous: a window is copied
            d = skfmm.distance(np.ma.MaskedArray(np.ascontiguousarray(phi[box]), np.ascontiguousarray(~self.navigable[box])),
                               dx=self.cell, **({"narrow": reach} if np.isfinite(reach) else {}))
            out[box] = np.where(np.ma.getmaskarray(d), np.inf, np.ma.getdata(d) + self.cell / 2)
            out[key] = 0.0
        self._fields[key] = (out, reach)
        self._fields.move_to_end(key)
        if len(self._fields) > self._cache_size:
            self._fields.popitem(last=False)
        return out

    def geodesic_distance(self, points: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Geodesic distance of ``points (..., 3)`` to ``goal``; inf where not navigable/unreachable."""
        f = self.field(goal)
        iz, ix, inside = self._cells(points)
        d = np.where(inside & self.navigable[iz, ix], f[iz, ix], np.inf)
        # within the goal's own cell the field is 0: use the straight-line distance there
        g = np.asarray(goal, dtype=np.float64)
        gz, gx = self.scene.cell_of(g)
        flat = np.linalg.norm(np.asarray(points, dtype=np.float64)[..., [0, 2]] - g[[0, 2]], axis=-1)
        return np.where((iz == gz) & (ix == gx) & np.isfinite(d), flat, d)

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Navigable cell centres ``(N, 3)`` from ``start`` to ``goal``: steepest descent of the
        geodesic field over the 8 neighbours, ending at ``goal`` itself. Raises if unreachable."""
        f = self.field(goal)
        iz, ix, inside = self._cells(np.asarray(start, dtype=np.float64))
        cur = (int(iz), int(ix))
        if not (inside and np.isfinite(f[cur])):
            raise ValueError(f"no path from {np.round(start, 2).tolist()} to {np.round(goal, 2).tolist()}")
        cells = _descend(f, cur[0], cur[1])
        c = cells.astype(np.float64)
        pts = np.stack([(c[:, 1] + 0.5) * self.cell, np.zeros(len(c)), (c[:, 0] + 0.5) * self.cell], axis=1)
        pts[0], g = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        return np.vstack([pts, g[None]]) if np.linalg.norm(pts[-1] - g) > 1e-9 else pts

    # --- motion -----------------------------------------------------------------------------
    def move(self, position: np.ndarray, delta: np.ndarray, substeps: int = 5,
             slide: bool = True) -> tuple[np.ndarray, bool]:
        """Try ``position + delta``; when blocked, slide along the wall (``slide``, habitat's
        ``try_step``) or stop where the straight move is blocked (``try_step_no_sliding``).
        Returns (new position, collided)."""
        out = np.empty(3)
        collided = _move(self.navigable, self.cell, np.asarray(position, dtype=np.float64),
                         np.asarray(delta, dtype=np.float64), int(substeps), bool(slide), out)
        return out, collided

    def next_action(self, position: np.ndarray, heading: float, goal: np.ndarray, radius: float,
                    forward_step: float, turn_deg: float) -> FollowerStep:
        pos, g = np.asarray(position, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        # a field that reaches well past the agent (FOLLOW_REACH), else the whole grid's
        reach = FOLLOW_REACH * max(float(np.linalg.norm(g[[0, 2]] - pos[[0, 2]])), forward_step) + 0.5
        for r in (reach, np.inf):
            action, reason = _follow(self.field(g, r), r, self.navigable, self.cell, pos, float(heading), g,
                                     float(radius), float(forward_step), float(np.radians(turn_deg)), _RING,
                                     _RING_ANGLES, _SUBSTEPS)
            if reason != _BEYOND:
                return FollowerStep(Action(action), _REASONS[reason])
        raise AssertionError("the whole grid's field is never beyond reach")


_RING_ANGLES = np.radians(np.arange(0, 360, 5.0))  # candidate headings of the follower
_RING = np.stack([-np.sin(_RING_ANGLES), np.zeros_like(_RING_ANGLES), -np.cos(_RING_ANGLES)], axis=1)
_SUBSTEPS = np.linspace(0.2, 1.0, 5)  # fractions of a forward step checked for a clear move
_REASONS = ("moving", "reached", "unreachable")
_BEYOND = 3  # _follow's answer when it needs field values past the field's reach
FOLLOW_REACH = 1.2  # the follower's field reaches this many times the straight-line distance (+ 0.5 m)


@numba.njit(cache=True)
def _nearest_cell(navigable, cell, qx, qz):
    """The navigable cell whose centre is nearest to ``(qx, qz)`` (the first in row-major order
    on a tie), searched in growing windows around the point's cell: a cell outside a window of
    radius r lies at least (r + 0.5) cells away, so a window's best nearer than that is the
    best of the grid (by a margin, so that a tie across the bound is searched on). ``(-1, -1)``
    when no cell is navigable."""
    nz, nx = navigable.shape
    iz, ix = int(np.floor(qz / cell)), int(np.floor(qx / cell))
    r = 1
    while True:
        bz, bx, bd = -1, -1, np.inf
        for a in range(max(iz - r, 0), min(iz + r + 1, nz)):
            for b in range(max(ix - r, 0), min(ix + r + 1, nx)):
                if navigable[a, b]:
                    dx, dz = (b + 0.5) * cell - qx, (a + 0.5) * cell - qz
                    d = dx * dx + dz * dz
                    if d < bd:
                        bz, bx, bd = a, b, d
        whole = iz - r <= 0 and ix - r <= 0 and iz + r >= nz - 1 and ix + r >= nx - 1
        if whole or bd < ((r + 0.5) * cell) ** 2 * (1 - 1e-9):
            return bz, bx
        r *= 2


@numba.njit(cache=True)
def _distance_at(f, navigable, cell, x, z, goal):
    """:meth:`NavGrid.geodesic_distance` of one point ``(x, z)``: the field at its cell, inf off
    the navigable grid, the straight-line distance inside the goal's own cell."""
    nz, nx = navigable.shape
    iz, ix = int(np.floor(z / cell)), int(np.floor(x / cell))
    if iz < 0 or iz >= nz or ix < 0 or ix >= nx or not navigable[iz, ix]:
        return np.inf
    d = f[iz, ix]
    if np.isfinite(d) and iz == int(np.floor(goal[2] / cell)) and ix == int(np.floor(goal[0] / cell)):
        return np.sqrt((x - goal[0]) ** 2 + (z - goal[2]) ** 2)
    return d


@numba.njit(cache=True)
def _navigable_at(navigable, cell, x, z):
    nz, nx = navigable.shape
    iz, ix = int(np.floor(z / cell)), int(np.floor(x / cell))
    return 0 <= iz < nz and 0 <= ix < nx and navigable[iz, ix]


@numba.njit(cache=True)
def _follow(f, reach, navigable, cell, pos, heading, goal, radius, forward_step, turn, ring, ring_angles, substeps):
    """The greedy follower's next action (module docstring) on the goal's field ``f``, exact
    below ``reach``: ``(Action code, index into _REASONS)``, or ``_BEYOND`` when a value it
    needs is not below ``reach`` (then it must be asked again with the whole grid's field).
    Compiled: it runs once per low-level action."""
    d = _distance_at(f, navigable, cell, pos[0], pos[2], goal)
    if not d < reach:
        return 0, (3 if reach < np.inf else 2)
    if d < radius:
        return 0, 1
    rx, rz = goal[0] - pos[0], goal[2] - pos[2]
    if np.sqrt(rx * rx + rz * rz) <= forward_step:  # the goal is within one step: face it
        best = np.arctan2(-rx, -rz)
    else:
        k_best, c_best = -1, np.inf
        for k in range(len(ring_angles)):
            qx, qz = pos[0] + forward_step * ring[k, 0], pos[2] + forward_step * ring[k, 2]
            clear = True  # the straight move stays free
            for s in substeps:
                if not _navigable_at(navigable, cell, pos[0] + s * (qx - pos[0]), pos[2] + s * (qz - pos[2])):
                    clear = False
                    break
            if clear:
                c = _distance_at(f, navigable, cell, qx, qz, goal)
                if not c < reach and reach < np.inf:
                    return 0, 3
                if c < c_best:
                    k_best, c_best = k, c
        if k_best < 0:  # boxed in: every direction collides; turn in place to look for a way out
            return 2, 0
        best = ring_angles[k_best]
    err = (best - heading + np.pi) % (2 * np.pi) - np.pi
    if abs(err) <= turn / 2 + 1e-9:
        return 1, 0
    return (2, 0) if err > 0 else (3, 0)


@numba.njit(cache=True)
def _advance(navigable, cell, p, delta, substeps, out):
    """The last of ``p + delta * k / substeps`` (k = 1..substeps) before the first that is not
    navigable, into ``out`` (``p`` when the first is blocked)."""
    out[:] = p
    for k in range(1, substeps + 1):
        f = k / substeps
        qx, qy, qz = p[0] + delta[0] * f, p[1] + delta[1] * f, p[2] + delta[2] * f
        if not _navigable_at(navigable, cell, qx, qz):
            return
        out[0], out[1], out[2] = qx, qy, qz


@numba.njit(cache=True)
def _move(navigable, cell, p, delta, substeps, slide, out):
    """:meth:`NavGrid.move` into ``out``; returns whether the move collided. Of the full move and
    its two axis-aligned parts, the slide keeps the one that gets furthest along ``delta`` (the
    first on a tie)."""
    _advance(navigable, cell, p, delta, substeps, out)
    reached = True  # np.allclose(out, p + delta)
    for i in range(3):
        b = p[i] + delta[i]
        if not abs(out[i] - b) <= 1e-8 + 1e-5 * abs(b):
            reached = False
    if reached:
        return False
    if not slide:
        return True
    best = (out[0] - p[0]) * delta[0] + (out[1] - p[1]) * delta[1] + (out[2] - p[2]) * delta[2]
    part, q = np.zeros(3), np.empty(3)
    for axis in (0, 2):
        part[:] = 0.0
        part[axis] = delta[axis]
        _advance(navigable, cell, p, part, substeps, q)
        gain = (q[0] - p[0]) * delta[0] + (q[1] - p[1]) * delta[1] + (q[2] - p[2]) * delta[2]
        if gain > best:
            best = gain
            out[:] = q
    return True


@numba.njit(cache=True)
def _descend(f, z, x):
    """Steepest descent of the field ``f`` from cell ``(z, x)`` over the 8 neighbours (the first
    lowest in row-major order) until 0 or no lower neighbour: the cells ``(N, 2)`` visited."""
    nz, nx = f.shape
    cells = [(z, x)]
    while f[z, x] > 0:
        z0, x0 = max(z - 1, 0), max(x - 1, 0)
        bz, bx = z0, x0
        for a in range(z0, min(z + 2, nz)):
            for b in range(x0, min(x + 2, nx)):
                if f[a, b] < f[bz, bx]:
                    bz, bx = a, b
        if not f[bz, bx] < f[z, x]:
            break
        z, x = bz, bx
        cells.append((z, x))
    out = np.empty((len(cells), 2), np.int64)
    for i in range(len(cells)):
        out[i, 0], out[i, 1] = cells[i]
    return out


def _largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected region of ``mask`` (the first in row-major order of its first
    cell on a tie; none when ``mask`` is empty)."""
    labels, best = _components(np.ascontiguousarray(mask, dtype=np.bool_))
    return labels == best if best else np.zeros_like(mask, dtype=bool)


@numba.njit(cache=True)
def _components(mask):
    """Flood fill: ``(labels, label of the largest component)``, labels numbered in row-major
    order of each component's first cell, 0 off the mask (0.15 s a scene in Python)."""
    nz, nx = mask.shape
    labels = np.zeros((nz, nx), np.int32)
    stack = np.empty(nz * nx, np.int64)
    best, best_size, current = 0, 0, 0
    for start in range(nz * nx):
        if not mask.flat[start] or labels.flat[start]:
            continue
        current += 1
        labels.flat[start] = current
        stack[0], top, size = start, 1, 0
        while top:
            top -= 1
            z, x = divmod(stack[top], nx)
            size += 1
            for a, b in ((z + 1, x), (z - 1, x), (z, x + 1), (z, x - 1)):
                if 0 <= a < nz and 0 <= b < nx and mask[a, b] and not labels[a, b]:
                    labels[a, b] = current
                    stack[top] = a * nx + b
                    top += 1
        if size > best_size:
            best, best_size = current, size
    return labels, best
