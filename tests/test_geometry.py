import numpy as np
import pytest

from g2p.geometry import (
    Camera,
    back_project,
    camera_to_world,
    egocentric_angles,
    in_image,
    pixel_index,
    project,
    reproject,
    visibility,
    world_to_camera,
)
from g2p.sim.planar import WallWorld

ORIGIN = np.zeros((1, 3))


def test_default_camera_intrinsics(camera):
    assert camera.fx == pytest.approx(128.0) and camera.fy == pytest.approx(128.0)
    assert (camera.cx, camera.cy) == (128.0, 128.0)
    assert camera.blind_distance == pytest.approx(1.25)  # 1.25 m sensor, 45 deg half VFOV


def test_floor_point_two_metres_ahead_projects_to_centre_column(camera):
    # camera 1.25 m above the floor: v = cy + fy * 1.25 / 2 = 208
    for heading, point in [(0.0, [0, 0, -2]), (np.pi / 2, [-2, 0, 0]), (np.pi, [0, 0, 2])]:
        cam = world_to_camera(np.array([point], float), ORIGIN, np.array([heading]), camera)
        np.testing.assert_allclose(cam[0, 0], [0, 1.25, 2], atol=1e-12)
        np.testing.assert_allclose(project(cam, camera)[0, 0], [128, 208], atol=1e-9)


def test_point_right_of_axis_at_eye_height(camera):
    cam = world_to_camera(np.array([[1.0, 1.25, -2.0]]), ORIGIN, np.array([0.0]), camera)
    np.testing.assert_allclose(project(cam, camera)[0, 0], [192, 128])  # 128 + 128 * 1/2


def test_points_behind_camera_have_no_pixel(camera):
    cam = world_to_camera(np.array([[0.0, 0.0, 2.0]]), ORIGIN, np.array([0.0]), camera)
    assert np.all(np.isnan(project(cam, camera)))


def test_project_back_project_round_trip(camera):
    rng = np.random.default_rng(0)
    positions = rng.uniform(-5, 5, (4, 3))
    headings = rng.uniform(-np.pi, np.pi, 4)
    uv = rng.uniform(0, 256, (4, 50, 2))
    depth = rng.uniform(0.1, 20, (4, 50))
    world = camera_to_world(back_project(uv, depth, camera), positions, headings, camera)
    cam = world_to_camera(world, positions, headings, camera)
    np.testing.assert_allclose(cam[..., 2], depth, rtol=1e-10)
    np.testing.assert_allclose(project(cam, camera), uv, rtol=1e-10)


def test_egocentric_angles_left_positive():
    pts = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, 0, -1.0], [0, 0, 1.0]])
    ang = egocentric_angles(pts, ORIGIN, np.array([0.0]))[0]
    np.testing.assert_allclose(ang, [np.pi / 2, -np.pi / 2, 0, np.pi])


def test_occluded_waypoint_fails_visibility(camera):
    pose, heading = ORIGIN, np.array([0.0])
    target = np.array([[0.0, 0.0, -5.0]])
    open_depth = WallWorld(np.zeros((0, 4))).render_depth(camera, pose, heading)
    walled = WallWorld(np.array([[-2.0, -3.0, 2.0, -3.0]])).render_depth(camera, pose, heading)
    assert visibility(camera, pose, heading, open_depth, target).visible[0, 0]
    v = visibility(camera, pose, heading, walled, target)
    assert v.in_image[0, 0] and not v.visible[0, 0]
    # a point on the wall itself is visible
    assert visibility(camera, pose, heading, walled, np.array([[0.5, 0.5, -3.0]])).visible[0, 0]


def test_visibility_threshold_is_configurable(camera):
    pose, heading = ORIGIN, np.array([0.0])
    depth = WallWorld(np.array([[-2.0, -4.6, 2.0, -4.6]])).render_depth(camera, pose, heading)
    target = np.array([[0.0, 0.0, -5.0]])  # behind a wall 0.4 m in front of it
    # the ray to the target meets the wall at 4.6/5 of its length: ||w - w_hat|| = 0.08 * 5.15 m
    assert visibility(camera, pose, heading, depth, target).visible[0, 0]
    assert not visibility(camera, pose, heading, depth, target, threshold=0.3).visible[0, 0]


