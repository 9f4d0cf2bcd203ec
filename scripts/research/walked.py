"""Replaying a recorded walk (sections 19-21): the poses of an evaluation record rendered again,
with the walked trajectory so far as the history, and the model's prompt at a pose."""
import numpy as np

from g2p.agent import Trajectory


def walk(sim, record, keep_frames: bool = True):
    """``(t, obs, trajectory)`` at every pose of ``record``'s trajectory, in order (the trajectory
    holds poses ``0 .. t``)."""
    path = np.asarray(record.trajectory, dtype=np.float64).reshape(-1, 3)
    obs = sim.reset(path[0], float(record.headings[0]))
    traj = Trajectory(sim.config.camera, obs, keep_frames=keep_frames)
    yield 0, obs, traj
    for t in range(1, len(path)):
        obs = sim.reset(path[t], float(record.headings[t]))
        traj.add(obs)
        yield t, obs, traj


def prompt_at(policy, episode, obs, traj):
    """The VLM policy's encoded prompt at a pose (round 1, no earlier answers)."""
    return policy._encode(policy.tok, policy.input_cfg, policy._chat(
        policy.input_cfg, policy.history, episode.instruction.text, obs.rgb, traj, ()), generate=True)
