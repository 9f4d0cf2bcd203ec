"""Shared scenes: an L-shaped corridor and an open floor, rendered exactly by WallWorld."""
import numpy as np
import pytest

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
