"""A pair whose handovers keep failing is asked about anyway, and that is logged once per
pair however often a resumed session comes back to the same prompt."""

from __future__ import annotations

from pathlib import Path

from opto_cli import storage
from opto_cli.answers import FileAnswers
from opto_cli.protocol import Protocol
from opto_cli.session import run_session
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import EVENTS_TABLE


def test_gave_up_is_written_once_across_resumes(protocol: Protocol, data_dir: Path) -> None:
    answers = data_dir.parent / "a.txt"
    answers.write_text("p\n")
    always_fails_tuning = FakeRobot(lambda params, seed: params.v_max == 0.1)
    run = lambda skip: FileAnswers(answers, skip)
    outcome = run_session(protocol, data_dir, "P01", run, seed=1, robot_factory=always_fails_tuning)
    assert outcome.status == "paused"
    for n in range(3):  # back at the same prompt three more times, pausing each time
        answers.write_text("p\n" * (n + 2))
        again = run_session(
            protocol, data_dir, "P01", run, resume=True, robot_factory=always_fails_tuning
        )
        assert again.status == "paused"
    events = storage.read_rows(outcome.info.path, EVENTS_TABLE)
    assert [e["event"] for e in events].count("gave_up") == 1
    assert [e["event"] for e in events].count("failed") == 3  # three attempts, then asked
