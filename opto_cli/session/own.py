"""The own-value question of the evaluation: which of the two handovers was the participant's
own (tuned) value. At the keyboard the answer is confirmed before it counts (`u` takes it
back); an earlier trial's answer stands."""

from __future__ import annotations

from opto_cli.decimals import fmt
from opto_cli.session import storage
from opto_cli.session.choice import show_last_choice
from opto_cli.session.endings import repeat_or_pause
from opto_cli.session.failures import note_gave_up
from opto_cli.session.plan import AskOwn
from opto_cli.session.question import Question
from opto_cli.vocab import EVALUATION


class OwnQuestion(Question):
    """Asks an `AskOwn` step and records the answer."""

    def __call__(self, step: AskOwn) -> str | None:
        """None to go on; the cause of a pause."""
        trial = step.trial
        note_gave_up(self.log, self.display, "evaluation", trial.parameter, None, trial.number)
        self.display.ask_own(step, self.protocol, self.pace.progress())
        answer = self.answers.own(step)
        if answer.text in ("1", "2"):
            verdict = self.answers.confirm(answer.text, trial.number)
            if verdict == "undo":  # taken back before it counted: on record, never in the table
                self.log.event(
                    "undo",
                    phase="evaluation",
                    parameter=trial.parameter,
                    trial=trial.number,
                    detail=f"answer {answer.text} taken back before the next trial",
                )
                self.display.note(f"Undid the answer to trial {trial.number}: it is asked again.")
                self.display.choice("none yet")  # unless an earlier trial's answer stands:
                show_last_choice(self.protocol, self.log, self.display)
                return None
            p = self.protocol.parameters[trial.parameter]
            offset = (trial.moved_value - trial.tuned_value) / p.step
            self.log.write(
                EVALUATION,
                {
                    "trial": trial.number,
                    "parameter": trial.parameter,
                    "offset_steps": fmt(offset),
                    "tuned_value": fmt(trial.tuned_value),
                    "moved_value": fmt(trial.moved_value),
                    "tuned_slot": trial.tuned_slot,
                    "answer": int(answer.text),
                    "correct": int(answer.text) == trial.tuned_slot,
                    "response_time": answer.response_time,
                    "answered_at": storage.now(),
                },
            )
            self.display.choice(f"handover {answer.text} (trial {trial.number})")
            if verdict == "pause":
                self.log.event("pause", phase="evaluation", trial=trial.number, detail="paused")
                return "paused after an evaluation answer"
            return None
        if answer.text == "u":
            self.log.ignored(
                answer, "an earlier trial's answer stands", phase="evaluation", trial=trial.number
            )
            self.display.note(
                "Undo works until the next trial starts; the earlier trials' answers stand."
            )
            return None
        return repeat_or_pause(
            self.log,
            self.display,
            answer,
            phase="evaluation",
            parameter=trial.parameter,
            trial=trial.number,
        )
