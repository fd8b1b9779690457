"""The protocol reader's field checks: every error names the file, the key and what was expected.

`ProtocolError` and `Fields` live apart from `opto_cli.protocol` so that the readers of the
protocol's parts (`_parameters`) share them without importing the package.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from decimal import Decimal
from pathlib import Path
from typing import Any

from opto_cli.decimals import parse
from opto_cli.errors import OptoError

MAX_DIGITS = 12
"""Significant digits and decimals a protocol value may have: well inside Decimal's 28, so
every sum and midpoint the OA forms is exact, and no value prints as a million digits."""


class ProtocolError(OptoError):
    """A protocol file that cannot be used, with the file, the key and what was expected."""

    def __init__(self, path: Path, key: str | None, expected: str) -> None:
        where = f"{path}: {key}" if key else str(path)
        super().__init__(
            f"{where}: {expected}",
            hint="Fix the file and check it with `opto protocol validate FILE`.",
        )
        self.path = path
        self.key = key


NAME_PATTERN = re.compile(r"[a-z][a-z0-9_]{0,31}")
"""A parameter's or an object's name in a protocol (a column name, or a column's value)."""


class Fields:
    """Validation with the file's path at hand, so every error can name it and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, key: str | None, expected: str) -> ProtocolError:
        return ProtocolError(self.path, key, expected)

    def name(self, section: str, name: str, why: str) -> None:
        """A `[section.NAME]` table's name, which lands in the session's tables (`why`):
        `NAME_PATTERN`, or the error naming the key."""
        if not NAME_PATTERN.fullmatch(name):
            raise self.error(
                f"{section}.{name}",
                "expected a name of at most 32 lowercase letters, digits and _, "
                f"beginning with a letter ({why})",
            )

    def table(self, data: Mapping[str, Any], key: str, where: str = "") -> Mapping[str, Any]:
        full = f"{where}{key}"
        if key not in data:
            raise self.error(full, "missing table")
        value = data[key]
        if not isinstance(value, dict):
            raise self.error(full, f"expected a table, got {kind_of(value)}")
        return value

    def get(self, data: Mapping[str, Any], key: str, where: str, kind: type, what: str) -> Any:
        full = f"{where}{key}"
        if key not in data:
            raise self.error(full, f"missing key (expected {what})")
        value = data[key]
        if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
            raise self.error(full, f"expected {what}, got {kind_of(value)} {value!r}")
        if not isinstance(value, kind):
            raise self.error(full, f"expected {what}, got {kind_of(value)} {value!r}")
        return value

    def decimal(self, data: Mapping[str, Any], key: str, where: str) -> Decimal:
        full = f"{where}{key}"
        if key not in data:
            raise self.error(full, 'missing key (expected a decimal string such as "0.1")')
        value = data[key]
        if isinstance(value, float):
            raise self.error(
                full,
                f'expected a decimal string such as "{value}", got the float {value!r} '
                "(write it in quotes so the value is exact)",
            )
        try:
            number = parse(value)
        except ValueError as exc:
            raise self.error(full, str(exc)) from None
        digits, exponent = len(number.as_tuple().digits), number.as_tuple().exponent
        assert isinstance(exponent, int)  # parse() admits finite values only
        if digits > MAX_DIGITS or exponent < -MAX_DIGITS or number.adjusted() >= MAX_DIGITS:
            raise self.error(
                full,
                f"expected at most {MAX_DIGITS} significant digits and {MAX_DIGITS} decimals, "
                f"got {value!r} (the OA's arithmetic is exact only within them)",
            )
        return number

    def unknown(self, data: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
        for key in data:
            if key not in allowed:
                raise self.error(
                    f"{where}{key}", f"unknown key; expected one of: {', '.join(allowed)}"
                )


def is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def kind_of(value: Any) -> str:
    return {
        str: "a string",
        bool: "a boolean",
        int: "an integer",
        float: "a float",
        list: "a list",
        dict: "a table",
    }.get(type(value), type(value).__name__)
