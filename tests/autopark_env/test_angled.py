"""The 'angled' scene family: echelon bays at 45 and 60 deg, entered forward or in reverse,
and their detection by the perception library."""

import math

import numpy as np
import pytest
import shapely

from autopark_env import DEFAULT_CAR
from autopark_env.geometry import footprint_polygon, pose_from_body_center
from autopark_env.perception.slots import detect_slots, row_posture
from autopark_env.reward import slot_in_goal_frame
from autopark_env.scenarios import SceneConfig, angled_entry, generate_scene
from autopark_env.scene import Slot

ANGLED = SceneConfig(family="angled")
LEAST = {"parallel": 6.0, "perpendicular": 2.0}


def _scene(seed, config=ANGLED, start="search"):
    return generate_scene("parallel", np.random.default_rng(seed), DEFAULT_CAR, config, start)


def _row_cars(scene):
    return [c for c in scene.cars if c.y < scene.row_depth]


def _mbr(cars):
    """The cars as the perception's rectangles: long-side yaw in (-pi/2, pi/2]."""
    rects = np.array([(c.x, c.y, c.yaw, c.length, c.width) for c in cars], dtype=float)
    rects[:, 2] = math.pi / 2 - np.remainder(math.pi / 2 - rects[:, 2], math.pi)
    return rects


def test_angled_scenes_draw_both_angles_and_entries_and_park_along_the_bay():
    drawn = set()
    for seed in range(24):
        scene = _scene(seed)
        slot = scene.slot
        assert scene.kind == slot.kind == "angled"
        entry = angled_entry(slot)
        theta = slot.angle if entry == "reverse" else math.pi - slot.angle
        drawn.add((round(math.degrees(theta)), entry))
        # The goal: the body centred in the bay, along its axis, nose out (reverse) or in.
        heading = slot.angle if entry == "reverse" else slot.angle - math.pi
        assert scene.goal[2] == pytest.approx(math.remainder(heading, 2 * math.pi))
        body = pose_from_body_center((slot.x, slot.y, scene.goal[2]), DEFAULT_CAR)
        assert np.allclose(body[:2], scene.goal[:2])
        # The car parked at the goal lies inside the bay, and the bay holds no parked car.
        bay = shapely.Polygon(slot.polygon())
        assert bay.contains(shapely.Polygon(footprint_polygon(scene.goal, DEFAULT_CAR)))
        cars = [shapely.Polygon(c.polygon()) for c in _row_cars(scene)]
        assert all(bay.intersection(car).area < 1e-9 for car in cars)
        # Its two sides are its neighbours' facing sides: each touches a car.
        assert sum(bay.distance(car) < 1e-6 for car in cars) == 2
        # The row's cars stand at the bay angle, behind the aisle edge, clear of the kerb.
        for car in _row_cars(scene):
            assert math.remainder(car.yaw - slot.angle, math.pi) == pytest.approx(0.0, abs=0.03)
            ys = car.polygon()[:, 1]
            assert ys.min() > 0.1 and ys.max() <= scene.row_depth + 1e-9
        assert slot.depth == pytest.approx(scene.row_depth)
    assert drawn == {(45, "forward"), (45, "reverse"), (60, "forward"), (60, "reverse")}


def test_angled_scene_fields_choose_the_angle_and_entry_and_each_seed_draws_one_scene():
    config = SceneConfig(family="angled", bay_angle_deg=(60,), angled_entry=("reverse",))
    for seed in range(5):
        slot = _scene(seed, config).slot
        assert slot.angle == pytest.approx(math.radians(60.0))
    a, b = _scene(7), _scene(7)
    assert a == b
    assert _scene(7, ANGLED, "near").slot == a.slot  # the start is drawn after the row
    # The other families' scenes do not see the angled fields.
    plain = generate_scene("perpendicular", np.random.default_rng(3), DEFAULT_CAR)
    other = SceneConfig(bay_angle_deg=(30.0,), angled_entry=("forward",))
    assert generate_scene("perpendicular", np.random.default_rng(3), DEFAULT_CAR, other) == plain


