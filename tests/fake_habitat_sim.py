"""A stand-in for the part of habitat-sim 0.3's Python API the adapter uses, with the same
names and behaviours as ``src_python/habitat_sim/simulator.py`` (habitat-sim cannot be installed
here). The world is an open 10 x 10 m floor; the navmesh is "loaded" only when
``{scene}.navmesh`` exists; ``step`` returns observations with ``"collided"``; there is no
``previous_step_collided`` (that is habitat-lab's wrapper); ``snap_point`` returns NaN off the mesh;
``reconfigure`` / ``close`` are counted so tests can see how many simulators lived."""
from __future__ import annotations

import math
import os
import types
from dataclasses import dataclass, field

import numpy as np

HALF = 5.0  # the floor is x, z in [-5, 5]
LOG: dict = {"created": 0, "reconfigured": 0, "closed": 0, "followers": 0, "configs": []}


def reset_log() -> None:
    LOG.update(created=0, reconfigured=0, closed=0, followers=0, configs=[])


class SensorType:
    COLOR, DEPTH = "color", "depth"


class SimulatorConfiguration:
    scene_id = "none"
    allow_sliding = True


class CameraSensorSpec:
    uuid = ""
    sensor_type = None
    resolution = [256, 256]
    position = [0.0, 0.0, 0.0]
    hfov = 90.0


@dataclass
class Configuration:
    sim_cfg: SimulatorConfiguration
    agents: list


@dataclass
class _Quat:
    x: float
    y: float
    z: float
    w: float


class AgentState:
    def __init__(self) -> None:
        self.position = np.zeros(3, np.float32)
        self.rotation = _Quat(0.0, 0.0, 0.0, 1.0)


def _quat_from_coeffs(c) -> _Quat:
    return _Quat(*(float(v) for v in c))


@dataclass
class ActuationSpec:
    amount: float


@dataclass
class ActionSpec:
    name: str
    actuation: ActuationSpec


@dataclass
class AgentConfiguration:
    radius: float = 0.1
    sensor_specifications: list = field(default_factory=list)
    action_space: dict = field(default_factory=dict)


class ShortestPath:
    def __init__(self) -> None:
        self.requested_start = np.zeros(3, np.float32)
        self.requested_end = np.zeros(3, np.float32)
        self.geodesic_distance = math.inf
        self.points: list = []


class GreedyFollowerError(RuntimeError):
    pass


def _inside(p) -> bool:
    return abs(float(p[0])) <= HALF and abs(float(p[2])) <= HALF


def _heading(q: _Quat) -> float:
    return 2.0 * math.atan2(q.y, q.w)


class _PathFinder:
    def __init__(self, loaded: bool) -> None:
        self.is_loaded = loaded

    def find_path(self, path: ShortestPath) -> bool:
        a, b = np.asarray(path.requested_start, float), np.asarray(path.requested_end, float)
        if not (self.is_loaded and _inside(a) and _inside(b)):
            path.geodesic_distance = math.inf
            return False
        path.geodesic_distance = float(np.linalg.norm(a - b))
        path.points = [a.astype(np.float32), b.astype(np.float32)]
        return True

    def snap_point(self, p):
        p = np.asarray(p, float)
        if max(abs(p[0]), abs(p[2])) > HALF + 1.0:
            return np.full(3, np.nan, np.float32)
        return np.array([np.clip(p[0], -HALF, HALF), 0.0, np.clip(p[2], -HALF, HALF)], np.float32)

    def is_navigable(self, p) -> bool:
        return _inside(p)


