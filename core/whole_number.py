"""Whole numbers read from text (a command-line option, a count in a mesh file), with a lower bound."""

from __future__ import annotations


def whole_number(text: str, minimum: int = 0) -> int:
    """`int(text)` when the text is a whole number of at least `minimum`; else a ValueError saying which
    of the two it is not (the caller adds where the text came from)."""
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"{text!r} is not a whole number") from None
    if value < minimum:
        raise ValueError(f"{value} is below the minimum {minimum}")
    return value
