"""Checks of constructor arguments that raise before any work starts.

Each names the argument, the rule and the value it got, so a bad option fails with a message
that says what is allowed.
"""

from __future__ import annotations

import math
import numbers

__all__ = ["check", "is_real", "non_negative_float", "positive_int"]


def check(value, name: str, rule: str, ok: bool):
    """``value`` if ``ok``, else a ``ValueError`` naming ``name``, the ``rule`` and the value.

    Examples:
        >>> check(0.5, "clip", "in (0, 1)", 0 < 0.5 < 1)
        0.5
        >>> check(2, "clip", "in (0, 1)", False)
        Traceback (most recent call last):
        ...
        ValueError: clip must be in (0, 1), got clip=2
    """
    if not ok:
        raise ValueError(f"{name} must be {rule}, got {name}={value!r}")
    return value


def positive_int(value, name: str) -> int:
    """``value`` if it is an ``int >= 1`` (a bool is not), else a ``ValueError`` naming it.

    Examples:
        >>> positive_int(3, "epochs")
        3
        >>> positive_int(0, "epochs")
        Traceback (most recent call last):
        ...
        ValueError: epochs must be an int >= 1, got epochs=0
    """
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
    return int(check(value, name, "an int >= 1", ok))


def is_real(value) -> bool:
    """Whether ``value`` is a real number (an ``int``, a ``float``, a NumPy scalar; not a bool).

    Examples:
        >>> is_real(0.5), is_real(2), is_real(True), is_real("0.5")
        (True, True, False, False)
    """
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def non_negative_float(value, name: str) -> float:
    """``float(value)`` if it is a finite real number ``>= 0`` (not a bool or a string), else a
    ``ValueError`` naming it.

    Examples:
        >>> non_negative_float(0, "weight")
        0.0
        >>> non_negative_float(float("nan"), "weight")
        Traceback (most recent call last):
        ...
        ValueError: weight must be a finite real number >= 0, got weight=nan
    """
    ok = is_real(value) and math.isfinite(value) and value >= 0
    return float(check(value, name, "a finite real number >= 0", ok))
