"""A session's answers replay (`session.replay`): every row of a session opto ran passes, and
any one answer row changed by hand is named by its table and row."""

from __future__ import annotations

import dataclasses
from decimal import Decimal

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opto_cli.protocol import Protocol, load_protocol
from opto_cli.session import replay, run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.session.log import read_records
from opto_cli.session.plan import Design, Records
from opto_cli.session.storage import SessionWriter
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import CHOICES, EVALUATION, META, TUNED

SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[Records, Design]]:
    """Three whole simulated sessions (the fake robot: the answers are what matter here)."""
    protocol = load_protocol()
    data = tmp_path_factory.mktemp("replay")
    found = {}
    for seed in SEEDS:
        who = participant.draw(protocol, seed)
        pid = f"R{seed}"
        outcome = run_session(
            protocol,
            data,
            pid,
            lambda skip, who=who: SimulatedAnswers(who),
            seed=seed,
            robot_factory=FakeRobot(),
        )
        assert outcome.status == "complete"
        writer = SessionWriter.reopen(data / pid / "S1")
        found[seed] = (read_records(writer), Design(seed=seed))
        writer.close()
        assert (data / pid / "S1" / META).is_file()
    return found


def test_every_session_opto_ran_replays(sessions: dict[int, tuple[Records, Design]]) -> None:
    protocol = load_protocol()
    for records, design in sessions.values():
        assert records.choices and records.tuned and records.evaluation
        assert replay.check(protocol, records, design) is None


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.sampled_from(SEEDS), data=st.data())
def test_one_answer_changed_is_named_by_its_table_and_row(
    sessions: dict[int, tuple[Records, Design]], seed: int, data: st.DataObject
) -> None:
    protocol: Protocol = load_protocol()
    records, design = sessions[seed]
    table = data.draw(st.sampled_from((CHOICES, TUNED, EVALUATION)))
    rows = {CHOICES: records.choices, TUNED: records.tuned, EVALUATION: records.evaluation}[table]
    index = data.draw(st.integers(0, len(rows) - 1))
    row = rows[index]
    if table == CHOICES:
        field = data.draw(st.sampled_from(("option_1", "option_2", "comparison", "deleted")))
    elif table == TUNED:
        field = data.draw(st.sampled_from(("value", "comparisons")))
    else:
        field = data.draw(st.sampled_from(("tuned_value", "moved_value", "tuned_slot")))
    changed = list(rows)
    if field == "deleted":
        del changed[index]
    else:
        value = getattr(row, field)
        if field == "tuned_slot":
            other = 3 - value
        else:
            other = value + (Decimal("0.05") if isinstance(value, Decimal) else 1)
        changed[index] = row._replace(**{field: other})
    edited = dataclasses.replace(records, **{_field_of(table): tuple(changed)})
    found = replay.check(protocol, edited, design)
    assert found is not None, (table, index, field)
    if field == "deleted":  # the next choice of its parameter, or (its last) its tuned value
        assert found.table in (CHOICES, TUNED), found
    else:
        assert (found.table, found.row) == (table, index + 1), found


def _field_of(table: str) -> str:
    return {CHOICES: "choices", TUNED: "tuned", EVALUATION: "evaluation"}[table]
