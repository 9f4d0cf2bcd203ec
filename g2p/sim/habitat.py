"""Habitat backend of the simulator protocol: habitat-sim 0.3 with MP3D scenes (App. C).

habitat-sim has no PyPI wheels; it is imported only when this backend is built, and a
missing install fails at once with the command to install it. The adapter is thin: the
agent's sensors (RGB + depth at the camera's height, resolution and HFOV), the discrete
action space (move_forward / turn_left / turn_right with the configured amounts, sliding as
``SimConfig.allow_sliding``), the navmesh pathfinder for geodesics / snapping /
navigability, and a follower for ``next_action``. Facts of habitat-sim 0.3 it relies on
(``src_python/habitat_sim/simulator.py``):

* ``Simulator.step(action)`` returns the observations with a ``"collided"`` entry
  (``previous_step_collided`` is habitat-lab's wrapper, not habitat-sim);
* the navmesh is ``{scene}.navmesh`` next to the scene; without one ``pathfinder.is_loaded``
  is false and every geodesic would be inf, so building refuses it;
* ``reconfigure(Configuration)`` moves a live simulator to another scene, ``close()`` frees it:
  one simulator per worker (:class:`g2p.sim.SceneSimulators`);
* ``pathfinder.snap_point`` returns NaN off the mesh.

The follower: VLN-CE's ``_gt`` actions come from its ``ShortestPathFollowerCompat``, so
``follower=vlnce_compat`` (the ``sim=habitat`` default) runs that port
(:mod:`g2p.sim.follower`); ``follower=native`` runs habitat-sim's ``GreedyGeodesicFollower``,
whose rollouts differ. Which one ran is a simulator setting (provenance, comparability).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from g2p.geometry import heading_to_quaternion, quaternion_to_heading
from g2p.labels import Action
from g2p.sim.follower import vlnce_compat_step
from g2p.sim.protocol import FollowerStep, Obs, SimConfig

INSTALL_HINT = ("sim=habitat needs habitat-sim 0.3, which has no PyPI wheels: "
                "`conda install -c aihabitat -c conda-forge habitat-sim=0.3 headless`, "
                "then `pip install -e .[habitat]`; or run with sim=embedded")
_KEYS = {Action.MOVE_FORWARD: "move_forward", Action.TURN_LEFT: "turn_left", Action.TURN_RIGHT: "turn_right"}
_ACTIONS = {v: k for k, v in _KEYS.items()}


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
        self.config, self._hs = config, import_habitat_sim()
        self._sim, self.scene = None, None
        self.reconfigure(scene_path)

    # --- scene ---------------------------------------------------------------------------------
    def _configuration(self, scene_path: Path):
        hs, config = self._hs, self.config
        backend = hs.SimulatorConfiguration()
        backend.scene_id = str(scene_path)
        backend.allow_sliding = bool(config.allow_sliding)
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
        return hs.Configuration(backend, [agent])

    def reconfigure(self, scene_path: str | Path) -> None:
        """Load ``scene_path`` (the first call builds the simulator, later ones reconfigure it)."""
        scene_path = Path(scene_path)
        if not scene_path.exists():
            raise FileNotFoundError(f"scene {scene_path} does not exist (set the dataset's scenes to the folder "
                                    f"that holds mp3d/, e.g. data/scene_datasets)")
        if self.scene == scene_path:
            return
        cfg = self._configuration(scene_path)
        if self._sim is None:
            self._sim = self._hs.Simulator(cfg)
        else:
            self._sim.reconfigure(cfg)
        if not self._sim.pathfinder.is_loaded:
            raise FileNotFoundError(f"scene {scene_path}: no navmesh loaded (habitat-sim looks for "
                                    f"{scene_path.with_suffix('.navmesh')}); without it every geodesic is inf and "
                                    f"every episode would count as unreachable")
        self.scene = scene_path
        self._agent = self._sim.initialize_agent(0)
        self._greedy: dict[float, object] = {}
        self._last: dict | None = None

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
            self._sim = None

    # --- episode -------------------------------------------------------------------------------
    def reset(self, position: np.ndarray, heading: float) -> Obs:
        state = self._hs.AgentState()
        state.position = np.asarray(position, dtype=np.float32)
        state.rotation = self._hs.utils.common.quat_from_coeffs(heading_to_quaternion(heading))
        self._agent.set_state(state)
        self._greedy.clear()  # habitat's greedy follower keeps state per goal; R2R's 3 instructions share one
        self._last = self._sim.get_sensor_observations()
        return self._observe(False)

    def step(self, action: Action) -> Obs:
        if self._last is None:
            raise RuntimeError("call reset() before step()")
        act = Action(int(action))
        if act == Action.STOP:
            return self._observe(False)
        self._last = self._sim.step(_KEYS[act])
        return self._observe(bool(self._last.get("collided", False)))

    def _observe(self, collided: bool) -> Obs:
        p, h = self.agent_state()
        rgb = np.ascontiguousarray(np.asarray(self._last["rgb"])[..., :3], dtype=np.uint8)
        depth = np.asarray(self._last["depth"], dtype=np.float32).reshape(rgb.shape[:2])
        return Obs(rgb, depth, p, h, collided)

    def agent_state(self) -> tuple[np.ndarray, float]:
        s = self._agent.get_state()
        q = s.rotation
        return np.asarray(s.position, dtype=np.float64), quaternion_to_heading([q.x, q.y, q.z, q.w])

    # --- navmesh -------------------------------------------------------------------------------
    def _path(self, start: np.ndarray, goal: np.ndarray):
        path = self._hs.ShortestPath()
        path.requested_start, path.requested_end = np.asarray(start, np.float32), np.asarray(goal, np.float32)
        return path, bool(self._sim.pathfinder.find_path(path))

    def geodesic_distance(self, points: np.ndarray, goal: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64)
        out = np.empty(pts.shape[:-1])
        for idx in np.ndindex(out.shape):
            path, found = self._path(pts[idx], goal)
            d = float(path.geodesic_distance) if found else np.inf
            out[idx] = d if np.isfinite(d) else np.inf
        return out

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        path, found = self._path(start, goal)
        if not found or not np.isfinite(path.geodesic_distance):
            raise ValueError(f"no path from {np.round(start, 2).tolist()} to {np.round(goal, 2).tolist()}")
        return np.asarray(path.points, dtype=np.float64)

    def snap_point(self, point: np.ndarray) -> np.ndarray:
        snapped = np.asarray(self._sim.pathfinder.snap_point(np.asarray(point, np.float32)), dtype=np.float64)
        if not np.all(np.isfinite(snapped)):
            raise ValueError(f"point {np.round(point, 2).tolist()} is off the navmesh of {self.scene} (snap_point "
                             f"returned NaN)")
        return snapped

    def is_navigable(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float32)
        flat = [bool(self._sim.pathfinder.is_navigable(p)) for p in pts.reshape(-1, 3)]
        return np.asarray(flat, dtype=bool).reshape(pts.shape[:-1])

    # --- follower ------------------------------------------------------------------------------
    def next_action(self, goal: np.ndarray, radius: float) -> FollowerStep:
        if self.config.follower == "vlnce_compat":
            return vlnce_compat_step(self, goal, radius)
        p, _ = self.agent_state()
        d = float(self.geodesic_distance(p[None], goal)[0])
        if not np.isfinite(d):
            return FollowerStep(Action.STOP, "unreachable")
        if d < radius:
            return FollowerStep(Action.STOP, "reached")
        if radius not in self._greedy:
            self._greedy[radius] = self._sim.make_greedy_follower(0, radius)
        try:
            key = self._greedy[radius].next_action_along(np.asarray(goal, np.float32))
        except self._hs.errors.GreedyFollowerError:
            return FollowerStep(Action.STOP, "unreachable")
        if key is None:  # the follower stops, yet the geodesic says the goal is not within the radius
            return FollowerStep(Action.STOP, "stuck")
        return FollowerStep(_ACTIONS[key], "moving")
