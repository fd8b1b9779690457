"""How a run ends: complete, or paused (everything saved, the command that continues it
said); and `r` and `p` at a prompt, which show the pair again or pause."""

from __future__ import annotations

from typing import Any

from opto_cli.protocol import Protocol
from opto_cli.session.answers import Answer
from opto_cli.session.display import Display
from opto_cli.session.log import SessionLog
from opto_cli.session.outcome import Outcome
from opto_cli.session.plan import Design, tuned_values
from opto_cli.session.progress import Pace
from opto_cli.session.start import resume_hint

RESUME_FLAGS = {"file": "--choices FILE", "simulated": "--simulated --seed N"}
"""What a resumed run must be given again, by answer source."""


def repeat_or_pause(log: SessionLog, display: Display, answer: Answer, **where: Any) -> str | None:
    """`r` logs a repeat (the plan then shows the pair again): None; `p` logs a pause and
    returns its cause.

    A pause nobody typed (Ctrl-C, end of input) is logged with its cause and no answer, so
    a resumed scripted run does not count it as a line of its file.
    """
    event = "repeat" if answer.text == "r" else "pause"
    text = answer.text if answer.typed else ""
    log.event(event, answer=text, detail=answer.cause or "", **where)
    if event == "repeat":
        display.note("Showing the pair again.")
        return None
    return answer.cause or "paused at the prompt"


class Endings:
    """The session's last rows and its status in session.json, for each way a run ends."""

    def __init__(
        self,
        protocol: Protocol,
        design: Design,
        log: SessionLog,
        pace: Pace,
        source: str,
        robot_spec: str,
    ) -> None:
        self.protocol = protocol
        self.design = design
        self.log = log
        self.pace = pace
        self.source = source
        self.robot_spec = robot_spec
        """What `--robot` names the robot with, when a resume must name it again."""

    def finish(self) -> Outcome:
        self.log.guard.hold()
        self.log.event("complete")
        self.log.writer.update(
            status="complete", phase="done", elapsed=round(self.pace.elapsed(), 1)
        )
        # with objects, each block has its own: the summary shows tuned.csv's, per object
        values = (
            {}
            if self.design.objects
            else tuned_values(self.protocol, self.log.records, self.design)
        )
        return Outcome(self.log.info(), "complete", False, values)

    def pause(self, why: str) -> Outcome:
        problem = self.pause_quietly(why)
        robot = f"--robot {self.robot_spec}" if self.robot_spec else ""
        hint = resume_hint(self.log.writer.path.parent, self.design.kind, self.protocol, robot)
        if self.source in RESUME_FLAGS:
            hint += f" (with the same {RESUME_FLAGS[self.source]})"
        if problem:
            return Outcome(
                self.log.info(),
                str(self.log.meta.get("status", "running")),
                False,
                message=f"Session stopped ({why}), but its pause could not be recorded: "
                f"{problem}. Every row written before it is on disk. To continue: {hint}",
            )
        return Outcome(
            self.log.info(),
            "paused",
            False,
            message=f"Session paused ({why}). Everything is saved. To continue: {hint}",
        )

    def pause_quietly(self, why: str) -> str:
        """Record the pause (a `pause` event, status paused); what went wrong, or ''.

        Signals are held from here on (`StopSignals.hold`): a second Ctrl-C or SIGTERM cannot
        cut the pause short."""
        self.log.guard.hold()
        try:
            events = self.log.records.events
            if not events or events[-1].event != "pause":
                self.log.event("pause", detail=why)
            self.log.writer.update(status="paused", elapsed=round(self.pace.elapsed(), 1))
        except Exception as exc:  # the original problem is what the user must see
            return str(exc) or type(exc).__name__
        return ""
