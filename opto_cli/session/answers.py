"""Who answers the session's questions: the experimenter's keyboard, a file, or a simulation.

Every source speaks the prompt's own syntax: `1`/`2` (a choice, or which handover was the
participant's own), `0` (no preference between the pair: tuning only, the evaluation asks which
handover was one's own and takes 1 or 2), `r` (show the pair again), `u` (undo the last choice),
`p` (pause), `?` (help, keyboard only). The session runner logs every answer, so a scripted run
resumed with the same file skips exactly the answers already in the session.
"""

from __future__ import annotations

import random
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from opto_cli.errors import OptoError
from opto_cli.limits import SCRIPT_BYTES, UnreadableError, read_input
from opto_cli.session.plan import AskGroup, AskOwn, AskPair
from opto_cli.simulation.participant import SimulatedParticipant

VALID = ("1", "2", "0", "r", "u", "p")
PAIR_PROMPT = "Which did the participant prefer? [1/2, 0: no preference]"
OWN_PROMPT = "Which handover was the participant's own? [1/2]"
NO_PREFERENCE = "0 (no preference)"
"""How a `0` at a tuning prompt is shown back (the last choice)."""
OWN_IS_1_OR_2 = (
    "The evaluation asks which handover was the participant's own: 1 or 2 (no 0: "
    "if they cannot tell, they guess)."
)
HELP = "\n".join(
    [
        "  1 or 2  the participant's answer",
        "  0       no preference: the two felt the same (tuning; recorded as 0, the",
        "          previous winner stays; the evaluation takes 1 or 2 only)",
        "  r       show the pair again",
        "  u       undo the last choice",
        "  p       pause (everything is saved; continue later with --resume)",
        "  n       add a note to the session (timestamped; not an answer)",
        "  ?       this help",
    ]
)


@dataclass(frozen=True)
class Answer:
    text: str  # one of VALID
    response_time: float | None  # seconds from the question to the answer, when measured
    cause: str | None = None
    """Why a pause came without anyone typing `p` (Ctrl-C, end of input): such a pause is not
    an answer, so it is not counted among the answers a resumed scripted run skips."""

    @property
    def typed(self) -> bool:
        return self.cause is None


GATE_PROMPT = "Press Enter when done (n: note, p: pause)"


class Answers(ABC):
    """A source of answers for the session's questions: the seam every source (the keyboard, a
    file, a simulated participant, a test's script) derives from.

    `pair` and `own` answer the questions; the rest has the defaults of a source that only
    answers them: it does not wait at a gate, keeps every evaluation answer, takes no notes."""

    source: str
    """How session.json names the source: keyboard, file, simulated."""

    @abstractmethod
    def pair(self, question: AskPair | AskGroup) -> Answer: ...

    @abstractmethod
    def own(self, question: AskOwn) -> Answer: ...

    def gate(self, prompt: str = GATE_PROMPT) -> Answer | None:
        """Wait until the experimenter is ready (the keyboard only: a scripted run or a
        simulated participant does not wait, and uses no line of a file): None, or a pause."""
        return None

    def confirm(self, answer: str, trial: int) -> str:
        """After an evaluation answer: `ok` (it counts), `undo` (taken back) or `pause` (it
        counts and the session pauses)."""
        return "ok"

    def take_notes(self, on_note: Callable[[str], None]) -> None:
        """Where a note the experimenter types at a prompt goes (the keyboard takes notes)."""
        del on_note  # no one types at this source's prompts


def normalise(text: str) -> str | None:
    """The answer a typed line means, or None when it means nothing (`Yes`, `3`, escapes)."""
    cleaned = text.strip().lower()
    return cleaned if cleaned in (*VALID, "?") else None


