"""The protocol's `[parameters.NAME]` tables and `[oa] order`: each parameter, its range and the
robot control it sets (`robot.controls.CONTROLS`), one parameter per control."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from decimal import Decimal
from typing import Any

from opto_cli.algorithm import stochastic_settings
from opto_cli.decimals import fmt
from opto_cli.protocol._fields import NAME_PATTERN, Fields, kind_of
from opto_cli.robot import ranges
from opto_cli.robot.controls import CONTROLS
from opto_cli.vocab import RESERVED_COLUMNS

PARAMETER_NAME = NAME_PATTERN
"""A study parameter's name (a column of handovers.csv): a lowercase identifier, matched whole."""

MAX_STEPS_IN_RANGE = 1000


@dataclass(frozen=True)
class Parameter:
    """One tunable parameter (a row of the paper's Table I), and the robot control it sets."""

    name: str
    label: str
    say: str
    unit: str
    minimum: Decimal
    step: Decimal
    maximum: Decimal
    practice: Decimal
    control: str = ""
    """The robot control (`robot.controls.CONTROLS`) it sets; "" is the parameter's own name."""

    def __post_init__(self) -> None:
        if not self.control:
            object.__setattr__(self, "control", self.name)

    @property
    def midpoint(self) -> Decimal:
        return (self.minimum + self.maximum) / 2

    def grid(self) -> tuple[Decimal, ...]:
        """min, min + step, ... up to max (max itself included even when off the step grid)."""
        values = []
        v = self.minimum
        while v <= self.maximum:
            values.append(v)
            v += self.step
        if values[-1] != self.maximum:
            values.append(self.maximum)
        return tuple(values)

    def describe(self) -> str:
        return f"{fmt(self.minimum)}–{fmt(self.maximum)} {self.unit}, step {fmt(self.step)}"


