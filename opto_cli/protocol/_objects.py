"""The protocol's `[objects.NAME]` tables and its `[blocks]`: what is handed over, and in what
order the session's blocks use the objects (issue 29.3).

A block is the whole protocol (practice, tuning, practice, evaluation) with one object in the
gripper; a protocol with `[blocks] objects = ["light", "heavy"]` tunes every parameter once per
object. `order = "counterbalanced"` rotates the list by the participant's number (the digits that
end the id: P01 takes it as written, P02 one place on, …), so that with two objects half the
participants start with each. A protocol without `[objects]` has one block and no object.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any, Literal

from opto_cli.decimals import fmt
from opto_cli.protocol._fields import Fields, is_number, kind_of
from opto_cli.protocol._parameters import Parameter
from opto_cli.robot.types import Payload

MASS = (Decimal("0"), Decimal("4"))
"""An object's mass in kg: above 0, at most the Sawyer's rated payload (4 kg)."""
SIZE = (Decimal("0.01"), Decimal("0.3"))
"""Each of an object's box dimensions in m: what the gripper and the scene's table hold."""

PLACED = "what the experimenter places in the gripper"

BlockOrder = Literal["fixed", "counterbalanced"]
PARTICIPANT_NUMBER = re.compile(r"([0-9]+)$")
"""The number that ends a participant id (P07 -> 7): it counterbalances the object order."""


@dataclass(frozen=True)
class HandedObject:
    """One object the robot hands over: its mass and size, and what the experimenter places."""

    name: str
    mass: Decimal
    size: tuple[Decimal, Decimal, Decimal]
    description: str
    """What the experimenter places in the gripper, shown when the session moves to it."""
    ideal_shift: Mapping[str, float] = field(default_factory=dict)
    """How far the simulated participant's ideal moves with this object, by parameter (in the
    parameter's unit; absent: the same ideal as for any object)."""

    def payload(self) -> Payload:
        """The object as the robot is told of it (the simulated scene's box)."""
        x, y, z = (float(v) for v in self.size)
        return Payload(self.name, float(self.mass), (x, y, z))

    def describe(self) -> str:
        dims = " × ".join(fmt(v) for v in self.size)
        return f"{self.name}: {fmt(self.mass)} kg, {dims} m: {self.description}"


@dataclass(frozen=True)
class Blocks:
    """`[blocks]`: the object of each block, and whether their order turns per participant."""

    objects: tuple[str, ...]
    order: BlockOrder = "fixed"

    def for_participant(self, participant: str) -> tuple[str, ...]:
        """The blocks' objects in this participant's order (ValueError: a counterbalanced
        order and an id that does not end in a number)."""
        if self.order == "fixed":
            return self.objects
        found = PARTICIPANT_NUMBER.search(participant)
        if found is None:
            raise ValueError(
                f"participant {participant!r}: a counterbalanced object order needs an id "
                "that ends in the participant's number (such as P07)"
            )
        turn = (int(found.group(1)) - 1) % len(self.objects)
        return self.objects[turn:] + self.objects[:turn]


class ObjectReader(Fields):
    """`[objects]` and `[blocks]`, checked against the declared parameters."""

    def objects(self, table: Any, parameters: Mapping[str, Parameter]) -> dict[str, HandedObject]:
        if not isinstance(table, dict):
            raise self.error("objects", f"expected a table of objects, got {kind_of(table)}")
        if not table:
            raise self.error("objects", "expected at least one [objects.NAME] table")
        out = {}
        for name, row in table.items():
            where = f"objects.{name}."
            self.name("objects", name, "it is written in the session's tables")
            if not isinstance(row, dict):
                raise self.error(f"objects.{name}", f"expected a table, got {kind_of(row)}")
            self.unknown(row, ("mass", "size", "description", "ideal_shift"), where)
            mass = self.decimal(row, "mass", where)
            if not MASS[0] < mass <= MASS[1]:
                raise self.error(
                    f"{where}mass",
                    f"expected a mass in kg above {fmt(MASS[0])} and at most {fmt(MASS[1])} "
                    f"(the Sawyer's rated payload), got {fmt(mass)}",
                )
            out[name] = HandedObject(
                name=name,
                mass=mass,
                size=self.size(row, where),
                description=" ".join(
                    self.get(
                        row,
                        "description",
                        where,
                        str,
                        "what the experimenter places in the gripper",
                    ).split()
                ),
                ideal_shift=self.shift(row.get("ideal_shift", {}), where, parameters),
            )
        return out

    def size(self, row: Mapping[str, Any], where: str) -> tuple[Decimal, Decimal, Decimal]:
        expected = (
            f"a list of three decimal strings, the box's x, y and z in m, each in "
            f"[{fmt(SIZE[0])}, {fmt(SIZE[1])}]"
        )
        raw = self.get(row, "size", where, list, expected)
        if len(raw) != 3:
            raise self.error(f"{where}size", f"expected {expected}, got {len(raw)} values")
        dims = tuple(self.decimal({"size": v}, "size", where) for v in raw)
        for value in dims:
            if not SIZE[0] <= value <= SIZE[1]:
                raise self.error(f"{where}size", f"expected {expected}, got {fmt(value)}")
        return dims[0], dims[1], dims[2]

    def shift(
        self, table: Any, where: str, parameters: Mapping[str, Parameter]
    ) -> dict[str, float]:
        key = f"{where}ideal_shift"
        if not isinstance(table, dict):
            raise self.error(key, f"expected a table of parameter = number, got {kind_of(table)}")
        out = {}
        for name, value in table.items():
            if name not in parameters:
                raise self.error(
                    f"{key}.{name}",
                    f"unknown parameter {name!r}; expected one of: {', '.join(parameters)}",
                )
            if not is_number(value):
                raise self.error(
                    f"{key}.{name}",
                    f"expected a number in the parameter's unit ({parameters[name].unit}), "
                    f"got {kind_of(value)} {value!r}",
                )
            out[name] = float(value)
        return out

    def blocks(self, table: Any, objects: Mapping[str, HandedObject]) -> Blocks:
        if not isinstance(table, dict):
            raise self.error("blocks", f"expected a table, got {kind_of(table)}")
        self.unknown(table, ("objects", "order"), "blocks.")
        names = self.get(table, "objects", "blocks.", list, "a list of object names")
        declared = ", ".join(objects) or "none: declare each in an [objects.NAME] table"
        if not names:
            raise self.error("blocks.objects", "expected at least one object")
        for item in names:
            if not isinstance(item, str) or item not in objects:
                raise self.error(
                    "blocks.objects",
                    f"object {item!r} is not declared; expected names from: {declared}",
                )
        if len(set(names)) != len(names):
            twice = next(n for n in names if names.count(n) > 1)
            raise self.error(
                "blocks.objects",
                f"object {twice!r} is listed twice; expected each object's block once",
            )
        unused = [n for n in objects if n not in names]
        if unused:
            raise self.error(
                f"objects.{unused[0]}", "declared, but no block uses it (blocks.objects)"
            )
        order = table.get("order", "fixed")
        if order not in ("fixed", "counterbalanced"):
            raise self.error("blocks.order", f"expected fixed or counterbalanced, got {order!r}")
        return Blocks(tuple(names), order)
