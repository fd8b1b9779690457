"""The data contract's vocabulary, declared once: tables, columns and types, names and ids.

Storage writes with it, the session and the plan read their rows by it, the analysis loader
checks files against it and test data is generated from it. `data/README.md` documents the
same names for people; `tests/test_vocab.py` checks that the two agree.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import Final, Literal

from opto_cli.robot.controls import PAPER as PAPER_CONTROLS

FORMAT_VERSION: Final = 2
"""`session.json` format: 2 carries the protocol's whole text; 1 (path and sha256) still loads."""

PARAMETERS: Final = PAPER_CONTROLS
"""The paper's parameters: the simulated Sawyer's first five controls (`robot.controls.PAPER`),
each a parameter of its own name. A protocol declares its own (`protocol.Protocol.parameters`);
these are handovers.csv's parameter columns where no protocol is at hand."""

Phase = Literal["practice_before", "tuning", "practice_after", "evaluation"]
PHASES: Final[tuple[Phase, ...]] = ("practice_before", "tuning", "practice_after", "evaluation")

Status = Literal["running", "paused", "complete", "aborted"]
STATUSES: Final[tuple[Status, ...]] = ("running", "paused", "complete", "aborted")

Kind = Literal["full", "evaluation"]
KINDS: Final[tuple[Kind, ...]] = ("full", "evaluation")
"""A session runs the whole protocol (`opto run`) or the evaluation alone (`opto evaluate`)."""

AnswerSource = Literal["keyboard", "file", "simulated"]
ANSWER_SOURCES: Final[tuple[AnswerSource, ...]] = ("keyboard", "file", "simulated")
"""Who answered: the experimenter at the prompt, a `--choices` file, a simulated participant."""

Action = Literal["choose", "undo"]
ACTIONS: Final[tuple[Action, ...]] = ("choose", "undo")

STOP_REASONS: Final = ("converged", "same_choice", "limit", "rejections")
"""tuned.csv `stop_reason`: the OA's, and a group's (`[oa.groups.NAME]`, the stochastic
reading: its max_comparisons reached, or the reference kept max_rejections times in a row)."""

EVENTS: Final = (
    "start",
    "resume",
    "pause",
    "repeat",
    "ignored",
    "failed",
    "gave_up",
    "complete",
    "abort",
    "note",
    "undo",
    "robot_clear",
    "robot",
)
"""What events.csv logs: a repeat the experimenter asked for (`r`; or made by a keyboard
session resumed at a pair's question: `detail` "shown again after the resume"), a pause (`p`,
Ctrl-C, a signal: `detail` says which), an answer that changed nothing (`ignored`: `u` with
nothing to undo), a failed handover and its automatic repeat, a pair shown despite repeated
failures (`gave_up`, once per pair), a note the experimenter typed (`n`, the text in `detail`),
a tuning choice taken back (`undo`, no answer: choices.csv holds the `u`; the plan matches each
`repeat` to the pair it was typed at by them) or an evaluation answer taken back (`undo`, `u`
before the next trial started), the experimenter's
confirmation that the robot is clear after a safety stop (`robot_clear`, at the resume), and at
the start of each run on a lab's robot (tcp or manual) which robot it is (`robot`)."""

