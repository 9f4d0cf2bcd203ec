import numpy as np
import pytest

from g2p.geometry import back_project, camera_to_world, project, world_to_camera
from g2p.labels import Action
from g2p.sim.embedded.scene import FLOOR, LANDMARK, WALL, Scene, generate_scene
from g2p.sim.embedded.simulator import EmbeddedSimulator


@pytest.fixture(scope="module")
def sim():
    return EmbeddedSimulator(generate_scene(3))


def room_centre(sim, k=0):
    r = sim.scene.rooms[k]
    return sim.snap_point(np.array([(r.x0 + r.x1) / 2, 0.0, (r.z0 + r.z1) / 2]))


def test_same_seed_same_scene_and_frames(tmp_path):
    a, b = generate_scene(7), generate_scene(7)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.room, b.room)
    assert a.rooms == b.rooms and a.landmarks == b.landmarks
    assert not np.array_equal(a.labels, generate_scene(8).labels) or a.rooms != generate_scene(8).rooms
    a.save(tmp_path / "s.npz")
    c = Scene.load(tmp_path / "s.npz")
    assert np.array_equal(a.labels, c.labels) and a.rooms == c.rooms and a.landmarks == c.landmarks
    pa, pc = EmbeddedSimulator(a), EmbeddedSimulator(c)
    start = room_centre(pa)
    oa, oc = pa.reset(start, 0.4), pc.reset(start, 0.4)
    assert oa.rgb.tobytes() == oc.rgb.tobytes() and oa.depth.tobytes() == oc.depth.tobytes()


def test_simulators_of_one_scene_file_share_its_parts_not_their_agents(tmp_path):
    from g2p.sim import make_simulator

    generate_scene(7).save(tmp_path / "s.npz")
    a, b = (make_simulator("embedded", "s.npz", tmp_path) for _ in range(2))
    assert a.nav is b.nav and a.renderer is b.renderer and a.scene is b.scene  # loaded and gridded once
    start = room_centre(a)
    a.reset(start, 0.0), b.reset(start, 1.0)
    a.step(Action.MOVE_FORWARD)
    assert not np.allclose(a.agent_state()[0], b.agent_state()[0]) and b.agent_state()[1] == 1.0
    fresh = EmbeddedSimulator(Scene.load(tmp_path / "s.npz"))  # built from a Scene: its own parts, same frames
    assert fresh.nav is not a.nav
    assert fresh.reset(start, 1.0).rgb.tobytes() == b.reset(start, 1.0).rgb.tobytes()
    generate_scene(8).save(tmp_path / "s.npz")  # the file rebuilt: read again
    c = make_simulator("embedded", "s.npz", tmp_path)
    assert c.nav is not a.nav and not np.array_equal(c.scene.labels, a.scene.labels)


def test_scene_has_rooms_landmarks_and_is_connected(sim):
    s = sim.scene
    assert len(s.rooms) == 6 and len({r.type for r in s.rooms}) >= 2
    assert len(s.landmarks) >= 6 and all(m.height > 0 for m in s.landmarks)
    assert (s.labels >= LANDMARK).sum() > 0
    # every room has navigable cells, all in one connected region
    for k in range(len(s.rooms)):
        assert (sim.nav.navigable & (s.room == k)).any()


def test_bad_scene_file(tmp_path):
    (tmp_path / "x.npz").write_bytes(b"not a scene")
    with pytest.raises(ValueError, match="is not a g2p scene"):
        Scene.load(tmp_path / "x.npz")


