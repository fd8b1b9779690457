"""`opto evaluate` evaluates only a live, completed tuning, names where it came from, and on a
later day than the tuning says so above the evaluation text (or reads the protocol's own)."""

from __future__ import annotations

import csv
import dataclasses
from datetime import date, datetime, timedelta
from pathlib import Path

import pytest

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.session import run_session, storage
from opto_cli.session.answers import FileAnswers, SimulatedAnswers
from opto_cli.session.scripts import session_scripts
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import TUNED
from tests.conftest import PROTOCOL
from tests.session.conftest import Screen


def abort(path: Path) -> None:
    """What --new-session does to the session it replaces."""
    writer = storage.SessionWriter.reopen(path)
    writer.update(status="aborted")
    writer.close()


def test_an_aborted_tuning_is_never_evaluated(protocol: Protocol, data_dir: Path) -> None:
    person = participant.draw(protocol, 4)
    sim = lambda s: SimulatedAnswers(person)
    first = run_session(protocol, data_dir, "P01", sim, seed=4, robot_factory=FakeRobot())
    second = run_session(
        protocol, data_dir, "P01", sim, seed=5, robot_factory=FakeRobot(), new_session=True
    )
    assert (first.status, second.status) == ("complete", "complete")
    abort(second.info.path)  # S2's tuning is complete, but the session was abandoned
    assert len(storage.read_rows(second.info.path, TUNED)) == len(protocol.order)

    evaluation = run_session(
        protocol, data_dir, "P01", sim, seed=7, kind="evaluation", robot_factory=FakeRobot()
    )
    assert evaluation.info.meta["source_session"] == "S1"  # not the aborted S2


def test_without_a_completed_tuning_evaluate_says_how_to_get_one(
    protocol: Protocol, data_dir: Path
) -> None:
    answers = data_dir.parent / "a.txt"
    answers.write_text("p\n")
    run = lambda s: FileAnswers(answers, s)
    paused = run_session(protocol, data_dir, "P01", run, seed=1, robot_factory=FakeRobot())
    abort(paused.info.path)
    with pytest.raises(OptoError, match="no session with a completed tuning") as refused:
        run_session(
            protocol, data_dir, "P01", run, seed=2, kind="evaluation", robot_factory=FakeRobot()
        )
    assert "--participant P01" in (refused.value.hint or "")


def days_back(session: Path, days: int) -> None:
    """The session's answers as if given `days` days before (its choices.csv's answered_at)."""
    path = session / "choices.csv"
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        at = datetime.fromisoformat(row["answered_at"]) - timedelta(days=days)
        row["answered_at"] = at.isoformat(timespec="milliseconds")
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


TODAY_TEXT = "the handover you chose today"


@pytest.mark.parametrize(("days", "note"), [(0, None), (1, "yesterday"), (4, "4 days ago")])
def test_a_follow_up_evaluation_names_the_day_of_the_tuning(
    protocol: Protocol, data_dir: Path, days: int, note: str | None
) -> None:
    """The paper's evaluation text says "the handover you chose today" (its protocol keeps its
    sha256): an evaluation on a later day than the tuning shows a note above it."""
    assert TODAY_TEXT in " ".join(protocol.scripts["evaluation"].split())
    person = participant.draw(protocol, 4)
    sim = lambda s: SimulatedAnswers(person)
    first = run_session(protocol, data_dir, "P01", sim, seed=4, robot_factory=FakeRobot())
    days_back(first.info.path, days)
    screen = Screen()
    run_session(
        protocol,
        data_dir,
        "P01",
        sim,
        seed=7,
        kind="evaluation",
        robot_factory=FakeRobot(),
        display=screen,
    )
    assert [t for t, _ in screen.gates] == ["Evaluation"]
    assert screen.gates[0][1] == protocol.scripts["evaluation"]  # as written
    follow_ups = [n for n in screen.notes if n.startswith("Follow-up")]
    if note is None:
        assert follow_ups == []
        return
    tuned_on = (datetime.now().astimezone() - timedelta(days=days)).date().isoformat()
    assert follow_ups == [
        f"Follow-up: the handover was tuned on {tuned_on}, {note}. The text was written for that "
        'day: say "that day" where it says "today".'
    ]


def test_a_protocol_s_follow_up_text_is_read_on_a_later_day(tmp_path: Path) -> None:
    """`[script] evaluation_followup`: read instead of `evaluation` on a later day; the note
    has no word about "today" for a text that does not say it."""
    text = PROTOCOL.read_text().replace(
        "[robot]\n",
        'evaluation_followup = """You tuned a handover with us last time."""\n\n[robot]\n',
        1,
    )
    path = tmp_path / "followup.toml"
    path.write_text(text)
    protocol = load_protocol(path)
    later = date(2026, 12, 24)
    scripts = session_scripts(protocol, date(2026, 12, 20), later)
    assert scripts.texts["evaluation"] == "You tuned a handover with us last time."
    assert scripts.notes == {}
    same_day = session_scripts(protocol, later, later)
    assert same_day.texts["evaluation"] == protocol.scripts["evaluation"]
    assert "evaluation_followup" not in same_day.texts and same_day.notes == {}
    plain = dataclasses.replace(protocol, scripts={"evaluation": "Which one is yours?"})
    assert session_scripts(plain, date(2026, 12, 20), later).notes == {
        "evaluation": "Follow-up: the handover was tuned on 2026-12-20, 4 days ago."
    }
    assert session_scripts(plain, None, later).notes == {}
    path.write_text(text.replace("evaluation_followup =", "evaluation_later ="))
    with pytest.raises(OptoError, match=r"script\.evaluation_later"):
        load_protocol(path)
