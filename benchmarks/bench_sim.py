"""Embedded simulator throughput (one core).

  render_fps_per_core        256x256 RGB-D frames rendered per second
  follower_steps_per_s       follower decision + step + render, on point-to-point walks
"""
from __future__ import annotations

import time

import numpy as np

from g2p.labels import Action
from g2p.sim.embedded.scene import generate_scene
from g2p.sim.embedded.simulator import EmbeddedSimulator


def run() -> dict[str, tuple[float, str]]:
    sim = EmbeddedSimulator(generate_scene(3))
    rng = np.random.default_rng(0)
    zs, xs = np.nonzero(sim.nav.navigable)
    cells = rng.integers(len(zs), size=400)
    poses = [(np.array([(xs[k] + 0.5) * 0.1, 0.0, (zs[k] + 0.5) * 0.1]), float(rng.uniform(-np.pi, np.pi))) for k in cells]
    sim.renderer.render(*poses[0])  # compile / load the numba cache
    best = float("inf")  # best of 5 passes: this machine's timings vary by up to 2x between runs
    for _ in range(5):
        t0 = time.perf_counter()
        for p, h in poses:
            sim.renderer.render(p, h)
        best = min(best, time.perf_counter() - t0)
    fps = len(poses) / best

    steps, t0 = 0, time.perf_counter()
    for (a, h), (g, _) in zip(poses[:20], poses[20:40]):
        sim.reset(a, h)
        for _ in range(600):
            step = sim.next_action(g, 0.5)
            if step.action == Action.STOP:
                break
            sim.step(step.action)
            steps += 1
    return {
        "render_fps_per_core": (fps, "frames/s"),
        "follower_steps_per_s": (steps / (time.perf_counter() - t0), "steps/s"),
    }
