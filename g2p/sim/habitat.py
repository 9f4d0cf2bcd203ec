"""Habitat backend of the simulator protocol: habitat-sim 0.3 with MP3D scenes (App. C).

habitat-sim has no PyPI wheels; it is imported only when this backend is built, and a
missing install fails at once with the command to install it. The adapter is thin: the
agent's sensors (RGB + depth at the camera's height, resolution and HFOV), the discrete
action space (move_forward / turn_left / turn_right with the configured amounts, sliding
on), the navmesh pathfinder for geodesics / snapping / navigability, and habitat's greedy
geodesic follower (the ShortestPathFollower VLN-CE uses) for ``next_action``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from g2p.data.episodes import heading_to_quaternion, quaternion_to_heading
from g2p.labels import Action
from g2p.sim.protocol import FollowerStep, Obs, SimConfig

INSTALL_HINT = ("sim=habitat needs habitat-sim 0.3, which has no PyPI wheels: "
                "`conda install -c aihabitat -c conda-forge habitat-sim=0.3 headless`, "
                "then `pip install -e .[habitat]`; or run with sim=embedded")
_KEYS = {Action.MOVE_FORWARD: "move_forward", Action.TURN_LEFT: "turn_left", Action.TURN_RIGHT: "turn_right"}


class BackendUnavailable(ImportError):
    pass


def import_habitat_sim():
    try:
        import habitat_sim
    except ImportError as e:
        raise BackendUnavailable(f"{INSTALL_HINT} (import failed: {e})") from None
    return habitat_sim


class HabitatSimulator:
    def __init__(self, scene_path: str | Path, config: SimConfig = SimConfig()) -> None:
        hs = import_habitat_sim()
        if not Path(scene_path).exists():
            raise FileNotFoundError(f"scene {scene_path} does not exist (set the dataset's scenes_dir to the MP3D root)")
        self.config, self._hs = config, hs
        backend = hs.SimulatorConfiguration()
        backend.scene_id = str(scene_path)
        backend.allow_sliding = True
        cam = config.camera
        sensors = []
        for uuid, kind in (("rgb", hs.SensorType.COLOR), ("depth", hs.SensorType.DEPTH)):
            spec = hs.CameraSensorSpec()
            spec.uuid, spec.sensor_type = uuid, kind
            spec.resolution = [cam.height, cam.width]
            spec.position = [0.0, cam.sensor_height, 0.0]
            spec.hfov = cam.hfov_deg
            sensors.append(spec)
        agent = hs.agent.AgentConfiguration()
        agent.radius = config.agent_radius
        agent.sensor_specifications = sensors
        agent.action_space = {
            "move_forward": hs.agent.ActionSpec("move_forward", hs.agent.ActuationSpec(amount=config.forward_step)),
            "turn_left": hs.agent.ActionSpec("turn_left", hs.agent.ActuationSpec(amount=config.turn_deg)),
            "turn_right": hs.agent.ActionSpec("turn_right", hs.agent.ActuationSpec(amount=config.turn_deg)),
        }
        self._sim = hs.Simulator(hs.Configuration(backend, [agent]))
        self._agent = self._sim.initialize_agent(0)
        self._followers: dict[float, object] = {}
        self._last: dict | None = None

    def reset(self, position: np.ndarray, heading: float) -> Obs:
        state = self._hs.AgentState()
        state.position = np.asarray(position, dtype=np.float32)
        state.rotation = self._hs.utils.common.quat_from_coeffs(heading_to_quaternion(heading))
        self._agent.set_state(state)
        self._last = self._sim.get_sensor_observations()
        return self._observe(False)

    def step(self, action: Action) -> Obs:
        if self._last is None:
            raise RuntimeError("call reset() before step()")
        act = Action(int(action))
        if act == Action.STOP:
            return self._observe(False)
        self._last = self._sim.step(_KEYS[act])
        return self._observe(bool(self._sim.previous_step_collided))

    def _observe(self, collided: bool) -> Obs:
        p, h = self.agent_state()
        rgb = np.ascontiguousarray(self._last["rgb"][..., :3], dtype=np.uint8)
        depth = np.asarray(self._last["depth"], dtype=np.float32).reshape(rgb.shape[:2])
        return Obs(rgb, depth, p, h, collided)

    def agent_state(self) -> tuple[np.ndarray, float]:
        s = self._agent.get_state()
        q = s.rotation
        return np.asarray(s.position, dtype=np.float64), quaternion_to_heading([q.x, q.y, q.z, q.w])

    def geodesic_distance(self, points: np.ndarray, goal: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64)
        out = np.empty(pts.shape[:-1])
        for idx in np.ndindex(out.shape):
            path = self._hs.ShortestPath()
            path.requested_start, path.requested_end = pts[idx].astype(np.float32), np.asarray(goal, np.float32)
            out[idx] = path.geodesic_distance if self._sim.pathfinder.find_path(path) else np.inf
        return out

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        path = self._hs.ShortestPath()
        path.requested_start, path.requested_end = np.asarray(start, np.float32), np.asarray(goal, np.float32)
        if not self._sim.pathfinder.find_path(path):
            raise ValueError(f"no path from {np.round(start, 2).tolist()} to {np.round(goal, 2).tolist()}")
        return np.asarray(path.points, dtype=np.float64)

    def snap_point(self, point: np.ndarray) -> np.ndarray:
        return np.asarray(self._sim.pathfinder.snap_point(np.asarray(point, np.float32)), dtype=np.float64)

    def is_navigable(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float32)
        flat = [bool(self._sim.pathfinder.is_navigable(p)) for p in pts.reshape(-1, 3)]
        return np.asarray(flat, dtype=bool).reshape(pts.shape[:-1])

    def next_action(self, goal: np.ndarray, radius: float) -> FollowerStep:
        p, _ = self.agent_state()
        d = float(self.geodesic_distance(p[None], goal)[0])
        if not np.isfinite(d):
            return FollowerStep(Action.STOP, "unreachable")
        if d < radius:
            return FollowerStep(Action.STOP, "reached")
        if radius not in self._followers:
            self._followers[radius] = self._sim.make_greedy_follower(0, radius)
        try:
            key = self._followers[radius].next_action_along(np.asarray(goal, np.float32))
        except self._hs.errors.GreedyFollowerError:
            return FollowerStep(Action.STOP, "unreachable")
        if key is None:
            return FollowerStep(Action.STOP, "reached")
        return FollowerStep({v: k for k, v in _KEYS.items()}[key], "moving")
