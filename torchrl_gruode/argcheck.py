"""Checks of constructor arguments that raise before any work starts.

Each names the argument, the rule and the value it got, so a bad option fails with a message
that says what is allowed.
"""

from __future__ import annotations

__all__ = ["check", "positive_int"]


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
