"""`opto evaluate` evaluates only a live, completed tuning, and names where it came from."""

from __future__ import annotations

from pathlib import Path

import pytest

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.session import run_session, storage
from opto_cli.session.answers import FileAnswers, SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import TUNED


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