Failure = Literal[
    "no_trajectory",
    "no_release",
    "drop",
    "fault",
    "estop",
    "protective_stop",
    "controller_fault",
    "cancelled",
    "unknown",
    "rejected",
]
FAILURES: Final[tuple[Failure, ...]] = ("no_trajectory", "no_release", "drop", "fault")
"""The failures of robot protocol 1 and of the simulated and manual robots; `fault`: the robot
itself failed (a real robot's error or emergency stop): a safety stop."""
RECOVERABLE_FAILURES: Final[tuple[Failure, ...]] = ("no_trajectory", "no_release", "drop")
"""Failed handovers the session shows again: nothing is wrong with the robot."""
STOP_CODES: Final[tuple[Failure, ...]] = ("estop", "protective_stop", "controller_fault")
"""Robot protocol 2's safety stops (a result's outcome, a backend's `SafetyStop` code)."""
SAFETY_STOPS: Final[tuple[Failure, ...]] = (*STOP_CODES, "fault")
"""Not safe to go on: protocol 2's stop codes and protocol 1's (and the manual robot's) `fault`
(docs/robot-protocol.md)."""
ALL_FAILURES: Final[tuple[Failure, ...]] = (
    *FAILURES,
    "estop",
    "protective_stop",
    "controller_fault",
    "cancelled",
    "unknown",
    "rejected",
)
"""Every handovers.csv `failure`: also `cancelled` (stopped on a timeout or Ctrl-C), `unknown`
(a repeated request whose outcome the robot cannot know) and `rejected` (a result the client
refused as impossible: the reason is in events.csv); each of these three pauses the session."""

RobotKind = Literal["simulated", "tcp", "manual"]
ROBOT_BACKENDS: Final[tuple[RobotKind, ...]] = ("simulated", "tcp", "manual")
"""What ran the handovers (session.json `robot_backend`; `opto run --robot`): the built-in
simulated Sawyer, a robot server over TCP (docs/robot-protocol.md), or the experimenter by hand
(`manual`: no activity timeline, nothing measured)."""

Agent = Literal["robot", "person"]
AGENTS: Final[tuple[Agent, ...]] = ("robot", "person")
ROBOT_ACTIVITIES: Final = ("pick", "move", "reach", "wait", "release", "retract")
PERSON_ACTIVITIES: Final = ("wait", "reach", "grasp_pull", "restore")
"""activities.csv `activity` values per agent, in the order a handover goes through them."""

PARTICIPANT_ID: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
"""A participant id names a folder: match it whole (`fullmatch`), never by prefix."""
SESSION_ID: Final = re.compile(r"S([1-9][0-9]*)")
"""`S1`, `S2`, …: match it whole (`fullmatch`)."""

HANDOVERS: Final = "handovers.csv"
ACTIVITIES: Final = "activities.csv"
CHOICES: Final = "choices.csv"
TUNED: Final = "tuned.csv"
EVALUATION: Final = "evaluation.csv"
EVENTS_TABLE: Final = "events.csv"
META: Final = "session.json"
UNSEEDED: Final = "evaluation_not_seeded"
"""session.json's key saying why a session's evaluation trials are not the ones its seed
draws (a session written by an earlier synthetic generator): its evaluation rows are then
replayed for what the choices give alone (`session.replay`)."""

# Column name -> type: "int", "decimal" (exact value as written), "float" (a measurement),
# "bool" (true/false), "str", "time" (ISO 8601 wall clock); a trailing "?" allows empty.
SCHEMAS: Final[dict[str, dict[str, str]]] = {
    HANDOVERS: {
        "handover": "int",
        "phase": "str",
        "parameter": "str?",
        "comparison": "int?",
        "trial": "int?",
        "slot": "int?",
        "attempt": "int",
        **dict.fromkeys(PARAMETERS, "decimal"),  # the protocol's parameters: `handover_schema`
        "success": "bool",
        "failure": "str?",
        "duration": "float",
        "sim_start": "float",
        "peak_speed": "float?",  # empty: a rejected result's (robot protocol: not kept)
        "release_force": "float?",
        "reached_x": "float?",
        "reached_y": "float?",
        "reached_z": "float?",
        "robot_active": "float",
        "person_active": "float",
        "started_at": "time",
    },
    ACTIVITIES: {
        "handover": "int",
        "agent": "str",
        "activity": "str",
        "start": "float",
        "end": "float",
    },
    CHOICES: {
        "parameter": "str",
        "comparison": "int",
        "action": "str",
        "option_1": "decimal",
        "option_2": "decimal",
        "choice": "int",  # 1, 2, or 0: no preference
        "chosen": "decimal?",  # empty for no preference
        "shown": "int",
        "response_time": "float?",
        "answered_at": "time",
    },
    TUNED: {
        "parameter": "str",
        "value": "decimal",
        "comparisons": "int",
        "stop_reason": "str",
        "reading": "str",
        "handovers": "int",
        "seconds": "float",
    },
    EVALUATION: {
        "trial": "int",
        "parameter": "str",
        "offset_steps": "decimal",
        "tuned_value": "decimal",
        "moved_value": "decimal",
        "tuned_slot": "int",
        "answer": "int",
        "correct": "bool",
        "response_time": "float?",
        "answered_at": "time",
    },
    EVENTS_TABLE: {
        "event": "str",
        "phase": "str?",
        "parameter": "str?",
        "comparison": "int?",
        "trial": "int?",
        "answer": "str?",
        "detail": "str?",
        "at": "time",
    },
}
TABLES: Final = tuple(SCHEMAS)

