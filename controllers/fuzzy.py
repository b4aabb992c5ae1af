"""The paper's two Sugeno fuzzy pedal controllers (section 4, Tables 2 and 3).

Both controllers read the same two inputs and drive one pedal each:

- ``speed_difference`` = current speed minus desired speed [m/s], on magnitudes (so a car
  reversing at 0.6 m/s toward a desired -0.5 m/s is 0.1 m/s too fast);
- ``acceleration`` = rate of change of that speed magnitude [m/s^2] (positive: speeding up).

Inference is zero-order Sugeno: each rule's strength is the product of its antecedent
memberships (product rather than min so that the surface is bilinear between sets instead of
creased), and the output is the strength-weighted average of the rules' constants. scikit-fuzzy
supplies the trapezoids of the array evaluation (``skfuzzy.trapmf``, used for the surfaces and
plots); it has no Sugeno inference, so the average is ours. A controller called on two numbers
(once per control step) evaluates the same trapezoids in scalar arithmetic and the same sums,
and returns the same number as the array evaluation.
Inputs are clamped into their universes first and the outer sets are shoulders (their plateau
runs to the universe's edge), so every finite or infinite input fires at least one set of each
variable; where no rule fires the output is the table's ``S`` (pedal released), never 0/0.

Breakpoints (the paper gives none; tuned on :class:`autopark_env.dynamics.PedalPowertrain` with
``DEFAULT_CAR`` at parking speeds 0.2-1.2 m/s, 10 Hz control, with and without 0.2 s pedal lag).
Each set is ``(a, b, c, d)`` for ``trapmf``: 0 below ``a``, 1 on ``[b, c]``, 0 above ``d``.

Brake (Table 2), speed difference [m/s], universe [-1, 1]::

    NS (-1.00, -1.00, -0.06, 0.00)   M (-0.06, 0.00, 0.04, 0.10)
    PS ( 0.04,  0.10,  0.20, 0.35)   PB (0.20, 0.35, 1.00, 1.00)

Accelerator (Table 3), speed difference [m/s], universe [-1, 1]::

    NB (-1.00, -1.00, -0.40, -0.25)   NS (-0.40, -0.25, -0.12, -0.03)
    M  (-0.12, -0.03,  0.03,  0.10)   PS ( 0.03,  0.10,  1.00,  1.00)

Acceleration [m/s^2], universe [-3, 3], both controllers::

    N (-3.0, -3.0, -1.6, -1.0)   M (-1.6, -1.0, 0.4, 0.8)   P (0.4, 0.8, 3.0, 3.0)

Why these: the plant's brake has 30 units of free play and kills the idle creep as soon as it
bites, and its accelerator has 100 units of travel before the throttle opens (see
``autopark_env.dynamics``). Table 2's ``M, M -> 40`` therefore means "hold the light brake
when on target": below the creep speed (1.2 m/s) the car settles where the brake output
crosses the free play, which the brake's NS/M edge (from -6 cm/s to 0) puts about 1.5 cm/s
under the target, the creep doing the driving; at standstill with a target of 0 the same rule
holds the car. The light brake decelerates the car by about 0.9 m/s^2, so the acceleration's M
set reaches down to -1.0 (fully M) and N starts only beyond: with N at the usual -0.2 m/s^2,
rules ``M/PS, N -> S`` released the brake after every braking step and, without pedal lag,
the creep and the brake chattered in a limit cycle that never stopped the car (measured: the
car ran 16 m past the end of an 8 m line). P begins at +0.4 m/s^2, a little under the creep's
push near standstill (about 1 m/s^2) and the MS throttle's 0.5 m/s^2.

Table 2 lists ``NS`` only with acceleration ``M``; the cells (NS, N) and (NS, P) are empty, and
an empty cell of a Sugeno table makes the surface jump (next to it only the neighbouring M row
fires, at full output). We fill both with ``S`` (0), the consequent of the table's NS row, which
is also what the row reads as if its ``M`` meant "any" like Table 3's ``PS`` row. The ten table
rules are kept as written; the two fills are listed separately (``BRAKE_FILL_RULES``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopark_env.config_utils import check_range
from autopark_env.dynamics import ACCEL_MAX, BRAKE_MAX

__all__ = [
    "Trapezoid",
    "FuzzyVariable",
    "SugenoRule",
    "SugenoController",
    "BrakeFuzzyController",
    "AcceleratorFuzzyController",
    "FuzzySpeedController",
    "BRAKE_OUTPUTS",
    "ACCELERATOR_OUTPUTS",
    "BRAKE_RULES",
    "BRAKE_FILL_RULES",
    "ACCELERATOR_RULES",
    "brake_speed_difference",
    "accelerator_speed_difference",
    "acceleration_variable",
]


@dataclass(frozen=True)
class Trapezoid:
    """A trapezoidal fuzzy set ``(a, b, c, d)``: rises on [a, b], 1 on [b, c], falls on [c, d]."""

    name: str
    a: float
    b: float
    c: float
    d: float

    def __post_init__(self) -> None:
        values = (self.a, self.b, self.c, self.d)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"fuzzy set {self.name!r} breakpoints must be finite, got {values}")
        if not (self.a <= self.b <= self.c <= self.d):
            raise ValueError(f"fuzzy set {self.name!r} needs a <= b <= c <= d, got {values}")

    @property
    def centre(self) -> float:
        """Middle of the plateau, where the membership is 1."""
        return 0.5 * (self.b + self.c)

    def membership(self, x: np.ndarray) -> np.ndarray:
        """Membership in [0, 1] of the 1-D array ``x`` (same shape)."""
        import skfuzzy  # only the array evaluation (surfaces, plots) needs it

        return skfuzzy.trapmf(x, [self.a, self.b, self.c, self.d])

    def degree(self, x: float) -> float:
        """Membership in [0, 1] of the number ``x``: :meth:`membership` in scalar arithmetic.

        The same cases and formulas as ``skfuzzy.trapmf``: where the falling edge and the
        rising edge both apply (``x = b = c``) the falling edge's value counts.
        """
        a, b, c, d = self.a, self.b, self.c, self.d
        if x < a or x > d:
            return 0.0
        if x >= c:
            if x == c:
                return 1.0
            return (d - x) / (d - c) if x < d else 0.0
        if x <= b:
            if x == b:
                return 1.0
            return (x - a) / (b - a) if a < x else 0.0
        return 1.0


@dataclass(frozen=True)
class FuzzyVariable:
    """An input variable: a universe ``(low, high)`` and its fuzzy sets.

    Inputs are clamped into the universe, so the first set must start and the last end at
    the universe's edge with a plateau there (shoulders) and the sets must cover it.
    """

    name: str
    unit: str
    low: float
    high: float
    sets: tuple[Trapezoid, ...]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(
                f"variable {self.name!r} needs a finite universe low < high, "
                f"got ({self.low}, {self.high})"
            )
        if len(self.sets) < 2:
            raise ValueError(f"variable {self.name!r} needs at least 2 sets")
        names = [s.name for s in self.sets]
        if len(set(names)) != len(names):
            raise ValueError(f"variable {self.name!r} has duplicate set names {names}")
        first, last = self.sets[0], self.sets[-1]
        if first.a != self.low or first.b != self.low:
            raise ValueError(
                f"variable {self.name!r}: first set {first.name!r} must be a left shoulder "
                f"(a = b = low = {self.low}), got a={first.a}, b={first.b}"
            )
        if last.c != self.high or last.d != self.high:
            raise ValueError(
                f"variable {self.name!r}: last set {last.name!r} must be a right shoulder "
                f"(c = d = high = {self.high}), got c={last.c}, d={last.d}"
            )
        for left, right in zip(self.sets[:-1], self.sets[1:], strict=True):
            # Neighbours must overlap (or touch at a plateau edge): no hole in the universe.
            if right.a > left.d or (right.a == left.d and right.b > left.c and left.d > left.c):
                raise ValueError(
                    f"variable {self.name!r}: sets {left.name!r} and {right.name!r} leave a gap"
                )

    def set_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sets)

    def get(self, name: str) -> Trapezoid:
        for s in self.sets:
            if s.name == name:
                return s
        raise ValueError(f"variable {self.name!r} has no set {name!r}; sets: {self.set_names()}")

    def memberships(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Membership of each set for the 1-D array ``x`` (clamped into the universe)."""
        xc = np.clip(x, self.low, self.high)
        return {s.name: s.membership(xc) for s in self.sets}

    def degrees(self, x: float) -> list[float]:
        """Membership of each set, in set order, for the number ``x`` (clamped into the universe)."""
        xc = min(max(x, self.low), self.high)
        return [s.degree(xc) for s in self.sets]


