"""The undo rule of `choices.csv`, for the session, the plan and the loader alike.

Apart from `opto_cli.vocab` so that what reads only the vocabulary (loading a protocol) does not
build these classes.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class UndoProblem:
    """An undo row that cancels nothing: its position in the log and why."""

    position: int
    message: str


@dataclass(frozen=True)
class Standing:
    """Which rows of a choice log stand once every undo has cancelled its choice."""

    positions: tuple[int, ...]
    """Positions of the `choose` rows still in effect, in log order."""
    problems: tuple[UndoProblem, ...] = ()


def resolve_undo(
    keys: Sequence[Hashable], actions: Sequence[str], comparisons: Sequence[object]
) -> Standing:
    """The undo rule, for the session, the plan and the loader alike.

    choices.csv is only appended to: an `undo` row cancels the latest `choose` row of the same
    key (the parameter, and the session when logs are pooled) that is still standing, and must
    name that row's comparison. An undo with nothing to cancel, one naming another comparison,
    and an unknown action are problems, reported and otherwise ignored.
    """
    same = len(keys) == len(actions) == len(comparisons)  # else zip's strict error below
    if same and all(action == "choose" for action in actions):  # nothing undone: all stand
        return Standing(tuple(range(len(actions))))
    stacks: dict[Hashable, list[int]] = {}
    problems: list[UndoProblem] = []
    for pos, (key, action, comparison) in enumerate(zip(keys, actions, comparisons, strict=True)):
        stack = stacks.setdefault(key, [])
        if action == "choose":
            stack.append(pos)
        elif action == "undo":
            name = key[-1] if isinstance(key, tuple) else key
            if not stack:
                problems.append(UndoProblem(pos, f"undo of {name} with no choice left to undo"))
            elif comparisons[stack[-1]] != comparison:
                problems.append(
                    UndoProblem(
                        pos,
                        f"undo of {name} comparison {comparison}, but its last standing "
                        f"choice is comparison {comparisons[stack[-1]]}",
                    )
                )
            else:
                stack.pop()
        else:
            problems.append(UndoProblem(pos, f"action {action!r} is not choose or undo"))
    positions = sorted(pos for stack in stacks.values() for pos in stack)
    return Standing(tuple(positions), tuple(problems))
