"""Simulator backends behind one protocol (:mod:`g2p.sim.protocol`).

``embedded`` (default): procedural scenes, numba raycaster, grid navigation, CPU only.
``habitat``: habitat-sim 0.3 + MP3D, imported only when selected. ``planar``: an analytic
wall world for tests and benchmarks.
"""
from __future__ import annotations

from pathlib import Path

from g2p.sim.protocol import SimConfig, Simulator

BACKENDS = ("embedded", "habitat")


def make_simulator(backend: str, scene_id: str, scenes_dir: str | Path, config: SimConfig = SimConfig()) -> Simulator:
    """The simulator of ``scene_id`` (as an episode names it) under ``scenes_dir``."""
    path = Path(scenes_dir) / scene_id
    if backend == "embedded":
        from g2p.sim.embedded.scene import Scene
        from g2p.sim.embedded.simulator import EmbeddedSimulator

        if not path.exists():
            raise FileNotFoundError(f"scene {path} does not exist; build the dataset first (its scenes/ folder)")
        return EmbeddedSimulator(Scene.load(path), config)
    if backend == "habitat":
        from g2p.sim.habitat import HabitatSimulator

        return HabitatSimulator(path, config)
    raise ValueError(f"unknown simulator backend {backend!r}; choose one of {list(BACKENDS)}")
