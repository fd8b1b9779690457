"""The protocol's `[oa.stochastic]` table: the group the stochastic reading tunes together and
when it stops (`opto_cli.algorithm.stochastic` is the tuner).

Apart from the tuner so that loading a protocol, which validates this table, does not build the
tuner's classes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

DEFAULT_GROUP = ("x", "y", "z")
DEFAULT_MAX_COMPARISONS = 12
DEFAULT_MAX_REJECTIONS = 5
DEFAULT_SCALE = 1.0


class SettingsError(ValueError):
    """A bad `[oa.stochastic]` table; `key` is relative to it."""

    def __init__(self, key: str, expected: str) -> None:
        super().__init__(f"oa.stochastic.{key}: {expected}")
        self.key = key
        self.expected = expected


@dataclass(frozen=True)
class Settings:
    """The protocol's `[oa.stochastic]` table: which parameters move together, and when to stop."""

    group: tuple[str, ...] = DEFAULT_GROUP
    max_comparisons: int = DEFAULT_MAX_COMPARISONS
    max_rejections: int = DEFAULT_MAX_REJECTIONS
    scale: float = DEFAULT_SCALE  # Cauchy scale of a move, in steps

    @property
    def label(self) -> str:
        return "+".join(self.group)


def parse_settings(
    table: Mapping[str, Any],
    parameters: Mapping[str, Any],
    default_group: tuple[str, ...] = DEFAULT_GROUP,
    members: str = "group",
) -> Settings:
    """Validate a raw `[oa.stochastic]` table against the protocol's parameter names
    (`default_group`: the group when the table names none). `members` is the key of the list
    (`[oa.groups.NAME]` names it `parameters`, and requires it)."""
    allowed = (members, "max_comparisons", "max_rejections", "scale")
    for key in table:
        if key not in allowed:
            raise SettingsError(key, f"unknown key; expected one of: {', '.join(allowed)}")
    group = table.get(members, list(default_group))
    if not isinstance(group, list) or not group:
        raise SettingsError(members, "expected a non-empty list of parameter names")
    for name in group:
        if not isinstance(name, str) or name not in parameters:
            raise SettingsError(
                members,
                f"unknown parameter {name!r}; expected names from: {', '.join(parameters)}",
            )
    if len(set(group)) != len(group):
        raise SettingsError(members, "a parameter is listed twice")
    out: dict[str, Any] = {"group": tuple(group)}
    for key in ("max_comparisons", "max_rejections"):
        value = table.get(key, getattr(Settings, key))
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise SettingsError(key, f"expected a whole number ≥ 1, got {value!r}")
        out[key] = value
    scale = table.get("scale", DEFAULT_SCALE)
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0:
        raise SettingsError("scale", f"expected a number > 0 (steps), got {scale!r}")
    out["scale"] = float(scale)
    return Settings(**out)
