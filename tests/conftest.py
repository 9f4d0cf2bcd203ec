"""Shared scenes: an L-shaped corridor and an open floor, rendered exactly by WallWorld."""
from pathlib import Path

import numpy as np
import pytest

from g2p.data.corpus import build_corpus
from g2p.data.episodes import split_path
from g2p.data.generate import DatasetSpec, build_dataset, scenes_dir
from g2p.geometry import Camera
from g2p.labels import Action
from g2p.sim.planar import WallWorld, dead_reckon
from g2p.track import Track

F, L, R = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT

# North branch x in [-1, 1] from z=1 to z=-6; west branch z in [-6, -4.2] from x=1 to x=-7.
L_WALLS = np.array(
    [
        [1, 1, 1, -6],  # east wall
        [1, -6, -7, -6],  # north wall
        [-1, 1, 1, 1],  # behind the start
        [-1, 1, -1, -4.2],  # west wall of the north branch
        [-1, -4.2, -7, -4.2],  # south wall of the west branch
        [-7, -4.2, -7, -6],  # end of the west branch
    ],
    dtype=float,
)
# 20 steps north to the corner (0, 0, -5), turn left 90 deg in place, 20 steps west to (-5, 0, -5).
L_ACTIONS = [F] * 20 + [L] * 6 + [F] * 20


@pytest.fixture(scope="session")
def camera():
    return Camera()


@pytest.fixture(scope="session")
def l_track(camera):
    p, h = dead_reckon(np.zeros(3), 0.0, L_ACTIONS)
    return Track(camera, p, h, WallWorld(L_WALLS).render_depth(camera, p, h))


def open_floor_track(camera, actions, start=np.zeros(3), heading=0.0):
    """A track on an unbounded floor (no walls, ceiling at 2.5 m)."""
    p, h = dead_reckon(start, heading, actions)
    return Track(camera, p, h, WallWorld(np.zeros((0, 4))).render_depth(camera, p, h))


# A small embedded R2R-like dataset and its train corpus, shared by the data and model tests.
SMALL = dict(train_scenes=2, episodes_per_scene=2, val_seen_episodes=2, unseen_scenes=1, unseen_episodes_per_scene=2)


@pytest.fixture(scope="session")
def r2r(tmp_path_factory) -> Path:
    return build_dataset(DatasetSpec(name="embedded_r2r", style="r2r", **SMALL), tmp_path_factory.mktemp("r2r"), progress=False)


@pytest.fixture(scope="session")
def corpus(r2r, tmp_path_factory):
    out = tmp_path_factory.mktemp("corpus")
    return build_corpus(split_path(r2r, "train"), scenes_dir(r2r), out, progress=False)


# The longest files first: `make test` runs the files in two processes (pytest-xdist, one file
# per process at a time), so starting the long ones early keeps both processes busy to the end.
LONGEST_FIRST = ("test_slurm.py", "test_sweep.py", "test_cluster_presets.py", "test_model.py", "test_agent.py",
                 "test_entrypoints.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file keeps its order
