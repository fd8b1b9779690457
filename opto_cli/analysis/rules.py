"""The rules a session's tables must keep beyond their types, within a table and across them.

Each check takes the typed rows of one table from many files (`tables.read_table`: `_file` is
the file's index, `_row` its data row) and records the first broken rule of each file in
`problems` ({file index: message}) as `<file>: row N (line L): what is wrong`. The allowed
values come from `opto_cli.vocab` (phases, actions, stop reasons) and `opto_cli.robot.types`
(failures, activities); undo follows `undo.resolve_undo`, the rule the session itself uses.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from opto_cli.errors import OptoError
from opto_cli.protocol import Parameter
from opto_cli.questionnaire import WHENS, Instruments
from opto_cli.robot.types import PERSON_ACTIVITIES, ROBOT_ACTIVITIES
from opto_cli.session.undo import Standing, resolve_undo
from opto_cli.vocab import (
    ACTIONS,
    ACTIVITIES,
    ALL_FAILURES,
    CHOICES,
    EVALUATION,
    HANDOVERS,
    OBJECT,
    PHASES,
    STOP_REASONS,
    TUNED,
    Phase,
)

Problems = dict[int, str]
"""The first problem of each bad file, by the file's index in the list read."""

AGENTS = ("robot", "person")
EVALUATED_PHASES: tuple[Phase, ...] = ("tuning", "evaluation")
"""The phases whose handovers name the parameter tuned or moved."""


class SessionProblems:
    """Problems found so far, by session key ("P03/S1"); raises at once unless collecting."""

    def __init__(self, collect: bool) -> None:
        self.collect = collect
        self.found: dict[str, str] = {}

    def add(self, key: str, message: str) -> None:
        if not self.collect:
            raise OptoError(message, hint="Fix the file, or pass --skip-bad to leave it out.")
        self.found.setdefault(key, message)


def flag(
    frame: pd.DataFrame,
    bad: pd.Series[bool] | np.ndarray,
    files: Sequence[Path],
    message: str,
    problems: Problems,
) -> None:
    """Record the first row of each file where `bad` holds; `message` may use {column}s."""
    mask = np.asarray(bad, dtype=bool)
    if not mask.any():
        return
    hits = frame.loc[mask].drop_duplicates("_file")
    for _, hit in hits.iterrows():
        f = int(hit["_file"])
        if f in problems:
            continue
        row = int(hit["_row"])
        values = {str(k): v for k, v in hit.items()}
        problems[f] = f"{files[f]}: row {row} (line {row + 1}): " + message.format(**values)


def _one_of(values: Sequence[str]) -> str:
    return ", ".join(values)


# -- within one table -----------------------------------------------------------------------


def _outside(
    frame: pd.DataFrame,
    parameter: pd.Series[str] | str,
    column: str,
    params: Mapping[str, Parameter],
) -> np.ndarray:
    """Rows whose `column` lies outside the range of their parameter (exact bounds, floats
    compared with a margin far below any protocol's 12 decimals)."""
    value = frame[column].to_numpy(dtype=float)
    if isinstance(parameter, str):  # one range for every row: no per-row lookup
        if parameter not in params:
            return np.zeros(len(value), dtype=bool)
        p = params[parameter]
        return (value < float(p.minimum) - 1e-9) | (value > float(p.maximum) + 1e-9)
    names = parameter
    lo = names.map({n: float(p.minimum) for n, p in params.items()}).to_numpy(dtype=float)
    hi = names.map({n: float(p.maximum) for n, p in params.items()}).to_numpy(dtype=float)
    known = ~np.isnan(lo)
    return known & ((value < lo - 1e-9) | (value > hi + 1e-9))


def _handovers(
    frame: pd.DataFrame,
    files: Sequence[Path],
    params: Mapping[str, Parameter],
    problems: Problems,
    groups: Collection[str] = (),
) -> None:
    rule = _flagger(frame, files, problems)
    failure = frame["failure"]
    rule(~frame["phase"].isin(PHASES), f"phase {{phase!r}} is not one of {_one_of(PHASES)}")
    rule(
        (failure != "") & ~failure.isin(ALL_FAILURES),
        f"failure {{failure!r}} is not one of {_one_of(ALL_FAILURES)}",
    )
    rule(frame["success"] & (failure != ""), "success is true but failure is {failure!r}")
    rule(~frame["success"] & (failure == ""), "success is false but no failure is given")
    rule(
        frame["phase"].isin(EVALUATED_PHASES)
        & ~frame["parameter"].isin(list(params))
        & ~((frame["phase"] == "tuning") & frame["parameter"].isin(list(groups))),
        "parameter {parameter!r} is not a tuned parameter",
    )
    rule(frame["duration"] < 0, "duration {duration} is negative")
    rule(frame.duplicated(["_file", "handover"]), "handover {handover} appears twice")
    for name in params:
        rule(
            _outside(frame, name, name, params),
            f"{name} {{{name}_text}} is outside the protocol's range for {name}",
        )


