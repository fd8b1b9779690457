"""Synthetic sessions for tests, the benchmark and the docs: the study's tables, no physics.

Test support (`opto_cli.testing`), not used by any command. Each participant is a seeded
`opto_cli.simulation.participant.SimulatedParticipant`; the OA is the real one
(`opto_cli.algorithm`), so choices, undo rows, tuned values and evaluation answers follow the
protocol. Handover timelines come from a simple kinematic sketch (pick, move, a reach at v_max, wait
for the pull, release, retract; the person reacts later the further the handover is from their
ideal), not from the simulator: these files exercise the analysis, they are not results.

Everything is written through `storage.SessionWriter` in the current `session.json` format
(`vocab.FORMAT_VERSION`: the protocol's text travels with the session), with the names of
`opto_cli.vocab` (parameters, phases, tables).
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from decimal import Decimal
from pathlib import Path
from typing import Any

from opto_cli import __version__, algorithm
from opto_cli.decimals import fmt
from opto_cli.protocol import Protocol
from opto_cli.questionnaire import WHENS, Instruments, storage_rows
from opto_cli.questionnaire import Answer as QuestionnaireAnswer
from opto_cli.robot.types import FAILURES
from opto_cli.session.plan import evaluation_trials
from opto_cli.session.storage import (
    SessionWriter,
    append_questionnaire,
    protocol_record,
    record_scales,
)
from opto_cli.simulation import participant as participant_mod
from opto_cli.vocab import (
    ACTIVITIES,
    CHOICES,
    EVALUATION,
    FORMAT_VERSION,
    HANDOVERS,
    PHASES,
    TUNED,
    AnswerSource,
    Kind,
    Phase,
    Status,
)

FAILURE_RATE = 0.01
UNDO_RATE = 0.03
START = datetime(2026, 3, 2, 9, 0, tzinfo=UTC)
LEGACY_FORMAT = 1
"""`session_format=1`: a `session.json` that names its protocol file but not its text."""
ANSWERS: AnswerSource = "simulated"
"""Who answers in a synthetic session: a simulated participant."""


@dataclass
class _Run:
    """What one session accumulates while it is written."""

    rng: random.Random
    sim: participant_mod.SimulatedParticipant
    protocol: Protocol
    clock: datetime
    handovers: list[dict[str, Any]] = field(default_factory=list)
    activities: list[dict[str, Any]] = field(default_factory=list)
    sim_time: float = 0.0
    next_id: int = 1

    def handover(
        self,
        values: Mapping[str, Decimal],
        phase: Phase,
        parameter: str | None = None,
        comparison: int | None = None,
        trial: int | None = None,
        slot: int | None = None,
        attempt: int = 1,
    ) -> dict[str, Any]:
        """One handover (a failed practice handover is recorded and not repeated)."""
        return self._one(values, phase, parameter, comparison, trial, slot, attempt)

    def pair(
        self,
        values: Sequence[Mapping[str, Decimal]],
        phase: Phase,
        parameter: str,
        comparison: int | None = None,
        trial: int | None = None,
    ) -> int:
        """Both handovers of a pair, shown again from slot 1 after a failure (at most 3 times).

        Returns how many times the pair was shown.
        """
        for attempt in (1, 2, 3):
            rows = [
                self._one(v, phase, parameter, comparison, trial, slot, attempt)
                for slot, v in enumerate(values, start=1)
            ]
            if all(r["success"] for r in rows):
                break
        return attempt

    def _one(
        self,
        values: Mapping[str, Decimal],
        phase: Phase,
        parameter: str | None,
        comparison: int | None,
        trial: int | None,
        slot: int | None,
        attempt: int,
    ) -> dict[str, Any]:
        rng = self.rng
        hid = self.next_id
        self.next_id += 1
        timing = self.sim.person_timing(values, f"{phase}/{hid}")
        controls = self.protocol.controls(values)
        v, f = controls["v_max"], controls["f_min"]
        target = (controls["x"], controls["y"], controls["z"])
        robot = self.protocol.robot
        failure: str | None = None
        if rng.random() < FAILURE_RATE:
            failure = rng.choice(FAILURES)
        acts: list[tuple[str, str, float, float]] = []
        pick_end = robot.pick_delay + 1.0 + rng.uniform(0.0, 0.1)
        move_end = pick_end + 1.0 + rng.uniform(0.0, 0.1)
        acts += [("robot", "pick", 0.0, pick_end), ("robot", "move", pick_end, move_end)]
        distance = math.dist(robot.start, target)
        reach_end = move_end + distance / v + v / robot.max_acceleration
        acts.append(("robot", "reach", move_end, reach_end))
        if failure == "no_trajectory":
            retract_end = reach_end + 1.2
            acts += [
                ("robot", "retract", reach_end, retract_end),
                ("person", "wait", 0.0, retract_end),
            ]
            return self._record(
                values,
                phase,
                parameter,
                comparison,
                trial,
                slot,
                attempt,
                hid,
                acts,
                retract_end,
                failure,
                0.0,
            )
        person_start = max(move_end, reach_end - 0.3 + timing.reaction_time)
        person_reach_end = person_start + 0.45 / timing.reach_speed
        pull_end = person_reach_end + f / timing.pull_rate
        if failure == "no_release":
            pull_end = person_reach_end + robot.release_timeout
        acts += [
            ("person", "wait", 0.0, person_start),
            ("person", "reach", person_start, person_reach_end),
            ("person", "grasp_pull", person_reach_end, pull_end),
            ("robot", "wait", reach_end, pull_end),
        ]
        release_end = pull_end + robot.release_delay
        retract_end = release_end + 1.2 + rng.uniform(0.0, 0.1)
        restore_end = release_end + 0.5 / timing.carry_speed
        acts += [
            ("robot", "release", pull_end, release_end),
            ("robot", "retract", release_end, retract_end),
            ("person", "restore", release_end, restore_end),
        ]
        duration = max(retract_end, restore_end) + timing.rest_time
        acts.append(("person", "wait", restore_end, duration))
        force = f + rng.uniform(0.0, 1.0) if failure != "no_release" else 0.0
        return self._record(
            values,
            phase,
            parameter,
            comparison,
            trial,
            slot,
            attempt,
            hid,
            acts,
            duration,
            failure,
            force,
        )

    def _record(
        self,
        values: Mapping[str, Decimal],
        phase: Phase,
        parameter: str | None,
        comparison: int | None,
        trial: int | None,
        slot: int | None,
        attempt: int,
        hid: int,
        acts: Sequence[tuple[str, str, float, float]],
        duration: float,
        failure: str | None,
        force: float,
    ) -> dict[str, Any]:
        rng = self.rng
        active = {"robot": 0.0, "person": 0.0}
        for agent, activity, start, end in acts:
            if activity != "wait":
                active[agent] += end - start
            self.activities.append(
                {"handover": hid, "agent": agent, "activity": activity, "start": start, "end": end}
            )
        controls = self.protocol.controls(values)
        row = {
            "handover": hid,
            "phase": phase,
            "parameter": parameter,
            "comparison": comparison,
            "trial": trial,
            "slot": slot,
            "attempt": attempt,
            **{name: fmt(values[name]) for name in self.protocol.parameters},
            "success": failure is None,
            "failure": failure,
            "duration": duration,
            "sim_start": self.sim_time,
            "peak_speed": controls["v_max"] * rng.uniform(0.95, 1.0),
            "release_force": force,
            "reached_x": controls["x"] + rng.gauss(0.0, 0.002),
            "reached_y": controls["y"] + rng.gauss(0.0, 0.002),
            "reached_z": controls["z"] + rng.gauss(0.0, 0.002),
            "robot_active": active["robot"],
            "person_active": active["person"],
            "started_at": self.clock.isoformat(timespec="milliseconds"),
        }
        self.sim_time += duration
        self.clock += timedelta(seconds=duration + rng.uniform(2.0, 4.0))
        self.handovers.append(row)
        return row

    def wait(self, seconds: float) -> str:
        self.clock += timedelta(seconds=seconds)
        return self.clock.isoformat(timespec="milliseconds")


def _meta(
    protocol: Protocol, participant: str, seed: int, kind: Kind, session_format: int
) -> dict[str, Any]:
    record = protocol_record(protocol)
    if session_format == LEGACY_FORMAT:
        del record["text"]  # format 1 named its protocol file only
    elif session_format != FORMAT_VERSION:
        raise ValueError(f"session_format {session_format}: expected 1 or {FORMAT_VERSION}")
    elif not protocol.text:
        raise ValueError("the protocol has no text (load it with protocol.load_protocol)")
    return {
        "participant": participant,
        "kind": kind,
        "protocol": record,
        "opto_version": __version__,
        "seed": seed,
        "answers": ANSWERS,
        "reading": protocol.reading,
        "phase": "done",
    }


def write_participant(
    root: Path,
    protocol: Protocol,
    participant: str,
    seed: int,
    *,
    status: Status = "complete",
    stop_after: Phase | None = None,
    session_format: int = FORMAT_VERSION,
) -> Path:
    """One full synthetic session for `participant`; returns its folder.

    `stop_after` ("practice_before", "tuning", ...) ends the session after that phase, with
    `status` as given (e.g. "aborted"), to make an incomplete session. `session_format` 1
    writes a `session.json` as opto did before the protocol's text travelled with it.
    """
    rng = random.Random(f"synthetic/{seed}")
    sim = participant_mod.draw(protocol, seed)
    run = _Run(rng, sim, protocol, START + timedelta(days=seed % 365, minutes=seed % 480))
    choices: list[dict[str, Any]] = []
    tuned_rows: list[dict[str, Any]] = []
    evaluation: list[dict[str, Any]] = []
    values = protocol.practice_values()
    last = PHASES.index(stop_after) if stop_after else len(PHASES) - 1

    for n in range(1, protocol.practice_before + 1):
        run.handover(values, "practice_before", trial=n)
    if last >= 1:
        for name in protocol.order:
            state = algorithm.start(protocol.spec(name))
            first_handover = len(run.handovers)
            while not state.done:
                o1, o2 = state.pair
                k = state.comparisons + 1
                pair = [{**values, name: o1}, {**values, name: o2}]
                shown = run.pair(pair, "tuning", name, k)
                choice = sim.choose(name, o1, o2, f"{name}/{k}")
                base = {
                    "parameter": name,
                    "comparison": k,
                    "option_1": fmt(o1),
                    "option_2": fmt(o2),
                    "shown": shown,
                }
                if rng.random() < UNDO_RATE:
                    wrong = 3 - choice if choice else rng.choice((1, 2))
                    mistaken = {
                        **base,
                        "action": "choose",
                        "choice": wrong,
                        "chosen": fmt(o1 if wrong == 1 else o2),
                        "response_time": rng.uniform(1.0, 4.0),
                        "answered_at": run.wait(3.0),
                    }
                    choices.append(mistaken)
                    choices.append({**mistaken, "action": "undo", "answered_at": run.wait(2.0)})
                choices.append(
                    {
                        **base,
                        "action": "choose",
                        "choice": choice,
                        "chosen": "" if choice == 0 else fmt(o1 if choice == 1 else o2),
                        "response_time": rng.uniform(1.5, 6.0),
                        "answered_at": run.wait(rng.uniform(2.0, 7.0)),
                    }
                )
                state = state.choose(choice)
            values = {**values, name: state.result}
            tuned_rows.append(
                {
                    "parameter": name,
                    "value": fmt(state.result),
                    "comparisons": state.comparisons,
                    "stop_reason": state.stop_reason,
                    "reading": protocol.reading,
                    "handovers": len(run.handovers) - first_handover,
                    "seconds": sum(h["duration"] for h in run.handovers[first_handover:])
                    + sum(c["response_time"] for c in choices if c["parameter"] == name),
                }
            )
    if last >= 2:
        for n in range(1, protocol.practice_after + 1):
            run.handover(values, "practice_after", trial=n)
    if last >= 3:
        evaluation = _evaluate(run, protocol, values, rng, seed)

    meta = _meta(protocol, participant, seed, "full", session_format)
    with SessionWriter.create(root / participant, meta, tuple(protocol.parameters)) as w:
        _append(w, HANDOVERS, run.handovers)
        _append(w, ACTIVITIES, run.activities)
        _append(w, CHOICES, choices)
        _append(w, TUNED, tuned_rows)
        _append(w, EVALUATION, evaluation)
        w.update(status=status, phase=stop_after or "done", format=session_format)
        return w.path


def _append(writer: SessionWriter, table: str, rows: Sequence[Mapping[str, Any]]) -> None:
    """Rows with exactly the table's columns (`SessionWriter.schemas`), in one write."""
    expected = set(writer.schemas[table])
    for row in rows[:1]:
        if set(row) != expected:
            raise ValueError(f"{table}: synthetic rows have {sorted(row)}, not {sorted(expected)}")
    writer.append_many(table, rows)