_HANDOVER_COLUMNS: Final = tuple(SCHEMAS[HANDOVERS].items())
_FIRST_VALUE: Final = list(SCHEMAS[HANDOVERS]).index(PARAMETERS[0])


def handover_schema(parameters: Iterable[str]) -> dict[str, str]:
    """handovers.csv's columns for a protocol's parameters (in protocol order): the fixed
    columns with one exact-decimal column per parameter where the paper's five stand."""
    return {
        **dict(_HANDOVER_COLUMNS[:_FIRST_VALUE]),
        **dict.fromkeys(parameters, "decimal"),
        **dict(_HANDOVER_COLUMNS[_FIRST_VALUE + len(PARAMETERS) :]),
    }


OBJECT: Final = "object"
"""The column naming the object handed over (a protocol's `[objects.NAME]`), last in each of
`OBJECT_TABLES`, present only in the sessions of a protocol that declares objects."""
OBJECT_TABLES: Final = (HANDOVERS, CHOICES, TUNED, EVALUATION, EVENTS_TABLE)


def schemas(parameters: Iterable[str], objects: bool = False) -> dict[str, dict[str, str]]:
    """Every session table's columns for a protocol's parameters (`SCHEMAS` for the paper's),
    with the `object` column when the protocol declares objects."""
    out = {**SCHEMAS, HANDOVERS: handover_schema(parameters)}
    if objects:
        for table in OBJECT_TABLES:  # events: "" for one no block owns (the start, a pause)
            out[table] = {**out[table], OBJECT: "str?" if table == EVENTS_TABLE else "str"}
    return out


EXPORT_COLUMNS: Final = ("participant", "session", "pilot", "answers", "choice", "chosen")
"""Columns the exports add beside the session tables' (analysis/export.py)."""
RECORD_NAMES: Final = {table: table.removesuffix(".csv") for table in TABLES}
"""A table's name as a field of `plan.Records` (`handovers.csv` -> `handovers`)."""

PARTICIPANT_FILE: Final = "participant.json"
"""`<participant>/participant.json`: the participant's information (age, gender, …)."""

QUESTIONNAIRE_FILE: Final = "questionnaires.csv"
SCALES_FILE: Final = "questionnaire_scales.json"
"""`<participant>/questionnaire_scales.json`: per instrument, the scale its scores were given
on (`min`, `max`, `step`), recorded with its first score: a scale changed since is named."""
QUESTIONNAIRE_SCHEMA: Final[dict[str, str]] = {
    "when": "str",
    "instrument": "str",
    "item": "str",
    "score": "decimal",
    "source": "str",
    "entered_at": "time",
}
"""`<participant>/questionnaires.csv`: one row per answered item, appended; when an item is
entered again, the latest row counts (earlier rows are kept, never rewritten)."""

RESERVED_COLUMNS: Final = frozenset(
    {
        *(c for table in SCHEMAS.values() for c in table if c not in PARAMETERS),
        *QUESTIONNAIRE_SCHEMA,
        *EXPORT_COLUMNS,
        OBJECT,
        "tuned_handover",
    }
)
"""Names a protocol's parameter cannot take: a column of the session tables or the exports."""
