"""The paper's Sugeno pedal controllers (Tables 2 and 3) and their arbitration."""

from __future__ import annotations

import numpy as np
import pytest

from autopark_env import DEFAULT_CAR
from autopark_env.dynamics import ACCEL_MAX, BRAKE_MAX, PedalPowertrain
from controllers.fuzzy import (
    ACCELERATOR_RULES,
    BRAKE_FILL_RULES,
    BRAKE_RULES,
    AcceleratorFuzzyController,
    BrakeFuzzyController,
    FuzzySpeedController,
    FuzzyVariable,
    Trapezoid,
)

# The paper's tables, transcribed once more by hand: (speed difference, acceleration, value).
TABLE_2 = [
    ("NS", "M", 0),
    ("M", "M", 40),
    ("M", "N", 0),
    ("M", "P", 40),
    ("PS", "M", 40),
    ("PS", "N", 0),
    ("PS", "P", 40),
    ("PB", "M", 60),
    ("PB", "N", 40),
    ("PB", "P", 70),
]
TABLE_3 = [
    ("NS", "M", 150),
    ("NS", "N", 170),
    ("NS", "P", 150),
    ("M", "M", 0),
    ("M", "N", 150),
    ("M", "P", 150),
    ("PS", None, 0),
    ("NB", "M", 170),
    ("NB", "N", 220),
    ("NB", "P", 170),
]


def _centre(variable: FuzzyVariable, name: str) -> float:
    return variable.get(name).centre


@pytest.mark.parametrize(
    "controller, table, rules",
    [
        (BrakeFuzzyController(), TABLE_2, BRAKE_RULES),
        (AcceleratorFuzzyController(), TABLE_3, ACCELERATOR_RULES),
    ],
    ids=["brake", "accelerator"],
)
def test_rule_base_is_the_table_rule_for_rule(controller, table, rules):
    got = [(r.speed_set, r.accel_set, controller.outputs[r.output]) for r in rules]
    assert got == [(e, a, float(v)) for e, a, v in table]


@pytest.mark.parametrize(
    "controller, table",
    [(BrakeFuzzyController(), TABLE_2), (AcceleratorFuzzyController(), TABLE_3)],
    ids=["brake", "accelerator"],
)
def test_each_rule_fires_alone_at_its_membership_centres(controller, table):
    accel_sets = controller.acceleration.set_names()
    for i, (e_set, a_set, value) in enumerate(table):
        for a_name in accel_sets if a_set is None else (a_set,):
            e = _centre(controller.speed_difference, e_set)
            a = _centre(controller.acceleration, a_name)
            strengths = controller.rule_strengths(e, a)
            assert strengths[i] == pytest.approx(1.0)
            others = np.delete(strengths, i)
            assert np.all(others == 0.0), (e_set, a_name, strengths)
            assert controller(e, a) == pytest.approx(value)


def test_brake_fill_cells_release_the_brake():
    brake = BrakeFuzzyController()
    n_table = len(BRAKE_RULES)
    for j, rule in enumerate(BRAKE_FILL_RULES):
        e = _centre(brake.speed_difference, rule.speed_set)
        a = _centre(brake.acceleration, rule.accel_set)
        w = brake.rule_strengths(e, a)
        assert w[n_table + j] == pytest.approx(1.0)
        assert brake(e, a) == 0.0


def test_brake_surface_has_no_jump_next_to_the_empty_cells():
    brake = BrakeFuzzyController()
    e = np.linspace(-0.2, 0.5, 701)  # 1 mm/s apart
    for a in (-2.0, -1.3, 0.0, 0.6, 2.0):
        out = brake.evaluate(e, np.full_like(e, a))
        # The steepest slope of the surface: 40 units over the 6 cm/s NS-M edge.
        assert np.max(np.abs(np.diff(out))) < 1.5


@pytest.mark.parametrize(
    "controller, high",
    [(BrakeFuzzyController(), BRAKE_MAX), (AcceleratorFuzzyController(), ACCEL_MAX)],
    ids=["brake", "accelerator"],
)
def test_outputs_stay_in_pedal_range_for_any_input(controller, high):
    rng = np.random.default_rng(0)
    e = np.concatenate(
        [
            rng.normal(0, 0.5, 2000),
            rng.uniform(-1e6, 1e6, 200),
            [np.inf, -np.inf, 1e300, -1e300, 0.0],
        ]
    )
    a = np.concatenate(
        [
            rng.normal(0, 2.0, 2000),
            rng.uniform(-1e6, 1e6, 200),
            [-np.inf, np.inf, -1e300, 1e300, 0.0],
        ]
    )
    out = controller.evaluate(e, a)
    assert np.all(np.isfinite(out))
    assert out.min() >= 0.0 and out.max() <= high
    grid = controller.evaluate(
        *np.meshgrid([-np.inf, -5, 0, 5, np.inf], [-np.inf, -5, 0, 5, np.inf])
    )
    assert np.all(np.isfinite(grid)) and grid.min() >= 0.0 and grid.max() <= high


def _breakpoints(variable: FuzzyVariable) -> list[float]:
    return [v for t in variable.sets for v in (t.a, t.b, t.c, t.d)]


