"""The privileged answers at any pose (App. C's upper bounds, and the labels of on-policy states).

:func:`oracle_pixel_target` is ``oracle_pixel``'s decision: Sec. 3.2's pixel rule
(:func:`g2p.labels.pixel_target_at`) for the current view against the simulator's shortest
path to the goal, with the follower's move where no waypoint is visible.
:func:`follower_actions` is ``oracle_action``'s: the follower's next actions, peeked and the
agent put back. The policies (:mod:`g2p.policies`) answer with them; the on-policy corpus
(:mod:`g2p.data.onpolicy`) labels the poses a learned policy visited with them.
"""
from __future__ import annotations

import numpy as np

from g2p.canvas import DIRECTIVE_COORDS, FORWARD_FALLBACK, Canvas, Region
from g2p.labels import Action, LabelConfig, PixelTargets, pixel_target_at
from g2p.sim.protocol import Obs, Simulator

GOAL_RADIUS = 0.25  # where the oracles stop, as the GT rollouts do


def resample(path: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres along a polyline (after its first point), ending at its end."""
    p = np.asarray(path, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return p[-1:]
    at = np.append(np.arange(spacing, s[-1], spacing), s[-1])
    return np.stack([np.interp(at, s, p[:, k]) for k in range(3)], axis=1)


def oracle_pixel_target(sim: Simulator, obs: Obs, goal: np.ndarray, canvas: Canvas,
                        label: LabelConfig = LabelConfig()) -> PixelTargets:
    """The pixel label of the view ``obs`` (the simulator's current pose) towards ``goal``
    (arrays of length 1; ``waypoint`` is -1 and ``rgb_xy`` NaN for the follower's fallback)."""
    try:
        path = sim.shortest_path(obs.position, goal)
    except ValueError:  # the goal is unreachable from here: head for it in a straight line
        path = np.stack([obs.position, goal])
    target = pixel_target_at(sim.config.camera, canvas, obs.position, obs.heading, obs.depth,
                             resample(path, sim.config.forward_step), goal, label,
                             goal_distance=float(sim.geodesic_distance(obs.position[None], goal)[0]))
    if target.region[0] not in (Region.LEFT, Region.RIGHT):
        return target
    # No waypoint is visible. Sec. 3.2's rule turns towards the next waypoints' mean direction,
    # but when they lie ahead inside the camera's blind band (around a door frame, say) a turn
    # cannot reveal them and the rule flips sign turn after turn. The oracle then does what the
    # follower does: step forward (the App. C forward pixel) or turn its way.
    follower = sim.next_action(goal, GOAL_RADIUS).action
    region = {Action.MOVE_FORWARD: Region.RGB, Action.TURN_LEFT: Region.LEFT, Action.TURN_RIGHT: Region.RIGHT,
              Action.STOP: Region.STOP}[Action(follower)]
    coord = FORWARD_FALLBACK if region == Region.RGB else DIRECTIVE_COORDS[region]
    return PixelTargets(np.array([region], dtype=np.int8), np.array([coord], dtype=np.int64),
                        np.array([-1]), np.full((1, 2), np.nan), target.direction)


def follower_actions(sim: Simulator, goal: np.ndarray, k: int) -> list[Action]:
    """The follower's next ``k`` actions from the current pose (STOP repeated after a STOP); the
    agent is put back where it stood."""
    position, heading = sim.agent_state()
    out: list[Action] = []
    for i in range(k):
        out.append(Action(sim.next_action(goal, GOAL_RADIUS).action) if not out or out[-1] != Action.STOP
                   else Action.STOP)
        if i < k - 1 and out[-1] != Action.STOP:
            sim.step(out[-1])
    if len(out) > 1:
        sim.reset(position, heading)
    return out
