"""A value read from TOML or JSON, checked against a dataclass field's type and converted: the one
coercer of the parameters, the training env's config and the train config.

A field's type is the truth, not its default: `X | None` takes an X (TOML has no null),
`tuple[X, Y]` a list of exactly two, `tuple[X, ...]` a non-empty list of any length. A bad value is
one ParamsError line that names the entry, says what it must be and shows what it got.
"""

from __future__ import annotations

import functools
import math
import typing
from dataclasses import fields
from typing import Any

from controller.params.rules import ParamsError


@functools.cache
def field_hints(cls: type) -> dict[str, Any]:
    """A dataclass's field types, resolved (its module uses `from __future__ import annotations`)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in fields(cls)}


def coerce(hint: Any, value: Any, name: str, what: str = "parameter") -> Any:
    """`value` as the type `hint`; ParamsError "{what} '{name}' must be ..., got ..." otherwise.

    Numbers: bool is not one, NaN and infinities are refused, an int field takes 3.0 but not 3.5,
    a float field takes an int as a float."""
    args = typing.get_args(hint)
    if type(None) in args:  # X | None
        hint = next(a for a in args if a is not type(None))
        args = typing.get_args(hint)
    where = f"{what} '{name}'"
    if hint is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{where} must be true or false, got {value!r}")
        return value
    if hint in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamsError(f"{where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ParamsError(f"{where} must be finite, got {value!r}")
        if hint is int:
            if int(value) != value:
                raise ParamsError(f"{where} must be an integer, got {value!r}")
            return int(value)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ParamsError(f"{where} must be a string, got {value!r}")
        return value
    if typing.get_origin(hint) is tuple:
        if len(args) == 2 and args[1] is Ellipsis:  # variable length: network widths, observation groups
            if not isinstance(value, (list, tuple)) or not value:
                raise ParamsError(f"{where} must be a non-empty list, got {value!r}")
            items = (args[0],) * len(value)
        else:
            kind = "numbers" if all(a in (int, float) for a in args) else "values"
            if not isinstance(value, (list, tuple)) or len(value) != len(args):
                raise ParamsError(f"{where} must be a list of {len(args)} {kind}, got {value!r}")
            items = args
        return tuple(coerce(a, v, f"{name}[{i}]", what) for i, (a, v) in enumerate(zip(items, value)))
    raise ParamsError(f"{where} cannot be set")