@dataclass(frozen=True)
class SugenoRule:
    """``IF speed difference is speed_set AND acceleration is accel_set THEN output``.

    ``accel_set=None`` means any acceleration (Table 3's blank cell).
    """

    speed_set: str
    accel_set: str | None
    output: str


def _as_input(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name} must not be NaN")
    return arr


def _as_number(value, name: str) -> float:
    x = float(value)
    if math.isnan(x):
        raise ValueError(f"{name} must not be NaN")
    return x


@dataclass(frozen=True)
class SugenoController:
    """Zero-order Sugeno controller of two inputs (speed difference, acceleration).

    ``outputs`` maps each consequent label to its constant (pedal units); ``rules`` are
    evaluated in order (``rule_strengths`` columns follow it).
    """

    name: str
    speed_difference: FuzzyVariable
    acceleration: FuzzyVariable
    outputs: dict[str, float]
    rules: tuple[SugenoRule, ...]
    released: str = "S"
    """Label whose constant is returned where no rule fires."""
    output_range: tuple[float, float] = field(init=False)
    _antecedents: tuple[tuple[int, int], ...] = field(init=False, repr=False, compare=False)
    """Per rule: the index of its speed set and of its acceleration set (-1: any)."""
    _constants: np.ndarray = field(init=False, repr=False, compare=False)
    """Per rule: its output constant, shape (n_rules,)."""

    def __post_init__(self) -> None:
        if self.released not in self.outputs:
            raise ValueError(f"{self.name}: released label {self.released!r} not in outputs")
        speed_names = set(self.speed_difference.set_names())
        accel_names = set(self.acceleration.set_names())
        for i, rule in enumerate(self.rules):
            if rule.speed_set not in speed_names:
                raise ValueError(f"{self.name}: rule {i} uses unknown speed set {rule.speed_set!r}")
            if rule.accel_set is not None and rule.accel_set not in accel_names:
                raise ValueError(
                    f"{self.name}: rule {i} uses unknown acceleration set {rule.accel_set!r}"
                )
            if rule.output not in self.outputs:
                raise ValueError(f"{self.name}: rule {i} uses unknown output {rule.output!r}")
        values = list(self.outputs.values())
        object.__setattr__(self, "output_range", (min(values), max(values)))
        speed_index = {n: i for i, n in enumerate(self.speed_difference.set_names())}
        accel_index = {n: i for i, n in enumerate(self.acceleration.set_names())}
        antecedents = tuple(
            (speed_index[r.speed_set], -1 if r.accel_set is None else accel_index[r.accel_set])
            for r in self.rules
        )
        object.__setattr__(self, "_antecedents", antecedents)
        constants = np.array([self.outputs[r.output] for r in self.rules], dtype=float)
        object.__setattr__(self, "_constants", constants)

    def rule_strengths(self, speed_difference, acceleration) -> np.ndarray:
        """Firing strength of each rule, shape ``broadcast(inputs).shape + (n_rules,)``.

        ``speed_difference`` [m/s] and ``acceleration`` [m/s^2], scalars or arrays; +-inf
        clamp to the universe's edge, NaN raises ``ValueError``.
        """
        e = _as_input(speed_difference, "speed_difference")
        a = _as_input(acceleration, "acceleration")
        e, a = np.broadcast_arrays(e, a)
        shape = e.shape
        mu_e = self.speed_difference.memberships(e.ravel())
        mu_a = self.acceleration.memberships(a.ravel())
        ones = np.ones(e.size)
        cols = [
            mu_e[r.speed_set] * (ones if r.accel_set is None else mu_a[r.accel_set])
            for r in self.rules
        ]
        return np.stack(cols, axis=-1).reshape(shape + (len(self.rules),))

    def evaluate(self, speed_difference, acceleration) -> np.ndarray:
        """Pedal output for array inputs (broadcast), shape of the broadcast inputs."""
        w = self.rule_strengths(speed_difference, acceleration)
        z = np.array([self.outputs[r.output] for r in self.rules])
        total = w.sum(axis=-1)
        weighted = w @ z
        fired = total > 1e-12
        out = np.full(total.shape, float(self.outputs[self.released]))
        np.divide(weighted, total, out=out, where=fired)
        lo, hi = self.output_range
        return np.clip(out, lo, hi)

    def __call__(self, speed_difference: float, acceleration: float) -> float:
        """Pedal output for scalar inputs (speed difference [m/s], acceleration [m/s^2]).

        :meth:`evaluate` for two numbers: the memberships in scalar arithmetic, the strengths'
        sum and the weighted sum by the same numpy reductions, so the result is the same.
        """
        mu_e = self.speed_difference.degrees(_as_number(speed_difference, "speed_difference"))
        mu_a = self.acceleration.degrees(_as_number(acceleration, "acceleration"))
        w = np.array([mu_e[i] * (1.0 if j < 0 else mu_a[j]) for i, j in self._antecedents])
        total = float(w.sum())
        if not total > 1e-12:
            return float(self.outputs[self.released])
        lo, hi = self.output_range
        return min(max(float(w @ self._constants) / total, lo), hi)


