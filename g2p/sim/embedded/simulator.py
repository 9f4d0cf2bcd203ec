"""The embedded backend of the simulator protocol: a procedural scene, its raycaster and
its navigation grid (the default, CPU-only stand-in for habitat-sim + MP3D).

A scene file's parts (the scene, its navigation grid with its geodesic fields, its renderer)
are read-only once built, so the simulators of one process share them (:func:`scene_parts`):
a batched evaluation's 8 episodes of one scene load it and build its grid once (~0.15 s
each), and they share the geodesic fields of goals they have in common.
"""
from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np

from g2p.labels import Action
from g2p.sim.embedded.nav import NavGrid
from g2p.sim.embedded.render import Renderer
from g2p.sim.embedded.scene import Scene
from g2p.sim.follower import vlnce_compat_step
from g2p.sim.protocol import FollowerStep, Obs, SimConfig


SHARED_SCENES = 4  # scene files whose parts a process keeps (a shard's episodes come grouped by scene)
_PARTS: OrderedDict[tuple, tuple[Scene, NavGrid, Renderer]] = OrderedDict()


def scene_parts(path: str | Path, config: SimConfig) -> tuple[Scene, NavGrid, Renderer]:
    """The scene saved at ``path`` with its grid and renderer for ``config``, built once per
    process for the last :data:`SHARED_SCENES` files (keyed by the file's size and mtime too, so
    a rebuilt dataset is read again)."""
    st = Path(path).stat()
    key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns, config.agent_radius, config.camera)
    if key in _PARTS:
        _PARTS.move_to_end(key)
        return _PARTS[key]
    scene = Scene.load(path)
    parts = _PARTS[key] = (scene, NavGrid(scene, config.agent_radius), Renderer(scene, config.camera))
    while len(_PARTS) > SHARED_SCENES:
        _PARTS.popitem(last=False)
    return parts


class EmbeddedSimulator:
    """``render=False`` skips the camera (Obs.rgb / depth are None): for rollouts that only
    need poses, such as writing the ``_gt`` files. Otherwise an observation's frames are
    rendered when first read (:class:`~g2p.sim.protocol.Obs`). :meth:`at` opens a scene file with the
    process's shared parts; the constructor builds its own from a :class:`Scene`."""

    def __init__(self, scene: Scene, config: SimConfig = SimConfig(), render: bool = True,
                 nav: NavGrid | None = None, renderer: Renderer | None = None) -> None:
        self.config, self.render = config, render
        self._load(scene, nav or NavGrid(scene, config.agent_radius), renderer or Renderer(scene, config.camera))

    @classmethod
    def at(cls, path: str | Path, config: SimConfig = SimConfig()) -> "EmbeddedSimulator":
        scene, nav, renderer = scene_parts(path, config)
        return cls(scene, config, nav=nav, renderer=renderer)

    def _load(self, scene: Scene, nav: NavGrid, renderer: Renderer) -> None:
        self.scene, self.nav, self.renderer = scene, nav, renderer
        self._position: np.ndarray | None = None
        self._heading = 0.0

    def reconfigure(self, scene_path) -> None:
        """Move to the scene saved at ``scene_path``."""
        self._load(*scene_parts(scene_path, self.config))

    def close(self) -> None:
        """Nothing to free: the scene is plain arrays."""

    def reset(self, position: np.ndarray, heading: float) -> Obs:
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"reset position must be a finite (x, y, z) point, got {np.asarray(position)!r}")
        if not self.nav.is_navigable(p):
            raise ValueError(f"reset position {p.round(3).tolist()} is not navigable in scene {self.scene.scene_id}")
        self._position, self._heading = p.copy(), float(heading)
        return self._observe(False)

    def step(self, action: Action) -> Obs:
        if self._position is None:
            raise RuntimeError("call reset() before step()")
        act = Action(int(action))
        collided = False
        if act == Action.MOVE_FORWARD:
            h = self._heading
            delta = self.config.forward_step * np.array([-np.sin(h), 0.0, -np.cos(h)])
            self._position, collided = self.nav.move(self._position, delta, slide=self.config.allow_sliding)
        elif act == Action.TURN_LEFT:
            self._heading += np.radians(self.config.turn_deg)
        elif act == Action.TURN_RIGHT:
            self._heading -= np.radians(self.config.turn_deg)
        return self._observe(collided)

    def _observe(self, collided: bool) -> Obs:
        """The observation at the current pose; its frames are rendered when first read."""
        position, heading, renderer = self._position.copy(), self._heading, self.renderer
        if not self.render:
            return Obs(None, None, position, heading, collided)
        return Obs(None, None, position, heading, collided, frames=lambda: renderer.render(position, heading),
                   depth_frame=lambda: renderer.render_depth(position, heading))

    def agent_state(self) -> tuple[np.ndarray, float]:
        if self._position is None:
            raise RuntimeError("call reset() before agent_state()")
        return self._position.copy(), self._heading

    def geodesic_distance(self, points: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return self.nav.geodesic_distance(points, goal)

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return self.nav.shortest_path(start, goal)

    def snap_point(self, point: np.ndarray) -> np.ndarray:
        return self.nav.snap_point(point)

    def is_navigable(self, points: np.ndarray) -> np.ndarray:
        return self.nav.is_navigable(points)

    def next_action(self, goal: np.ndarray, radius: float) -> FollowerStep:
        if self.config.follower == "vlnce_compat":
            return vlnce_compat_step(self, goal, radius)
        p, h = self.agent_state()
        return self.nav.next_action(p, h, goal, radius, self.config.forward_step, self.config.turn_deg)
