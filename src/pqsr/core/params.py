"""Hyper-parameter constraints declared once per class, as scikit-learn's
``_parameter_constraints`` are, and one check built on them.

A class lists, for each parameter, the values it accepts: a :class:`Interval` of numbers, an
:class:`Options` set, a type (:class:`InstanceOf`) or a :class:`Grid` of numbers; several mean
any of them. :func:`validate_params` refuses the first parameter that fits none, with a message
that says what was expected and what came (``"alpha must be 'auto' or a number in [0, 1]; got
2"``). Booleans are never numbers here: ``True`` is not 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, TypeGuard

from ..errors import ParameterError


def is_number(value: object) -> TypeGuard[int | float]:
    """A number as a file or caller may give one: an int or float, not a boolean (JSON's
    ``true`` is no count)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class Interval:
    """Numbers from ``low`` to ``high``; ``whole`` for integers only; ``closed`` says which
    ends belong (``"both"``, ``"left"``, ``"right"``, ``"neither"``).

    Examples
    --------
    >>> Interval(0, 1, closed="left").accepts(1.0), Interval(1, 20, whole=True).describe()
    (False, 'a whole number in [1, 20]')
    """

    low: float
    high: float
    whole: bool = False
    closed: Literal["both", "left", "right", "neither"] = "both"

    def accepts(self, value: object) -> bool:
        if self.whole and type(value) is not int:
            return False
        if not (is_number(value) and math.isfinite(value)):
            return False
        number = float(value)
        above = number >= self.low if self.closed in ("both", "left") else number > self.low
        below = number <= self.high if self.closed in ("both", "right") else number < self.high
        return above and below

    def describe(self) -> str:
        if math.isinf(self.low) and math.isinf(self.high):
            return "a whole number" if self.whole else "a number"
        left = "[" if self.closed in ("both", "left") else "("
        right = "]" if self.closed in ("both", "right") else ")"
        kind = "a whole number" if self.whole else "a number"
        return f"{kind} in {left}{self.low:g}, {self.high:g}{right}"


@dataclass(frozen=True)
class Options:
    """One of the given values."""

    values: tuple[object, ...]

    def accepts(self, value: object) -> bool:
        return any(value == v and type(value) is type(v) for v in self.values)

    def describe(self) -> str:
        return "one of " + ", ".join(repr(v) for v in self.values)


@dataclass(frozen=True)
class InstanceOf:
    """An instance of a type (or None, when ``optional``)."""

    kind: type
    optional: bool = False

    def accepts(self, value: object) -> bool:
        return isinstance(value, self.kind) or (self.optional and value is None)

    def describe(self) -> str:
        return f"a {self.kind.__name__}" + (" or None" if self.optional else "")


@dataclass(frozen=True)
class Grid:
    """A non-empty sequence of numbers, each in ``within``."""

    within: Interval

    def accepts(self, value: object) -> bool:
        return (
            isinstance(value, Sequence)
            and not isinstance(value, str)
            and len(value) > 0
            and all(self.within.accepts(v) for v in value)
        )

    def describe(self) -> str:
        low, high = self.within.low, self.within.high
        return f"a non-empty list of numbers in [{low:g}, {high:g}]"


Constraint = Interval | Options | InstanceOf | Grid


def validate_params(
    params: Mapping[str, Any], constraints: Mapping[str, Sequence[Constraint]]
) -> None:
    """Refuse the first parameter of ``params`` that fits none of its constraints.

    Raises
    ------
    ParameterError
        ``"<name> must be <what it accepts>; got <value>"`` (a ``ValueError``).

    Examples
    --------
    >>> validate_params({"alpha": 2}, {"alpha": [Options(("auto",)), Interval(0, 1)]})
    Traceback (most recent call last):
    ...
    pqsr.errors.ParameterError: alpha must be 'auto' or a number in [0, 1]; got 2
    """
    for name, accepted in constraints.items():
        if name not in params:
            continue
        value = params[name]
        if not any(c.accepts(value) for c in accepted):
            wanted = " or ".join(
                repr(c.values[0]) if isinstance(c, Options) and len(c.values) == 1 else c.describe()
                for c in accepted
            )
            raise ParameterError(name, f"must be {wanted}; got {value!r}")
