"""The habitat adapter against a stand-in with habitat-sim 0.3's API (tests/fake_habitat_sim.py):
everything but habitat-sim itself. Also VLN-CE's compat follower, hand-checked."""
from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np
import pytest

from g2p.config import DatasetConfig, SimSettings
from g2p.labels import Action
from g2p.sim import SceneSimulators, make_simulator
from g2p.sim.follower import vlnce_compat_step
from g2p.sim.protocol import SimConfig
from tests import fake_habitat_sim as fake


@pytest.fixture
def hs(monkeypatch, tmp_path):
    """habitat_sim importable as the stand-in; two MP3D-like scenes with navmeshes, one without."""
    monkeypatch.setitem(sys.modules, "habitat_sim", fake.module())
    fake.reset_log()
    for scan in ("A", "B", "C"):
        (tmp_path / "mp3d" / scan).mkdir(parents=True)
        (tmp_path / "mp3d" / scan / f"{scan}.glb").write_bytes(b"glb")
        if scan != "C":
            (tmp_path / "mp3d" / scan / f"{scan}.navmesh").write_bytes(b"navmesh")
    return tmp_path


def test_step_reads_collided_from_the_observations(hs):
    sim = make_simulator("habitat", "mp3d/A/A.glb", hs)
    sim.reset(np.array([0.0, 0.0, -4.8]), 0.0)  # facing -z, 0.2 m from the boundary
    assert not sim.step(Action.TURN_LEFT).collided
    sim.reset(np.array([0.0, 0.0, -4.8]), 0.0)
    obs = sim.step(Action.MOVE_FORWARD)  # habitat-sim has no previous_step_collided: this must not raise
    assert obs.collided and obs.rgb.shape == (256, 256, 3) and obs.depth.shape == (256, 256)
    assert not sim.step(Action.STOP).collided


def test_a_scene_without_navmesh_is_refused(hs):
    with pytest.raises(FileNotFoundError, match=r"no navmesh loaded .*C\.navmesh"):
        make_simulator("habitat", "mp3d/C/C.glb", hs)


def test_scene_ids_with_the_vlnce_prefix(hs):
    sim = make_simulator("habitat", "data/scene_datasets/mp3d/A/A.glb", hs)
    assert sim.scene == hs / "mp3d" / "A" / "A.glb"


def test_one_simulator_per_worker_reconfigured_and_closed(hs):
    with SceneSimulators("habitat", hs, SimConfig()) as sims:
        a = sims.get("mp3d/A/A.glb")
        assert sims.get("mp3d/A/A.glb") is a  # same scene: nothing happens
        b = sims.get("mp3d/B/B.glb")
        assert b is a and sims.switches == 1
        sims.get("mp3d/A/A.glb")
    assert fake.LOG["created"] == 1 and fake.LOG["reconfigured"] == 2 and fake.LOG["closed"] == 1
    assert [c.sim_cfg.scene_id.rsplit("/", 1)[-1] for c in fake.LOG["configs"]] == ["A.glb", "B.glb", "A.glb"]


@pytest.mark.parametrize("dataset, sliding", [(DatasetConfig(name="r2r_ce"), True),
                                              (DatasetConfig(name="rxr_ce", allow_sliding=False), False)])
def test_sliding_follows_the_benchmark_and_reaches_habitat(hs, dataset, sliding):
    cfg = SimSettings(name="habitat").sim_config(dataset)
    assert cfg.allow_sliding is sliding
    sim = make_simulator("habitat", "mp3d/A/A.glb", hs, cfg)
    assert fake.LOG["configs"][-1].sim_cfg.allow_sliding is sliding
    sim.reset(np.array([0.0, 0.0, -4.9]), np.radians(10))  # a glancing forward step into the wall
    after = sim.step(Action.MOVE_FORWARD).position
    assert bool(after[0] != 0.0) is sliding  # slides along the wall, or stays put
    assert SimSettings(name="habitat", allow_sliding=True).sim_config(dataset).allow_sliding  # explicit wins


