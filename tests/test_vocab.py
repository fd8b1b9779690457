"""The vocabulary is declared once, and the data dictionary people read says the same."""

from __future__ import annotations

import re
from decimal import Decimal
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from opto_cli import vocab
from opto_cli.analysis.rules import effective_choices as loader_effective_choices
from opto_cli.robot.types import Controls
from opto_cli.rows import Choice
from opto_cli.session import undo
from opto_cli.session.plan import effective_choices as plan_effective_choices
from opto_cli.session.plan import standing_rows

ROOT = Path(__file__).resolve().parent.parent
DICTIONARY = (ROOT / "data" / "README.md").read_text(encoding="utf-8")


def _documented(table: str) -> dict[str, str]:
    """`column -> type` as data/README.md's section on `table` lists them."""
    section = re.search(rf"^## {re.escape(table)} —.*?(?=^## |\Z)", DICTIONARY, re.M | re.S)
    assert section, f"data/README.md has no section for {table}"
    out: dict[str, str] = {}
    for line in section.group(0).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3 or not cells[0].startswith("`"):
            continue
        for name in re.findall(r"`([a-z_0-9]+)`", cells[0]):
            out[name] = cells[1]
    return out


def test_the_data_dictionary_lists_every_column_of_every_table_with_its_type() -> None:
    for table, columns in vocab.SCHEMAS.items():
        documented = _documented(table)
        assert list(documented) == list(columns), table
        for name, kind in columns.items():
            if documented[name]:  # "as in choices.csv" rows leave the type to that table
                assert documented[name] == kind, f"{table} {name}"


def test_the_handover_parameters_are_the_robot_parameters_in_order() -> None:
    """The paper's five come first among the simulated Sawyer's controls, in wire order (robot
    protocols 1 and 2 send exactly them); the controls added since follow."""
    from opto_cli.robot import controls

    assert vocab.PARAMETERS == controls.PAPER
    assert tuple(Controls())[: len(vocab.PARAMETERS)] == vocab.PARAMETERS
    assert tuple(Controls())[len(vocab.PARAMETERS) :] == ("release_delay", "retract_speed")


def test_ids_match_whole_strings_only() -> None:
    assert vocab.PARTICIPANT_ID.fullmatch("P07")
    for bad in ("P07\n", "../x", "", "-P", "P 7", "P/7", "a" * 65):
        assert not vocab.PARTICIPANT_ID.fullmatch(bad), bad
    assert vocab.SESSION_ID.fullmatch("S12")
    for bad in ("S0", "S01", "S1\n", "s1", "S"):
        assert not vocab.SESSION_ID.fullmatch(bad), bad


@st.composite
def choice_logs(draw: st.DrawFn) -> list[dict[str, str]]:
    """A choices.csv as the session writes it: undo only cancels a standing choice."""
    rows: list[dict[str, str]] = []
    standing: dict[str, list[dict[str, str]]] = {}
    for _ in range(draw(st.integers(0, 40))):
        parameter = draw(st.sampled_from(("v_max", "x", "y")))
        stack = standing.setdefault(parameter, [])
        if stack and draw(st.booleans()):
            rows.append({**stack.pop(), "action": "undo"})
        else:
            choice = draw(st.sampled_from(("1", "2")))
            row = {
                "parameter": parameter,
                "comparison": str(len(stack) + 1),
                "action": "choose",
                "choice": choice,
            }
            stack.append(row)
            rows.append(row)
    return rows


def _choice(row: dict[str, str]) -> Choice:
    """The choices.csv record of a drawn row (the columns the undo rule reads; the rest fixed)."""
    one = Decimal("0.1")
    return Choice(
        row["parameter"],
        int(row["comparison"]),
        row["action"],
        one,
        one,
        int(row["choice"]),
        one,
        1,
        None,
        "2026-01-01T00:00:00+00:00",
    )


@given(choice_logs())
def test_the_session_plan_and_loader_agree_on_which_choices_stand(
    log: list[dict[str, str]],
) -> None:
    import pandas as pd

    frame = pd.DataFrame(log, columns=["parameter", "comparison", "action", "choice"])
    by_loader = loader_effective_choices(frame)
    records = [_choice(row) for row in log]
    for parameter in ("v_max", "x", "y"):
        plan = plan_effective_choices(records, parameter)
        session = [r.choice for r in standing_rows(records, parameter)]
        loader = [int(c) for c in by_loader.loc[by_loader["parameter"] == parameter, "choice"]]
        reference = [
            int(log_row["choice"])
            for log_row, keep in zip(log, _standing_mask(log), strict=True)
            if keep and log_row["parameter"] == parameter
        ]
        assert plan == session == loader == reference


def _standing_mask(log: list[dict[str, str]]) -> list[bool]:
    keep = [False] * len(log)
    stacks: dict[str, list[int]] = {}
    for i, row in enumerate(log):
        stack = stacks.setdefault(row["parameter"], [])
        if row["action"] == "choose":
            stack.append(i)
            keep[i] = True
        else:
            keep[stack.pop()] = False
    return keep


def test_an_undo_with_nothing_to_cancel_is_a_problem_not_a_crash() -> None:
    standing = undo.resolve_undo(["x", "x"], ["undo", "choose"], ["1", "1"])
    assert standing.positions == (1,)
    assert [p.position for p in standing.problems] == [0]
    assert "nothing" in standing.problems[0].message or "no choice" in standing.problems[0].message
