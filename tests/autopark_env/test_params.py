"""VehicleParams: derived quantities, presets and validation."""

import math

import pytest

from autopark_env import DEFAULT_CAR, TPCAP_CAR, VehicleParams


def test_tpcap_preset_matches_the_competition_car():
    assert TPCAP_CAR.length == pytest.approx(4.689)
    assert TPCAP_CAR.wheelbase + TPCAP_CAR.front_overhang + TPCAP_CAR.rear_overhang == (
        pytest.approx(TPCAP_CAR.length, abs=1e-3)
    )
    assert TPCAP_CAR.min_turning_radius == pytest.approx(3.006, abs=1e-3)


def test_default_car_turns_like_a_compact_car():
    # Golf-class cars have a kerb-to-kerb turning circle of about 10.5-11.5 m.
    assert 10.0 < 2 * DEFAULT_CAR.outer_turning_radius < 12.0
    assert DEFAULT_CAR.min_turning_radius == pytest.approx(
        DEFAULT_CAR.wheelbase / math.tan(DEFAULT_CAR.max_steer)
    )
    assert DEFAULT_CAR.max_curvature == pytest.approx(1 / DEFAULT_CAR.min_turning_radius)


@pytest.mark.parametrize(
    "changes, fragment",
    [
        ({"width": -1.0}, "width"),
        ({"wheelbase": float("nan")}, "wheelbase"),
        ({"max_steer": 1.5}, "max_steer"),
        ({"length": 5.0}, "length must equal"),
        ({"max_speed": 0.0}, "max_speed"),
        ({"rear_overhang": -0.1, "length": 4.28 - 0.88}, "rear_overhang"),
        ({"width": 5.0}, "width"),
    ],
)
def test_impossible_vehicles_raise_naming_the_field(changes, fragment):
    with pytest.raises(ValueError, match=fragment):
        DEFAULT_CAR.with_(**changes)


def test_from_dict_names_unknown_keys():
    with pytest.raises(ValueError, match="wheel_base"):
        VehicleParams.from_dict({"wheel_base": 2.7})
    car = VehicleParams.from_dict({"max_steer": 0.5})
    assert car.max_steer == 0.5 and car.length == DEFAULT_CAR.length
