"""The pair question of the tuning: which of the two handovers the participant preferred (or
none); `u` undoes the parameter's last standing choice, `r` shows the pair again, `p` pauses."""

from __future__ import annotations

from decimal import Decimal
from typing import Any

from opto_cli.decimals import fmt
from opto_cli.session import storage
from opto_cli.session.answers import NO_PREFERENCE, Answer
from opto_cli.session.choice import show_last_choice
from opto_cli.session.display import shown, shown_all
from opto_cli.session.endings import repeat_or_pause
from opto_cli.session.failures import note_gave_up
from opto_cli.session.plan import AskGroup, AskPair, standing_rows
from opto_cli.session.question import Question
from opto_cli.vocab import CHOICES


def choice_row(
    parameter: str,
    comparison: int,
    action: str,
    option_1: Decimal,
    option_2: Decimal,
    choice: int,
    shown: int,
    answer: Answer,
) -> dict[str, Any]:
    """choices.csv's row for a choice made (`choose`) or taken back (`undo`)."""
    return {
        "parameter": parameter,
        "comparison": comparison,
        "action": action,
        "option_1": fmt(option_1),
        "option_2": fmt(option_2),
        "choice": choice,
        "chosen": "" if choice == 0 else fmt(option_1 if choice == 1 else option_2),
        "shown": shown,
        "response_time": answer.response_time,
        "answered_at": storage.now(),
    }


class PairQuestion(Question):
    """Asks an `AskPair` step and records the answer."""

    def __call__(self, step: AskPair | AskGroup) -> str | None:
        """None to go on; the cause of a pause."""
        note_gave_up(self.log, self.display, "tuning", step.parameter, step.comparison, None)
        self.display.ask_pair(step, self.protocol, self.pace.progress())
        answer = self.answers.pair(step)
        if answer.text in ("0", "1", "2"):
            choice = int(answer.text)
            if isinstance(step, AskGroup):
                self._choose_group(step, choice, answer)
            else:
                self._choose(step, choice, answer)
            return None
        if answer.text == "u":
            if isinstance(step, AskGroup):
                self._undo_group(step, answer)
            else:
                self._undo(step, answer)
            return None
        return repeat_or_pause(
            self.log,
            self.display,
            answer,
            phase="tuning",
            parameter=step.parameter,
            comparison=step.comparison,
        )

    def _choose(self, step: AskPair, choice: int, answer: Answer) -> None:
        """A parameter's choice: its choices.csv row, and the choice shown."""
        self.log.write(
            CHOICES,
            choice_row(
                step.parameter,
                step.comparison,
                "choose",
                step.option_1,
                step.option_2,
                choice,
                step.shown,
                answer,
            ),
        )
        if choice == 0:
            self.display.choice(NO_PREFERENCE)
        else:
            chosen = step.option_1 if choice == 1 else step.option_2
            self.display.choice(f"{choice} ({shown(step.parameter, chosen, self.protocol)})")

    def _choose_group(self, step: AskGroup, choice: int, answer: Answer) -> None:
        """A group's choice: a choices.csv row per parameter of the group, written together."""
        rows = [
            choice_row(
                name,
                step.comparison,
                "choose",
                step.option_1[name],
                step.option_2[name],
                choice,
                step.shown,
                answer,
            )
            for name in step.option_1
        ]
        self.log.write_together(CHOICES, rows)
        if choice == 0:
            self.display.choice(NO_PREFERENCE)
        else:
            chosen = step.option_1 if choice == 1 else step.option_2
            self.display.choice(f"{choice} ({shown_all(chosen, self.protocol)})")

    def _undo_group(self, step: AskGroup, answer: Answer) -> None:
        names = list(step.option_1)
        standing = {name: standing_rows(self.log.block.choices, name) for name in names}
        last = standing[names[-1]]
        if not last:
            self.log.ignored(answer, "nothing to undo", phase="tuning", parameter=step.group)
            self.display.note("Nothing to undo for this group: the earlier parameters are settled.")
            return
        target = last[-1]
        self.log.event(
            "undo",
            phase="tuning",
            parameter=step.group,
            comparison=target.comparison,
            detail=f"choice {target.choice} on comparison {target.comparison} taken back",
        )
        rows = [
            choice_row(
                name,
                row.comparison,
                "undo",
                row.option_1,
                row.option_2,
                row.choice,
                row.shown,
                answer,
            )
            for name in names
            for row in (standing[name][-1],)
        ]
        self.log.write_together(CHOICES, rows)
        self.display.note(
            f"Undid choice {target.choice} on comparison {target.comparison}: "
            "that pair is asked again."
        )
        self.display.choice("none for this group")
        remaining = last[:-1]
        if remaining:
            chosen = remaining[-1]
            self.display.choice(
                NO_PREFERENCE
                if chosen.choice == 0
                else f"{chosen.choice} (comparison {chosen.comparison})"
            )

    def _undo(self, step: AskPair, answer: Answer) -> None:
        name = step.parameter
        standing = standing_rows(self.log.block.choices, name)
        if not standing:
            self.log.ignored(answer, "nothing to undo", phase="tuning", parameter=name)
            self.display.note(
                "Nothing to undo for this parameter: the earlier parameters are settled."
            )
            return
        target = standing[-1]
        # events.csv first: the plan reads which pair a later `r` was for from the undos there,
        # and an undo event whose choices row a crash lost undoes nothing it could miscount
        self.log.event(
            "undo",
            phase="tuning",
            parameter=name,
            comparison=target.comparison,
            detail=f"choice {target.choice} on comparison {target.comparison} taken back",
        )
        self.log.write(
            CHOICES,
            choice_row(
                name,
                target.comparison,
                "undo",
                target.option_1,
                target.option_2,
                target.choice,
                target.shown,
                answer,
            ),
        )
        self.display.note(
            f"Undid choice {target.choice} on comparison {target.comparison}: "
            "that pair is asked again."
        )
        self.display.choice("none for this parameter")  # unless an earlier one stands:
        show_last_choice(self.protocol, self.log, self.display, name)
