"""Command lines from dataclasses: one option per field, its help the field's docstring.

``evaluate.py`` and ``train.py`` each keep their arguments in a dataclass with a docstring
per field (CleanRL's style); :func:`dataclass_parser` turns one into an ``argparse``
parser and :func:`parse_dataclass` parses a command line back into it, so a value the
dataclass rejects (its ``__post_init__`` raises ``ValueError``) is an argparse error
(exit 2).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

__all__ = ["dataclass_parser", "field_docs", "parse_dataclass", "parse_overrides"]

T = TypeVar("T")


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass and its dataclass bases (the string literal
    after each field)."""
    docs: dict[str, str] = {}
    for klass in reversed([k for k in cls.__mro__ if dataclasses.is_dataclass(k)]):
        docs.update(_own_field_docs(klass))
    return docs


def _own_field_docs(cls: type) -> dict[str, str]:
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def dataclass_parser(
    cls: type,
    prog: str | None = None,
    description: str | None = None,
    choices: Mapping[str, Sequence[Any]] | None = None,
    flags: Mapping[str, str] | None = None,
) -> argparse.ArgumentParser:
    """An ``argparse`` parser with one ``--field-name`` option per field of ``cls``.

    ``bool`` fields get ``--x / --no-x``; ``list[str]`` fields are repeatable options;
    ``dict`` fields are repeatable ``KEY=VALUE`` options (``--config a=1 --config b=2``,
    values Python literals: :func:`parse_overrides`); other ``list`` fields take several
    values; ``X | None`` fields parse as ``X``. An option not given leaves the field's
    default. ``flags`` renames the option of a field (``{"hyperparams": "config"}``).
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        flag = "--" + (flags or {}).get(f.name, f.name).replace("_", "-")
        hint = hints[f.name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        shown = " ".join(map(str, default)) if isinstance(default, list) else default
        kwargs: dict[str, Any] = {
            "help": f"{docs.get(f.name, '')} (default: {shown if shown != [] else 'none'})",
            "default": None,
            "dest": f.name,
        }
        args = typing.get_args(hint)
        if typing.get_origin(hint) is dict:
            kwargs.update(action="append", metavar="KEY=VALUE", type=_key_value)
            kwargs["help"] = f"{docs.get(f.name, '')} (repeatable)"
        elif hint is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(hint) is list and args[0] is str:
            kwargs.update(action="append")
        elif typing.get_origin(hint) is list:
            kwargs.update(nargs="*", type=args[0])
        else:
            if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
                hint = next(a for a in args if a is not type(None))
            kwargs["type"] = hint
        if choices and f.name in choices:
            kwargs["choices"] = list(choices[f.name])
        parser.add_argument(flag, **kwargs)
    return parser


def parse_dataclass(parser: argparse.ArgumentParser, cls: type[T], argv: Sequence[str]) -> T:
    """Parse ``argv`` with a :func:`dataclass_parser` parser into ``cls`` (bad values: exit 2)."""
    values = {k: v for k, v in vars(parser.parse_args(list(argv))).items() if v is not None}
    hints = typing.get_type_hints(cls)
    for name, value in values.items():
        if typing.get_origin(hints[name]) is dict:
            values[name] = dict(value)  # the (key, value) pairs of KEY=VALUE options
    try:
        return cls(**values)
    except ValueError as exc:
        parser.error(str(exc))


def _key_value(item: str) -> tuple[str, Any]:
    """One ``KEY=VALUE`` option as a pair (a malformed one is a usage error)."""
    try:
        return next(iter(parse_overrides([item]).items()))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Parse ``["key=value", ...]``; values are Python literals, else kept as strings.

    >>> parse_overrides(["learning_rate=3e-4", "policy_kwargs={'net_arch': [64, 64]}"])
    {'learning_rate': 0.0003, 'policy_kwargs': {'net_arch': [64, 64]}}
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"expected KEY=VALUE, got {item!r}")
        try:
            value = ast.literal_eval(raw.strip())
        except (ValueError, SyntaxError):
            value = raw.strip()
        out[key] = value
    return out
