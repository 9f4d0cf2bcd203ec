"""An analytic world of full-height walls over a flat floor, and VLN-CE's discrete motion.

``WallWorld`` renders exact z-depth by casting one horizontal ray per image column against
wall segments (the camera has no pitch, so a vertical wall has one depth per column) and
intersecting each row's ray with the floor and ceiling planes. It is the hand-checkable
ground truth for the geometry, label and ViKeyMem tests and the label benchmark.

``dead_reckon`` integrates the low-level action space of Sec. 3.1 (MOVE_FORWARD 0.25 m,
TURN_LEFT / TURN_RIGHT 15 deg, STOP) without collisions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g2p.geometry import Camera, validate_poses
from g2p.labels import Action

FORWARD_STEP_M = 0.25
TURN_ANGLE_DEG = 15.0


@dataclass(frozen=True)
class WallWorld:
    """Wall segments ``(S, 4)`` as ``x0, z0, x1, z1`` on a floor at ``floor_y``."""

    walls: np.ndarray
    floor_y: float = 0.0
    ceiling_height: float = 2.5

    def render_depth(self, camera: Camera, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """``(T, H, W)`` float32 z-depth from each pose; 0 where a ray meets nothing."""
        p, h = validate_poses(positions, headings)
        walls = np.asarray(self.walls, dtype=np.float64).reshape(-1, 4)
        xc = (np.arange(camera.width) + 0.5 - camera.cx) / camera.fx  # camera x per unit z
        c, s = np.cos(h)[:, None], np.sin(h)[:, None]
        dx = c * xc[None] - s  # world direction of each column ray with camera z = 1
        dz = -s * xc[None] - c
        a = walls[None, None, :, 0:2] - p[:, None, None][..., [0, 2]]  # (T, 1, S, 2)
        e = (walls[:, 2:4] - walls[:, 0:2])[None, None]
        den = -dx[..., None] * e[..., 1] + dz[..., None] * e[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-a[..., 0] * e[..., 1] + a[..., 1] * e[..., 0]) / den
            w = (dx[..., None] * a[..., 1] - dz[..., None] * a[..., 0]) / den
        hit = (np.abs(den) > 1e-12) & (t > 1e-9) & (w >= 0) & (w <= 1)
        wall = np.where(hit, t, np.inf).min(axis=-1) if walls.size else np.full(dx.shape, np.inf)  # (T, W)

        yc = (np.arange(camera.height) + 0.5 - camera.cy) / camera.fy  # camera y (down) per unit z
        eye = (p[:, 1] + camera.sensor_height - self.floor_y)[:, None]  # camera height above the floor
        with np.errstate(divide="ignore"):
            plane = np.where(yc > 0, eye / yc, np.where(yc < 0, (self.ceiling_height - eye) / -yc, np.inf))
        depth = np.minimum(wall[:, None, :], plane[:, :, None])
        return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)


def dead_reckon(
    start: np.ndarray,
    heading: float,
    actions,
    forward_step: float = FORWARD_STEP_M,
    turn_deg: float = TURN_ANGLE_DEG,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses before each action and after the last: ``positions (A+1, 3)``, ``headings (A+1,)``.

    STOP leaves the pose unchanged.
    """
    p, h = validate_poses(np.asarray(start, dtype=np.float64)[None], np.array([heading], dtype=np.float64))
    acts = [Action(int(a)) for a in actions]
    turn = np.radians(turn_deg)
    pos, head = [p[0]], [h[0]]
    for act in acts:
        q, th = pos[-1].copy(), head[-1]
        if act == Action.MOVE_FORWARD:
            q += forward_step * np.array([-np.sin(th), 0.0, -np.cos(th)])
        elif act == Action.TURN_LEFT:
            th = th + turn
        elif act == Action.TURN_RIGHT:
            th = th - turn
        pos.append(q)
        head.append(th)
    return np.array(pos), np.array(head)