def test_snap_point_off_the_mesh_is_an_error(hs):
    sim = make_simulator("habitat", "mp3d/A/A.glb", hs)
    np.testing.assert_allclose(sim.snap_point(np.array([5.5, 0.0, 0.0])), [5.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="off the navmesh"):
        sim.snap_point(np.array([20.0, 0.0, 0.0]))


def test_greedy_follower_state_is_reset_between_episodes_and_reached_means_within_radius(hs):
    sim = make_simulator("habitat", "mp3d/A/A.glb", hs, SimConfig(follower="native"))
    goal = np.array([0.0, 0.0, -3.0])
    for _ in range(2):  # R2R: three instructions of one path share the goal
        sim.reset(np.zeros(3), 0.0)
        assert sim.next_action(goal, 0.5).action == Action.MOVE_FORWARD
    assert fake.LOG["followers"] == 2  # a fresh follower per episode
    sim.reset(np.array([0.0, 0.0, -2.8]), 0.0)
    assert sim.next_action(goal, 0.5).reason == "reached"
    sim.reset(np.zeros(3), 0.0)
    sim.next_action(goal, 0.5)
    fake._GreedyFollower.stop_short = True
    try:
        step = sim.next_action(goal, 0.5)  # the follower says stop 3 m away: not "reached"
    finally:
        fake._GreedyFollower.stop_short = False
    assert step.action == Action.STOP and step.reason == "stuck"


def test_compat_follower_walks_to_the_goal(hs):
    sim = make_simulator("habitat", "mp3d/A/A.glb", hs, SimConfig(follower="vlnce_compat"))
    assert SimSettings(name="habitat").follower == "native" and SimConfig().follower == "native"
    sim.reset(np.zeros(3), 0.0)
    goal, actions = np.array([3.0, 0.0, 2.0]), []
    while (step := sim.next_action(goal, 0.25)).action != Action.STOP and len(actions) < 200:
        actions.append(step.action)
        sim.step(step.action)
    assert step.reason == "reached" and np.linalg.norm(sim.agent_state()[0] - goal) <= 0.25
    assert actions[0] == Action.TURN_RIGHT  # the goal is behind-right: (3, 2) from facing -z


def _agent(heading_deg: float, goal, turn_deg: float = 15.0):
    """A protocol object whose shortest path is the straight line (hand-checkable decisions)."""
    goal = np.asarray(goal, float)
    return SimpleNamespace(
        config=SimConfig(turn_deg=turn_deg),
        agent_state=lambda: (np.zeros(3), np.radians(heading_deg)),
        geodesic_distance=lambda pts, g: np.linalg.norm(pts - g, axis=-1),
        shortest_path=lambda a, b: np.stack([a, b]),
    ), goal


@pytest.mark.parametrize("heading, goal, action, reason", [
    (0, [0, 0, -5], Action.MOVE_FORWARD, "moving"),  # straight ahead
    (0, [-5, 0, 0], Action.TURN_LEFT, "moving"),  # 90 deg to the left (-x from facing -z)
    (0, [5, 0, 0], Action.TURN_RIGHT, "moving"),
    (14, [0, 0, -5], Action.MOVE_FORWARD, "moving"),  # within one 15 deg turn: forward
    (16, [0, 0, -5], Action.TURN_RIGHT, "moving"),  # 16 deg left of it: turn back right
    (0, [0, 0, 5], Action.TURN_LEFT, "moving"),  # straight behind: a left turn is no worse, compat picks left
    (0, [0, 0, -3], Action.STOP, "reached"),  # distance 3.0 <= radius 3.0 (compat's <=)
])
def test_compat_follower_decisions_by_hand(heading, goal, action, reason):
    sim, g = _agent(heading, goal)
    step = vlnce_compat_step(sim, g, 3.0 if reason == "reached" else 0.5)
    assert (step.action, step.reason) == (action, reason)
