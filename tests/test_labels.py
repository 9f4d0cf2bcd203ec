import numpy as np
import pytest

from g2p.canvas import Canvas, Region
from g2p.labels import Action, LabelConfig, action_targets, pixel_targets
from tests.conftest import F, L, R, open_floor_track

C = Canvas()


def test_straight_approach_stop_forward_and_blind_band(camera):
    track = open_floor_track(camera, [F] * 8)  # (0,0,0) -> (0,0,-2)
    goal = track.positions[-1]
    t = pixel_targets(track, C, goal)
    # steps 5..8 are < 1.0 m from the goal; steps 3, 4 (1.25 m, 1.0 m) see nothing: the goal
    # floor point is nearer than the 1.25 m blind distance; the path is straight ahead -> LEFT
    assert t.region.tolist() == [Region.RGB] * 3 + [Region.LEFT] * 2 + [Region.STOP] * 4
    assert t.waypoint[:3].tolist() == [8, 8, 8]
    # goal 2.0 / 1.75 / 1.5 m ahead: v = 128 + 160 / d -> 208, 219.43, 234.67 (canvas x = 160)
    assert t.coord[:3].tolist() == [[500, 793], [500, 837], [500, 895]]
    assert t.coord[-1].tolist() == [500, 999]
    assert np.all(np.isnan(t.rgb_xy[3:]))


def test_stop_radius_is_configurable(camera):
    track = open_floor_track(camera, [F] * 8)
    t = pixel_targets(track, C, track.positions[-1], LabelConfig(stop_radius=1.5))  # the prompt's 1.5 m
    assert t.region.tolist() == [Region.RGB] * 3 + [Region.STOP] * 6


@pytest.mark.parametrize("turn, region", [(R, Region.RIGHT), (L, Region.LEFT)])
def test_turn_label_by_mean_direction_of_next_waypoints(camera, turn, region):
    track = open_floor_track(camera, [turn] * 6 + [F] * 8)  # turn 90 deg in place, then walk 2 m
    t = pixel_targets(track, C, track.positions[-1])
    # steps 0, 1 face away from the path: the next five distinct waypoints are 90 deg aside
    assert t.region[:2].tolist() == [region, region]
    assert t.coord[0].tolist() == ([999, 500] if region == Region.RIGHT else [0, 500])
    # once facing the path the farthest waypoint (2 m ahead) is the target
    assert t.region[6] == Region.RGB and t.waypoint[6] == 14
    assert t.coord[6].tolist() == [500, 793]
    # the path's direction at every step: 90 deg aside before the turn, 45 deg halfway (three of
    # six 15 deg turns), straight ahead once facing it; positive to the left
    side = 1.0 if region == Region.LEFT else -1.0
    np.testing.assert_allclose(t.direction[[0, 3, 6, 10]], side * np.array([np.pi / 2, np.pi / 4, 0, 0]), atol=1e-9)


def test_farthest_visible_not_farthest_overall(l_track, camera):
    t = pixel_targets(l_track, C, l_track.positions[-1])
    # from the start the west branch is visible up to x = -1.0 (waypoint 30); from x = -1.25
    # on it hides behind the west wall (rays cross x=-1 at z = -5/|x| > -4.2)
    assert l_track.visible[0, 27:31].all() and not l_track.visible[0, 31:].any()
    assert t.region[0] == Region.RGB and t.waypoint[0] == 30
    assert t.coord[0].tolist() == C.rgb_to_normalized(l_track.uv[0, 30]).tolist()
    assert t.coord[0][0] < 500  # left of centre
    # on the west leg the end of the corridor is the target
    assert t.waypoint[30] == 46


def test_last_step_without_future_uses_goal_direction(camera):
    track = open_floor_track(camera, [F] * 2)
    goal = np.array([-5.0, 0.0, 0.0])  # far to the left
    t = pixel_targets(track, C, goal)
    assert t.region[-1] == Region.LEFT


def test_action_targets_pad_with_stop():
    acts = np.array([Action.MOVE_FORWARD, Action.MOVE_FORWARD, Action.TURN_LEFT, Action.STOP])
    assert action_targets(acts, 1)[:, 0].tolist() == acts.tolist()
    four = action_targets(acts, 4)
    assert four[0].tolist() == [1, 1, 2, 0]
    assert four[2].tolist() == [2, 0, 0, 0]
    assert four[3].tolist() == [0, 0, 0, 0]


def test_bad_label_inputs(camera, l_track):
    with pytest.raises(ValueError, match="goal must be"):
        pixel_targets(l_track, C, np.zeros(2))
    with pytest.raises(ValueError, match="does not match the camera"):
        pixel_targets(l_track, Canvas(rgb_width=128, rgb_height=128, bottom_pad=3), np.zeros(3))
    with pytest.raises(ValueError, match="actions must be"):
        action_targets(np.array([]), 1)
    with pytest.raises(ValueError, match="outside"):
        action_targets(np.array([7]), 1)
    with pytest.raises(ValueError, match="stop_radius"):
        LabelConfig(stop_radius=-1)


def test_every_forward_label_decodes_to_the_rgb_region(camera, l_track):
    # the target string of a forward label must mean "forward" when parsed back (never the STOP pad)
    t = pixel_targets(l_track, C, l_track.positions[-1])
    forward = t.region == Region.RGB
    assert forward.sum() > 10
    assert (C.region(t.coord[forward]) == Region.RGB).all()
    edge = C.rgb_to_normalized(np.array([[128.0, 255.98]]))  # a waypoint ~1.25 m ahead on the floor
    assert C.region(edge)[0] == Region.RGB
