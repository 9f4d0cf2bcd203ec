"""Ground-truth targets for every step of an oracle trajectory (paper Sec. 3.2).

Pixel target (the Pixel paradigm), in the paper's order of precedence:

1. Task completion: the agent is within ``stop_radius`` (1.0 m, Euclidean) of the goal ->
   STOP = (500, 999). The App. A prompt tells the model 1.5 m; the label rule uses 1.0 m.
   Both are kept: ``LabelConfig.stop_radius`` (labels) and the prompt text (model).
2. Forward: the farthest (latest along the path) future waypoint that passes the
   project-reproject visibility test is projected onto the image; its canvas coordinate
   is the target.
3. Out of view: no future waypoint is visible -> TURN_LEFT / TURN_RIGHT by the mean
   egocentric direction of the next ``turn_lookahead`` (5) waypoints. Waypoints at the
   agent's own position (turning in place) carry no direction and are skipped; when no
   waypoint is left, the goal's direction decides. A mean straight ahead or behind turns left.

That mean direction is kept for every step, whatever its region (``PixelTargets.direction``,
the corpus's ``path_angle``): the target of a research option's readout (``loss.heading_weight``,
not the paper's).

The waypoints are the oracle rollout's per-step positions. Floor points nearer than the
camera's ``blind_distance`` (1.25 m for VLN-CE's camera) are below the image and never
visible, so with ``stop_radius = 1.0`` the steps 1.0-1.25 m before the goal get a TURN
label; ``corpus`` statistics count them.

Action targets (action paradigms of Table 2): the next oracle action and the next ``k``
actions, padded with STOP past the end of the episode.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from g2p.canvas import DIRECTIVE_COORDS, Canvas, Region
from g2p.geometry import VISIBILITY_THRESHOLD_M, Camera, egocentric_angles, visibility
from g2p.track import Track


class Action(IntEnum):
    """VLN-CE's low-level action space (Sec. 3.1), habitat's action ids."""

    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3


@dataclass(frozen=True)
class LabelConfig:
    stop_radius: float = 1.0
    turn_lookahead: int = 5
    same_position_eps: float = 1e-3

    def __post_init__(self) -> None:
        if not self.stop_radius >= 0:
            raise ValueError(f"LabelConfig.stop_radius must be >= 0 metres, got {self.stop_radius}")
        if int(self.turn_lookahead) != self.turn_lookahead or self.turn_lookahead < 1:
            raise ValueError(f"LabelConfig.turn_lookahead must be a positive integer, got {self.turn_lookahead}")


@dataclass(frozen=True)
class PixelTargets:
    """One pixel target per step (all arrays of length T).

    ``region``: ``Region`` code; ``coord``: ``(T, 2)`` integer canvas coordinates 000-999;
    ``waypoint``: index of the target waypoint in the trajectory, -1 for directives;
    ``rgb_xy``: continuous RGB pixel of the projected waypoint, NaN for directives;
    ``direction``: egocentric angle (radians, positive to the left) of the next waypoints' mean
    direction, the one rule 3 turns by, at every step.
    """

    region: np.ndarray
    coord: np.ndarray
    waypoint: np.ndarray
    rgb_xy: np.ndarray
    direction: np.ndarray


def pixel_targets(track: Track, canvas: Canvas, goal: np.ndarray, config: LabelConfig = LabelConfig()) -> PixelTargets:
    """GT pixel of Sec. 3.2 for every step of an oracle trajectory.

    ``track`` holds the rollout's poses and depth frames (its visibility threshold is the
    paper's 0.6 m by default); ``goal (3,)`` is the episode goal. The future waypoints of
    step t are ``track.positions[t + 1:]``.
    """
    g = _goal(goal)
    _check_canvas(canvas, track.camera)
    n = len(track)
    future = np.triu(np.ones((n, n), dtype=bool), k=1)
    goal_angle = egocentric_angles(g[None], track.positions, track.headings)[:, 0]
    return _decide(track.visible & future, track.uv, track.angle, future & (track.distance > config.same_position_eps),
                   np.linalg.norm(track.positions - g, axis=1), goal_angle, canvas, config)


def pixel_target_at(camera: Camera, canvas: Canvas, position: np.ndarray, heading: float, depth: np.ndarray,
                    path: np.ndarray, goal: np.ndarray, config: LabelConfig = LabelConfig(),
                    threshold: float = VISIBILITY_THRESHOLD_M, goal_distance: float | None = None) -> PixelTargets:
    """The same rule for one pose whose future waypoints are ``path (N, 3)`` (e.g. the
    shortest path to the goal, for the ``oracle_pixel`` policy); arrays of length 1.
    ``goal_distance`` replaces the Euclidean distance of the STOP test (a geodesic one keeps
    an agent off the far side of a wall from the goal)."""
    g = _goal(goal)
    _check_canvas(canvas, camera)
    pts = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    pose_p, pose_h = np.asarray(position, dtype=np.float64)[None], np.array([heading], dtype=np.float64)
    v = visibility(camera, pose_p, pose_h, np.asarray(depth)[None], pts, threshold)
    angle = egocentric_angles(pts, pose_p, pose_h)
    away = np.linalg.norm(pts - pose_p, axis=1)[None] > config.same_position_eps
    goal_angle = egocentric_angles(g[None], pose_p, pose_h)[:, 0]
    to_goal = np.linalg.norm(pose_p - g, axis=1) if goal_distance is None else np.array([goal_distance])
    return _decide(v.visible, v.uv, angle, away, to_goal, goal_angle, canvas, config)


def _decide(seen: np.ndarray, uv: np.ndarray, angle: np.ndarray, usable: np.ndarray, to_goal: np.ndarray,
            goal_angle: np.ndarray, canvas: Canvas, config: LabelConfig) -> PixelTargets:
    """Sec. 3.2's precedence for S poses over N waypoints in path order: ``seen (S, N)``
    visible, ``uv (S, N, 2)`` their pixels, ``angle (S, N)`` egocentric angles, ``usable``
    waypoints that may steer a turn (future and away from the pose), ``to_goal (S,)``
    Euclidean distance to the goal and ``goal_angle (S,)``."""
    n = seen.shape[1]
    # farthest along the path: the last visible waypoint of each row
    last = np.where(seen.any(axis=1), n - 1 - np.argmax(seen[:, ::-1], axis=1), -1)
    region = np.full(len(seen), Region.RGB, dtype=np.int8)
    direction = _path_direction(angle, usable, goal_angle, config)
    blind = last < 0
    region[blind] = np.where(direction[blind] >= 0, Region.LEFT, Region.RIGHT)
    region[to_goal < config.stop_radius] = Region.STOP
    forward = region == Region.RGB
    rgb_xy = np.full((len(seen), 2), np.nan)
    rgb_xy[forward] = uv[forward, last[forward]]
    coord = np.zeros((len(seen), 2), dtype=np.int64)
    coord[forward] = canvas.rgb_to_normalized(rgb_xy[forward])
    for r, xy in DIRECTIVE_COORDS.items():
        coord[region == r] = xy
    waypoint = np.where(forward, last, -1)
    return PixelTargets(region=region, coord=coord, waypoint=waypoint, rgb_xy=rgb_xy, direction=direction)


def _path_direction(angle: np.ndarray, usable: np.ndarray, goal_angle: np.ndarray, config: LabelConfig) -> np.ndarray:
    """The egocentric angle of the mean direction of the next ``turn_lookahead`` usable
    waypoints (the goal's direction when none is usable); ``>= 0`` turns left."""
    use = usable & (np.cumsum(usable, axis=1) <= config.turn_lookahead)
    lateral = (np.sin(angle) * use).sum(axis=1)
    ahead = (np.cos(angle) * use).sum(axis=1)
    none = ~use.any(axis=1)
    lateral[none], ahead[none] = np.sin(goal_angle[none]), np.cos(goal_angle[none])
    return np.arctan2(lateral, ahead)


def _goal(goal: np.ndarray) -> np.ndarray:
    g = np.asarray(goal, dtype=np.float64)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"goal must be a finite (x, y, z) point of shape (3,), got {np.asarray(goal).shape}")
    return g


def _check_canvas(canvas: Canvas, camera: Camera) -> None:
    if canvas.rgb_width != camera.width or canvas.rgb_height != camera.height:
        raise ValueError(
            f"canvas RGB region {canvas.rgb_width}x{canvas.rgb_height} does not match the camera "
            f"{camera.width}x{camera.height}"
        )


def action_targets(actions: np.ndarray, k: int) -> np.ndarray:
    """``(T, k)``: the next ``k`` oracle actions from each step, STOP past the episode's end.

    ``k = 1`` is the One Action paradigm's target, ``k = 4`` the Four Actions one (Table 2).
    """
    a = np.asarray(actions)
    if a.ndim != 1 or a.size == 0 or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"actions must be a non-empty 1-D integer array of Action ids, got {a.dtype} {a.shape}")
    if np.any((a < 0) | (a > max(Action))):
        raise ValueError(f"actions contains ids outside {[int(x) for x in Action]}")
    if int(k) != k or k < 1:
        raise ValueError(f"k must be a positive integer, got {k}")
    padded = np.concatenate([a, np.full(k, Action.STOP, dtype=a.dtype)])
    idx = np.arange(a.size)[:, None] + np.arange(k)[None, :]
    return padded[idx]
