"""The simulator protocol every backend implements (embedded by default, habitat on a
cluster). It is habitat-sim shaped and small, so that labels, agent and metrics never
depend on which backend runs (App. C: 0.25 m forward, 15 deg turns, 256x256 RGB-D, HFOV 90).
"""
from __future__ import annotations

import time
from collections.abc import Callable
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


class Obs:
    """One observation. ``rgb (H, W, 3)`` uint8 and ``depth (H, W)`` float32 metres (z-depth,
    0 = no return) are None from a simulator built not to render. A backend may hand them over
    unrendered: ``frames`` is then a call that returns ``(rgb, depth)``, made the first time
    either is read, so a step whose frames nobody looks at costs no render (an oracle's moves
    between decisions); ``depth_frame``, if given, returns the depth frame alone, made when the
    depth is read before the colour (an oracle reads only depth: ~2/3 of a render). ``position
    (3,)`` floor position; ``heading`` radians, 0 faces -z, left positive. Read-only."""

    __slots__ = ("_rgb", "_depth", "_frames", "_depth_frame", "position", "heading", "collided")

    def __init__(self, rgb: np.ndarray | None, depth: np.ndarray | None, position: np.ndarray, heading: float,
                 collided: bool = False, frames: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
                 depth_frame: Callable[[], np.ndarray] | None = None) -> None:
        for name, value in (("_rgb", rgb), ("_depth", depth), ("_frames", frames), ("_depth_frame", depth_frame),
                            ("position", position), ("heading", heading), ("collided", collided)):
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value):
        raise AttributeError(f"Obs is read-only (tried to set {name!r})")

    def __getstate__(self) -> tuple:  # pickle and copy the frames, rendered (a pending render is a closure)
        return self.rgb, self.depth, self.position, self.heading, self.collided

    def __setstate__(self, state: tuple) -> None:
        Obs.__init__(self, *state)

    def _set(self, **values) -> None:
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def _render(self) -> None:
        if self._frames is not None:
            rgb, depth = self._frames()
            self._set(_rgb=rgb, _depth=depth if self._depth is None else self._depth, _frames=None, _depth_frame=None)

    @property
    def rgb(self) -> np.ndarray | None:
        self._render()
        return self._rgb

    @property
    def depth(self) -> np.ndarray | None:
        if self._depth is None and self._depth_frame is not None:
            self._set(_depth=self._depth_frame(), _depth_frame=None)
        if self._depth is None:
            self._render()
        return self._depth

    @property
    def rendered(self) -> bool:
        """Whether the frames exist yet (False until a lazy observation's frames are read)."""
        return self._frames is None

    def timed(self, clock) -> "Obs":
        """This observation with its pending renders timed into ``clock.seconds`` (the agent's
        simulator clock: a render is simulator time whoever triggers it)."""
        if self._frames is None:
            return self

        def timing(call):
            if call is None:
                return None

            def timed_call():
                t = time.perf_counter()
                try:
                    return call()
                finally:
                    clock.seconds += time.perf_counter() - t
            return timed_call
        return Obs(None, self._depth, self.position, self.heading, self.collided, frames=timing(self._frames),
                   depth_frame=timing(self._depth_frame))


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