class ParameterReader(Fields):
    """`[parameters]` and `[oa] order`, checked against the robot's controls."""

    @staticmethod
    def default_group(parameters: Mapping[str, Parameter]) -> tuple[str, ...]:
        """The stochastic reading's group when `[oa.stochastic]` names none: the parameters
        that set the position's controls (x, y, z), or every parameter when none does."""
        group = tuple(
            p.name
            for control in stochastic_settings.DEFAULT_GROUP
            for p in parameters.values()
            if p.control == control
        )
        return group or tuple(parameters)

    def parameters(self, table: Mapping[str, Any]) -> dict[str, Parameter]:
        if not table:
            raise self.error("parameters", "expected at least one [parameters.NAME] table")
        out: dict[str, Parameter] = {}
        taken: dict[str, str] = {}
        for name, row in table.items():
            where = f"parameters.{name}."
            self.name("parameters", name, "it names a column of handovers.csv")
            if name in RESERVED_COLUMNS:
                raise self.error(
                    f"parameters.{name}",
                    f"{name!r} is already a column of the session's tables; name the "
                    "parameter otherwise (and set control = ... if it is that control's)",
                )
            if not isinstance(row, dict):
                raise self.error(f"parameters.{name}", f"expected a table, got {kind_of(row)}")
            self.unknown(
                row, ("label", "say", "unit", "min", "step", "max", "practice", "control"), where
            )
            control = (
                self.get(row, "control", where, str, "a control name") if "control" in row else name
            )
            if control not in CONTROLS:
                raise self.error(
                    f"{where}control" if "control" in row else f"parameters.{name}",
                    f"unknown robot control {control!r}; expected one of: {', '.join(CONTROLS)}"
                    + ("" if "control" in row else ' (a parameter of another name: control = "…")'),
                )
            if control in taken:
                raise self.error(
                    f"{where}control" if "control" in row else f"parameters.{name}",
                    f"control {control!r} is already set by parameters.{taken[control]}; "
                    "expected one parameter per control",
                )
            taken[control] = name
            lo, step, hi = (self.decimal(row, k, where) for k in ("min", "step", "max"))
            if not lo < hi:
                raise self.error(
                    f"{where}min", f"expected min < max, got min {fmt(lo)} and max {fmt(hi)}"
                )
            if step <= 0:
                raise self.error(f"{where}step", f"expected a positive step, got {fmt(step)}")
            if step * 2 > hi - lo:
                raise self.error(
                    f"{where}step",
                    f"expected a step of at most half the range ({fmt((hi - lo) / 2)}), "
                    f"got {fmt(step)}: the OA would only ever show min and max",
                )
            if (hi - lo) / step > MAX_STEPS_IN_RANGE:
                raise self.error(
                    f"{where}step",
                    f"expected at most {MAX_STEPS_IN_RANGE} steps in the range, got "
                    f"{fmt((hi - lo) / step)} (step {fmt(step)})",
                )
            for key, bound in (("min", lo), ("max", hi)):
                try:
                    ranges.check_value(name, float(bound), CONTROLS[control].limits)
                except ranges.LimitError as exc:
                    raise self.error(f"{where}{key}", exc.expected) from None
            practice = self.decimal(row, "practice", where)
            if not lo <= practice <= hi:
                raise self.error(
                    f"{where}practice",
                    f"expected a value in [{fmt(lo)}, {fmt(hi)}], got {fmt(practice)}",
                )
            out[name] = Parameter(
                name=name,
                label=self.get(row, "label", where, str, "a short label"),
                say=self.get(row, "say", where, str, "the words read aloud to the participant"),
                unit=self.get(row, "unit", where, str, 'a unit such as "m"'),
                minimum=lo,
                step=step,
                maximum=hi,
                practice=practice,
                control=control,
            )
        return out

    def order(
        self, table: Mapping[str, Any], parameters: Mapping[str, Parameter]
    ) -> tuple[str, ...]:
        order = self.get(table, "order", "oa.", list, "a list of parameter names")
        if not order:
            raise self.error("oa.order", "expected at least one parameter to tune")
        seen: set[str] = set()
        for item in order:
            if not isinstance(item, str) or item not in parameters:
                raise self.error(
                    "oa.order",
                    f"unknown parameter {item!r}; expected names from: {', '.join(parameters)}",
                )
            if item in seen:
                raise self.error("oa.order", f"parameter {item!r} is listed twice")
            seen.add(item)
        return tuple(order)

    def groups(
        self, table: Any, parameters: Mapping[str, Parameter], order: tuple[str, ...]
    ) -> dict[str, stochastic_settings.Settings]:
        """`[oa.groups.NAME]`: parameters tuned together by the stochastic reading, at their
        place in `oa.order` (where they stand next to each other), each in one group at most."""
        if not isinstance(table, dict):
            raise self.error("oa.groups", f"expected a table of groups, got {kind_of(table)}")
        out: dict[str, stochastic_settings.Settings] = {}
        owner: dict[str, str] = {}
        for name, row in table.items():
            key = f"oa.groups.{name}"
            self.name("oa.groups", name, "it names the group in handovers.csv and events.csv")
            if name in parameters or name in RESERVED_COLUMNS:
                raise self.error(
                    key,
                    f"{name!r} is already a parameter or a column; expected a name of its own",
                )
            if not isinstance(row, dict):
                raise self.error(key, f"expected a table, got {kind_of(row)}")
            if "parameters" not in row:
                raise self.error(f"{key}.parameters", "missing (expected a list of parameters)")
            try:
                settings = stochastic_settings.parse_settings(row, parameters, members="parameters")
            except stochastic_settings.SettingsError as exc:
                raise self.error(f"{key}.{exc.key}", exc.expected) from None
            members = settings.group
            where = f"{key}.parameters"
            if len(members) < 2:
                raise self.error(where, "expected at least two parameters (tuned together)")
            for member in members:
                if member in owner:
                    raise self.error(
                        where,
                        f"{member!r} is already in oa.groups.{owner[member]}; expected "
                        "each parameter in one group at most",
                    )
                if member not in order:
                    raise self.error(
                        where, f"{member!r} is not in oa.order; expected tuned parameters"
                    )
                owner[member] = name
            places = sorted(order.index(m) for m in members)
            if places[-1] - places[0] != len(members) - 1:
                raise self.error(
                    where,
                    f"expected parameters next to each other in oa.order ({', '.join(order)}), "
                    f"got {', '.join(members)}",
                )
            out[name] = settings
        return out
