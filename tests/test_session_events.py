"""What events.csv says happened: a pair whose handovers keep failing is asked about anyway,
logged once per pair however often a resumed session returns to the prompt; a pause by a
signal names the signal."""

from __future__ import annotations

from pathlib import Path

from opto_cli.protocol import Protocol
from opto_cli.session import run_session, storage
from opto_cli.session.answers import FileAnswers
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import EVENTS_TABLE


def test_gave_up_is_written_once_across_resumes(protocol: Protocol, data_dir: Path) -> None:
    answers = data_dir.parent / "a.txt"
    answers.write_text("p\n")
    always_fails_tuning = FakeRobot(lambda params, seed: params["v_max"] == 0.1)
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


def test_a_pause_by_signal_names_the_signal(protocol: Protocol, data_dir: Path) -> None:
    import os
    import signal

    from opto_cli.session.answers import Answer, Answers

    class Terminated(Answers):
        """An answer source during which another process sends SIGTERM (or SIGHUP)."""

        source = "keyboard"

        def __init__(self, sig: signal.Signals) -> None:
            self.sig = sig

        def pair(self, question: object) -> Answer:
            os.kill(os.getpid(), self.sig)
            return Answer("1", None)

        own = pair

    for pid, sig in (("P01", signal.SIGTERM), ("P02", signal.SIGHUP)):
        outcome = run_session(
            protocol,
            data_dir,
            pid,
            lambda skip, sig=sig: Terminated(sig),
            seed=1,
            robot_factory=FakeRobot(),
        )
        assert outcome.status == "paused"
        assert f"{sig.name} from another process" in outcome.message
        assert "Ctrl-C" not in outcome.message
        pauses = [
            e for e in storage.read_rows(outcome.info.path, EVENTS_TABLE) if e["event"] == "pause"
        ]
        assert sig.name in pauses[-1]["detail"]