# --- The paper's tables ------------------------------------------------------------------

BRAKE_OUTPUTS = {"S": 0.0, "MS": 40.0, "MB": 60.0, "B": 70.0}
"""Table 2's output constants (brake pedal units, full scale ``BRAKE_MAX`` = 70)."""
ACCELERATOR_OUTPUTS = {"S": 0.0, "MS": 150.0, "MB": 170.0, "B": 220.0}
"""Table 3's output constants (accelerator pedal units, full scale ``ACCEL_MAX`` = 220)."""

BRAKE_RULES = (
    SugenoRule("NS", "M", "S"),
    SugenoRule("M", "M", "MS"),
    SugenoRule("M", "N", "S"),
    SugenoRule("M", "P", "MS"),
    SugenoRule("PS", "M", "MS"),
    SugenoRule("PS", "N", "S"),
    SugenoRule("PS", "P", "MS"),
    SugenoRule("PB", "M", "MB"),
    SugenoRule("PB", "N", "MS"),
    SugenoRule("PB", "P", "B"),
)
"""Table 2, rule for rule, in the paper's order."""
BRAKE_FILL_RULES = (SugenoRule("NS", "N", "S"), SugenoRule("NS", "P", "S"))
"""The two empty cells of Table 2, filled with the NS row's ``S`` (see the module docstring)."""

