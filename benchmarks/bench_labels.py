"""Label and history throughput on a 500-step synthetic trajectory (issue: geometry core).

Figures, per core (the run pins BLAS/OpenMP to one thread):
  labels_per_s_per_core     Track (all-pairs visibility) + GT pixel of every step
  vikeymem_per_s_per_core   ViKeyMem history of every step, given the Track
  label_history_samples_per_s_per_core   both together: what a corpus build pays per sample
"""
from __future__ import annotations

import time

import numpy as np

from g2p.canvas import Canvas
from g2p.geometry import Camera
from g2p.history import build_history
from g2p.labels import Action, pixel_targets
from g2p.sim.planar import WallWorld, dead_reckon
from g2p.track import Track

STEPS = 500


def synthetic_trajectory(camera: Camera, steps: int = STEPS, seed: int = 0):
    """A 20 m x 20 m room with a few wall stubs and a random walk of ``steps`` actions."""
    rng = np.random.default_rng(seed)
    room = [[-10, -10, 10, -10], [10, -10, 10, 10], [10, 10, -10, 10], [-10, 10, -10, -10]]
    stubs = [[-4, -4, 0, -4], [3, 2, 3, 7], [-6, 3, -2, 3], [5, -6, 8, -6]]
    actions = rng.choice([Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT], size=steps - 1, p=[0.7, 0.15, 0.15])
    p, h = dead_reckon(np.zeros(3), 0.0, actions)
    p[:, [0, 2]] = np.clip(p[:, [0, 2]], -9.5, 9.5)
    depths = WallWorld(np.array(room + stubs, float)).render_depth(camera, p, h)
    return p, h, depths


def _best(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def run() -> dict[str, tuple[float, str]]:
    camera, canvas = Camera(), Canvas()
    p, h, depths = synthetic_trajectory(camera)
    goal = p[-1]
    vm = build_history("vikeymem")

    def labels():
        pixel_targets(Track(camera, p, h, depths), canvas, goal)

    tracks = [Track(camera, p, h, depths) for _ in range(3)]  # fresh ones: ViKeyMem memoises per track

    def history():
        tr = tracks.pop()
        for t in range(STEPS):
            vm.select(tr, t)

    def both():
        tr = Track(camera, p, h, depths)
        pixel_targets(tr, canvas, goal)
        for t in range(STEPS):
            vm.select(tr, t)

    return {
        "labels_per_s_per_core": (STEPS / _best(labels), "samples/s"),
        "vikeymem_per_s_per_core": (STEPS / _best(history), "samples/s"),
        "label_history_samples_per_s_per_core": (STEPS / _best(both), "samples/s"),
    }