@pytest.mark.parametrize(
    ("values", "fragment"),
    [
        ({"bay_angle_deg": (20.0,)}, "scene.bay_angle_deg"),
        ({"bay_angle_deg": ()}, "scene.bay_angle_deg"),
        ({"angled_entry": ("sideways",)}, "scene.angled_entry"),
        ({"angled_entry": ("reverse", "reverse")}, "scene.angled_entry"),
        ({"angled": "yes"}, "scene.angled"),
        ({"angled_slot_width": (0.5, 1.0)}, "scene.angled_slot_width"),
        ({"family": "angled", "painted": True}, "scene.painted"),
        ({"family": "angled", "decoys": (1, 1)}, "scene.decoys"),
    ],
)
def test_bad_angled_config_names_the_field(values, fragment):
    with pytest.raises(ValueError, match=fragment.replace(".", r"\.")):
        SceneConfig(**values)


def test_an_angled_aisle_too_narrow_for_the_car_is_named():
    from dataclasses import replace

    from autopark_env.scenarios import check_vehicle_fits

    wide = replace(DEFAULT_CAR, width=2.5)  # needs 2.9 m: its width and 0.2 m each side
    narrow = SceneConfig(family="angled", angled_aisle_width=(2.6, 3.0))
    with pytest.raises(ValueError, match=r"scene\.angled_aisle_width"):
        check_vehicle_fits(wide, narrow)
    check_vehicle_fits(wide, ANGLED)
    check_vehicle_fits(wide, SceneConfig(angled_aisle_width=(2.6, 3.0)))  # not angled


def test_angled_reaches_the_registered_envs_and_the_env_scores_its_parallelogram():
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the envs)

    env = gym.make("autopark/Parking-v0", config={"scene": {"family": "angled"}})
    _, info = env.reset(seed=1)
    assert info["slot"]["kind"] == "angled" and info["kind"] == "angled"
    scene = env.unwrapped.scene
    assert info["slot"]["angle"] == scene.slot.angle
    # The reward's footprint test is the parallelogram's: 7 numbers, the shear last.
    assert len(info["slot_in_goal_frame"]) == 7
    assert info["slot_in_goal_frame"][6] == pytest.approx(scene.slot.shear)
    env.close()


def test_the_footprint_test_follows_the_bays_sides_not_a_rectangle():
    from autopark_env.reward import reward_batch, reward_one

    slot = Slot(0.0, 0.0, 0.0, 2.6 / math.sin(math.pi / 4), 5.0, "angled", math.pi / 4)
    goal = pose_from_body_center((0.0, 0.0, math.pi / 4), DEFAULT_CAR)
    from autopark_env.config import EnvConfig
    from autopark_env.env import _reward_spec

    spec = _reward_spec(EnvConfig())
    g = np.array([goal[0], goal[1], math.cos(goal[2]), math.sin(goal[2])])
    inside = {
        "speed": 0.0,
        "slot_in_goal_frame": slot_in_goal_frame(
            (slot.x, slot.y, slot.yaw), slot.length / 2, slot.depth / 2, goal, slot.shear
        ),
    }
    # The same numbers read as a rectangle (no shear): the slanted car leaves it.
    as_rectangle = {**inside, "slot_in_goal_frame": inside["slot_in_goal_frame"][:6]}
    won = reward_one(spec, g.tolist(), g.tolist(), inside)
    lost = reward_one(spec, g.tolist(), g.tolist(), as_rectangle)
    assert won > lost
    batch = reward_batch(spec, np.stack([g, g]), np.stack([g, g]), [inside, as_rectangle])
    assert batch.tolist() == [won, lost]


def test_the_free_bay_is_wider_than_the_minimum_the_records_divide_by():
    from agents.evaluation.records import minimum_slot_length

    for seed in range(8):
        slot = _scene(seed).slot
        least = minimum_slot_length("angled", DEFAULT_CAR, slot.angle)
        assert 1.13 < slot.length / least < 1.44  # angled_slot_width: 1.4-1.75 car widths
    assert math.isnan(minimum_slot_length("angled", DEFAULT_CAR))


