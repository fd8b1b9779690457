"""What a question's handler (the tuning's pair, the evaluation's own handover) is built with."""

from __future__ import annotations

from opto_cli.protocol import Protocol
from opto_cli.session.answers import Answers
from opto_cli.session.display import Display
from opto_cli.session.log import SessionLog
from opto_cli.session.progress import Pace


class Question:
    """A handler that asks one kind of question: whoever answers, the screen that shows it, the
    log its answer goes to, and the pace the progress line reports."""

    def __init__(
        self,
        protocol: Protocol,
        log: SessionLog,
        display: Display,
        answers: Answers,
        pace: Pace,
    ) -> None:
        self.protocol = protocol
        self.log = log
        self.display = display
        self.answers = answers
        self.pace = pace
