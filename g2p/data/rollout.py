"""Oracle rollouts: the shortest-path follower along an episode's reference path (Sec. 3.2).

This is how VLN-CE's ``{split}_gt.json.gz`` files were made (VLN-CE ran habitat-lab v0.1.4's
``ShortestPathFollower``, kept as ``ShortestPathFollowerCompat``; the embedded backend uses its
own grid follower, the habitat one :mod:`g2p.sim.follower`'s compat port by default) and how the training corpus
gets its trajectories: from the start pose, the follower walks to each reference waypoint
in turn (within ``waypoint_radius``) and then to the goal (within ``goal_radius``), and
stops. ``locations[i]`` and ``headings[i]`` are the pose before ``actions[i]``; the last
action is STOP. With ``observe=True`` the frame of every step is kept as well.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g2p.data.episodes import Episode, GroundTruth
from g2p.labels import Action
from g2p.sim.protocol import Simulator


@dataclass(frozen=True)
class RolloutConfig:
    waypoint_radius: float = 0.5
    goal_radius: float = 0.25
    max_steps: int = 500


@dataclass(frozen=True)
class Rollout:
    actions: np.ndarray  # (T,) Action ids, last = STOP
    locations: np.ndarray  # (T, 3)
    headings: np.ndarray  # (T,)
    rgb: np.ndarray | None  # (T, H, W, 3) uint8 when observed
    depth: np.ndarray | None  # (T, H, W) float32 when observed

    @property
    def gt(self) -> GroundTruth:
        """The ``_gt`` record: the actions and the start plus the position after each forward step."""
        return GroundTruth.from_poses(self.actions, self.locations)


class RolloutError(RuntimeError):
    """The follower could not complete an episode (unreachable waypoint, or too many steps)."""


def oracle_rollout(sim: Simulator, episode: Episode, config: RolloutConfig = RolloutConfig(),
                   observe: bool = False) -> Rollout:
    obs = sim.reset(episode.start_position, episode.start_heading)
    if observe and obs.rgb is None:
        raise ValueError("oracle_rollout(observe=True) needs a simulator that renders (built with render=True)")
    actions, locations, headings, rgbs, depths = [], [], [], [], []
    targets = [(p, config.waypoint_radius) for p in episode.reference_path[1:-1]]
    targets.append((episode.goal, config.goal_radius))

    def record(action: Action) -> None:
        actions.append(int(action))
        locations.append(obs.position)
        headings.append(obs.heading)
        if observe:
            rgbs.append(obs.rgb)
            depths.append(obs.depth)

    for target, radius in targets:
        while True:
            step = sim.next_action(target, radius)
            if step.reason in ("unreachable", "stuck"):
                raise RolloutError(f"episode {episode.episode_id}: waypoint {np.round(target, 2).tolist()} "
                                   f"is {step.reason} from {np.round(obs.position, 2).tolist()}")
            if step.action == Action.STOP:
                break
            if len(actions) >= config.max_steps - 1:
                raise RolloutError(f"episode {episode.episode_id}: the follower did not finish within "
                                   f"{config.max_steps} steps (RolloutConfig.max_steps)")
            record(step.action)
            obs = sim.step(step.action)
    record(Action.STOP)
    stack = (lambda xs: np.stack(xs)) if observe else (lambda xs: None)
    return Rollout(np.asarray(actions, dtype=np.int64), np.stack(locations), np.asarray(headings),
                   stack(rgbs), stack(depths))
