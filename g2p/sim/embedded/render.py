"""RGB-D raycaster for embedded scenes (numba, one horizontal ray per image column).

The camera has no pitch, so each column's ray is a line in the floor plane. It is marched
cell by cell through the scene grid (DDA); landmark cells it crosses are remembered
(entry and exit depth), and the march stops at the first wall. Each pixel of the column
then takes, in order of distance, the first landmark whose front face or top it meets at
its height, else the wall, else the floor or the ceiling. Depth is the z-depth of that
hit (the column ray is parameterised with camera z = 1). Colours: the wall and the floor
take their room type's colour, the floor with a 0.5 m checker (a per-cell texture looked
up per pixel), faces are shaded by orientation, landmarks take their colour (tops brighter).
"""
from __future__ import annotations

import numba
import numpy as np

from g2p.geometry import Camera, validate_poses
from g2p.sim.embedded.scene import CEILING_RGB, LANDMARK, WALL_HEIGHT, Scene

MAX_HITS = 8
MAX_DEPTH = 60.0
CHECKER_M = 0.5


@numba.njit(cache=True)
def _dda_axis(p, d, cell):
    """Start of a grid march along one axis: (cell index, step, t per cell, t to the first boundary)."""
    i = int(np.floor(p / cell))
    if d > 0:
        return i, 1, cell / d, ((i + 1) * cell - p) / d
    if d < 0:
        return i, -1, cell / -d, (i * cell - p) / d
    return i, 1, 1e30, 1e30


@numba.njit(cache=True)
def _tint(table, i, scale, offset, gray):
    """Colour ``table[i] * scale + offset``; ``gray * scale`` where ``i < 0`` (outside every room)."""
    if i < 0:
        v = gray * scale
        return v, v, v
    return table[i, 0] * scale + offset, table[i, 1] * scale + offset, table[i, 2] * scale + offset


@numba.njit(cache=True, fastmath=True)
def _render(labels, room, cell, px, pz, eye, heading, width, height, fx, fy, cx, cy,
            wall_rgb, floor_tex, mark_rgb, mark_h, wall_h, ceil_rgb, rgb, depth, with_rgb):
    nz, nx = labels.shape
    c, s = np.cos(heading), np.sin(heading)
    hit_in = np.empty(MAX_HITS)
    hit_out = np.empty(MAX_HITS)
    hit_id = np.empty(MAX_HITS, np.int64)
    hit_side = np.empty(MAX_HITS, np.int64)
    slope = np.empty(height)  # downward slope of each row's ray per unit depth
    plane = np.empty(height)  # depth at which each row's ray meets the floor or the ceiling
    for row in range(height):
        slope[row] = (row + 0.5 - cy) / fy
        plane[row] = eye / slope[row] if slope[row] > 0 else ((wall_h - eye) / -slope[row] if slope[row] < 0 else 0.0)
    for col in range(width):
        xc = (col + 0.5 - cx) / fx
        dx = c * xc - s
        dz = -s * xc - c
        ix, step_x, tdx, tx = _dda_axis(px, dx, cell)
        iz, step_z, tdz, tz = _dda_axis(pz, dz, cell)
        n_hits = 0
        t_wall = MAX_DEPTH
        wall_room = -1
        wall_side = 0
        cur_room = room[iz, ix] if 0 <= iz < nz and 0 <= ix < nx else -1
        side = 0
        while True:
            if tx < tz:
                t_next = tx
                tx += tdx
                ix += step_x
                side = 0
            else:
                t_next = tz
                tz += tdz
                iz += step_z
                side = 1
            if t_next > MAX_DEPTH:
                break
            if not (0 <= iz < nz and 0 <= ix < nx):
                t_wall = t_next
                wall_room = cur_room
                wall_side = side
                break
            lab = labels[iz, ix]
            if lab == 1:
                t_wall = t_next
                wall_room = cur_room
                wall_side = side
                break
            if lab >= LANDMARK:
                t_exit = min(tx, tz)
                if n_hits > 0 and hit_id[n_hits - 1] == lab - LANDMARK and abs(hit_out[n_hits - 1] - t_next) < 1e-9:
                    hit_out[n_hits - 1] = t_exit  # same box, next cell
                elif n_hits < MAX_HITS:
                    hit_in[n_hits] = t_next
                    hit_out[n_hits] = t_exit
                    hit_id[n_hits] = lab - LANDMARK
                    hit_side[n_hits] = side
                    n_hits += 1
            else:
                r = room[iz, ix]
                if r >= 0:
                    cur_room = r
        wr, wg, wb = _tint(wall_rgb, wall_room, 0.9 if wall_side == 0 else 0.75, 0.0, 120.0)
        for row in range(height):
            sy = slope[row]
            found = False
            for k in range(n_hits):
                hk = mark_h[hit_id[k]]
                y_in = eye - sy * hit_in[k]
                if 0.0 <= y_in <= hk:
                    depth[row, col] = hit_in[k]
                    if with_rgb:
                        r0, g0, b0 = _tint(mark_rgb, hit_id[k], 0.8 if hit_side[k] == 0 else 0.65, 0.0, 0.0)
                        _put(rgb, row, col, r0, g0, b0)
                    found = True
                    break
                if y_in > hk and sy > 0:
                    t_top = (eye - hk) / sy
                    if hit_in[k] <= t_top <= hit_out[k]:
                        depth[row, col] = t_top
                        if with_rgb:
                            r0, g0, b0 = _tint(mark_rgb, hit_id[k], 1.1, 10.0, 0.0)  # tops brighter
                            _put(rgb, row, col, r0, g0, b0)
                        found = True
                        break
            if found:
                continue
            y_w = eye - sy * t_wall
            if t_wall < MAX_DEPTH and 0.0 <= y_w <= wall_h:
                depth[row, col] = t_wall
                if with_rgb:
                    _put(rgb, row, col, wr, wg, wb)
            elif sy > 0:
                d = plane[row]
                depth[row, col] = d
                if not with_rgb:
                    continue
                jx = int(np.floor((px + d * dx) / cell))
                jz = int(np.floor((pz + d * dz) / cell))
                if 0 <= jz < nz and 0 <= jx < nx:
                    rgb[row, col, 0] = floor_tex[jz, jx, 0]
                    rgb[row, col, 1] = floor_tex[jz, jx, 1]
                    rgb[row, col, 2] = floor_tex[jz, jx, 2]
                else:
                    _put(rgb, row, col, 100.0, 100.0, 100.0)
            else:
                depth[row, col] = plane[row]  # the ceiling (0 on an exact horizon row)
                if with_rgb:
                    _put(rgb, row, col, ceil_rgb[0], ceil_rgb[1], ceil_rgb[2])


