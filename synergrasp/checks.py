"""Checks of settings values, run by each ``*Settings.__post_init__``: one typed error naming the field.

A settings class lists what each field must be; string choices are ``Literal[...]`` annotations,
checked here once (not wherever the value is used)::

    def __post_init__(self):
        check_fields(self, SynthesisError, at_least={"iterations": 1}, fractions=("final_ratio",))
"""

from __future__ import annotations

import math
import numbers
import sys
import typing
from dataclasses import fields
from functools import cache

from synergrasp.errors import SynergraspError


@cache
def _choices(cls: type) -> dict[str, tuple]:
    """The ``Literal`` fields of a settings class: {name: allowed values} (``None`` allowed when optional)."""
    out = {}
    for f in fields(cls):
        # in the module of the class that declares the field (a subclass may live elsewhere); only the
        # Literal annotations are evaluated (others may name types imported for checkers only)
        owner = next(c for c in cls.__mro__ if f.name in vars(c).get("__annotations__", {}))
        module = sys.modules[owner.__module__].__dict__
        hint = eval(f.type, module) if isinstance(f.type, str) and "Literal" in f.type else f.type
        args = (hint,) if typing.get_origin(hint) is typing.Literal else typing.get_args(hint)
        allowed = tuple(v for a in args if typing.get_origin(a) is typing.Literal for v in typing.get_args(a))
        if allowed:
            out[f.name] = allowed + ((None,) if type(None) in args else ())
    return out


def _number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _all(value, test) -> bool:
    """``test`` holds for a number (not NaN), or for every number of a tuple or list (a vector setting)."""
    values = value if isinstance(value, (tuple, list)) else (value,)
    real = [isinstance(v, numbers.Real) and not isinstance(v, bool) and not math.isnan(v) for v in values]
    return len(values) > 0 and all(real) and all(test(v) for v in values)


def check_fields(settings, error: type[SynergraspError] = SynergraspError, *, positive=(), non_negative=(), fractions=(),
                 intervals=(), at_least: dict | None = None) -> None:
    """Raise ``error`` naming the first field of ``settings`` that is out of its range.

    positive: numbers > 0; non_negative: numbers ≥ 0 (infinity allowed: a limit switched off);
    fractions: numbers in [0, 1] (each element, for a tuple); intervals: pairs (lo, hi) of finite numbers with lo ≤ hi;
    at_least: {name: smallest allowed value}. A ``None`` value passes every check (an optional field left unset). ``Literal`` fields
    must hold one of their values.
    """
    name = type(settings).__name__

    def fail(field: str, value, must: str):
        raise error(f"{name}.{field} must be {must}, got {value!r}")

    for field, allowed in _choices(type(settings)).items():
        value = getattr(settings, field)
        if value not in allowed:
            fail(field, value, "one of " + ", ".join(map(str, allowed)))
    for field in positive:
        value = getattr(settings, field)
        if value is not None and not _all(value, lambda v: v > 0):
            fail(field, value, "a number > 0")
    for field in non_negative:
        value = getattr(settings, field)
        if value is not None and not _all(value, lambda v: v >= 0):
            fail(field, value, "a number ≥ 0")
    for field in fractions:
        value = getattr(settings, field)
        if value is not None and not _all(value, lambda v: 0 <= v <= 1):
            fail(field, value, "a number in [0, 1]")
    for field in intervals:
        value = getattr(settings, field)
        if value is not None and not (len(value) == 2 and all(map(_number, value)) and value[0] <= value[1]):
            fail(field, value, "a pair (low, high) of finite numbers, low ≤ high")
    for field, low in (at_least or {}).items():
        value = getattr(settings, field)
        if value is not None and not (_number(value) and value >= low):
            fail(field, value, f"a number ≥ {low}")