def test_rendered_depth_back_projects_onto_what_it_sees(sim):
    cam = sim.config.camera
    start = room_centre(sim)
    obs = sim.reset(start, 0.0)
    rows, cols = np.mgrid[0:256:5, 0:256:5]
    uv = np.stack([cols + 0.5, rows + 0.5], -1).reshape(1, -1, 2)
    d = obs.depth[rows, cols].reshape(1, -1)
    world = camera_to_world(back_project(uv, d, cam), start[None], np.array([0.0]), cam)[0]
    floor = world[:, 1] < 1e-3
    np.testing.assert_allclose(world[floor, 1], 0.0, atol=1e-4)  # floor pixels land on y = 0
    # everything else lands on the ceiling (2.5 m) or on a wall / landmark cell face
    rest = world[~floor & (world[:, 1] < 2.5 - 1e-3)]
    ray = rest - (start + [0, cam.sensor_height, 0])
    inside = rest + 1e-3 * ray / np.linalg.norm(ray, axis=1, keepdims=True)  # just past the hit
    iz, ix = sim.scene.cell_of(inside)
    lab = sim.scene.labels[np.clip(iz, 0, sim.scene.shape[0] - 1), np.clip(ix, 0, sim.scene.shape[1] - 1)]
    assert np.all((lab == WALL) | (lab >= LANDMARK))
    assert floor.sum() > 100 and rest.shape[0] > 100


def test_forward_step_reduces_depth_ahead_by_a_quarter_metre(sim):
    start = room_centre(sim)
    for heading in np.radians(np.arange(0, 360, 15)):
        before = sim.reset(start, heading)
        after = sim.step(Action.MOVE_FORWARD)
        if not after.collided and before.depth[128, 128] > 1.0:
            assert before.depth[128, 128] - after.depth[128, 128] == pytest.approx(0.25, abs=1e-4)
            return
    pytest.fail("no collision-free heading found")


def test_turn_shifts_a_far_point_by_the_expected_columns(sim):
    cam = sim.config.camera
    start = room_centre(sim)
    obs = sim.reset(start, 0.0)
    point = camera_to_world(back_project(np.array([[[128.5, 120.5]]]), obs.depth[120, 128][None, None], cam),
                            start[None], np.array([0.0]), cam)
    turned = sim.step(Action.TURN_LEFT)
    h = np.radians(15)
    uv = project(world_to_camera(point[0], start[None], np.array([h]), cam), cam)[0, 0]
    # the point sat atan(0.5 / 128) right of the axis; turning 15 deg left puts it 15 deg
    # further right: u = cx + fx * tan(15 deg + atan(0.5 / 128)) = 162.83 (34.3 columns on)
    expected = 128 + 128 * np.tan(h + np.arctan(0.5 / 128))
    assert uv[0] == pytest.approx(expected, abs=1e-6)
    z = world_to_camera(point[0], start[None], np.array([h]), cam)[0, 0, 2]
    assert turned.depth[int(uv[1]), int(uv[0])] == pytest.approx(z, rel=0.02)


def test_walking_into_a_wall_collides_and_slides(sim):
    start = room_centre(sim)
    sim.reset(start, np.radians(10))  # nearly straight at the north wall
    collided = []
    for _ in range(60):
        obs = sim.step(Action.MOVE_FORWARD)
        collided.append(obs.collided)
        assert sim.is_navigable(obs.position)
    assert any(collided)


def test_follower_reaches_goals_and_says_why_it_stops(sim):
    rng = np.random.default_rng(1)
    zs, xs = np.nonzero(sim.nav.navigable)
    for _ in range(8):
        i, j = rng.integers(len(zs), size=2)
        a = np.array([(xs[i] + 0.5) * 0.1, 0, (zs[i] + 0.5) * 0.1])
        g = np.array([(xs[j] + 0.5) * 0.1, 0, (zs[j] + 0.5) * 0.1])
        sim.reset(a, float(rng.uniform(-np.pi, np.pi)))
        for _ in range(1500):
            step = sim.next_action(g, 0.5)
            if step.action == Action.STOP:
                break
            sim.step(step.action)
        assert step.reason == "reached"
        assert sim.geodesic_distance(sim.agent_state()[0][None], g)[0] < 0.5
    wall = np.argwhere(sim.scene.labels == WALL)[0]
    inside_wall = np.array([(wall[1] + 0.5) * 0.1, 0, (wall[0] + 0.5) * 0.1])
    assert sim.next_action(inside_wall, 0.5).reason == "unreachable"