def test_missing_depth_is_not_visible(camera):
    pose, heading = ORIGIN, np.array([0.0])
    depth = np.zeros((1, 256, 256), np.float32)
    assert not visibility(camera, pose, heading, depth, np.array([[0.0, 0.0, -3.0]])).visible[0, 0]


def _reference_reproject(camera, positions, headings, depths, points, threshold):
    """The project-reproject test as its numpy definition (what the compiled kernel replaces)."""
    cam = world_to_camera(points, positions, headings, camera)
    uv = project(cam, camera)
    inside = in_image(uv, camera)
    rows, cols = pixel_index(uv, camera)
    z = depths[np.arange(positions.shape[0])[:, None], rows, cols].astype(np.float64)
    err = np.linalg.norm(back_project(uv, np.where(inside, z, 0.0), camera) - cam, axis=-1)
    return cam, uv, inside, inside & (z > 0) & (err < threshold)


def test_compiled_reproject_equals_its_numpy_definition(camera):
    """Random rooms, poses and points (a third near the floor ahead, some behind the camera,
    some on the image's edges, missing depth in patches), shared and per-pose points: every
    value equal, not just close."""
    rng = np.random.default_rng(7)
    walls = np.array([[-4.0, -3.0, 4.0, -3.0], [2.5, 2.0, 2.5, -6.0], [-3.0, 1.0, -3.0, -6.0], [-1.0, -1.5, 0.5, -1.5]])
    world = WallWorld(walls)
    t = 12
    positions = np.column_stack([rng.uniform(-2, 2, t), np.zeros(t), rng.uniform(-2, 1, t)])
    headings = rng.uniform(-np.pi, np.pi, t)
    depths = world.render_depth(camera, positions, headings).astype(np.float32)
    depths[:, 100:140, 30:60] = 0.0  # no return
    floor = np.column_stack([rng.uniform(-4, 4, 300), np.zeros(300), rng.uniform(-6, 2, 300)])
    raised = floor + np.column_stack([np.zeros(300), rng.uniform(0, 2.5, 300), np.zeros(300)])
    shared = np.concatenate([floor, raised, positions])
    per_pose = shared[None].repeat(t, 0) + rng.normal(0, 0.05, (t, len(shared), 3))
    for points in (shared, per_pose):
        for threshold in (0.6, 0.2):
            got = reproject(camera, positions, headings, depths, points, threshold)
            want = _reference_reproject(camera, positions, headings, depths, points, threshold)
            np.testing.assert_array_equal(got.cam, want[0])
            np.testing.assert_array_equal(got.uv, want[1])
            np.testing.assert_array_equal(got.in_image, want[2])
            np.testing.assert_array_equal(got.visible, want[3])
            assert 100 < want[3].sum() < want[2].sum() < want[2].size  # visible, hidden and outside all occur


def test_negative_depth_read_raises(camera):
    depth = np.ones((1, 256, 256), np.float32)
    depth[0, 128, 128] = -1.0  # where a point 3 m straight ahead at eye height lands
    with pytest.raises(ValueError, match="negative"):
        visibility(camera, ORIGIN, np.array([0.0]), depth, np.array([[0.0, 1.25, -3.0]]))
    assert not visibility(camera, ORIGIN, np.array([0.0]), depth, np.array([[0.0, 1.25, 3.0]])).visible[0, 0]  # behind: reads (0, 0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(positions=np.zeros(3)), "positions must have shape"),
        (dict(headings=np.zeros(2)), "headings must have shape"),
        (dict(depths=np.full((1, 256, 256), np.nan, np.float32)), "depths contains NaN"),
        (dict(depths=np.zeros((1, 128, 128), np.float32)), "depths must have shape"),
        (dict(points=np.zeros((4, 2))), "points must have shape"),
        (dict(positions=np.zeros((0, 3)), headings=np.zeros(0)), "positions is empty"),
        (dict(threshold=0.0), "threshold must be > 0"),
    ],
)
def test_bad_input_names_the_argument(camera, kwargs, message):
    args = dict(
        positions=ORIGIN,
        headings=np.array([0.0]),
        depths=np.ones((1, 256, 256), np.float32),
        points=np.zeros((2, 3)),
    )
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        visibility(camera, **args)


def test_camera_rejects_bad_fov():
    with pytest.raises(ValueError, match="hfov_deg"):
        Camera(hfov_deg=180)