@pytest.mark.parametrize(
    "controller",
    [BrakeFuzzyController(), AcceleratorFuzzyController()],
    ids=["brake", "accelerator"],
)
def test_scalar_evaluation_equals_the_skfuzzy_one_on_a_dense_grid(controller):
    e = np.concatenate(
        [np.linspace(-1.2, 1.2, 241), _breakpoints(controller.speed_difference), [-np.inf, np.inf]]
    )
    a = np.concatenate(
        [np.linspace(-3.5, 3.5, 71), _breakpoints(controller.acceleration), [-np.inf, np.inf]]
    )
    ee, aa = np.meshgrid(e, a)
    array = controller.evaluate(ee, aa)  # skfuzzy.trapmf memberships
    scalar = np.array([controller(x, y) for x, y in zip(ee.ravel(), aa.ravel(), strict=True)])
    assert np.max(np.abs(scalar - array.ravel())) <= 1e-12
    # One pair at a time, the array evaluation makes the same sums: the same number.
    for x, y in zip(ee.ravel()[::97], aa.ravel()[::97], strict=True):
        assert controller(x, y) == float(controller.evaluate(x, y))


@pytest.mark.parametrize(
    "abcd",
    [(-1.0, -0.5, 0.2, 0.6), (-1.0, -1.0, 0.0, 0.3), (0.0, 0.2, 0.2, 0.5), (0.1, 0.4, 1.0, 1.0)],
)
def test_trapezoid_degree_is_trapmf(abcd):
    t = Trapezoid("X", *abcd)
    x = np.concatenate([np.linspace(-1.5, 1.5, 3001), abcd, np.nextafter(abcd, np.inf)])
    np.testing.assert_array_equal([t.degree(v) for v in x], t.membership(x))


def test_nan_input_raises():
    with pytest.raises(ValueError, match="speed_difference"):
        BrakeFuzzyController()(float("nan"), 0.0)
    with pytest.raises(ValueError, match="acceleration"):
        AcceleratorFuzzyController()(0.0, float("nan"))


def test_bad_sets_are_rejected():
    with pytest.raises(ValueError, match="a <= b <= c <= d"):
        Trapezoid("X", 0.0, 1.0, 0.5, 2.0)
    with pytest.raises(ValueError, match="shoulder"):
        FuzzyVariable(
            "v",
            "m/s",
            -1.0,
            1.0,
            (Trapezoid("A", -0.9, -0.9, 0.0, 0.1), Trapezoid("B", 0.0, 0.1, 1.0, 1.0)),
        )
    with pytest.raises(ValueError, match="gap"):
        FuzzyVariable(
            "v",
            "m/s",
            -1.0,
            1.0,
            (Trapezoid("A", -1.0, -1.0, -0.5, -0.4), Trapezoid("B", 0.0, 0.1, 1.0, 1.0)),
        )


def test_speed_controller_never_presses_both_and_mirrors_reverse():
    ctrl = FuzzySpeedController()
    rng = np.random.default_rng(1)
    for _ in range(500):
        v, vd, a = rng.normal(0, 1.0), rng.normal(0, 1.0), rng.normal(0, 1.5)
        if v * vd < 0:
            continue
        acc, brk = ctrl.step(v, vd, a)
        assert acc == 0.0 or brk == 0.0
        assert 0.0 <= acc <= ACCEL_MAX and 0.0 <= brk <= BRAKE_MAX
        assert ctrl.step(-v, -vd, -a) == (acc, brk)


def test_speed_controller_brakes_when_rolling_the_wrong_way_and_holds_at_rest():
    ctrl = FuzzySpeedController()
    acc, brk = ctrl.step(0.4, -0.5, 0.0)  # reverse wanted, still rolling forward
    assert acc == 0.0 and brk > 30.0
    acc, brk = ctrl.step(0.0, 0.0, 0.0)  # standing, target 0: hold the light brake
    assert acc == 0.0 and brk == pytest.approx(40.0)
    acc, brk = ctrl.step(0.0, 0.8, 0.0)  # standing, target ahead: throttle past its dead travel
    assert brk == 0.0 and acc > 100.0


@pytest.mark.parametrize("pedal_lag", [0.0, 0.2])
@pytest.mark.parametrize("gear", [1, -1])
def test_closed_loop_speed_holds_target_and_stops(pedal_lag, gear):
    car = DEFAULT_CAR
    plant = PedalPowertrain(
        car.max_acceleration,
        car.max_deceleration,
        car.max_speed,
        car.max_reverse_speed,
        pedal_lag,
        gear=gear,
    )
    ctrl = FuzzySpeedController()
    speed, last, dt, sub = 0.0, 0.0, 0.1, 2
    history = []
    for k in range(200):  # 20 s at 10 Hz, plant at 20 Hz
        desired = gear * (0.6 if k < 120 else 0.0)
        acc_meas = (speed - last) / dt
        last = speed
        acc, brk = ctrl.step(speed, desired, acc_meas)
        for _ in range(sub):
            speed = plant.step(speed, acc, brk, gear, dt / sub)
        history.append(speed)
    cruise = gear * np.array(history[60:120])
    assert abs(np.mean(cruise) - 0.6) < 0.06
    assert np.max(np.abs(cruise - 0.6)) < 0.15
    assert np.all(np.abs(history[150:]) < 1e-6)  # stopped 3 s after the target dropped, and held