def test_geodesic_at_least_euclidean(sim):
    rng = np.random.default_rng(2)
    zs, xs = np.nonzero(sim.nav.navigable)
    pts = np.stack([(xs + 0.5) * 0.1, np.zeros(len(xs)), (zs + 0.5) * 0.1], 1)[rng.integers(len(xs), size=50)]
    goal = pts[0]
    d = sim.geodesic_distance(pts, goal)
    e = np.linalg.norm(pts - goal, axis=1)
    assert np.all(np.isfinite(d)) and np.all(d >= e - 0.1) and d[0] == 0.0
    assert sim.geodesic_distance(np.array([[-5.0, 0, -5.0]]), goal)[0] == np.inf


def test_reset_rejects_non_navigable(sim):
    with pytest.raises(ValueError, match="is not navigable"):
        sim.reset(np.array([-1.0, 0.0, -1.0]), 0.0)
    assert (sim.scene.labels == FLOOR).any()


def test_followers_and_sliding_are_settings(r2r):
    from g2p.data.episodes import load_split, split_path
    from g2p.data.generate import scenes_dir
    from g2p.data.rollout import oracle_rollout
    from g2p.sim import make_simulator
    from g2p.sim.protocol import SimConfig

    lengths = {}
    for e in load_split(split_path(r2r, "train")).episodes:
        for follower in ("native", "vlnce_compat"):
            sim = make_simulator("embedded", e.scene_id, scenes_dir(r2r), SimConfig(follower=follower))
            roll = oracle_rollout(sim, e)  # both walk every reference path to the goal
            assert np.linalg.norm(roll.locations[-1] - e.goal) <= 0.25 + 1e-9
            lengths.setdefault(e.episode_id, []).append(len(roll.actions))
    assert any(a != b for a, b in lengths.values())  # different followers, different rollouts
    sim = make_simulator("embedded", e.scene_id, scenes_dir(r2r))
    p = sim.nav.snap_point(e.start_position)
    wall = next(d for d in (np.array([1.0, 0, 0.3]), np.array([-1.0, 0, 0.3]), np.array([0.3, 0, 1.0]),
                            np.array([0.3, 0, -1.0])) if not sim.nav.is_navigable(p + 20 * d))
    q = p.copy()
    while sim.nav.is_navigable(q + 0.25 * wall):
        q = q + 0.25 * wall  # walk up to the wall
    slid, hit = sim.nav.move(q, 0.25 * wall, slide=True)
    stuck, hit2 = sim.nav.move(q, 0.25 * wall, slide=False)
    assert hit and hit2 and np.dot(slid - q, wall) >= np.dot(stuck - q, wall)
    assert np.allclose(np.cross(stuck - q, wall), 0, atol=1e-9)  # no sliding: only along the straight move
    with pytest.raises(ValueError, match="unknown follower 'greedy'"):
        SimConfig(follower="greedy")


# --- the compiled navigation kernels against plain numpy references --------------------------
def _reference_next_action(nav, pos, heading, goal, radius, step, turn_deg):
    """The greedy follower of the module docstring in numpy (the code the kernel replaced)."""
    from g2p.sim.embedded.nav import _RING, _RING_ANGLES, _SUBSTEPS

    d = float(nav.geodesic_distance(pos[None], goal)[0])
    if not np.isfinite(d):
        return Action.STOP, "unreachable"
    if d < radius:
        return Action.STOP, "reached"
    rel = goal[[0, 2]] - pos[[0, 2]]
    if np.linalg.norm(rel) <= step:
        best = np.arctan2(-rel[0], -rel[1])
    else:
        ring = pos + step * _RING
        clear = nav.is_navigable(pos + _SUBSTEPS[:, None, None] * (ring - pos)[None]).all(axis=0)
        cost = np.where(clear, nav.geodesic_distance(ring, goal), np.inf)
        if not np.isfinite(cost).any():
            return Action.TURN_LEFT, "moving"
        best = _RING_ANGLES[int(np.argmin(cost))]
    err = (best - heading + np.pi) % (2 * np.pi) - np.pi
    if abs(err) <= np.radians(turn_deg) / 2 + 1e-9:
        return Action.MOVE_FORWARD, "moving"
    return (Action.TURN_LEFT if err > 0 else Action.TURN_RIGHT), "moving"