def test_detect_slots_reads_an_angled_row_and_its_free_bay():
    for seed in range(12):
        scene = _scene(seed)
        rects = _mbr(_row_cars(scene))
        slots = detect_slots(rects, scene.start, LEAST, row_direction=0.0)
        true = scene.slot
        match = [s for s in slots if math.hypot(s.x - true.x, s.y - true.y) < 1.5]
        assert len(match) == 1, seed
        (found,) = match
        assert found.kind == "angled"
        assert found.angle == pytest.approx(true.angle, abs=math.radians(2.0))
        # The angle read off cars tilted by up to 1.5 deg shears the gap by a few cm.
        assert found.length == pytest.approx(true.length, abs=0.15)
        assert math.hypot(found.x - true.x, found.y - true.y) < 0.3
        # Without the row's direction the row is read as before (never angled).
        assert all(s.kind != "angled" for s in detect_slots(rects, scene.start, LEAST))


def test_row_posture_reads_angled_rows_and_leaves_the_others_as_they_were():
    # Rows within a few degrees of parallel or perpendicular: the answer without it.
    for yaws, heading in (([0.01, -0.02], 0.02), ([1.55, -1.56], 0.3), ([0.2, -0.1], -0.2)):
        assert row_posture(yaws, heading, 0.0) == row_posture(yaws, heading)
    assert row_posture([math.radians(45.0)] * 3, 0.0, 0.0) == ("angled", 0.0)
    assert row_posture([math.radians(-60.0)] * 3, 0.1, 0.0) == ("angled", 0.0)
    assert row_posture([math.radians(88.0)] * 3, 0.0, 0.0)[0] == "perpendicular"
    assert row_posture([math.radians(3.0)] * 3, 0.0, 0.0)[0] == "parallel"
    with pytest.raises(ValueError, match="row_direction"):
        row_posture([0.0], 0.0, math.nan)


def test_the_fusion_keeps_an_angled_bays_angle_and_the_pipeline_reads_the_kerbs_direction():
    from autopark_env.perception.pipeline import kerb_direction
    from autopark_env.perception.slot_fusion import SlotFusion

    slot = Slot(10.0, 2.5, 0.0, 3.7, 5.0, "angled", math.pi / 4)
    fusion = SlotFusion()
    for dx in (0.0, 0.02, -0.01):
        shifted = Slot(slot.x + dx, slot.y, 0.0, slot.length, slot.depth, "angled", slot.angle)
        fused = fusion.update([shifted], (0.0, 7.0, 0.0))
    assert fused.kind == "angled" and fused.angle == slot.angle
    assert fused.x == pytest.approx(10.0, abs=0.02)
    # The longest kerb piece on the right, within 30 deg of the heading, pointed along it.
    kerbs = np.array([[5.0, -0.1, math.pi + 0.02, 9.0, 0.3], [5.0, -0.1, 0.6, 12.0, 0.3]])
    assert kerb_direction(kerbs, (0.0, 7.0, 0.0)) == pytest.approx(0.02)
    assert kerb_direction(kerbs[:1], (0.0, -7.0, 0.0)) is None  # on the left
    assert kerb_direction(kerbs, (0.0, 7.0, 1.2)) is None  # none within 30 deg


