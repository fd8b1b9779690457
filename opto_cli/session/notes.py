"""The experimenter's notes (`n` at a prompt): timestamped events, not answers."""

from __future__ import annotations

from opto_cli.limits import TEXT_CHARS, cut
from opto_cli.session.display import Display
from opto_cli.session.log import SessionLog


class Notes:
    """Where the keyboard's notes go (`Answers.take_notes`): events.csv, in the phase and at
    the parameter, comparison or trial the session is at (`SessionLog.at`)."""

    def __init__(self, log: SessionLog, display: Display) -> None:
        self.log = log
        self.display = display

    def __call__(self, text: str) -> None:
        """A timestamped note from the experimenter: at most `limits.TEXT_CHARS` characters are
        kept, and the screen says so."""
        text = " ".join(text.split())
        if len(text) > TEXT_CHARS:
            self.display.note(
                f"The note has {len(text):,} characters: it is cut to {TEXT_CHARS:,}."
            )
            text = cut(text)
        parameter, comparison, trial = self.log.at
        self.log.event(
            "note",
            phase=self.log.meta.get("phase") or "",
            parameter=parameter,
            comparison="" if comparison is None else comparison,
            trial="" if trial is None else trial,
            detail=text,
        )
