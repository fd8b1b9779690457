"""What the experimenter sees during a session: the rich console behind `display.Display`.

Every line is a `Text` built by `styled` (common.py): labels, units, read-aloud texts, robot
messages and typed notes are shown as they are, whatever console this display is given.
"""

from __future__ import annotations

from collections.abc import Mapping
from decimal import Decimal

from rich.console import Console
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from opto_cli.commands.common import as_text, cells, styled
from opto_cli.decimals import fmt
from opto_cli.protocol import Protocol
from opto_cli.robot.types import HandoverResult
from opto_cli.rows import Tuned
from opto_cli.session.display import Progress, SessionStart, shown, shown_all, side_words
from opto_cli.session.plan import AskGroup, AskOwn, AskPair, RunHandover

PHASE_TITLES = {
    "practice_before": "Practice before tuning",
    "tuning": "Tuning",
    "practice_after": "Practice at the tuned values",
    "evaluation": "Evaluation",
    "done": "Done",
}


class RichDisplay:
    """The experimenter's console: phase, parameter in lay words, which handover, progress."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self._parameter: str | None = None
        self._last_choice = "none yet"
        self._protocol: Protocol | None = None
        self._moving = 0  # the width of the "Robot moving" line the outcome goes on
        self._manual = False  # the experimenter sets the robot: nothing moves on its own

    def start(self, start: SessionStart) -> None:
        self._manual = start.backend == "manual"
        self.console.print(
            styled(
                "opto {} · participant [bold]{}[/] · session {} ({}) · protocol {} · answers: {} "
                "· seed {}" + (" · [yellow]pilot[/]" if start.pilot else ""),
                start.version,
                start.participant,
                start.session,
                "resumed" if start.resumed else "new",
                start.protocol,
                start.answers,
                start.seed,
            )
        )
        robot = f"Robot: {start.robot}" if start.robot else "Robot:"
        if start.backend != "simulated":  # a lab's robot: no window of opto's to speak of
            self.console.print(as_text(f"{robot}."))
        elif start.view == "none":
            self.console.print(as_text(f"{robot}, headless (--view window shows it)."))
        else:
            from opto_cli.robot.sim.bullet import window_log  # stdlib only: no pybullet

            self.console.print(as_text(f"{robot}, in its window."))
            self.console.print(as_text(f"The pybullet window's own messages go to {window_log()}."))
        if start.source_session:
            self.console.print(
                as_text(
                    f"Evaluating the tuned values of session {start.source_session}, the "
                    "participant's latest completed tuning."
                )
            )

    def phase(self, phase: str, protocol: Protocol) -> None:
        self._parameter = None
        self._protocol = protocol  # for the units of what follows
        title = PHASE_TITLES.get(phase, phase)
        detail = {
            "practice_before": f"{protocol.practice_before} handovers at the fixed practice values",
            "tuning": f"the OA on {', '.join(protocol.order)}, two handovers per comparison",
            "practice_after": f"{protocol.practice_after} handovers at the tuned values",
            "evaluation": f"{len(protocol.evaluation.trials)} trials: which handover is their own?",
            "done": "",
        }.get(phase, "")
        heading = styled("[bold]{}[/]" + (" · {}" if detail else ""), title, detail)
        if heading.cell_len + 6 <= self.console.width:
            self.console.rule(heading)
        else:  # a rule would cut its title short: the title whole, wrapped, under a bare rule
            self.console.rule()
            self.console.print(heading)

    def gate(self, title: str, text: str) -> None:
        self.console.print(styled("[bold]{}[/]. Read aloud:", title))
        self._say(as_text(f'  "{text}"'))

    def handover(self, step: RunHandover, protocol: Protocol) -> None:
        key = step.key
        blind = step.blind
        if key.phase.startswith("practice"):
            total = (
                protocol.practice_before
                if key.phase == "practice_before"
                else protocol.practice_after
            )
            what = f"handover {key.trial} of {total}" + (" (again)" if step.again else "")
        else:
            what = f"handover {key.slot} of 2"
            if key.phase == "evaluation":
                n = len(protocol.evaluation.trials)
                what = f"trial {key.trial} of {n}, handover {key.slot}"
            if step.again:
                what += " (shown again)"
        if key.phase == "tuning" and key.parameter in protocol.groups:
            members = protocol.groups[key.parameter].group
            what += f": {shown_all({n: step.values[n] for n in members}, protocol)}"
        elif key.phase in ("tuning", "evaluation") and not blind:
            p = protocol.parameters[key.parameter]
            what += (
                f": {p.label.lower()} {shown(key.parameter, step.values[key.parameter], protocol)}"
            )
        moving = as_text(f"  {'Handover' if self._manual else 'Robot moving'} · {what} …")
        self._moving = moving.cell_len
        self.console.print(moving, end="")

    def handover_done(self, step: RunHandover, result: HandoverResult) -> None:
        if step.blind:  # nothing that tells the two apart: the end summary has the details
            said = styled(" [green]done[/]") if result.success else styled(" [bold red]failed[/]")
        elif result.success:
            said = styled(" [green]ok[/] ({})", f"{result.duration:.1f} s")
        else:
            said = styled(
                " [bold red]failed: {}[/] ({})", result.failure, f"{result.duration:.1f} s"
            )
        if not self.console.soft_wrap and self._moving + said.cell_len > self.console.width:
            self.console.print()  # at a terminal the outcome goes on, whole, below
            said = Text("   ") + said
        self.console.print(said)

    def ask_pair(
        self, question: AskPair | AskGroup, protocol: Protocol, progress: Progress
    ) -> None:
        self._progress(progress)
        if isinstance(question, AskGroup):
            labels = " + ".join(protocol.parameters[n].label for n in question.option_1)
            self._say(
                styled(
                    "  {} comparison {}: [bold]1[/] = {}, [bold]2[/] = {}, [bold]0[/] = no "
                    "preference   (last choice: {})",
                    labels,
                    question.comparison,
                    shown_all(question.option_1, protocol),
                    shown_all(question.option_2, protocol),
                    self._last_choice,
                )
            )
            return
        p = protocol.parameters[question.parameter]
        self._say(
            styled(
                "  {} comparison {}: [bold]1[/] = {}, [bold]2[/] = {}, [bold]0[/] = no preference"
                "   (last choice: {})",
                p.label,
                question.comparison,
                shown(question.parameter, question.option_1, protocol),
                shown(question.parameter, question.option_2, protocol),
                self._last_choice,
            )
        )

    def ask_own(self, question: AskOwn, protocol: Protocol, progress: Progress) -> None:
        self._progress(progress)
        trial = question.trial
        n = len(protocol.evaluation.trials)
        if protocol.evaluation.blind:
            self._say(
                as_text(
                    f"  Evaluation trial {trial.number} of {n}: handover 1 or handover 2, which "
                    f"was the participant's own?   (last answer: {self._last_choice})"
                )
            )
            return
        p = protocol.parameters[trial.parameter]
        values = [shown(trial.parameter, v, protocol) for v in trial.values_by_slot]
        self._say(
            as_text(
                f"  Evaluation trial {trial.number} of {n}: 1 = {values[0]}, "
                f"2 = {values[1]} ({p.label.lower()}; the tuned one is "
                f"{trial.tuned_slot})   (last answer: {self._last_choice})"
            )
        )

    def choice(self, text: str) -> None:
        self._last_choice = text

    def note(self, text: str) -> None:
        self._say(as_text(f"  {text}"))

    def tuned(self, parameter: str, value: Decimal, comparisons: int, reason: str) -> None:
        protocol = self._protocol
        self._say(
            styled(
                "  [bold green]Tuned {} = {}[/] after {} comparisons ({})",
                parameter,
                shown(parameter, value, protocol) if protocol is not None else fmt(value),
                comparisons,
                STOP_WORDS.get(reason, reason),
            )
        )

    def _say(self, line: Text) -> None:
        say(self.console, line)

    def _progress(self, progress: Progress) -> None:
        done, low, high = progress.done, progress.low, max(progress.high, progress.done)
        span = f"{low}" if low == high else f"{low}–{high}"
        left = (
            f" · about {minutes(progress.left)} left"
            if progress.left is not None and high > done
            else ""
        )
        grid = Table.grid(padding=(0, 1))
        grid.add_row(
            as_text("  Session"),
            ProgressBar(total=max(high, 1), completed=done, width=30),
            as_text(f"{done} of {span} handovers · {minutes(progress.elapsed)} elapsed{left}"),
        )
        self.console.print(grid)


STOP_WORDS = {
    "converged": "the two options closed in to one step apart",
    "same_choice": "the participant kept choosing the same value",
    "limit": "the group's max_comparisons were made",
    "rejections": "the participant kept the reference max_rejections times in a row",
}


def say(console: Console, line: Text) -> None:
    """An indented line: whole into a file or a pipe; at a terminal wrapped between words with
    its continuation lines under its first word (a read-aloud text under its quote)."""
    if console.soft_wrap:
        console.print(line)
        return
    plain = line.plain
    indent = len(plain) - len(plain.lstrip(" "))
    indent += plain[indent : indent + 1] == '"'
    grid = Table.grid()
    grid.add_column(no_wrap=True)
    grid.add_column()
    grid.add_row(line[:indent], line[indent:])
    console.print(grid)


def minutes(seconds: float) -> str:
    """`12 min`, `< 1 min`."""
    whole = round(seconds / 60)
    return "< 1 min" if whole < 1 else f"{whole} min"


def summary_table(
    values: Mapping[str, Decimal],
    protocol: Protocol,
    tuned: Mapping[str, Tuned] | None = None,
) -> Table:
    """The tuned handover: each value with its unit (the side as the participant's left or
    right) and, when tuned in this session, how its tuning stopped in plain words."""
    table = Table(title="Tuned handover", title_justify="left")
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("unit")
    if tuned:
        table.add_column("comparisons", justify="right")
        table.add_column("why it stopped")
    for name, value in values.items():
        p = protocol.parameters[name]
        unit = p.unit + side_words(value, p)
        row_cells = [f"{p.label} ({name})", fmt(value), unit]
        if tuned:
            row = tuned.get(name)
            row_cells += (
                [str(row.comparisons), STOP_WORDS.get(row.stop_reason, "")] if row else ["", ""]
            )
        table.add_row(*cells(*row_cells))
    return table