def _reference_move(nav, p, delta, slide, substeps=5):
    def advance(d):
        last = p
        for k in range(1, substeps + 1):
            q = p + d * (k / substeps)
            if not nav.is_navigable(q):
                break
            last = q
        return last

    full = advance(delta)
    if np.allclose(full, p + delta):
        return full, False
    if not slide:
        return full, True
    options = [full, advance(delta * np.array([1.0, 0, 0])), advance(delta * np.array([0, 0, 1.0]))]
    return max(options, key=lambda q: float(np.dot(q - p, delta))), True


def _random_floor_point(nav, rng, cells):
    zs, xs = cells
    i = rng.integers(len(zs))
    return np.array([(xs[i] + rng.random()) * nav.cell, 0.0, (zs[i] + rng.random()) * nav.cell])


def test_compiled_follower_answers_what_the_numpy_follower_does(sim):
    nav, rng = sim.nav, np.random.default_rng(5)
    cells = np.nonzero(nav.navigable)
    reference = type(nav)(sim.scene, nav.agent_radius)  # its own field cache: whole-grid fields only
    n = 0
    for _ in range(12):
        goal = _random_floor_point(nav, rng, cells)
        for k in range(150):  # near the goal (inside its cell, within one step) and anywhere
            pos = goal + rng.normal(0, 0.4, 3) * [1, 0, 1] if k % 3 == 0 else _random_floor_point(nav, rng, cells)
            heading, radius = rng.uniform(-7, 7), rng.choice([0.25, 3.0])
            got = nav.next_action(pos, heading, goal, radius, 0.25, 15.0)
            assert (got.action, got.reason) == _reference_next_action(reference, pos, heading, goal, radius, 0.25, 15.0)
            n += 1
    assert n == 1800


def test_a_field_cut_at_a_reach_holds_the_whole_fields_values_below_it(sim):
    nav, rng = sim.nav, np.random.default_rng(6)
    cells = np.nonzero(nav.navigable)
    for reach in (0.7, 2.0, 4.5):
        goal = _random_floor_point(nav, rng, cells)
        nav._fields.clear()
        cut = nav.field(goal, reach).copy()
        whole = nav.field(goal)  # asks for more than is cached: marched again on the whole grid
        assert np.isinf(cut[whole >= reach + nav.cell]).all()
        assert np.array_equal(cut[whole < reach], whole[whole < reach]) and (whole < reach).sum() > 10
        assert nav.field(goal, reach) is whole  # the whole field serves any reach


def test_snapping_and_moving_match_their_numpy_definitions(sim):
    nav, rng = sim.nav, np.random.default_rng(7)
    cells = np.nonzero(nav.navigable)
    zs, xs = np.nonzero(nav.navigable)
    centres = np.stack([(xs + 0.5) * nav.cell, (zs + 0.5) * nav.cell], axis=1)
    h, w = nav.navigable.shape
    for k in range(3000):  # anywhere, off the grid too; every 4th on a cell edge or centre (ties)
        q = np.array([rng.uniform(-2, w * nav.cell + 2), 0, rng.uniform(-2, h * nav.cell + 2)])
        if k % 4 == 0:
            q = np.round(q / nav.cell * 2) * nav.cell / 2
        best = centres[int(np.argmin(((centres - q[[0, 2]]) ** 2).sum(axis=1)))]
        assert np.array_equal(nav.snap_point(q), [best[0], 0.0, best[1]])
    collided = 0
    for k in range(3000):
        p = _random_floor_point(nav, rng, cells)
        a = rng.uniform(-7, 7)
        delta = rng.choice([0.25, 1.0]) * np.array([-np.sin(a), 0.0, -np.cos(a)])
        got, hit = nav.move(p, delta, slide=bool(k % 2))
        want, want_hit = _reference_move(nav, p, delta, bool(k % 2))
        assert np.array_equal(got, want) and hit == want_hit
        collided += hit
    assert 100 < collided < 2900  # both outcomes exercised


