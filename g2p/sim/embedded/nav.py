"""Navigation on an embedded scene: navigable grid, geodesics, collisions, greedy follower.

* Navigable: floor cells whose centre is farther than ``agent_radius`` from any non-floor
  cell (signed distance from scikit-fmm), restricted to the largest connected region.
* Geodesic distance to a goal: fast marching (scikit-fmm) from the goal's cell over the
  navigable cells, cached per goal cell; ``inf`` where the goal is unreachable.
* Motion: MOVE_FORWARD is checked in small sub-steps; a blocked move slides along the wall
  (the axis-aligned component that stays navigable), as habitat-sim's sliding does, and
  reports a collision.
* Follower (habitat's ShortestPathFollower, greedy): the best heading is the direction, on
  a circle of one forward step, with the lowest geodesic distance; turn toward it until
  within half a turn angle, then move forward.
"""
from __future__ import annotations

from collections import OrderedDict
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
        zs, xs = np.nonzero(self.navigable)
        self._centres = np.stack([(xs + 0.5) * self.cell, (zs + 0.5) * self.cell], axis=1)  # (N, 2) x, z
        self._fields: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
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
        k = int(np.argmin(((self._centres - q[[0, 2]]) ** 2).sum(axis=1)))
        return np.array([self._centres[k, 0], 0.0, self._centres[k, 1]])

    def field(self, goal: np.ndarray) -> np.ndarray:
        """Geodesic distance (metres) from every cell to the goal's cell; inf off the grid."""
        iz, ix, inside = self._cells(np.asarray(goal, dtype=np.float64))
        key = (int(iz), int(ix))
        if key in self._fields:
            self._fields.move_to_end(key)
            return self._fields[key]
        if not (inside and self.navigable[key]):
            out = np.full(self.navigable.shape, np.inf)
        else:
            phi = np.ones(self.navigable.shape)
            phi[key] = -1.0
            d = skfmm.distance(np.ma.MaskedArray(phi, ~self.navigable), dx=self.cell)
            out = np.where(np.ma.getmaskarray(d), np.inf, np.ma.getdata(d) + self.cell / 2)
            out[key] = 0.0
        self._fields[key] = out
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
        cells = [cur]
        while f[cur] > 0:
            z, x = cur
            z0, x0 = max(z - 1, 0), max(x - 1, 0)
            window = f[z0:z + 2, x0:x + 2]  # the cell and its neighbours; the first lowest in row-major order
            k = int(window.argmin())
            if not window.flat[k] < f[cur]:
                break
            cur = (z0 + k // window.shape[1], x0 + k % window.shape[1])
            cells.append(cur)
        c = np.asarray(cells, dtype=np.float64)
        pts = np.stack([(c[:, 1] + 0.5) * self.cell, np.zeros(len(c)), (c[:, 0] + 0.5) * self.cell], axis=1)
        pts[0], g = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        return np.vstack([pts, g[None]]) if np.linalg.norm(pts[-1] - g) > 1e-9 else pts

    # --- motion -----------------------------------------------------------------------------
    def move(self, position: np.ndarray, delta: np.ndarray, substeps: int = 5,
             slide: bool = True) -> tuple[np.ndarray, bool]:
        """Try ``position + delta``; when blocked, slide along the wall (``slide``, habitat's
        ``try_step``) or stop where the straight move is blocked (``try_step_no_sliding``).
        Returns (new position, collided)."""
        p = np.asarray(position, dtype=np.float64)
        full = self._advance(p, delta, substeps)
        if np.allclose(full, p + delta):
            return full, False
        if not slide:
            return full, True
        options = [full, self._advance(p, delta * np.array([1.0, 0, 0]), substeps),
                   self._advance(p, delta * np.array([0, 0, 1.0]), substeps)]
        best = max(options, key=lambda q: float(np.dot(q - p, delta)))
        return best, True

    def _advance(self, p: np.ndarray, delta: np.ndarray, substeps: int) -> np.ndarray:
        last = p
        for k in range(1, substeps + 1):
            q = p + delta * (k / substeps)
            if not self.is_navigable(q):
                break
            last = q
        return last

    def next_action(self, position: np.ndarray, heading: float, goal: np.ndarray, radius: float,
                    forward_step: float, turn_deg: float) -> FollowerStep:
        pos = np.asarray(position, dtype=np.float64)
        d = float(self.geodesic_distance(pos[None], goal)[0])
        if not np.isfinite(d):
            return FollowerStep(Action.STOP, "unreachable")
        if d < radius:
            return FollowerStep(Action.STOP, "reached")
        rel = np.asarray(goal, dtype=np.float64)[[0, 2]] - pos[[0, 2]]
        if np.linalg.norm(rel) <= forward_step:  # the goal is within one step: face it
            best = np.arctan2(-rel[0], -rel[1])
        else:
            ring = pos + forward_step * _RING
            clear = self.is_navigable(pos + _SUBSTEPS * (ring - pos)[None]).all(axis=0)  # straight move stays free
            cost = np.where(clear, self.geodesic_distance(ring, goal), np.inf)
            if not np.isfinite(cost).any():  # boxed in: every direction collides; turn in place to look for a way out
                return FollowerStep(Action.TURN_LEFT, "moving")
            best = _RING_ANGLES[int(np.argmin(cost))]
        err = (best - heading + np.pi) % (2 * np.pi) - np.pi
        if abs(err) <= np.radians(turn_deg) / 2 + 1e-9:
            return FollowerStep(Action.MOVE_FORWARD, "moving")
        return FollowerStep(Action.TURN_LEFT if err > 0 else Action.TURN_RIGHT, "moving")


_RING_ANGLES = np.radians(np.arange(0, 360, 5.0))  # candidate headings of the follower
_RING = np.stack([-np.sin(_RING_ANGLES), np.zeros_like(_RING_ANGLES), -np.cos(_RING_ANGLES)], axis=1)
_SUBSTEPS = np.linspace(0.2, 1.0, 5)[:, None, None]


def _largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected region of ``mask`` (iterative flood fill)."""
    labels = np.zeros(mask.shape, dtype=np.int32)
    best, best_size, current = 0, 0, 0
    nz, nx = mask.shape
    for start in zip(*np.nonzero(mask)):
        if labels[start]:
            continue
        current += 1
        stack, size = [start], 0
        labels[start] = current
        while stack:
            z, x = stack.pop()
            size += 1
            for dz, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                a, b = z + dz, x + dx
                if 0 <= a < nz and 0 <= b < nx and mask[a, b] and not labels[a, b]:
                    labels[a, b] = current
                    stack.append((a, b))
        if size > best_size:
            best, best_size = current, size
    return labels == best if best else np.zeros_like(mask)
