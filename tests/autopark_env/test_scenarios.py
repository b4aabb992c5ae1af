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


# ------------------------------------------------------------------------- families
# Drawn by the generator before the families existed (seed 5, DEFAULT_CAR): the default
# config must keep drawing the same scenes, so that recorded evaluations stay valid.
PINNED = {
    ("parallel", "near"): (14.604599365458544, 7.779762568673332, 6.872884123684006, 18.897470505958175),
    ("parallel", "search"): (14.604599365458544, 7.779762568673332, 6.872884123684006, -7.109743459858123),
    ("perpendicular", "near"): (5.820121002892687, 2.907575317902423, 6.695736540125051, 9.602174246309357),
    ("perpendicular", "search"): (5.820121002892687, 2.907575317902423, 6.695736540125051, -7.136006884783753),
}  # fmt: skip


@pytest.mark.parametrize(("kind", "start"), list(PINNED))
def test_the_default_config_draws_the_scenes_it_always_drew(kind, start):
    for config in (None, SceneConfig(family="default"), SceneConfig(decoys=(0, 0))):
        scene = generate_scene(kind, np.random.default_rng(5), DEFAULT_CAR, config, start)
        got = (scene.slot.x, scene.slot.length, scene.aisle_width, scene.start[0])
        assert got == PINNED[(kind, start)]


def _row_cars(scene):
    return sorted((c for c in scene.cars if c.y < scene.row_depth), key=lambda c: c.x)


def _gaps(scene):
    """Free gaps (start, end) along x between consecutive cars of the parked row."""
    cars = _row_cars(scene)
    return [
        (float(a.polygon()[:, 0].max()), float(b.polygon()[:, 0].min()))
        for a, b in zip(cars[:-1], cars[1:], strict=True)
    ]


def test_narrow_aisle_family_needs_the_fig3b_exit():
    from planners.slot_geometry import min_perpendicular_slot, perpendicular_exit

    wide = min_perpendicular_slot(DEFAULT_CAR)
    for seed in range(20):
        scene = generate_scene(
            "perpendicular",
            np.random.default_rng(seed),
            DEFAULT_CAR,
            SceneConfig(family="narrow_aisle"),
        )
        # Narrower than the wide-aisle exit of eq 5-6 sweeps: eq 7-8 apply.
        assert 4.1 <= scene.aisle_width <= 4.5 < wide.aisle_width
        with pytest.raises(ValueError, match="too narrow"):
            perpendicular_exit(_min_bay_at(scene, wide), DEFAULT_CAR, aisle_width=scene.aisle_width)
        # The bay fits a one-manoeuvre exit from its centre in that aisle (eq 7-8).
        m = perpendicular_exit(scene.slot, DEFAULT_CAR, aisle_width=scene.aisle_width)
        assert m.park[0] == pytest.approx(scene.slot.x)
        # The far side of the aisle is the opposite row's bumpers (up to their 2 deg tilt).
        opposite = [c for c in scene.cars if c.y > scene.row_depth]
        near_face = min(float(c.polygon()[:, 1].min()) for c in opposite)
        assert near_face == pytest.approx(scene.row_depth + scene.aisle_width, abs=0.05)


def _min_bay_at(scene, size):
    """A bay of the wide-aisle minimum at the scene's slot."""
    from autopark_env.scene import Slot

    s = scene.slot
    return Slot(s.x, s.y, s.yaw, size.length, s.depth, s.kind)


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_tight_family_draws_slots_down_to_the_one_manoeuvre_minimum(kind):
    from agents.evaluation.records import minimum_slot_length

    least = minimum_slot_length(kind, DEFAULT_CAR)
    ratios = []
    for seed in range(40):
        scene = generate_scene(
            kind, np.random.default_rng(seed), DEFAULT_CAR, SceneConfig(family="tight")
        )
        ratios.append(scene.slot.length / least)
        # The slot is the free gap between the neighbours' (tilted) outlines.
        cars = _row_cars(scene)
        gap = next(g for g in _gaps(scene) if g[0] <= scene.slot.x <= g[1])
        assert scene.slot.length == pytest.approx(gap[1] - gap[0], abs=1e-9)
        assert len(cars) >= 2
    assert 1.0 <= min(ratios) < 1.01 and 1.06 < max(ratios) <= 1.07


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_decoy_family_puts_too_small_gaps_before_the_slot(kind):
    from agents.evaluation.records import minimum_slot_length

    least = minimum_slot_length(kind, DEFAULT_CAR)
    car = DEFAULT_CAR.length if kind == "parallel" else DEFAULT_CAR.width
    counts = set()
    for seed in range(20):
        scene = generate_scene(
            kind, np.random.default_rng(seed), DEFAULT_CAR, SceneConfig(family="decoys")
        )
        gaps = [b - a for a, b in _gaps(scene)]
        slot_index = next(i for i, (a, b) in enumerate(_gaps(scene)) if a <= scene.slot.x <= b)
        # A decoy is a gap where a car could stand, yet under 0.93 of the minimum; the
        # row's ordinary gaps are far shorter (at most 2 m / 0.9 m).
        decoys = [i for i, g in enumerate(gaps) if g > (0.8 * car if kind == "parallel" else 1.4)]
        decoys.remove(slot_index)
        counts.add(len(decoys))
        assert all(i < slot_index for i in decoys)
        assert all(0.6 * least < gaps[i] < 0.93 * least for i in decoys)
        assert scene.slot.length >= 1.07 * least
    assert counts == {1, 2}


def test_a_family_value_given_explicitly_wins():
    cfg = SceneConfig(family="narrow_aisle", perpendicular_aisle_width=(3.9, 4.0))
    assert cfg.perpendicular_aisle_width == (3.9, 4.0)
    assert cfg.perpendicular_slot_width == (1.6, 1.8)  # the family's
    assert cfg.parallel_slot_length == (1.5, 1.9)  # the default: the family leaves it
    assert SceneConfig(family="tight").exact_slot is True
    assert SceneConfig().exact_slot is False


def test_a_family_draws_one_scene_per_seed():
    cfg = SceneConfig(family="decoys")
    a = generate_scene("parallel", np.random.default_rng(3), DEFAULT_CAR, cfg, start="search")
    b = generate_scene("parallel", np.random.default_rng(3), DEFAULT_CAR, cfg, start="search")
    assert a == b


@pytest.mark.parametrize(
    "values, fragment",
    [
        ({"family": "cramped"}, "scene.family"),
        ({"decoys": (1, 2), "cars_before_slot": (2, 4)}, "scene.decoys"),
        ({"decoys": (0.5, 1)}, "scene.decoys"),
        ({"exact_slot": "yes"}, "scene.exact_slot"),
        ({"perpendicular_opposite_gap": (-0.1, 0.2)}, "perpendicular_opposite_gap"),
        ({"parallel_decoy_length": (2.0, 1.0)}, "parallel_decoy_length"),
    ],
)
def test_bad_family_config_names_the_field(values, fragment):
    with pytest.raises(ValueError, match=fragment):
        SceneConfig(**values)


def test_families_reach_the_registered_envs_from_the_command_line():
    from agents.cli import parse_overrides
    from autopark_env.config import EnvConfig

    # evaluate.py --env-config "scene={'family': 'narrow_aisle'}"
    config = EnvConfig.from_dict(parse_overrides(["scene={'family': 'narrow_aisle'}"]))
    assert config.scene == SceneConfig(family="narrow_aisle")
    with pytest.raises(ValueError, match="scene.family"):
        EnvConfig.from_dict({"scene": {"family": "narow_aisle"}})
