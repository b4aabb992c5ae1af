"""The 'painted' scene family: bays marked by painted lines, seen by the LiDAR's intensity."""

import math

import numpy as np
import pytest

from autopark_env import DEFAULT_CAR, TPCAP_CAR
from autopark_env.geometry import convex_polygons_intersect, footprint_polygon, points_in_polygon
from autopark_env.lidar import HDL32E
from autopark_env.scenarios import MARKING_WIDTH, SceneConfig, generate_scene
from autopark_env.scene import INTENSITY

PAINTED = SceneConfig(family="painted")
KINDS = ("parallel", "perpendicular")


def _lines(scene):
    """Centres along x of the lines across the row, sorted."""
    return np.sort([b.x for b in scene.boxes if b.kind == "marking" and b.length < 1.0])


def _row_cars(scene):
    return [c for c in scene.cars if c.y < scene.row_depth]


def _bays(scene):
    """(a, b, holds a car) for each bay between consecutive lines."""
    xs = _lines(scene)
    cars = [float(c.x) for c in _row_cars(scene)]
    return [(a, b, any(a < x < b for x in cars)) for a, b in zip(xs[:-1], xs[1:], strict=True)]


@pytest.mark.parametrize("kind", KINDS)
def test_the_free_bay_lies_between_lines_with_no_car_on_one_side_or_both(kind):
    from agents.evaluation.records import minimum_slot_length

    least = minimum_slot_length(kind, DEFAULT_CAR)
    sides = set()
    for seed in range(30):
        scene = generate_scene(kind, np.random.default_rng(seed), DEFAULT_CAR, PAINTED, "search")
        bays = _bays(scene)
        free = next(i for i, (a, b, _) in enumerate(bays) if a < scene.slot.x < b)
        a, b, taken = bays[free]
        assert not taken
        # The slot spans the bay between the inner edges of its two lines.
        assert scene.slot.x - scene.slot.length / 2 == pytest.approx(a + MARKING_WIDTH / 2)
        assert scene.slot.x + scene.slot.length / 2 == pytest.approx(b - MARKING_WIDTH / 2)
        assert scene.slot.length >= 1.07 * least
        # Every empty bay before it is too small: it is the first a driver can take.
        for a0, b0, held in bays[:free]:
            assert held or b0 - a0 - MARKING_WIDTH < 0.81 * least
        assert bays[0][2], "the search starts behind a parked car"
        car_before, car_after = bays[free - 1][2], bays[free + 1][2]
        assert not (car_before and car_after)
        sides.add((car_before, car_after))
        # Cars keep clear of the lines.
        for car in _row_cars(scene):
            xs = car.polygon()[:, 0]
            lines = _lines(scene)
            assert np.all(np.abs(lines[:, None] - xs[None, :]) > MARKING_WIDTH / 2)
    assert sides == {(True, False), (False, True), (False, False)}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("start", ["near", "search"])
def test_painted_scenes_are_valid(kind, start):
    for seed in range(10):
        for vehicle in (DEFAULT_CAR, TPCAP_CAR):
            scene = generate_scene(kind, np.random.default_rng(seed), vehicle, PAINTED, start)
            for pose in (scene.goal, scene.start):
                fp = footprint_polygon(pose, vehicle)
                assert not [
                    p for p in scene.obstacle_polygons() if convex_polygons_intersect(fp, p)
                ]
            fp = footprint_polygon(scene.goal, vehicle)
            slot = scene.slot.polygon()
            assert points_in_polygon(fp, slot + 1e-6 * np.sign(slot - slot.mean(axis=0))).all()


def test_painted_parallel_lines_stop_short_of_the_edge_line():
    scene = generate_scene("parallel", np.random.default_rng(1), DEFAULT_CAR, PAINTED)
    across = [b for b in scene.boxes if b.kind == "marking" and b.length < 1.0]
    (edge,) = [b for b in scene.boxes if b.kind == "marking" and b.length > 10.0]
    for line in across:
        assert line.y - line.width / 2 == pytest.approx(0.0)  # from the kerb face
        assert edge.y - edge.width / 2 - (line.y + line.width / 2) >= 0.3 - 1e-9
    assert scene.slot.depth == pytest.approx(across[0].width)


def test_painted_draws_one_scene_per_seed_and_leaves_the_default_alone():
    a = generate_scene("perpendicular", np.random.default_rng(3), DEFAULT_CAR, PAINTED, "search")
    b = generate_scene("perpendicular", np.random.default_rng(3), DEFAULT_CAR, PAINTED, "search")
    assert a == b
    assert SceneConfig().painted is False and PAINTED.painted is True


@pytest.mark.parametrize(
    "values, fragment",
    [
        ({"painted": "yes"}, "scene.painted"),
        ({"family": "painted", "exact_slot": True}, "scene.exact_slot"),
        ({"family": "painted", "decoys": (1, 1)}, "scene.decoys"),
        ({"narrow_bays": (0.5, 1)}, "scene.narrow_bays"),
        ({"empty_bays_after": (2, 1)}, "scene.empty_bays_after"),
        ({"perpendicular_bay_width": (1.6, 1.4)}, "scene.perpendicular_bay_width"),
        ({"parallel_narrow_bay_length": (0.1, 0.2)}, "scene.parallel_narrow_bay_length"),
    ],
)
def test_bad_painted_config_names_the_field(values, fragment):
    with pytest.raises(ValueError, match=fragment):
        SceneConfig(**values)


def test_painted_reaches_the_registered_envs_from_the_command_line():
    from agents.cli import parse_overrides
    from autopark_env.config import EnvConfig

    config = EnvConfig.from_dict(parse_overrides(["scene={'family': 'painted'}"]))
    assert config.scene == PAINTED


def _world_returns(lidar, scene, rear_axle, seed=0):
    """One revolution from ``rear_axle``: world x, y, height above ground, intensity."""
    pose = lidar.sensor_pose(rear_axle)
    pts = lidar.scan(scene, pose, np.random.default_rng(seed))
    c, s = math.cos(pose[3]), math.sin(pose[3])
    x = pose[0] + c * pts[:, 0] - s * pts[:, 1]
    y = pose[1] + s * pts[:, 0] + c * pts[:, 1]
    return x, y, pts[:, 2] + pose[2], pts[:, 3], pose


def test_the_lidar_sees_a_line_bright_and_the_asphalt_beside_it_dark():
    scene = generate_scene("perpendicular", np.random.default_rng(0), DEFAULT_CAR, PAINTED)
    x, y, h, intensity, pose = _world_returns(HDL32E(), scene, scene.start)
    ground = np.abs(h) < 0.05
    # The line nearest beside the sensor, away from the cars' shadows.
    line = min(
        (b for b in scene.boxes if b.kind == "marking" and b.length < 1.0),
        key=lambda b: abs(b.x - pose[0]),
    )
    along = (y > 0.5) & (y < line.width - 0.5)
    on = ground & along & (np.abs(x - line.x) < MARKING_WIDTH / 2 - 0.01)
    beside = ground & along & (np.abs(x - line.x) > 0.2) & (np.abs(x - line.x) < 0.5)
    assert on.sum() >= 10 and beside.sum() >= 10
    assert np.mean(intensity[on]) == pytest.approx(INTENSITY["marking"], abs=0.05)
    assert np.mean(intensity[beside]) == pytest.approx(INTENSITY["asphalt"], abs=0.05)
    assert intensity[on].min() > 0.5 > intensity[beside].max()