def _evaluate(
    run: _Run,
    protocol: Protocol,
    tuned: Mapping[str, Decimal],
    rng: random.Random,
    seed: int,
) -> list[dict[str, Any]]:
    """The evaluation's rows: the trials the session's `seed` draws, as a session runs them
    (`plan.evaluation_trials`: order, side shown, a move's direction), answered by the
    simulated participant."""
    rows: list[dict[str, Any]] = []
    for trial in evaluation_trials(protocol, tuned, seed):
        number, name = trial.number, trial.parameter
        value, moved, tuned_slot = trial.tuned_value, trial.moved_value, trial.tuned_slot
        pair = [{**tuned, name: option} for option in trial.values_by_slot]
        run.pair(pair, "evaluation", name, None, number)
        answer = run.sim.identify(name, value, moved, tuned_slot, f"{number}")
        rows.append(
            {
                "trial": number,
                "parameter": name,
                "offset_steps": fmt((moved - value) / protocol.parameters[name].step),
                "tuned_value": fmt(value),
                "moved_value": fmt(moved),
                "tuned_slot": tuned_slot,
                "answer": answer,
                "correct": answer == tuned_slot,
                "response_time": rng.uniform(1.0, 5.0),
                "answered_at": run.wait(rng.uniform(3.0, 8.0)),
            }
        )
    return rows


