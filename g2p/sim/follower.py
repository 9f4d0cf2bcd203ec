"""VLN-CE's shortest-path follower, on any backend of the simulator protocol (App. C).

VLN-CE's ``_gt`` actions were made by habitat-lab v0.1.4's ``ShortestPathFollower``, which
VLN-CE keeps as ``ShortestPathFollowerCompat`` (``habitat_extensions/shortest_path_follower.py``),
in its ``geodesic_path`` mode: stop once the geodesic distance is ``<= radius``; otherwise take
the direction from the first to the second point of the shortest path, move forward when the
agent faces it within one turn angle, else turn to the side whose turn brings the heading
closer. habitat-sim's ``GreedyGeodesicFollower`` (which tries every action against the
navmesh) is a different follower with different rollouts, so a backend names which follower
it runs (``SimConfig.follower``: ``native`` = the backend's own, ``vlnce_compat`` = this one)
and that name is part of the simulator settings provenance and tables compare.
"""
from __future__ import annotations

import numpy as np

from g2p.labels import Action
from g2p.sim.protocol import FollowerStep
EPSILON = 1e-6  # as the compat follower's


def wrap(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def vlnce_compat_step(sim, goal: np.ndarray, radius: float) -> FollowerStep:
    """The next action of ``ShortestPathFollowerCompat`` (geodesic_path mode) for ``sim``
    (anything with ``agent_state``, ``geodesic_distance``, ``shortest_path`` and ``config``)."""
    position, heading = sim.agent_state()
    goal = np.asarray(goal, dtype=np.float64)
    d = float(sim.geodesic_distance(np.asarray(position)[None], goal)[0])
    if not np.isfinite(d):
        return FollowerStep(Action.STOP, "unreachable")
    if d <= radius:
        return FollowerStep(Action.STOP, "reached")
    points = np.asarray(sim.shortest_path(position, goal), dtype=np.float64)
    if len(points) < 2:
        return FollowerStep(Action.MOVE_FORWARD, "moving")
    v = points[1] - points[0]
    target = float(np.arctan2(-v[0], -v[2]))  # heading 0 faces -z, left positive
    turn = np.radians(sim.config.turn_deg)
    alpha = abs(wrap(target - heading))
    if alpha <= turn + EPSILON:
        return FollowerStep(Action.MOVE_FORWARD, "moving")
    after_left = abs(wrap(target - (heading + turn)))
    return FollowerStep(Action.TURN_LEFT if after_left < alpha else Action.TURN_RIGHT, "moving")
