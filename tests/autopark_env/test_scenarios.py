"""Seeded scene generation: determinism, validity, configuration errors."""

import numpy as np
import pytest

from autopark_env import DEFAULT_CAR, TPCAP_CAR
from autopark_env.geometry import convex_polygons_intersect, footprint_polygon, points_in_polygon
from autopark_env.scenarios import SceneConfig, generate_scene


def _footprint_hits(scene, pose, vehicle):
    fp = footprint_polygon(pose, vehicle)
    return [p for p in scene.obstacle_polygons() if convex_polygons_intersect(fp, p)]


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
@pytest.mark.parametrize("start", ["near", "search"])
def test_scenes_are_valid(kind, start):
    for seed in range(25):
        for vehicle in (DEFAULT_CAR, TPCAP_CAR):
            scene = generate_scene(kind, np.random.default_rng(seed), vehicle, start=start)
            assert scene.kind == kind and scene.slot.kind == kind
            assert not _footprint_hits(scene, scene.goal, vehicle)
            assert not _footprint_hits(scene, scene.start, vehicle)
            fp = footprint_polygon(scene.goal, vehicle)
            slot = scene.slot.polygon()
            grown = slot + 1e-6 * np.sign(slot - slot.mean(axis=0))
            assert points_in_polygon(fp, grown).all(), "the goal footprint lies in the slot"
            xmin, xmax, ymin, ymax = scene.bounds
            assert xmin < scene.start[0] < xmax and ymin < scene.start[1] < ymax


def test_search_start_is_behind_the_row_and_near_start_by_the_slot():
    scene = generate_scene("parallel", np.random.default_rng(3), DEFAULT_CAR, start="search")
    first_car_rear = min(c.polygon()[:, 0].min() for c in scene.cars if c.y < scene.row_depth)
    front_bumper = scene.start[0] + DEFAULT_CAR.wheelbase + DEFAULT_CAR.front_overhang
    assert front_bumper < first_car_rear
    near = generate_scene("parallel", np.random.default_rng(3), DEFAULT_CAR, start="near")
    assert abs(near.start[0] - near.slot.x) < near.slot.length + 3.0


def test_slot_length_follows_the_configured_range():
    cfg = SceneConfig(parallel_slot_length=(1.6, 1.6), perpendicular_slot_width=(1.5, 1.5))
    for seed in range(10):
        par = generate_scene("parallel", np.random.default_rng(seed), DEFAULT_CAR, cfg)
        # Parked cars tilt by up to 1.5 deg, which eats a few centimetres of the gap.
        assert par.slot.length == pytest.approx(1.6 * DEFAULT_CAR.length, abs=0.12)
        per = generate_scene("perpendicular", np.random.default_rng(seed), DEFAULT_CAR, cfg)
        assert per.slot.length == pytest.approx(1.5 * DEFAULT_CAR.width, abs=0.25)


def test_one_seed_one_scene():
    a = generate_scene("perpendicular", np.random.default_rng(7), DEFAULT_CAR, start="search")
    b = generate_scene("perpendicular", np.random.default_rng(7), DEFAULT_CAR, start="search")
    c = generate_scene("perpendicular", np.random.default_rng(8), DEFAULT_CAR, start="search")
    assert a == b
    assert a != c


@pytest.mark.parametrize(
    "values, fragment",
    [
        ({"parallel_slot_length": (2.0, 1.0)}, "parallel_slot_length"),
        ({"perpendicular_aisle_width": (1.0, 2.0)}, "perpendicular_aisle_width"),
        ({"trees": (0.5, 2)}, "trees"),
        ({"cars_before_slot": (0, 2)}, "cars_before_slot"),
        ({"near_yaw_offset_deg": float("nan")}, "near_yaw_offset_deg"),
    ],
)
def test_bad_scene_config_names_the_field(values, fragment):
    with pytest.raises(ValueError, match=fragment):
        SceneConfig(**values)


def test_unknown_kind_and_start_raise():
    with pytest.raises(ValueError, match="kind"):
        generate_scene("diagonal", np.random.default_rng(0), DEFAULT_CAR)
    with pytest.raises(ValueError, match="start"):
        generate_scene("parallel", np.random.default_rng(0), DEFAULT_CAR, start="teleport")