class KeyboardAnswers(Answers):
    """The experimenter at the prompt. Anything but a valid answer gets a hint and the prompt again.

    Ctrl-C pauses the session; Ctrl-D on a terminal gets the hint; end of input on a pipe
    (nobody can type) pauses the session too, so a run never spins on a closed stdin.
    """

    source = "keyboard"

    def __init__(
        self,
        ask: Callable[[str], str] = input,
        say: Callable[[str], None] = print,
        interactive: bool | None = None,
    ) -> None:
        self._ask = ask
        self._say = say
        self._interactive = sys.stdin.isatty() if interactive is None else interactive
        self.on_note: Callable[[str], None] | None = None
        """Where a note typed at any prompt (`n`) goes (`take_notes`: the session's)."""

    def take_notes(self, on_note: Callable[[str], None]) -> None:
        self.on_note = on_note

    def gate(self, prompt: str = GATE_PROMPT) -> Answer | None:
        """Wait for Enter after a read-aloud text; `p`, Ctrl-C or end of input pause."""
        while True:
            try:
                line = self._ask(f"{prompt} ")
            except KeyboardInterrupt:
                self._say("")
                return Answer("p", None, cause="Ctrl-C at the prompt")
            except EOFError:
                self._say("(end of input: pausing the session)")
                return Answer("p", None, cause="end of input")
            cleaned = line.strip().lower()
            if cleaned == "":
                return None
            if cleaned == "p":
                return Answer("p", None, cause="paused before the phase")
            if cleaned == "n":
                self._take_note()
                continue
            self._say("Press Enter to go on (n: note, p: pause).")

    def confirm(self, answer: str, trial: int) -> str:
        """After an evaluation answer: Enter keeps it (`ok`), `u` takes it back (`undo`), `p`
        or Ctrl-C keep it and pause (`pause`). The answer is recorded only once kept."""
        while True:
            try:
                line = self._ask(
                    f"Handover {answer} for trial {trial}. Enter: next trial, u: undo, p: pause "
                )
            except KeyboardInterrupt:
                self._say("")
                return "pause"
            except EOFError:
                return "ok"
            cleaned = line.strip().lower()
            if cleaned == "":
                return "ok"
            if cleaned == "u":
                return "undo"
            if cleaned == "p":
                return "pause"
            if cleaned == "n":
                self._take_note()
                continue
            self._say("Press Enter for the next trial, u to undo the answer, p to pause.")

    def _take_note(self) -> None:
        try:  # Ctrl-C here pauses the session, as at every prompt
            text = self._ask("Note: ").strip()
        except EOFError:
            self._say("")
            text = ""
        if not text:
            self._say("No note added.")
            return
        if self.on_note is not None:
            self.on_note(text)
        self._say("Note saved.")

    def pair(self, question: AskPair | AskGroup) -> Answer:
        return self._read(PAIR_PROMPT)

    def own(self, question: AskOwn) -> Answer:
        while True:
            answer = self._read(OWN_PROMPT)
            if answer.text != "0":
                return answer
            self._say(OWN_IS_1_OR_2)

    def _read(self, prompt: str) -> Answer:
        started = time.monotonic()
        while True:
            try:
                line = self._ask(f"{prompt} ")
            except KeyboardInterrupt:
                self._say("")
                return Answer("p", None, cause="Ctrl-C at the prompt")
            except EOFError:
                if not self._interactive:
                    self._say("(end of input: pausing the session)")
                    return Answer("p", None, cause="end of input")
                self._say("")
                self._say("Type 1 or 2, 0 for no preference (or ? for help); to pause, type p.")
                continue
            if line.strip().lower() == "n":
                self._take_note()
                continue
            answer = normalise(line)
            if answer == "?":
                self._say(HELP)
                continue
            if answer is None:
                shown = line.encode("unicode_escape").decode("ascii")[:20]
                self._say(
                    f"'{shown}' is not an answer: type 1 or 2, 0 for no preference "
                    "(r, u, p, n, ? for help)."
                )
                continue
            return Answer(answer, round(time.monotonic() - started, 3))


