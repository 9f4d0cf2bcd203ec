"""The simulator protocol every backend implements (embedded by default, habitat on a
cluster). It is habitat-sim shaped and small, so that labels, agent and metrics never
depend on which backend runs (App. C: 0.25 m forward, 15 deg turns, 256x256 RGB-D, HFOV 90).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from g2p.geometry import Camera
from g2p.labels import Action
from g2p.sim.planar import FORWARD_STEP_M, TURN_ANGLE_DEG


FOLLOWERS = ("native", "vlnce_compat")  # the backend's own follower | VLN-CE's (g2p/sim/follower.py)


@dataclass(frozen=True)
class SimConfig:
    forward_step: float = FORWARD_STEP_M
    turn_deg: float = TURN_ANGLE_DEG
    agent_radius: float = 0.1
    camera: Camera = field(default_factory=Camera)
    allow_sliding: bool = True  # slide along walls on a blocked forward step (VLN-CE: R2R-CE on, RxR-CE off)
    follower: str = "native"  # native (the backend's own) | vlnce_compat (g2p.sim.follower)

    def __post_init__(self) -> None:
        if self.follower not in FOLLOWERS:
            raise ValueError(f"unknown follower {self.follower!r}; choose one of {list(FOLLOWERS)}")
        if not self.forward_step > 0 or not 0 < self.turn_deg < 180 or not self.agent_radius >= 0:
            raise ValueError(
                f"SimConfig needs forward_step > 0, turn_deg in (0, 180), agent_radius >= 0; got "
                f"{self.forward_step}, {self.turn_deg}, {self.agent_radius}"
            )


@dataclass(frozen=True)
class Obs:
    rgb: np.ndarray | None  # (H, W, 3) uint8; None from a simulator built not to render
    depth: np.ndarray | None  # (H, W) float32 metres (z-depth), 0 = no return
    position: np.ndarray  # (3,) floor position
    heading: float  # radians, 0 faces -z, left positive
    collided: bool = False


@dataclass(frozen=True)
class FollowerStep:
    """The shortest-path follower's answer: STOP when reached, when unreachable, and when the
    follower gives up short of the goal (``stuck``: never reported as reached)."""

    action: Action
    reason: str  # "moving", "reached", "unreachable" or "stuck"


class Simulator(Protocol):
    config: SimConfig

    def reset(self, position: np.ndarray, heading: float) -> Obs: ...

    def step(self, action: Action) -> Obs: ...

    def agent_state(self) -> tuple[np.ndarray, float]: ...

    def geodesic_distance(self, points: np.ndarray, goal: np.ndarray) -> np.ndarray: ...

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray: ...

    def snap_point(self, point: np.ndarray) -> np.ndarray: ...

    def is_navigable(self, points: np.ndarray) -> np.ndarray: ...

    def next_action(self, goal: np.ndarray, radius: float) -> FollowerStep: ...

    def reconfigure(self, scene_path: str) -> None: ...  # move to another scene (one simulator per worker)

    def close(self) -> None: ...