@numba.njit(cache=True)
def _put(rgb, row, col, r, g, b):
    rgb[row, col, 0] = np.uint8(min(255.0, max(0.0, r)))
    rgb[row, col, 1] = np.uint8(min(255.0, max(0.0, g)))
    rgb[row, col, 2] = np.uint8(min(255.0, max(0.0, b)))


def floor_texture(scene: Scene, floors: np.ndarray) -> np.ndarray:
    """``(Nz, Nx, 3) uint8`` floor colour of every cell: its room's floor with a 0.5 m checker
    (at cell resolution), gray outside every room. Looked up per floor pixel."""
    nz, nx = scene.shape
    iz, ix = np.mgrid[0:nz, 0:nx]
    per = max(1, int(round(CHECKER_M / scene.cell)))
    check = np.where((iz // per + ix // per) % 2 == 0, 1.0, 0.85)[..., None]
    base = np.where(scene.room[..., None] >= 0, floors[np.maximum(scene.room, 0)], 100.0)
    return np.clip(base * check, 0, 255).astype(np.uint8)


class Renderer:
    """Renders RGB (uint8) and z-depth (float32 metres) of a scene from agent poses."""

    def __init__(self, scene: Scene, camera: Camera) -> None:
        self.scene, self.camera = scene, camera
        self._walls, floors, self._marks, self._heights = scene.colour_tables()
        self._floor = floor_texture(scene, floors)
        self._ceiling = np.array(CEILING_RGB, dtype=np.float32)

    def render(self, position: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """``(rgb, depth)`` at a pose."""
        return self._frames(position, heading, True)

    def render_depth(self, position: np.ndarray, heading: float) -> np.ndarray:
        """The depth frame alone, equal to :meth:`render`'s (no colour work: ~half a render)."""
        return self._frames(position, heading, False)[1]

    def _frames(self, position: np.ndarray, heading: float, with_rgb: bool) -> tuple[np.ndarray, np.ndarray]:
        p, h = validate_poses(np.asarray(position, dtype=np.float64)[None], np.array([heading], dtype=np.float64))
        cam = self.camera
        rgb = np.empty((cam.height, cam.width, 3) if with_rgb else (0, 0, 3), dtype=np.uint8)
        depth = np.empty((cam.height, cam.width), dtype=np.float32)
        eye = p[0, 1] + cam.sensor_height
        _render(self.scene.labels, self.scene.room, self.scene.cell, p[0, 0], p[0, 2], eye, h[0],
                cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy,
                self._walls, self._floor, self._marks, self._heights, WALL_HEIGHT, self._ceiling, rgb, depth, with_rgb)
        return rgb, depth