def test_frames_are_rendered_when_first_read_at_the_pose_of_their_step(sim):
    start = room_centre(sim)
    eager = [sim.renderer.render(start, 0.3)]
    obs = [sim.reset(start, 0.3)]
    for a in (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.MOVE_FORWARD):
        obs.append(sim.step(a))
        eager.append(sim.renderer.render(obs[-1].position, obs[-1].heading))
    assert not any(o.rendered for o in obs)  # stepping renders nothing
    for o, (rgb, depth) in zip(reversed(obs), reversed(eager)):  # read after the agent moved on
        assert np.array_equal(o.depth, depth) and not o.rendered  # the depth alone so far
        assert np.array_equal(o.rgb, rgb) and o.rendered and np.array_equal(o.depth, depth)
    colour_first = sim.step(Action.TURN_RIGHT)
    assert colour_first.rgb is not None and colour_first.rendered  # one render gave both
    assert np.array_equal(colour_first.depth, sim.renderer.render_depth(colour_first.position, colour_first.heading))
    with pytest.raises(AttributeError, match="read-only"):
        obs[0].heading = 1.0
    import copy
    import pickle

    pending = sim.step(Action.TURN_LEFT)
    for twin in (pickle.loads(pickle.dumps(pending)), copy.deepcopy(pending)):  # the frames travel rendered
        assert twin.rendered and np.array_equal(twin.rgb, pending.rgb) and twin.heading == pending.heading
    blind = EmbeddedSimulator(sim.scene, render=False, nav=sim.nav, renderer=sim.renderer)
    assert blind.reset(start, 0.3).rgb is None


def _reference_largest_component(mask):
    """The largest 4-connected region by breadth-first search over a Python set (the first
    found in row-major order on a tie)."""
    seen, best = set(), set()
    nz, nx = mask.shape
    for start in zip(*np.nonzero(mask)):
        if start in seen:
            continue
        part, frontier = {start}, [start]
        while frontier:
            z, x = frontier.pop()
            for a, b in ((z + 1, x), (z - 1, x), (z, x + 1), (z, x - 1)):
                if 0 <= a < nz and 0 <= b < nx and mask[a, b] and (a, b) not in part:
                    part.add((a, b))
                    frontier.append((a, b))
        seen |= part
        if len(part) > len(best):
            best = part
    out = np.zeros(mask.shape, bool)
    for cell in best:
        out[cell] = True
    return out


def test_the_navigable_grid_is_the_largest_four_connected_floor_region():
    from g2p.sim.embedded.nav import _largest_component

    rng = np.random.default_rng(8)
    for density in (0.45, 0.55, 0.62, 0.75):  # around the square lattice's percolation threshold: many parts
        mask = rng.random((40, 57)) < density
        got = _largest_component(mask)
        assert np.array_equal(got, _reference_largest_component(mask)) and got.sum() > 10
    tie = np.zeros((5, 5), bool)
    tie[0, :2] = tie[4, 3:] = tie[2, 2] = True  # two parts of 2 cells (diagonals do not connect)
    assert np.array_equal(np.argwhere(_largest_component(tie)), [[0, 0], [0, 1]])
    assert not _largest_component(np.zeros((3, 3), bool)).any()
