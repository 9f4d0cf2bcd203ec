import numpy as np
import pytest

from g2p.geometry import egocentric_angles
from g2p.history import build_history
from g2p.history.overlay import draw_dots, overlay_trajectory, trajectory_dots
from g2p.sim.planar import WallWorld, dead_reckon
from g2p.track import Track
from tests.conftest import F, L, L_WALLS, R, open_floor_track


@pytest.fixture(scope="module")
def floor30(camera):
    return open_floor_track(camera, [F] * 29)


@pytest.mark.parametrize(
    "name, params, t, expected",
    [
        ("none", {}, 20, []),
        ("fixed_interval", {"interval": 1}, 20, [19, 18, 17, 16, 15, 14, 13, 12]),
        ("fixed_interval", {"interval": 5}, 20, [15, 10, 5, 0]),
        ("fixed_interval", {"interval": 5}, 3, []),
        # linspace(0, 19, 8) = 0, 2.71, 5.43, 8.14, 10.86, 13.57, 16.29, 19
        ("uniform", {}, 20, [19, 16, 14, 11, 8, 5, 3, 0]),
        ("uniform", {}, 3, [2, 1, 0]),
        ("uniform", {}, 0, []),
        ("uniform", {"max_images": 3}, 20, [19, 10, 0]),  # linspace(0, 19, 3) = 0, 9.5, 19
        ("multi_frequency", {}, 20, [19, 18, 17, 16, 15, 10, 5, 0]),
        ("multi_frequency", {}, 5, [4, 3, 2, 1, 0]),
        ("multi_frequency", {}, 2, [1, 0]),
    ],
)
def test_baseline_strategies(floor30, name, params, t, expected):
    assert build_history(name, **params).select(floor30, t).tolist() == expected


def test_strategy_registry_errors(floor30):
    with pytest.raises(ValueError, match="unknown history strategy 'uniformm'"):
        build_history("uniformm")
    with pytest.raises(ValueError, match="bad parameters for history strategy 'uniform'"):
        build_history("uniform", interval=3)
    with pytest.raises(ValueError, match="interval must be a positive integer"):
        build_history("fixed_interval", interval=0)
    with pytest.raises(ValueError, match="t must be a step index"):
        build_history("uniform").select(floor30, 30)
    with pytest.raises(ValueError, match="lookahead"):
        build_history("vikeymem", lookahead="future")


def test_vikeymem_l_corridor_keyframes(l_track):
    vm = build_history("vikeymem")
    # frame 0 always; the north leg and the corner stay visible from frame 0; the first west
    # step hidden from frame 0 is x = -1.25 (frame 31), which faces the rest of the corridor
    assert vm.keyframes(l_track, 46).tolist() == [0, 31]
    assert vm.select(l_track, 46).tolist() == [31, 0]  # latest first
    assert vm.select(l_track, 31).tolist() == [0]
    assert vm.keyframes(l_track, 0).tolist() == []


def test_vikeymem_blind_zone_counts_as_covered(l_track):
    # frame 1 is 0.25 m ahead of frame 0: under frame 0's image, so not "visible", but covered
    assert not l_track.visible[0, 1] and l_track.below_image[0, 1]
    assert l_track.below_image[0, 1:5].all()


def test_vikeymem_executed_lookahead_waits_for_visible_waypoints(l_track):
    vm = build_history("vikeymem", lookahead="executed")
    # frame 31 (x=-1.25) first sees a later waypoint at x=-2.75 (frame 37, 1.5 m ahead);
    # x=-2.5 is exactly at the 1.25 m blind distance
    assert vm.keyframes(l_track, 35).tolist() == [0]
    assert vm.keyframes(l_track, 38).tolist() == [0, 31]


@pytest.fixture(scope="module")
def detour_track(camera):
    # like the L walk, but at x=-1.25 (frame 31) turn right 30 deg, take two diagonal steps,
    # turn back left and walk west: frame 31 faces west while the next moves go 30 deg right
    actions = [F] * 20 + [L] * 6 + [F] * 5 + [R] * 2 + [F] * 2 + [L] * 2 + [F] * 8
    p, h = dead_reckon(np.zeros(3), 0.0, actions)
    return Track(camera, p, h, WallWorld(L_WALLS).render_depth(camera, p, h))


def test_vikeymem_forward_fov_and_same_position_rules(detour_track):
    vm = build_history("vikeymem")
    f = vm.facts(detour_track)
    # condition 3: frame 31's next distinct waypoints are 30 deg off its heading (> 22.5)
    assert not f.facing[31]
    assert not f.covered(0, 31) and f.first_visible[31] < len(detour_track)
    # frame 32 (turned 15 deg right) has them 15 deg off: it becomes the keyframe
    assert vm.keyframes(detour_track, len(detour_track) - 1).tolist() == [0, 32]
    # frame 33 turns in place at frame 32's position: neither visible nor under the image from
    # 32, and it qualifies otherwise; the "same position" rule alone keeps it out
    assert f.facing[33] and f.first_visible[33] < len(detour_track)
    assert not detour_track.visible[32, 33] and not detour_track.below_image[32, 33]
    assert f.covered(32, 33)


def _keyframes_by_definition(track: Track, t: int, lookahead: str, fov_deg: float = 45.0, r: float = 0.1) -> list[int]:
    """Algorithm 1 read literally, frame by frame over the track's full (n, n) matrices."""
    n, dist, half = len(track), track.distance, np.radians(fov_deg) / 2
    covered = track.visible | track.below_image | (dist <= r)
    first = lambda k, ok: next((j for j in range(k + 1, n) if ok(k, j)), n)
    limit = t if lookahead == "executed" else n - 1
    keys = [0] if t > 0 else []
    for k in range(1, t):
        visible = first(k, lambda a, j: track.visible[a, j])
        j1 = first(k, lambda a, j: dist[a, j] > r)
        j2 = first(j1, lambda a, j: dist[a, j] > r) if j1 < n else n
        facing = j2 < n and abs(track.angle[k, j1]) <= half and abs(track.angle[k, j2]) <= half
        if not covered[keys[-1], k] and facing and visible <= limit and j2 <= limit:
            keys.append(k)
    return keys