def _activities(
    frame: pd.DataFrame, files: Sequence[Path], params: Mapping[str, Parameter], problems: Problems
) -> None:
    rule = _flagger(frame, files, problems)
    agent, activity = _Distinct(frame["agent"]), _Distinct(frame["activity"])
    rule(~agent.isin(AGENTS), "agent {agent!r} is not robot or person")
    rule(
        agent.isin(("robot",)) & ~activity.isin(ROBOT_ACTIVITIES),
        f"robot activity {{activity!r}} is not one of {_one_of(ROBOT_ACTIVITIES)}",
    )
    rule(
        agent.isin(("person",)) & ~activity.isin(PERSON_ACTIVITIES),
        f"person activity {{activity!r}} is not one of {_one_of(PERSON_ACTIVITIES)}",
    )
    rule(frame["end"] < frame["start"], "the activity ends ({end}) before it starts ({start})")
    rule(frame["start"] < 0, "start {start} is negative")


class _Distinct:
    """A text column by its distinct cells (648,000 activity rows, a dozen cells): membership
    worked out once per distinct cell and spread back to the rows, not hashed per row."""

    def __init__(self, column: pd.Series[str]) -> None:
        self.codes, distinct = pd.factorize(column.to_numpy(dtype=object), use_na_sentinel=False)
        self.cells: list[Any] = list(distinct)

    def isin(self, values: Collection[str]) -> np.ndarray:
        """Which rows hold one of `values` (what `Series.isin` gives)."""
        inside = np.array([cell in values for cell in self.cells], dtype=bool)
        return inside[self.codes]


def _choices(
    frame: pd.DataFrame, files: Sequence[Path], params: Mapping[str, Parameter], problems: Problems
) -> None:
    rule = _flagger(frame, files, problems)
    choice = frame["choice"]
    rule(~frame["parameter"].isin(list(params)), "parameter {parameter!r} is not a tuned parameter")
    rule(~frame["action"].isin(ACTIONS), "action {action!r} is not choose or undo")
    rule(~choice.isin([0, 1, 2]), "choice {choice} is not 1, 2 or 0 (no preference)")
    picked = np.where(choice == 1, frame["option_1"], frame["option_2"])
    rule(
        choice.isin([1, 2]) & (frame["chosen"] != picked),
        "chosen {chosen_text} is not option {choice}",
    )
    rule(
        (choice == 0) & (frame["chosen_text"] != ""),
        "chosen {chosen_text} on a no-preference answer (0), which chose neither",
    )


def _tuned(
    frame: pd.DataFrame, files: Sequence[Path], params: Mapping[str, Parameter], problems: Problems
) -> None:
    rule = _flagger(frame, files, problems)
    rule(~frame["parameter"].isin(list(params)), "parameter {parameter!r} is not a tuned parameter")
    rule(
        frame.duplicated(["_file", *_block(frame), "parameter"]),
        "parameter {parameter!r} is tuned twice",
    )
    rule(
        _outside(frame, frame["parameter"], "value", params),
        "value {value_text} is outside the protocol's range for {parameter}",
    )
    rule(
        ~frame["stop_reason"].isin(STOP_REASONS),
        f"stop_reason {{stop_reason!r}} is not one of {_one_of(STOP_REASONS)}",
    )


def _evaluation(
    frame: pd.DataFrame, files: Sequence[Path], params: Mapping[str, Parameter], problems: Problems
) -> None:
    rule = _flagger(frame, files, problems)
    rule(~frame["parameter"].isin(list(params)), "parameter {parameter!r} is not a tuned parameter")
    for column in ("tuned_slot", "answer"):
        rule(~frame[column].isin([1, 2]), f"{column} {{{column}}} is not 1 or 2")
    rule(frame.duplicated(["_file", *_block(frame), "trial"]), "trial {trial} appears twice")
    for column in ("tuned_value", "moved_value"):
        rule(
            _outside(frame, frame["parameter"], column, params),
            f"{column} {{{column}_text}} is outside the protocol's range for {{parameter}}",
        )
    rule(
        frame["correct"] != (frame["answer"] == frame["tuned_slot"]),
        "correct is {correct} but answer {answer} vs tuned_slot {tuned_slot} says otherwise",
    )