def test_an_angled_detection_replaces_a_row_read_before_the_kerb_was_seen():
    from autopark_env.perception.slot_fusion import SlotFusion
    from autopark_env.scenarios import slot_goal_pose

    scene = _scene(3)
    sensor = (scene.slot.x - 12.0, scene.row_depth + 2.0, 0.0)
    # Before the kerb is seen the pipeline reads 60-deg bays as a perpendicular row 30 deg
    # off the aisle, at a wrong gap (angled seed 1 000 002 of the goal benchmark); the car,
    # driving along the aisle, is then 30 deg off that row, so no scan would be taken.
    wrong = Slot(scene.slot.x - 5.5, 2.1, math.radians(31.0), 3.1, 3.4, "perpendicular")
    fusion = SlotFusion()
    for _ in range(5):
        assert fusion.update([wrong], sensor) == wrong
    fused = fusion.update([scene.slot], sensor)
    assert fused.kind == "angled" and fused.angle == pytest.approx(scene.slot.angle)
    assert angled_entry(fused) == angled_entry(scene.slot)
    goal = slot_goal_pose(fused, DEFAULT_CAR)
    assert math.hypot(goal[0] - scene.goal[0], goal[1] - scene.goal[1]) < 1e-6
    assert math.remainder(goal[2] - scene.goal[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # The row read without the kerb no longer moves it.
    assert fusion.update([wrong], sensor) is fused
    # A car that has turned off the row to manoeuvre keeps its slot: an angled reading
    # then (the neighbours seen from inside the bay) replaces nothing.
    turned = SlotFusion()
    first = turned.update([wrong], sensor)
    assert turned.update([scene.slot], (*sensor[:2], 0.5)) == first


@pytest.mark.parametrize("angle_deg", [60.0, 135.0])
def test_an_angled_bay_is_fused_along_its_sides_from_the_kerb_to_its_lines_ends(angle_deg):
    from autopark_env.perception.slot_fusion import SlotFusion
    from autopark_env.scenarios import slot_goal_pose

    # The bay: sides at sheared u = 8.25 and 11.75 (u - v cot(angle)), kerb y = 0, lines to 5.
    true = Slot(0.0, 2.5, 0.0, 3.5, 5.0, "angled", math.radians(angle_deg))
    true = Slot(10.0 + true.shear * 2.5, 2.5, 0.0, 3.5, 5.0, "angled", true.angle)
    k = true.shear
    rng = np.random.default_rng(4)
    fusion, no_paint = SlotFusion(), SlotFusion()
    for _ in range(40):
        # The neighbours' corners stand 0.15-0.4 m out from the kerb and end 0.3-0.6 m
        # short of the lines' far ends; paint on the two lines from somewhere near the kerb
        # to somewhere before their far end.
        v0, v1 = rng.uniform(0.15, 0.4), 5.0 - rng.uniform(0.3, 0.6)
        vm = (v0 + v1) / 2
        seen = Slot(10.0 + k * vm, vm, 0.0, 3.5, v1 - v0, "angled", true.angle)
        vs = np.linspace(rng.uniform(0.0, 0.3), rng.uniform(4.8, 5.0), 15)
        paint = np.concatenate([np.column_stack([side + k * vs, vs]) for side in (8.2, 11.8)])
        fused = fusion.update([seen], (true.x + 3.0, 7.5, 0.0), paint)
        plain = no_paint.update([seen], (true.x + 3.0, 7.5, 0.0))
    assert fused.y - fused.depth / 2 == pytest.approx(0.0, abs=0.05)
    assert fused.y + fused.depth / 2 == pytest.approx(5.0, abs=0.05)
    # The centre moved along the bay's sides with its back and front, as the bay's does.
    assert fused.x - k * fused.y == pytest.approx(10.0, abs=0.02)
    goal, want = slot_goal_pose(fused, DEFAULT_CAR), slot_goal_pose(true, DEFAULT_CAR)
    assert math.hypot(goal[0] - want[0], goal[1] - want[1]) < 0.05
    # Without the paint, the detections' back: short of the kerb.
    assert plain.y - plain.depth / 2 > 0.1


def test_the_kerbs_direction_from_its_pieces_and_over_scans():
    from autopark_env.perception.pipeline import kerb_direction, median_direction, perceive

    # Beside an angled row the kerb (y = 0) is seen as ring arcs a few degrees off it,
    # the two nearest the car turned opposite ways (angled seed 1 000 008): no piece is
    # long enough, their centres give the line.
    xs = [-13.4, -11.5, -9.0, -4.8, -2.3, -0.3]
    yaws = np.radians([-16.0, -12.0, -7.0, 7.0, 12.0, 15.0])
    kerbs = np.array(
        [[x, -0.1, a, 2.6 if abs(a) < 0.2 else 1.3, 0.2] for x, a in zip(xs, yaws, strict=True)]
    )
    sensor = (-6.9, 7.5, 0.02)
    assert kerb_direction(kerbs, sensor) == pytest.approx(0.0, abs=1e-9)
    assert kerb_direction(kerbs[:3], sensor) is None  # too few pieces
    bent = kerbs.copy()
    bent[0, 1] = 0.4  # one piece off the line (not a kerb)
    assert kerb_direction(bent, sensor) is None
    # Over the scans, the median: a piece passing out of view gives one degrees off.
    seen = [0.01, -0.01, 0.02, math.radians(-6.0), math.pi + 0.015]
    assert median_direction(seen) == pytest.approx(0.01)
    assert median_direction([]) is None
    with pytest.raises(ValueError, match="row_direction"):
        perceive(np.zeros((0, 4)), (0.0, 0.0, 1.8, 0.0), row_direction=math.nan)