class FileAnswers(Answers):
    """Answers read one per line from a file, for scripted runs (blank lines and # comments skip).

    `skip` answers are passed over first: those already recorded in a resumed session.
    """

    source = "file"

    def __init__(self, path: Path, skip: int = 0) -> None:
        try:
            data = read_input(path, SCRIPT_BYTES)
        except UnreadableError as exc:
            raise OptoError(
                f"--choices {path}: {exc.reason}",
                hint="Check the path; the file holds one answer per line (1, 2, 0, r, u, p).",
            ) from None
        try:
            text = data.decode("utf-8-sig")  # a BOM (spreadsheet exports) is fine
        except UnicodeDecodeError as exc:
            bad_line = data[: exc.start].count(b"\n") + 1
            raise OptoError(
                f"--choices {path}, line {bad_line}: not UTF-8 text",
                hint=(
                    "Save the file as UTF-8 (plain text): one answer per line (1, 2, 0, r, u, p)."
                ),
            ) from None
        self.path = path
        self._answers: list[tuple[int, str]] = []
        for number, raw in enumerate(text.splitlines(), start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            answer = normalise(line)
            if answer is None or answer == "?":
                raise OptoError(
                    f"--choices {path}, line {number}: {raw.strip()!r} is not an answer",
                    hint=(
                        "Each line holds one of 1, 2, 0 (no preference), r, u, p (as typed at "
                        "the prompt)."
                    ),
                )
            self._answers.append((number, answer))
        if skip > len(self._answers):
            raise OptoError(
                f"--choices {path}: the session already holds {skip} answers but the file has "
                f"only {len(self._answers)}",
                hint="Pass the file this session was run with, or add the missing answers.",
            )
        self._next = skip

    def pair(self, question: AskPair | AskGroup) -> Answer:
        return self._take(f"the choice on {question.parameter} comparison {question.comparison}")

    def own(self, question: AskOwn) -> Answer:
        what = f"the answer to evaluation trial {question.trial.number}"
        if self._peek() == "0":
            number = self._answers[self._next][0]
            raise OptoError(
                f"--choices {self.path}, line {number}: 0 (no preference) answers {what}, "
                "which takes 1 or 2",
                hint=f"The session is paused. {OWN_IS_1_OR_2} Put 1 or 2 on that line and run "
                "again with --resume.",
            )
        return self._take(what)

    def _peek(self) -> str | None:
        return self._answers[self._next][1] if self._next < len(self._answers) else None

    def _take(self, what: str) -> Answer:
        if self._next >= len(self._answers):
            raise OptoError(
                f"--choices {self.path} ran out after {len(self._answers)} answers; the session "
                f"needs {what} next",
                hint="The session is paused: add answers to the file and run again with --resume.",
            )
        _, answer = self._answers[self._next]
        self._next += 1
        return Answer(answer, None)


class SimulatedAnswers(Answers):
    """A simulated participant answering through the experimenter (pilots, CI).

    Its answers and response times depend only on its seed and on which question it is.
    """

    source = "simulated"

    def __init__(self, person: SimulatedParticipant) -> None:
        self.person = person

    def pair(self, question: AskPair | AskGroup) -> Answer:
        key = _in_block(question.object, f"tuning/{question.parameter}/{question.comparison}")
        person = self.person.holding(question.object)
        if isinstance(question, AskGroup):
            choice = person.choose_many(question.option_1, question.option_2, key)
        else:
            choice = person.choose(question.parameter, question.option_1, question.option_2, key)
        return Answer(str(choice), self._response_time(key))

    def own(self, question: AskOwn) -> Answer:
        trial = question.trial
        key = _in_block(question.object, f"evaluation/{trial.number}")
        answer = self.person.holding(question.object).identify(
            trial.parameter, trial.tuned_value, trial.moved_value, trial.tuned_slot, key
        )
        return Answer(str(answer), self._response_time(key))

    def _response_time(self, key: str) -> float:
        rng = random.Random(f"{self.person.seed}/response/{key}")
        return round(rng.lognormvariate(1.0, 0.4), 3)


def _in_block(name: str, key: str) -> str:
    """A question's key within its object's block (the key itself without objects)."""
    return f"{name}/{key}" if name else key