def _block(frame: pd.DataFrame) -> list[str]:
    """["object"] in a study with objects: each object's block tunes and evaluates anew (its
    parameters, comparisons and trials numbered within it), else []."""
    return [OBJECT] if OBJECT in frame.columns else []


def _flagger(
    frame: pd.DataFrame, files: Sequence[Path], problems: Problems
) -> Callable[[Any, str], None]:
    def rule(bad: Any, message: str) -> None:
        flag(frame, bad, files, message, problems)

    return rule


_TABLE_RULES: Mapping[
    str, Callable[[pd.DataFrame, Sequence[Path], Mapping[str, Parameter], Problems], None]
] = {
    HANDOVERS: _handovers,
    ACTIVITIES: _activities,
    CHOICES: _choices,
    TUNED: _tuned,
    EVALUATION: _evaluation,
}


def check_table(
    table: str,
    frame: pd.DataFrame,
    files: Sequence[Path],
    parameters: Mapping[str, Parameter],
    problems: Problems,
    groups: Collection[str] = (),
) -> None:
    """The rules of one table (a table without rules, such as events.csv, passes); `groups`
    the protocol's groups, which name their tuning handovers (`[oa.groups.NAME]`)."""
    if table == HANDOVERS:
        _handovers(frame, files, parameters, problems, groups)
        return
    check = _TABLE_RULES.get(table)
    if check is not None:
        check(frame, files, parameters, problems)


# -- across the tables of a session ---------------------------------------------------------


def check_across(
    folders: Sequence[Path],
    complete: Sequence[bool],
    tables: Mapping[str, pd.DataFrame],
    problems: Mapping[str, Problems],
) -> None:
    """Activities of a handover not in handovers.csv (complete sessions), undo with no choice.

    `folders[i]` is the session folder of file index i in every table; `complete[i]` whether
    that session is complete (a running one may have activities of a handover in flight).
    """
    act, hand = tables[ACTIVITIES], tables[HANDOVERS]
    if len(act):
        known = pd.MultiIndex.from_frame(hand[["_file", "handover"]])
        keys = pd.MultiIndex.from_frame(act[["_file", "handover"]])
        done = np.asarray(complete, dtype=bool)[act["_file"].to_numpy(dtype=np.int64)]
        flag(
            act,
            ~keys.isin(known) & done,
            [f / ACTIVITIES for f in folders],
            f"handover {{handover}} is not in {HANDOVERS}",
            problems[ACTIVITIES],
        )
    log = tables[CHOICES]
    files = [f / CHOICES for f in folders]
    for pos, message in undo_problems(log, ["_file"]):
        f, row = int(log["_file"].iloc[pos]), int(log["_row"].iloc[pos])
        problems[CHOICES].setdefault(f, f"{files[f]}: row {row} (line {row + 1}): {message}")


def check_complete(
    folders: Sequence[Path],
    expected: Sequence[tuple[Sequence[str], int] | None],
    tables: Mapping[str, pd.DataFrame],
    problems: Mapping[str, Problems],
) -> None:
    """A complete session holds what completing takes: a tuned row for every parameter of its
    protocol's order (a full session) and an answer to every evaluation trial.

    `expected[i]` is (the order to tune, the number of trials) of file index i's session, or
    None where nothing is required (an unfinished session, included on request).
    """
    tuned: dict[int, set[str]] = {}  # by file index, as plain dicts: a lookup per session
    for f, name in zip(
        tables[TUNED]["_file"].tolist(), tables[TUNED]["parameter"].tolist(), strict=True
    ):
        tuned.setdefault(f, set()).add(name)
    trials = Counter(tables[EVALUATION]["_file"].tolist())
    handovers = Counter(tables[HANDOVERS]["_file"].tolist())
    for i, need in enumerate(expected):
        if need is None:
            continue
        order, n_trials = need
        names = tuned.get(i, set())
        missing = [name for name in order if name not in names]
        where = folders[i]
        if missing:
            problems[TUNED].setdefault(
                i,
                f"{where / TUNED}: the session is complete but {', '.join(missing)} has no "
                "tuned value",
            )
        elif int(trials.get(i, 0)) != n_trials:
            problems[EVALUATION].setdefault(
                i,
                f"{where / EVALUATION}: {_first_gap(tables[EVALUATION], i)}the session is "
                f"complete but holds {int(trials.get(i, 0))} of its protocol's {n_trials} "
                "evaluation trials",
            )
        elif n_trials and not int(handovers.get(i, 0)):
            problems[HANDOVERS].setdefault(
                i, f"{where / HANDOVERS}: the session is complete but holds no handover"
            )


