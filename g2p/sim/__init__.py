"""Simulator backends behind one protocol (:mod:`g2p.sim.protocol`).

``embedded`` (default): procedural scenes, numba raycaster, grid navigation, CPU only.
``habitat``: habitat-sim 0.3 + MP3D, imported only when selected. ``planar``: an analytic
wall world for tests and benchmarks.

A worker holds one simulator at a time (:class:`SceneSimulators`): it is moved to the next
episode's scene with ``reconfigure`` (one live habitat-sim per worker, as VLN-CE runs) and
closed when the worker is done.
"""
from __future__ import annotations

from pathlib import Path

from g2p.sim.protocol import SimConfig, Simulator

BACKENDS = ("embedded", "habitat")
SCENE_PREFIX = "data/scene_datasets/"  # VLN-CE's episodes name scenes under it; it is stripped, as VLN-CE does


def scene_path(scenes_dir: str | Path, scene_id: str) -> Path:
    """The file of ``scene_id`` (``mp3d/X/X.glb`` or ``data/scene_datasets/mp3d/X/X.glb``) under ``scenes_dir``."""
    return Path(scenes_dir) / scene_id.removeprefix(SCENE_PREFIX)


def make_simulator(backend: str, scene_id: str, scenes_dir: str | Path, config: SimConfig = SimConfig()) -> Simulator:
    """The simulator of ``scene_id`` (as an episode names it) under ``scenes_dir``."""
    path = scene_path(scenes_dir, scene_id)
    if backend == "embedded":
        from g2p.sim.embedded.simulator import EmbeddedSimulator

        if not path.exists():
            raise FileNotFoundError(f"scene {path} does not exist; build the dataset first (its scenes/ folder)")
        return EmbeddedSimulator.at(path, config)
    if backend == "habitat":
        from g2p.sim.habitat import HabitatSimulator

        return HabitatSimulator(path, config)
    raise ValueError(f"unknown simulator backend {backend!r}; choose one of {list(BACKENDS)}")


class SceneSimulators:
    """One simulator per worker: built for the first scene, reconfigured when the scene
    changes, closed by :meth:`close` (or leaving the ``with`` block)."""

    def __init__(self, backend: str, scenes_dir: str | Path, config: SimConfig = SimConfig()) -> None:
        self.backend, self.scenes_dir, self.config = backend, scenes_dir, config
        self._sim: Simulator | None = None
        self._scene: str | None = None
        self.switches = 0  # scene changes, for tests and logs

    def get(self, scene_id: str) -> Simulator:
        if self._sim is None:
            self._sim = make_simulator(self.backend, scene_id, self.scenes_dir, self.config)
        elif scene_id != self._scene:
            path = scene_path(self.scenes_dir, scene_id)
            if not path.exists():
                raise FileNotFoundError(f"scene {path} does not exist")
            self._sim.reconfigure(path)
            self.switches += 1
        self._scene = scene_id
        return self._sim

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
        self._sim, self._scene = None, None

    def __enter__(self) -> "SceneSimulators":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
