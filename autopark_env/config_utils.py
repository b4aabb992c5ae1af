"""Helpers for typed, validated configuration dataclasses (no gymnasium inside)."""

from __future__ import annotations

import math
import numbers
from dataclasses import fields, is_dataclass
from typing import Any, TypeVar

T = TypeVar("T")

__all__ = [
    "dataclass_from_dict",
    "check_range",
    "check_count",
    "check_interval",
    "check_choice",
    "is_number",
    "is_integer",
    "plain_number",
    "key_names",
]


def is_number(value: Any) -> bool:
    """Whether ``value`` is a real number: Python's or numpy's ints and floats, not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_integer(value: Any) -> bool:
    """Whether ``value`` is an integer: Python's or numpy's, not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def plain_number(value: Any) -> Any:
    """A number as Python's int or float (numpy scalars converted); anything else unchanged."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    return float(value)


def key_names(keys) -> list[str]:
    """The keys of a mapping as sorted strings, so keys of mixed types can be named."""
    return sorted(repr(k) if not isinstance(k, str) else k for k in keys)


def dataclass_from_dict(cls: type[T], values: dict[str, Any] | None, where: str) -> T:
    """Build ``cls(**values)``; an unknown key raises a ``ValueError`` naming it.

    Nested dataclass fields accept a dict of their own, validated the same way.
    """
    if values is None:
        return cls()
    if isinstance(values, cls):
        return values
    if not isinstance(values, dict):
        raise ValueError(f"{where} must be a dict, got {type(values).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = key_names(k for k in values if k not in known)
    if unknown:
        raise ValueError(f"unknown {where} key(s) {unknown}; known keys: {sorted(known)}")
    defaults = cls()
    kwargs = {}
    for key, value in values.items():
        default = getattr(defaults, key)
        if is_dataclass(default) and isinstance(value, dict):
            value = dataclass_from_dict(type(default), value, f"{where}.{key}")
        kwargs[key] = value
    return cls(**kwargs)


def check_range(
    where: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """Check a finite number within [low, high] (or open ends); return it as float.

    Numbers are Python's or numpy's ints and floats; a bool is not a number here.
    """
    if not is_number(value):
        raise ValueError(f"{where} must be a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:
        raise ValueError(f"{where} must be finite, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{where} must be finite, got {value}")
    if low is not None and (value < low or (not low_inclusive and value == low)):
        op = ">=" if low_inclusive else ">"
        raise ValueError(f"{where} must be {op} {low}, got {value}")
    if high is not None and (value > high or (not high_inclusive and value == high)):
        op = "<=" if high_inclusive else "<"
        raise ValueError(f"{where} must be {op} {high}, got {value}")
    return value


def check_count(where: str, value: Any, low: int = 0) -> int:
    """Check an integer (Python's or numpy's, not a bool) of at least ``low``; return it as int."""
    if not is_integer(value) or value < low:
        raise ValueError(f"{where} must be an integer >= {low}, got {value!r}")
    return int(value)


def check_interval(
    where: str, value: Any, low: float | None = None, high: float | None = None
) -> tuple[float, float]:
    """Check a pair ``(a, b)`` with ``low <= a <= b <= high``; return it as a tuple."""
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a pair (min, max), got {value!r}") from None
    a = check_range(f"{where}[0]", a, low, high)
    b = check_range(f"{where}[1]", b, low, high)
    if a > b:
        raise ValueError(f"{where} must have min <= max, got ({a}, {b})")
    return (a, b)


def check_choice(where: str, value: Any, choices: tuple) -> Any:
    if value not in choices:
        raise ValueError(f"{where} must be one of {list(choices)}, got {value!r}")
    return value