class _Agent:
    def __init__(self, config: Configuration) -> None:
        self.config = config
        self.state = AgentState()

    def set_state(self, state: AgentState) -> None:
        self.state = AgentState()
        self.state.position = np.asarray(state.position, np.float32).copy()
        self.state.rotation = state.rotation

    def get_state(self) -> AgentState:
        return self.state

    def act(self, name: str) -> bool:
        agent_cfg, sim_cfg = self.config.agents[0], self.config.sim_cfg
        amount = agent_cfg.action_space[name].actuation.amount
        h = _heading(self.state.rotation)
        if name == "move_forward":
            p = self.state.position.astype(float)
            q = p + amount * np.array([-math.sin(h), 0.0, -math.cos(h)])
            if _inside(q):
                self.state.position = q.astype(np.float32)
                return False
            if sim_cfg.allow_sliding:  # slide along the boundary
                self.state.position = np.array([np.clip(q[0], -HALF, HALF), q[1], np.clip(q[2], -HALF, HALF)],
                                               np.float32)
            return True
        h += math.radians(amount) * (1 if name == "turn_left" else -1)
        self.state.rotation = _Quat(0.0, math.sin(h / 2), 0.0, math.cos(h / 2))
        return False


class _GreedyFollower:
    """Greedy towards the goal in a straight line; ``stop_short`` makes it stop early (as the real
    one can, e.g. when it judges the goal by another distance than the geodesic)."""

    stop_short = False

    def __init__(self, sim: "Simulator", goal_radius: float) -> None:
        self.sim, self.goal_radius, self.calls = sim, goal_radius, 0
        LOG["followers"] += 1

    def next_action_along(self, goal):
        self.calls += 1
        s = self.sim._agent.state
        p, g = s.position.astype(float), np.asarray(goal, float)
        if self.stop_short or np.linalg.norm(g - p) < self.goal_radius:
            return None
        want = math.atan2(-(g[0] - p[0]), -(g[2] - p[2]))
        err = (want - _heading(s.rotation) + math.pi) % (2 * math.pi) - math.pi
        turn = math.radians(self.sim.config.agents[0].action_space["turn_left"].actuation.amount)
        if abs(err) <= turn / 2:
            return "move_forward"
        return "turn_left" if err > 0 else "turn_right"


class Simulator:
    def __init__(self, config: Configuration) -> None:
        LOG["created"] += 1
        self._set(config)

    def _set(self, config: Configuration) -> None:
        self.config = config
        LOG["configs"].append(config)
        navmesh = os.path.splitext(config.sim_cfg.scene_id)[0] + ".navmesh"
        self.pathfinder = _PathFinder(os.path.exists(navmesh))
        self._agent = _Agent(config)
        self.closed = False

    def reconfigure(self, config: Configuration) -> None:
        LOG["reconfigured"] += 1
        self._set(config)

    def close(self, destroy: bool = True) -> None:
        LOG["closed"] += 1
        self.closed = True

    def initialize_agent(self, agent_id: int) -> _Agent:
        return self._agent

    def get_sensor_observations(self) -> dict:
        h, w = self.config.agents[0].sensor_specifications[0].resolution
        return {"rgb": np.zeros((h, w, 4), np.uint8), "depth": np.ones((h, w, 1), np.float32)}

    def step(self, action: str) -> dict:
        collided = self._agent.act(action)
        obs = self.get_sensor_observations()
        obs["collided"] = collided
        return obs

    def make_greedy_follower(self, agent_id=None, goal_radius=None, **_):
        return _GreedyFollower(self, goal_radius)


def module() -> types.ModuleType:
    """``habitat_sim`` as a module object, to put in ``sys.modules``."""
    m = types.ModuleType("habitat_sim")
    for name in ("SensorType", "SimulatorConfiguration", "CameraSensorSpec", "Configuration", "AgentState",
                 "ShortestPath", "Simulator"):
        setattr(m, name, globals()[name])
    m.agent = types.SimpleNamespace(AgentConfiguration=AgentConfiguration, ActionSpec=ActionSpec,
                                    ActuationSpec=ActuationSpec)
    m.utils = types.SimpleNamespace(common=types.SimpleNamespace(quat_from_coeffs=_quat_from_coeffs))
    m.errors = types.SimpleNamespace(GreedyFollowerError=GreedyFollowerError)
    return m
