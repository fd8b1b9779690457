"""Exact decimal values: parsed from the protocol's strings, printed as plain decimals.

The OA compares |o1 - o2| with the step; 0.1 and 0.025 are not exact in binary floating point,
so every parameter value is a `Decimal` built from the protocol's text and never a float.
"""

from __future__ import annotations

import re
from decimal import Decimal, InvalidOperation

__all__ = ["WHOLE_DIGITS", "Decimal", "fmt", "parse", "parse_whole"]

_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_WHOLE = re.compile(r"-?[0-9]+")
WHOLE_DIGITS = 9
"""The most digits a typed or imported whole number (a score, an age) may have."""


def parse(text: str | int) -> Decimal:
    """A finite Decimal from a decimal string or an int; ValueError otherwise (floats refused)."""
    if isinstance(text, bool) or not isinstance(text, str | int):
        raise ValueError(f'expected a decimal string such as "0.1", got {text!r}')
    # Decimal() itself also reads "0_5", "٥" and "５" as 5: only ASCII digits are a number here
    if isinstance(text, str) and not _DECIMAL.fullmatch(text.strip()):
        raise ValueError(f'expected a decimal number such as "0.1", got {text!r}')
    try:
        value = Decimal(text.strip()) if isinstance(text, str) else Decimal(text)
    except InvalidOperation:
        raise ValueError(f'expected a decimal number such as "0.1", got {text!r}') from None
    if not value.is_finite():
        raise ValueError(f"expected a finite number, got {text!r}")
    return value


def parse_whole(text: str) -> int:
    """A whole number typed or imported: ASCII digits with an optional minus, at most
    `WHOLE_DIGITS` of them; ValueError otherwise.

    `int()` reads "0_5", "+5", "٥" (Arabic-Indic) and "５" (fullwidth) as 5: a score or an
    age written so is refused instead of recorded as something nobody typed.
    """
    stripped = text.strip()
    if not _WHOLE.fullmatch(stripped):
        raise ValueError(f"{stripped!r} is not a whole number written with the digits 0-9")
    if len(stripped.lstrip("-")) > WHOLE_DIGITS:
        raise ValueError(f"{stripped[:20]!r}… has more than {WHOLE_DIGITS} digits")
    return int(stripped)


def fmt(value: Decimal) -> str:
    """Plain decimal text: `0.45`, `18`, `-0.125`, `0` (never exponents, trailing zeros or -0)."""
    text = format(value, "f")
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    if text in ("-0", ""):
        text = "0"
    return text