ACCELERATOR_RULES = (
    SugenoRule("NS", "M", "MS"),
    SugenoRule("NS", "N", "MB"),
    SugenoRule("NS", "P", "MS"),
    SugenoRule("M", "M", "S"),
    SugenoRule("M", "N", "MS"),
    SugenoRule("M", "P", "MS"),
    SugenoRule("PS", None, "S"),
    SugenoRule("NB", "M", "MB"),
    SugenoRule("NB", "N", "B"),
    SugenoRule("NB", "P", "MB"),
)
"""Table 3, rule for rule, in the paper's order (``PS``, blank: any acceleration)."""


def acceleration_variable() -> FuzzyVariable:
    """Acceleration [m/s^2] with sets N, M, P (both controllers)."""
    return FuzzyVariable(
        "acceleration",
        "m/s^2",
        -3.0,
        3.0,
        (
            Trapezoid("N", -3.0, -3.0, -1.6, -1.0),
            Trapezoid("M", -1.6, -1.0, 0.4, 0.8),
            Trapezoid("P", 0.4, 0.8, 3.0, 3.0),
        ),
    )


def brake_speed_difference() -> FuzzyVariable:
    """Speed difference [m/s] of the brake controller: NS, M, PS, PB."""
    return FuzzyVariable(
        "speed_difference",
        "m/s",
        -1.0,
        1.0,
        (
            Trapezoid("NS", -1.0, -1.0, -0.06, 0.0),
            Trapezoid("M", -0.06, 0.0, 0.04, 0.10),
            Trapezoid("PS", 0.04, 0.10, 0.20, 0.35),
            Trapezoid("PB", 0.20, 0.35, 1.0, 1.0),
        ),
    )


