"""autopark/TPCAP-v0 on small case files the tests write (never the shared cases)."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import shapely
from gymnasium.utils.env_checker import check_env

import autopark_env
from autopark_env.collision import CollisionChecker, convex_pieces
from autopark_env.config import EnvConfig
from autopark_env.geometry import footprint_polygon
from autopark_env.render import ASPHALT, WALL
from autopark_env.tpcap_case import BOUNDS_MARGIN, case_scene, read_case

TPCAP = "autopark/TPCAP-v0"
# A concave L (its hollow faces the car's way) and a clockwise square; the car starts 8 m
# before its goal, in line with it, both headings along +x.
L_SHAPE = [(10, 3), (16, 3), (16, 9), (14, 9), (14, 5), (10, 5)]
SQUARE_CW = [(0, -6), (0, -4), (3, -4), (3, -6)]
START, GOAL = (-2.0, 0.0, 0.0), (6.0, 0.0, 0.0)


def _write(tmp_path, start=START, goal=GOAL, polygons=(L_SHAPE, SQUARE_CW), name="Case.csv"):
    values = [*start, *goal, len(polygons), *(len(p) for p in polygons)]
    for poly in polygons:
        for x, y in poly:
            values += [x, y]
    path = tmp_path / name
    path.write_text(",".join(str(v) for v in values) + "\n")
    return str(path)


def _make(path, **config):
    return gym.make(TPCAP, config={"case_file": path, **config})


def test_registered_with_a_longer_time_limit_and_the_competition_car(tmp_path):
    assert TPCAP in autopark_env.ENV_IDS
    assert gym.spec(TPCAP).max_episode_steps == 3000
    env = _make(_write(tmp_path))
    assert env.unwrapped.config.kind == "tpcap"
    assert env.unwrapped.config.vehicle == autopark_env.TPCAP_CAR


@pytest.mark.parametrize(
    "config", [{}, {"perception": "lidar", "expose_scan": "info"}], ids=["truth", "lidar"]
)
def test_check_env_without_warnings(tmp_path, config):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(_make(_write(tmp_path), **config).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_the_scene_is_the_case(tmp_path):
    env = _make(_write(tmp_path))
    obs, info = env.reset(seed=0)
    scene = env.unwrapped.scene
    assert scene.kind == info["kind"] == "tpcap"
    assert scene.start == START and info["goal"] == GOAL
    assert info["rear_axle_pose"] == pytest.approx(START)
    polys = scene.obstacle_polygons()
    np.testing.assert_array_equal(polys[0], np.array(L_SHAPE, dtype=float))
    np.testing.assert_array_equal(polys[1], np.array(SQUARE_CW, dtype=float))
    x0, x1, y0, y1 = scene.bounds
    assert (x0, x1, y0, y1) == pytest.approx(
        (-2 - BOUNDS_MARGIN, 16 + BOUNDS_MARGIN, -6 - BOUNDS_MARGIN, 9 + BOUNDS_MARGIN)
    )
    # The observation shows each polygon as its minimum-area bounding rectangle: the L's
    # is the 6 m x 6 m square around it, centred on (13, 6).
    dec = env.unwrapped.layout.decode(obs)
    rects = sorted(dec.rectangles.tolist(), key=lambda r: r[0], reverse=True)
    assert rects[0][:2] == pytest.approx([13.0, 6.0], abs=1e-4)
    assert sorted(rects[0][3:5]) == pytest.approx([6.0, 6.0], abs=1e-4)
    assert sorted(rects[1][3:5]) == pytest.approx([2.0, 3.0], abs=1e-4)
    np.testing.assert_allclose(dec.goal, GOAL, atol=1e-5)


def test_huge_coordinates_are_shifted_to_the_goal(tmp_path):
    off = np.array([4.0e9, -3.0e9])
    shifted = [[(x + off[0], y + off[1]) for x, y in p] for p in (L_SHAPE, SQUARE_CW)]
    start = (START[0] + off[0], START[1] + off[1], START[2])
    goal = (GOAL[0] + off[0], GOAL[1] + off[1], GOAL[2])
    env = _make(_write(tmp_path, start, goal, shifted))
    _, info = env.reset(seed=0)
    assert info["goal"] == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(env.unwrapped.case.origin, off + np.array(GOAL[:2]))
    np.testing.assert_array_equal(env.unwrapped.scene.obstacle_polygons()[1][0], [-6.0, -6.0])


def test_convex_pieces_are_exact():
    rng = np.random.default_rng(0)
    for _ in range(20):
        # A star-shaped polygon of 12 vertices at random radii: concave, simple.
        a = np.sort(rng.uniform(0, 2 * math.pi, 12))
        r = rng.uniform(0.5, 3.0, 12)
        poly = np.column_stack([r * np.cos(a), r * np.sin(a)])
        for ring in (poly, poly[::-1]):
            pieces = convex_pieces(ring)
            union = shapely.union_all([shapely.Polygon(p) for p in pieces])
            assert union.symmetric_difference(shapely.Polygon(ring)).area < 1e-9
            assert all(shapely.Polygon(p).convex_hull.area == pytest.approx(
                shapely.Polygon(p).area) for p in pieces)  # fmt: skip
    square = np.array(SQUARE_CW, dtype=float)
    assert len(convex_pieces(square)) == 1


def test_collision_with_the_concave_polygon_is_exact(tmp_path):
    case = read_case(_write(tmp_path))
    car = autopark_env.TPCAP_CAR
    checker = CollisionChecker(case_scene(case, car), car)
    obstacle = shapely.union_all([shapely.Polygon(p) for p in case.obstacles])
    rng = np.random.default_rng(1)
    poses = np.column_stack(
        [rng.uniform(4, 18, 3000), rng.uniform(-3, 11, 3000), rng.uniform(-math.pi, math.pi, 3000)]
    )
    want = shapely.intersects(shapely.polygons(_footprints(poses, car)), obstacle)
    got = np.array([checker.collides(*p) for p in poses])
    assert 200 < want.sum() < 2800  # both outcomes well represented
    np.testing.assert_array_equal(got, want)
    # A car in the L's hollow, heading up: inside the L's bounding rectangle, clear of the L.
    in_hollow = (11.0, 7.5, math.pi / 2)
    assert shapely.box(10, 3, 16, 9).intersects(shapely.Polygon(footprint_polygon(in_hollow, car)))
    assert not checker.collides(*in_hollow)
    assert checker.collides(11.0, 5.0, math.pi / 2)  # its rear bumper in the L's foot


def _footprints(poses, car):
    return np.array([footprint_polygon(p, car) for p in poses])


def test_driving_into_the_polygon_is_a_collision(tmp_path):
    # Start 1 m before the L's foot (x = 10), heading at it: full throttle hits it.
    front = autopark_env.TPCAP_CAR.wheelbase + autopark_env.TPCAP_CAR.front_overhang
    env = _make(_write(tmp_path, start=(9.0 - front, 4.0, 0.0)))
    env.reset(seed=0)
    for _ in range(50):
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
        if terminated:
            break
    assert info["collision"] and terminated and not info["is_success"]
    assert reward < -env.unwrapped.config.collision_penalty + 1e-9


def test_success_at_the_goal_within_the_env_tolerances(tmp_path):
    env = _make(_write(tmp_path, start=(5.9, 0.05, math.radians(1.0))))
    _, info = env.reset(seed=0)
    assert info["is_success"]  # standing 11 cm and 1 deg off the goal
    _, _, terminated, _, info = env.step(np.array([0.0, 0.0]))
    assert info["is_success"] and terminated
    env = _make(_write(tmp_path, start=(5.7, 0.0, 0.0)))
    _, info = env.reset(seed=0)
    assert not info["is_success"] and info["position_error_m"] == pytest.approx(0.3)
    env = _make(_write(tmp_path, start=(6.0, 0.0, math.radians(4.0))))
    assert not env.reset(seed=0)[1]["is_success"]


def test_same_seed_same_rollout_with_noise(tmp_path):
    path = _write(tmp_path)
    config = {
        "localization_noise_m": 0.05,
        "localization_noise_deg": 0.5,
        "rectangle_noise_m": 0.03,
    }

    def rollout(seed):
        env = _make(path, **config)
        obs, _ = env.reset(seed=seed)
        out = [obs["observation"]]
        rng = np.random.default_rng(0)
        for _ in range(30):
            obs, *_ = env.step(rng.uniform(-1, 1, 2))
            out.append(obs["observation"])
        return np.array(out)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_render_draws_the_polygons(tmp_path):
    env = gym.make(TPCAP, config={"case_file": _write(tmp_path)}, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    renderer = env.unwrapped._renderer

    def color(x, y):
        px, py = renderer._px((x, y))[0]
        return tuple(image[int(py), int(px)])

    assert color(15.0, 8.0) == WALL  # in the L's upright arm
    assert color(12.0, 4.0) == WALL  # in its foot
    assert color(12.0, 7.0) == ASPHALT  # in its hollow


@pytest.mark.parametrize(
    "config, match",
    [
        ({}, "config.case_file is required for kind 'tpcap'"),
        ({"case_file": "no/such/Case.csv"}, "no/such/Case.csv: cannot read the TPCAP case file"),
        ({"case_file": 3}, "config.case_file must be a path"),
        ({"case_file": "CASE", "kind": "parallel"}, "read only by kind 'tpcap'"),
    ],
)
def test_bad_config_raises_naming_the_problem(tmp_path, config, match):
    if config.get("case_file") == "CASE":
        config = {**config, "case_file": _write(tmp_path)}
    with pytest.raises(ValueError, match=match):
        gym.make(TPCAP, config=config or None)


def test_malformed_case_and_blocked_start_raise(tmp_path):
    bad = tmp_path / "Bad.csv"
    bad.write_text("1,2,3,4,5,6,1,3,0,0,1,0\n")
    with pytest.raises(ValueError, match="Bad.csv: expected 14 values"):
        _make(str(bad))
    with pytest.raises(ValueError, match="the case's start pose .* touches an obstacle"):
        _make(_write(tmp_path, start=(12.0, 4.0, 0.0)))
    with pytest.raises(ValueError, match="read only by kind 'tpcap'"):
        gym.make("autopark/ParallelParking-v0", config={"case_file": _write(tmp_path)})


def test_reset_options_do_not_apply(tmp_path):
    env = _make(_write(tmp_path))
    with pytest.raises(ValueError, match="do not apply to kind 'tpcap'"):
        env.reset(seed=0, options={"start": "search"})


def test_a_case_file_alone_means_kind_tpcap_and_its_car(tmp_path):
    path = _write(tmp_path)
    cfg = EnvConfig.from_dict({"case_file": path})
    assert cfg.kind == "tpcap" and cfg.vehicle == autopark_env.TPCAP_CAR
    cfg = EnvConfig.from_dict({"case_file": path, "vehicle": "default"})
    assert cfg.vehicle == autopark_env.DEFAULT_CAR


def test_lidar_perception_sees_the_case_polygons(tmp_path):
    env = _make(_write(tmp_path), perception="lidar", expose_scan="info")
    obs, info = env.reset(seed=0)
    points, pose = info["lidar_points"], info["lidar_pose"]
    sx, sy, sz, syaw = pose
    c, s = math.cos(syaw), math.sin(syaw)
    world = np.stack(
        [sx + c * points[:, 0] - s * points[:, 1], sy + s * points[:, 0] + c * points[:, 1]], 1
    )
    above_ground = points[:, 2] + sz > 0.1
    shapes = [shapely.Polygon(L_SHAPE), shapely.Polygon(SQUARE_CW)]
    rects = env.unwrapped.layout.decode(obs).rectangles
    assert len(rects) >= 2
    centres = shapely.points(rects[:, :2])
    for shape in shapes:
        # Returns off the ground lie on the prism (within the range noise) near each outline...
        near = shapely.distance(shape, shapely.points(world)) < 0.1
        assert (near & above_ground).sum() > 100
        # ... and a rectangle of the observation lies at it.
        assert shapely.distance(shape, centres).min() < 1.0
    # Every return off the ground is on one of the two prisms.
    off = world[above_ground]
    gaps = np.minimum(*(shapely.distance(shape, shapely.points(off)) for shape in shapes))
    assert gaps.max() < 0.1
    # None comes from the L's hollow (12, 7), which its bounding rectangle covers.
    hollow = shapely.box(10.2, 5.2, 13.8, 8.8)
    assert not shapely.contains(hollow, shapely.points(off)).any()
    # The case gives its goal: with LiDAR the observation's goal is still the case's.
    assert env.unwrapped.config.resolved_goal_source == "scene"
    assert "goal_detected" not in obs
    np.testing.assert_allclose(
        obs["desired_goal"][2:], [math.cos(info["goal"][2]), math.sin(info["goal"][2])], atol=1e-6
    )
    env.close()
    with pytest.raises(ValueError, match="goal_source"):
        _make(_write(tmp_path), perception="lidar", goal_source="perception")
