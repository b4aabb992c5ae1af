"""The env's collision checker against shapely, on generated scenes and hand-built cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from autopark_env.collision import CollisionChecker, split_long_rectangle
from autopark_env.geometry import footprint_polygon, rectangle_polygon
from autopark_env.scenarios import generate_scene
from autopark_env.scene import Box, Cylinder, ParkedCar, Scene, Slot
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR


@pytest.mark.parametrize("vehicle", [DEFAULT_CAR, TPCAP_CAR])
@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_matches_shapely_on_generated_scenes(kind, vehicle):
    rng = np.random.default_rng(0)
    n_hits = 0
    for seed in range(6):
        scene = generate_scene(kind, np.random.default_rng(seed), vehicle)
        checker = CollisionChecker(scene, vehicle)
        polys = [Polygon(p) for p in scene.obstacle_polygons()]
        for i in range(150):
            # Half around the goal (tight, mostly contacts), half around the start (aisle).
            anchor = scene.goal if i % 2 else scene.start
            pose = np.array(anchor) + rng.normal(0.0, [3.0, 2.0, 0.8])
            fp = Polygon(footprint_polygon(pose, vehicle))
            expected = any(fp.intersects(p) for p in polys)
            n_hits += expected
            assert checker.collides(*pose) == expected, pose
            assert checker.collides_numpy(*pose) == expected, pose
    assert 150 <= n_hits <= 750  # both outcomes well represented (of 900)


def _scene(cars=(), boxes=(), cylinders=()):
    return Scene(
        kind="parallel",
        cars=tuple(cars),
        boxes=tuple(boxes),
        cylinders=tuple(cylinders),
        slot=Slot(0, 0, 0, 6, 2.2, "parallel"),
        goal=(0, 0, 0),
        start=(0, 0, 0),
        bounds=(-50, 50, -10, 10),
        row_depth=2.2,
        aisle_width=6.0,
    )


def _car(x, y, yaw):
    return ParkedCar(x, y, yaw, 4.5, 1.8, 1.5, 0.9, 0.15, 2.4, 0.2, 0.5)


def test_hand_built_contacts():
    v = DEFAULT_CAR
    front = v.wheelbase + v.front_overhang
    scene = _scene(
        cars=[_car(10.0, 0.0, 0.0)],
        cylinders=[
            Cylinder(0.0, 3.0, 0.1, 0.0, 4.0, "pole", 0.5),
            Cylinder(0.0, 3.0, 1.5, 3.0, 6.0, "crown", 0.1),
        ],
    )
    checker = CollisionChecker(scene, v)
    rear_bumper_of_car = 10.0 - 2.25
    # Nose 1 cm short of the parked car's rear bumper, then 1 cm into it.
    assert not checker.collides(rear_bumper_of_car - front - 0.01, 0.0, 0.0)
    assert checker.collides(rear_bumper_of_car - front + 0.01, 0.0, 0.0)
    # Corner contact under a rotation: the body's left front corner clips the bumper.
    assert checker.collides(rear_bumper_of_car - front + 0.2, -1.7, 0.3)
    # The pole (12-gon containing r = 0.1): the side of the car 5 cm from it, then on it.
    assert not checker.collides(-1.0, 3.0 - 0.1 / math.cos(math.pi / 12) - v.width / 2 - 0.05, 0.0)
    assert checker.collides(-1.0, 3.0 - v.width / 2, 0.0)
    # A tree crown overhead (z_min 3 m) is not an obstacle of the body.
    assert not checker.collides(-1.0, 4.6, 0.0)


def test_long_kerb_is_cut_exactly_and_still_caught():
    kerb = Box(0.0, -0.15, 0.0, 80.0, 0.3, 0.15, "kerb", 0.3)
    pieces = split_long_rectangle(kerb.polygon(), 4.0)
    assert len(pieces) == 20
    union = Polygon(pieces[0])
    for p in pieces[1:]:
        union = union.union(Polygon(p))
    assert union.symmetric_difference(Polygon(kerb.polygon())).area < 1e-9
    checker = CollisionChecker(_scene(boxes=[kerb]), DEFAULT_CAR)
    y_clear = DEFAULT_CAR.width / 2 + 0.01
    for x in np.linspace(-38.0, 36.0, 25):
        assert not checker.collides(x, y_clear, 0.0)
        assert checker.collides(x, y_clear - 0.02, 0.0)
    # A rotated rectangle keeps its area when cut, and a non-rectangle is left whole.
    rot = rectangle_polygon(1.0, 2.0, 0.4, 9.0, 1.0)
    cut = split_long_rectangle(rot, 4.0)
    assert len(cut) == 3
    assert sum(Polygon(p).area for p in cut) == pytest.approx(9.0)
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 1.0]])
    assert len(split_long_rectangle(tri, 1.0)) == 1


def test_bounds():
    checker = CollisionChecker(_scene(), DEFAULT_CAR)
    v = DEFAULT_CAR
    front = v.wheelbase + v.front_overhang
    assert not checker.out_of_bounds(50.0 - front - 0.01, 0.0, 0.0)
    assert checker.out_of_bounds(50.0 - front + 0.01, 0.0, 0.0)
    # Turned by 90 deg near the top edge: the footprint's corners decide.
    assert checker.out_of_bounds(0.0, 10.0 - front + 0.01, math.pi / 2)
    assert not checker.out_of_bounds(0.0, 10.0 - front - 0.01, math.pi / 2)
    fp = box(-50, -10, 50, 10)
    rng = np.random.default_rng(3)
    for _ in range(300):
        pose = (rng.uniform(-52, 52), rng.uniform(-12, 12), rng.uniform(-math.pi, math.pi))
        inside = fp.contains(Polygon(footprint_polygon(pose, v)))
        assert checker.out_of_bounds(*pose) == (not inside)


def test_empty_scene_never_collides():
    checker = CollisionChecker(_scene(), DEFAULT_CAR)
    assert not checker.collides(0.0, 0.0, 0.0)


def test_check_combines_contact_and_bounds():
    from autopark_env.collision import CONTACT_BOUNDS, CONTACT_OBSTACLE

    scene = generate_scene("parallel", np.random.default_rng(4), DEFAULT_CAR)
    checker = CollisionChecker(scene, DEFAULT_CAR)
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(400):
        pose = np.array(scene.goal) + rng.normal(0.0, [25.0, 5.0, 1.5])
        code = checker.check(*pose)
        if checker.collides(*pose):
            expected = CONTACT_OBSTACLE
        elif checker.out_of_bounds(*pose):
            expected = CONTACT_BOUNDS
        else:
            expected = 0
        assert code == expected
        seen.add(code)
    assert seen == {0, CONTACT_OBSTACLE, CONTACT_BOUNDS}