def accelerator_speed_difference() -> FuzzyVariable:
    """Speed difference [m/s] of the accelerator controller: NB, NS, M, PS."""
    return FuzzyVariable(
        "speed_difference",
        "m/s",
        -1.0,
        1.0,
        (
            Trapezoid("NB", -1.0, -1.0, -0.40, -0.25),
            Trapezoid("NS", -0.40, -0.25, -0.12, -0.03),
            Trapezoid("M", -0.12, -0.03, 0.03, 0.10),
            Trapezoid("PS", 0.03, 0.10, 1.0, 1.0),
        ),
    )


class BrakeFuzzyController(SugenoController):
    """Table 2: brake pedal in [0, 70] from (speed difference [m/s], acceleration [m/s^2])."""

    def __init__(
        self,
        speed_difference: FuzzyVariable | None = None,
        acceleration: FuzzyVariable | None = None,
    ) -> None:
        super().__init__(
            name="brake",
            speed_difference=speed_difference or brake_speed_difference(),
            acceleration=acceleration or acceleration_variable(),
            outputs=dict(BRAKE_OUTPUTS),
            rules=BRAKE_RULES + BRAKE_FILL_RULES,
        )


class AcceleratorFuzzyController(SugenoController):
    """Table 3: accelerator pedal in [0, 220] from (speed difference, acceleration)."""

    def __init__(
        self,
        speed_difference: FuzzyVariable | None = None,
        acceleration: FuzzyVariable | None = None,
    ) -> None:
        super().__init__(
            name="accelerator",
            speed_difference=speed_difference or accelerator_speed_difference(),
            acceleration=acceleration or acceleration_variable(),
            outputs=dict(ACCELERATOR_OUTPUTS),
            rules=ACCELERATOR_RULES,
        )


@dataclass
class FuzzySpeedController:
    """Both pedals from the speed, the desired speed and the acceleration (signed inputs).

    Works on magnitudes along the desired direction of travel, so reverse driving needs no
    special case; the gear is the caller's business. A speed against the desired direction
    (the car still rolling the other way) counts as a desired speed of zero: brake first.

    Arbitration (never both pedals): the brake has priority once its output exceeds the
    brake's free play ``brake_threshold`` (30 units on the simulated car, below which a brake
    pedal does nothing); then the accelerator is released. Otherwise the brake is released
    and the accelerator gets its own controller's output. Near the target both outputs are
    small, so the hand-over is smooth: at the switch the brake is just biting and the
    accelerator sits inside its dead travel, the car creeping.
    """

    brake: BrakeFuzzyController = field(default_factory=BrakeFuzzyController)
    accelerator: AcceleratorFuzzyController = field(default_factory=AcceleratorFuzzyController)
    brake_threshold: float = 30.0
    """Brake output [pedal units] above which the brake is pressed and the accelerator released."""

    def __post_init__(self) -> None:
        check_range("FuzzySpeedController.brake_threshold", self.brake_threshold, 0.0, BRAKE_MAX)

    def step(self, speed: float, desired_speed: float, acceleration: float) -> tuple[float, float]:
        """Return ``(accelerator in [0, 220], brake in [0, 70])``.

        Parameters
        ----------
        speed : float
            Signed measured speed [m/s] (positive forward).
        desired_speed : float
            Signed desired speed [m/s]; its sign is the desired direction.
        acceleration : float
            Signed measured acceleration [m/s^2] (time derivative of ``speed``).
        """
        speed = check_range("speed", speed)
        desired_speed = check_range("desired_speed", desired_speed)
        acceleration = check_range("acceleration", acceleration)
        if desired_speed != 0.0:
            direction = math.copysign(1.0, desired_speed)
        elif speed != 0.0:
            direction = math.copysign(1.0, speed)
        else:
            direction = 1.0
        along = speed * direction
        if along >= 0.0:
            difference = along - abs(desired_speed)
            accel_along = acceleration * direction
        else:
            # Rolling the wrong way: the target is to stop, and "speeding up" means |v| grows.
            difference = -along
            accel_along = -acceleration * direction
        brake = self.brake(difference, accel_along)
        if brake > self.brake_threshold:
            return 0.0, min(brake, BRAKE_MAX)
        return min(self.accelerator(difference, accel_along), ACCEL_MAX), 0.0