def write_evaluation_session(
    root: Path,
    protocol: Protocol,
    participant: str,
    seed: int,
    tuned: Mapping[str, Decimal],
    source_session: str = "S1",
    session_format: int = FORMAT_VERSION,
) -> Path:
    """A complete `kind` "evaluation" session (as `opto evaluate` writes) at the tuned values."""
    rng = random.Random(f"synthetic-evaluation/{seed}")
    sim = participant_mod.draw(protocol, seed)
    run = _Run(rng, sim, protocol, START + timedelta(days=seed % 365 + 7))
    rows = _evaluate(run, protocol, tuned, rng, seed)
    meta = {
        **_meta(protocol, participant, seed, "evaluation", session_format),
        "tuned": {name: fmt(v) for name, v in tuned.items()},
        "source_session": source_session,
    }
    with SessionWriter.create(root / participant, meta, tuple(protocol.parameters)) as w:
        _append(w, HANDOVERS, run.handovers)
        _append(w, ACTIVITIES, run.activities)
        _append(w, EVALUATION, rows)
        w.update(status="complete", format=session_format)
        return w.path


def write_questionnaires(
    root: Path,
    instruments: Instruments,
    participant: str,
    seed: int,
    skip: Sequence[str] = (),
) -> Path:
    """Synthetic answers to every instrument: one leaning per person and instrument, plus noise.

    Items listed in `skip` are left unanswered.
    """
    rng = random.Random(f"synthetic-questionnaire/{seed}")
    answers: list[QuestionnaireAnswer] = []
    for inst in instruments.instruments.values():
        span = inst.maximum - inst.minimum
        lean = rng.uniform(0.35, 0.9)
        for item in inst.items:
            level = min(max(lean + rng.gauss(0.0, 0.15), 0.0), 1.0)
            score = inst.minimum + round(level * span)
            if item.reverse:
                score = inst.minimum + inst.maximum - score
            if item.id not in skip:
                answers.append(
                    QuestionnaireAnswer(participant, inst.when, inst.name, item.id, score)
                )
    path = Path()
    given = {a.instrument for a in answers}  # recorded first, as an import does
    scales = {n: i.scale() for n, i in instruments.instruments.items() if n in given}
    record_scales(root / participant, scales)
    for when in WHENS:
        rows = storage_rows([a for a in answers if a.when == when], "import")
        if rows:
            path = append_questionnaire(root / participant, rows)
    return path


def write_study(
    root: Path,
    protocol: Protocol,
    participants: int,
    *,
    seed: int = 0,
    instruments: Instruments | None = None,
    prefix: str = "P",
) -> list[Path]:
    """`participants` complete synthetic sessions (P001, P002, ...), with questionnaires."""
    width = max(2, len(str(participants)))
    paths = []
    for n in range(1, participants + 1):
        pid = f"{prefix}{n:0{width}d}"
        paths.append(write_participant(root, protocol, pid, seed + n))
        if instruments is not None:
            write_questionnaires(root, instruments, pid, seed + n)
    return paths
