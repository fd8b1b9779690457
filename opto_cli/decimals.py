"""Exact decimal values: parsed from the protocol's strings, printed as plain decimals.

The OA compares |o1 - o2| with the step; 0.1 and 0.025 are not exact in binary floating point,
so every parameter value is a `Decimal` built from the protocol's text and never a float.
"""

from __future__ import annotations

from decimal import Decimal, InvalidOperation

__all__ = ["Decimal", "fmt", "parse"]


def parse(text: str | int) -> Decimal:
    """A finite Decimal from a decimal string or an int; ValueError otherwise (floats refused)."""
    if isinstance(text, bool) or not isinstance(text, str | int):
        raise ValueError(f'expected a decimal string such as "0.1", got {text!r}')
    try:
        value = Decimal(text.strip()) if isinstance(text, str) else Decimal(text)
    except InvalidOperation:
        raise ValueError(f'expected a decimal number such as "0.1", got {text!r}') from None
    if not value.is_finite():
        raise ValueError(f"expected a finite number, got {text!r}")
    return value


def fmt(value: Decimal) -> str:
    """Plain decimal text: `0.45`, `18`, `-0.125`, `0` (never exponents, trailing zeros or -0)."""
    text = format(value, "f")
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    if text in ("-0", ""):
        text = "0"
    return text