@pytest.mark.parametrize("walk", ["l", "detour", "circle"])
def test_vikeymem_facts_grown_a_step_at_a_time_are_algorithm_1s(l_track, detour_track, camera, walk):
    """The per-frame facts extend themselves as an agent's track grows (O(n) a step): at every
    step, for both lookaheads, the keyframes are Algorithm 1's read literally over the full matrices."""
    full = {"l": l_track, "detour": detour_track, "circle": open_floor_track(camera, [F] * 6 + [R] * 30 + [F] * 4)}[walk]
    grown = Track(camera, full.positions[:1], full.headings[:1], full.depths[:1])
    executed, oracle = build_history("vikeymem", lookahead="executed"), build_history("vikeymem")
    seen = set()
    for t in range(len(full)):
        if t:
            grown.append(full.positions[t], full.headings[t], full.depths[t])
        got = executed.keyframes(grown, t).tolist()
        assert got == _keyframes_by_definition(grown, t, "executed"), t
        seen.add(tuple(got))
    assert len(seen) > 2 or walk == "circle"  # keyframes were added along the walks (turning in place adds none)
    for t in range(len(full)):  # the oracle lookahead on the whole track, as a corpus episode reads it
        assert oracle.keyframes(full, t).tolist() == _keyframes_by_definition(full, t, "oracle"), t


def test_a_tracks_keyframe_facts_do_not_keep_it_alive(l_track, camera):
    """A finished episode's track (its depth frames) is freed when its trajectory is, by reference
    counting: facts kept on the track that referred back to it made a cycle, and a warm evaluation
    worker holding dead tracks until the cyclic collector's rare full pass was killed for memory."""
    import gc
    import weakref

    track = Track(camera, l_track.positions[:5], l_track.headings[:5], l_track.depths[:5])
    track.append(l_track.positions[5], l_track.headings[5], l_track.depths[5])
    assert build_history("vikeymem", lookahead="executed").keyframes(track, 5).tolist() == [0]
    gone = weakref.ref(track)
    gc.disable()
    try:
        del track
        assert gone() is None
    finally:
        gc.enable()


def test_vikeymem_cap_keeps_latest(detour_track):
    assert build_history("vikeymem", max_images=1).select(detour_track, 45).tolist() == [32]
    assert build_history("vikeymem", max_images=0).select(detour_track, 45).tolist() == []


def test_vikeymem_standing_still_keeps_only_the_first_frame(camera):
    track = open_floor_track(camera, [L] * 30)
    assert build_history("vikeymem").keyframes(track, 30).tolist() == [0]


def test_track_append_matches_batch(l_track, camera):
    n = 30
    grown = Track(camera, l_track.positions[:1], l_track.headings[:1], l_track.depths[:1])
    for k in range(1, n):
        grown.append(l_track.positions[k], l_track.headings[k], l_track.depths[k])
    batch = Track(camera, l_track.positions[:n], l_track.headings[:n], l_track.depths[:n])
    assert np.array_equal(grown.visible, batch.visible)
    np.testing.assert_allclose(grown.uv, batch.uv, equal_nan=True)
    np.testing.assert_allclose(grown.angle, batch.angle)
    np.testing.assert_allclose(batch.angle, egocentric_angles(batch.positions, batch.positions, batch.headings), atol=1e-12)
    vm = build_history("vikeymem", lookahead="executed")
    assert vm.keyframes(grown, n - 1).tolist() == vm.keyframes(batch, n - 1).tolist()
    # the frames live in a buffer with room to grow (no copy of every frame per step), seen as exactly the n frames
    assert np.array_equal(grown.depths, l_track.depths[:n]) and grown.depths.base is not None
    assert grown._depths.shape[0] >= n and not np.shares_memory(grown.depths, l_track.depths)


def test_draw_dots_disc_and_mask():
    img = np.zeros((40, 40, 3), np.uint8)
    out, mask = draw_dots(img, np.array([[10.5, 20.5]]), radius=2)
    assert mask.sum() == 13  # x^2 + y^2 <= 4: 1 + 3 + 5 + 3 + 1
    assert mask[20, 10] and mask[18, 10] and mask[20, 12] and not mask[18, 12]
    assert out[20, 10].tolist() == [0, 0, 255] and out[0, 0].tolist() == [0, 0, 0]
    assert img.sum() == 0  # input untouched
    _, edge = draw_dots(img, np.array([[0.2, 39.9]]), radius=2)  # clipped at the corner
    assert edge.sum() == 6


def test_trajectory_overlay_marks_visible_positions(l_track):
    dots = trajectory_dots(l_track, frame=0, until=10)
    # positions 6..10 (1.5-2.5 m ahead) are visible; 1..5 are under the image
    assert dots.shape == (5, 2)
    np.testing.assert_allclose(dots[:, 0], 128.0)
    np.testing.assert_allclose(dots[:, 1], 128 + 160 / (0.25 * np.arange(6, 11)))
    rgb = np.zeros((256, 256, 3), np.uint8)
    img, mask = overlay_trajectory(l_track, rgb, 0, 10)
    assert mask.sum() > 0 and np.all(img[mask] == [0, 0, 255]) and np.all(img[~mask] == 0)
    with pytest.raises(ValueError, match="step indices"):
        trajectory_dots(l_track, 0, 99)
