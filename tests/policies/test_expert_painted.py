"""The expert on painted bays (the 'painted' scene family): lines found from the LiDAR's
intensity on the accumulated map bound the slot where no car does."""

import numpy as np
import pytest

from agents.policies.expert import ExpertAgent
from agents.policies.expert.detect import detect, measure_again
from agents.policies.expert.lidar_map import LidarMap, RowFrame
from agents.policies.expert.search import row_frame
from agents.policies.expert.slot_estimate import bay_lines, line_bounds
from autopark_env import DEFAULT_CAR
from autopark_env.lidar import HDL32E
from autopark_env.scenarios import MARKING_WIDTH, SceneConfig, generate_scene

PAINTED = SceneConfig(family="painted")


def _lines(scene):
    """Centres along x of the lines across the row, sorted."""
    return np.sort([b.x for b in scene.boxes if b.kind == "marking" and b.length < 1.0])


def _bays(scene):
    """(a, b, holds a car) for each bay between consecutive lines."""
    xs = _lines(scene)
    cars = [float(c.x) for c in scene.cars if c.y < scene.row_depth]
    return [(a, b, any(a < x < b for x in cars)) for a, b in zip(xs[:-1], xs[1:], strict=True)]


def _drive_along(scene, stop=None, step=0.5):
    """The expert's search on the map of real scans taken every ``step`` [m] along the
    search line from the scene's start, up to the first slot taken (``stop`` None) or to
    ``stop`` [m] along x: the episode."""
    agent = ExpertAgent({"perception": "lidar"}, seed=0)
    ep = agent.episode
    lidar = HDL32E()
    x0, y0, _ = scene.start
    ep.search.line = (x0, y0, 0.0)
    end = scene.slot.x + 8.0 if stop is None else stop
    for i, x in enumerate(np.arange(x0, end, step)):
        ep.pose = np.array([x, y0, 0.0])
        ep.steps = i
        pose = lidar.sensor_pose(ep.pose)
        ep.map.add_scan(lidar.scan(scene, pose, np.random.default_rng(i)), pose)
        row = row_frame(ep)
        if ep.estimate is None and detect(ep, ep.map.rectangles(), row) and stop is None:
            break
    return ep


@pytest.mark.parametrize(("kind", "seed"), [("perpendicular", 4), ("parallel", 6)])
def test_the_expert_takes_the_marked_bay_and_passes_the_narrow_one(kind, seed):
    from agents.evaluation.records import minimum_slot_length

    scene = generate_scene(kind, np.random.default_rng(seed), DEFAULT_CAR, PAINTED, "search")
    bays = _bays(scene)
    free = next(i for i, (a, b, _) in enumerate(bays) if a < scene.slot.x < b)
    # This scene has a narrow empty bay before the free one: no car bounds it there.
    assert not bays[free - 1][2]
    # Driven on to beyond the start point (past the slot by more than a turning radius).
    ep = _drive_along(scene, stop=scene.slot.x + 6.0)
    assert len(ep.taken) == 1 and ep.estimate.slot.kind == kind
    # Taken once the sensor has passed its far end (a line seen from afar falls between the
    # rings): the free bay, never the narrow one; measured again on the map (as at the start
    # point) it is the same.
    least = minimum_slot_length(kind, DEFAULT_CAR)
    assert ep.estimate.slot.length > least
    assert ep.estimate.slot.x == pytest.approx(scene.slot.x, abs=0.08)
    estimate = measure_again(ep, ep.map.rectangles())
    assert estimate.slot.x == pytest.approx(scene.slot.x, abs=0.08)
    assert estimate.slot.length == pytest.approx(scene.slot.length, abs=0.1)
    assert estimate.goal[:2] == pytest.approx(np.array(scene.goal[:2]), abs=0.08)


def test_bay_lines_are_found_where_they_are_painted():
    scene = generate_scene(
        "perpendicular", np.random.default_rng(0), DEFAULT_CAR, PAINTED, "search"
    )
    lidar, lidar_map = HDL32E(), LidarMap()
    x0, y0, _ = scene.start
    for i, dx in enumerate(np.arange(0.0, 30.0, 1.0)):
        pose = lidar.sensor_pose((x0 + dx, y0, 0.0))
        lidar_map.add_scan(lidar.scan(scene, pose, np.random.default_rng(i)), pose)
    found = bay_lines(*lidar_map.marking_points(), RowFrame(0.0, 0.0, 0.0))
    painted = _lines(scene)
    centres = found[:, :2].mean(axis=1)
    # Every line passed is found, within 3 cm of its centre; nothing else is.
    passed = painted[painted < x0 + 30.0 - 4.0]
    for x in passed:
        assert np.min(np.abs(centres - x)) < 0.03
    for u0, u1, _, _ in found:
        assert np.min(np.abs(painted - (u0 + u1) / 2)) < 0.03
        assert u1 - u0 < MARKING_WIDTH + 0.05
    depth = next(b.width for b in scene.boxes if b.kind == "marking")
    # The far ends of the lines the sensor has driven past, to 4 cm.
    behind = found[found[:, 1] < x0 + 29.0 + 1.3 - 4.0]
    assert len(behind) >= 5
    assert np.all(np.abs(behind[:, 3] - depth) < 0.04)


def test_a_line_beside_a_car_is_left_to_the_car():
    # A perpendicular row: cars 1.8 m wide at x 0-1.8 and 5.0-6.8; lines at 1.85 (beside
    # the first car: it bounds the slot there), 2.6 and 4.9 (0.1 m from the second car's
    # side: beside it as well).
    lidar_map = LidarMap()
    pts = []
    for x in (1.85, 2.6, 4.9):
        u, v = np.meshgrid(np.arange(x - 0.05, x + 0.051, 0.025), np.arange(0.1, 5.0, 0.025))
        pts.append(np.column_stack([u.ravel(), v.ravel()]))
    pts = np.concatenate(pts)
    scan = np.column_stack(
        [pts[:, 0], pts[:, 1] - 8.0, np.full(len(pts), -2.0), np.full(len(pts), 0.85)]
    )
    assert lidar_map.add_scan(scan, (0.0, 8.0, 2.0, 0.0))
    rects = np.array([[0.9, 2.5, np.pi / 2, 4.5, 1.8], [5.9, 2.5, np.pi / 2, 4.5, 1.8]])
    (line,) = line_bounds(lidar_map, rects, RowFrame(0.0, 0.0, 0.0))
    assert line[0] == pytest.approx(2.6, abs=0.03)
    assert line[3] < MARKING_WIDTH + 0.05 and line[4] > 4.5


def test_a_slot_a_line_bounds_waits_until_the_sensor_has_passed_it():
    scene = generate_scene(
        "perpendicular", np.random.default_rng(4), DEFAULT_CAR, PAINTED, "search"
    )
    ep = _drive_along(scene)
    assert len(ep.taken) == 1
    slot = ep.estimate.slot
    sensor_x = ep.pose[0] + ep.setup.lidar.mount_x
    assert sensor_x >= slot.x + slot.length / 2
    assert any("far end not passed" in text for _, text in ep.events)
    # The row goes on as far as its lines: the search does not end at its last car seen.
    far_end = ep.search.row.to_row(np.array([slot.x + slot.length / 2, slot.y]))[0]
    assert ep.search.row_end > far_end