def _first_gap(evaluation: pd.DataFrame, i: int) -> str:
    """`row 2 (line 3): no trial 2: `, where file index i's trials (each object's block
    numbered from 1) first leave their order 1, 2, …; "" where they do not before the end."""
    mine = evaluation[evaluation["_file"] == i]
    blocks = mine[OBJECT].tolist() if OBJECT in mine.columns else [""] * len(mine)
    count: dict[str, int] = {}
    rows = mine["_row"].tolist()
    for row, trial, block in zip(rows, mine["trial"].tolist(), blocks, strict=True):
        count[block] = count.get(block, 0) + 1
        if trial != count[block]:
            return f"row {row} (line {row + 1}): trial {trial} where trial {count[block]} is due: "
    return ""


# -- undo -----------------------------------------------------------------------------------


class ChoiceLogError(ValueError):
    """An undo row that cancels nothing; `index` is its position in the log."""

    def __init__(self, index: int, message: str) -> None:
        super().__init__(message)
        self.index = index


def undo_problems(log: pd.DataFrame, by: Sequence[str] = ()) -> list[tuple[int, str]]:
    """(position, message) of every undo row that cancels nothing (`undo.resolve_undo`)."""
    return [(p.position, p.message) for p in _standing(log, by).problems]


def effective_choices(log: pd.DataFrame, by: Sequence[str] = ()) -> pd.DataFrame:
    """The choices that stand once every undo has cancelled its choice.

    `log` is choices.csv in file order (columns `parameter`, `comparison`, `action`, plus the
    `by` columns that tell sessions apart). An `undo` row cancels the most recent not yet undone
    `choose` row of the same parameter (and session), which must carry the same comparison
    number (`undo.resolve_undo`). Returns the remaining `choose` rows in their original order
    (index kept). Raises ChoiceLogError for an undo with nothing to cancel or another
    comparison number.
    """
    standing = _standing(log, by)
    if standing.problems:
        first = standing.problems[0]
        raise ChoiceLogError(first.position, first.message)
    return log.iloc[list(standing.positions)]


def _standing(log: pd.DataFrame, by: Sequence[str]) -> Standing:
    keys = list(zip(*(log[c].tolist() for c in [*by, *_block(log), "parameter"]), strict=True))
    return resolve_undo(keys, log["action"].tolist(), log["comparison"].tolist())


# -- questionnaires -------------------------------------------------------------------------


def check_questionnaires(
    frame: pd.DataFrame, files: Sequence[Path], instruments: Instruments, problems: Problems
) -> None:
    """Known instrument, item and time (pre/post), and a whole score within its scale."""
    rule = _flagger(frame, files, problems)
    rule(~frame["when"].isin(WHENS).to_numpy(), f"when {{when!r}} is not {' or '.join(WHENS)}")
    known = dict(instruments.instruments)
    instrument = frame["instrument"]
    rule(~instrument.isin(list(known)).to_numpy(), "unknown instrument {instrument!r}")
    # each instrument's rules on the columns' arrays: pandas' per-operation cost, ~15
    # operations an instrument, was most of a small study's load
    instrument_at, when = instrument.to_numpy(dtype=object), frame["when"].to_numpy(dtype=object)
    item, score = frame["item"], frame["score"].to_numpy(dtype=float)
    with np.errstate(all="ignore"):  # as pandas' operators: a NaN score is off the scale
        not_whole = score != np.round(score)
        for name, inst in known.items():
            here = instrument_at == name
            rule(
                here & (when != inst.when),
                f"{name} is a {inst.when} questionnaire, but the row says {{when!r}}",
            )
            ids = [i.id for i in inst.items]
            rule(here & ~item.isin(ids).to_numpy(), f"{name} has no item {{item!r}}")
            out_of_range = (score < inst.minimum) | (score > inst.maximum)
            off_step = (score - inst.minimum) % inst.step != 0
            rule(
                here & (out_of_range | not_whole | off_step),
                f"score {{score_text}} is not {inst.answers_text()} ({name})",
            )
