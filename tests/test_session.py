"""The session runner with a stand-in robot: the protocol's flow, every answer, pause and resume,
failed handovers, and that no session is ever clobbered. The real simulated Sawyer runs the same
runner in test_session_e2e.py."""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from opto_cli import algorithm
from opto_cli import rows as typed
from opto_cli.decimals import parse
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.rows import Choice
from opto_cli.session import run_session, storage
from opto_cli.session.answers import FileAnswers, SimulatedAnswers
from opto_cli.session.plan import effective_choices
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot


def rows(path: Path, table: str) -> list[dict[str, str]]:
    with (path / table).open(newline="") as handle:
        return list(csv.DictReader(handle))


def records(choices: list[dict[str, str]]) -> list[Choice]:
    """choices.csv's rows as the plan reads them (typed)."""
    return typed.parse(Choice, [list(row.values()) for row in choices])


def simulate(protocol: Protocol, data_dir: Path, pid: str = "P01", seed: int = 1, **kw):
    person = participant.draw(protocol, seed)
    robot = kw.pop("robot", FakeRobot())
    return run_session(
        protocol,
        data_dir,
        pid,
        lambda skip: SimulatedAnswers(person),
        seed=seed,
        robot_factory=robot,
        **kw,
    )


def scripted(protocol: Protocol, data_dir: Path, lines: list[str], pid: str = "P01", **kw):
    path = data_dir.parent / f"{pid}-answers.txt"
    path.write_text("\n".join(lines) + "\n")
    robot = kw.pop("robot", FakeRobot())
    return run_session(
        protocol,
        data_dir,
        pid,
        lambda skip: FileAnswers(path, skip),
        seed=kw.pop("seed", 3),
        robot_factory=robot,
        **kw,
    )


def consistent_answers(protocol: Protocol, ideal: dict[str, str]) -> list[str]:
    """The file a participant with these ideals would produce (then 5 evaluation answers)."""
    lines = []
    for name in protocol.order:
        state = algorithm.walk_ideal(protocol.spec(name), parse(ideal[name]))
        lines += [str(c) for c in state.choices]
    return lines + ["1", "2", "1", "2", "1"]


IDEAL = {"v_max": "0.6", "x": "0.95", "y": "0", "z": "0.2", "f_min": "13"}


def test_a_simulated_session_runs_the_whole_protocol(protocol: Protocol, data_dir: Path) -> None:
    outcome = simulate(protocol, data_dir)
    assert outcome.status == "complete"
    path = outcome.info.path
    assert path == data_dir / "P01" / "S1"
    meta = storage.read_meta(path)
    assert (meta["status"], meta["phase"], meta["answers"]) == ("complete", "done", "simulated")
    assert meta["protocol"]["sha256"] == protocol.sha256
    handovers = rows(path, "handovers.csv")
    phases = Counter(r["phase"] for r in handovers)
    assert phases["practice_before"] == 5 and phases["practice_after"] == 5
    assert phases["evaluation"] == 10
    tuned = rows(path, "tuned.csv")
    assert [r["parameter"] for r in tuned] == list(protocol.order)
    choices = rows(path, "choices.csv")
    total = 0
    for r in tuned:
        effective = effective_choices(records(choices), r["parameter"])
        state = algorithm.replay(protocol.spec(r["parameter"]), effective)
        assert state.done and parse(r["value"]) == state.result
        assert int(r["comparisons"]) == len(effective) == state.comparisons
        total += len(effective)
    assert phases["tuning"] == 2 * total
    assert len(rows(path, "evaluation.csv")) == 5
    # every handover's activities are there, numbered like the handovers
    activity_ids = {r["handover"] for r in rows(path, "activities.csv")}
    assert activity_ids == {r["handover"] for r in handovers}
    # practice after tuning runs at the tuned values
    after = [r for r in handovers if r["phase"] == "practice_after"]
    for r in tuned:
        assert {parse(h[r["parameter"]]) for h in after} == {parse(r["value"])}


def test_the_same_seed_gives_the_same_session(protocol: Protocol, tmp_path: Path) -> None:
    a = simulate(protocol, tmp_path / "a").info.path
    b = simulate(protocol, tmp_path / "b").info.path
    for table in ("choices.csv", "tuned.csv", "evaluation.csv"):
        strip = lambda rs: [{k: v for k, v in r.items() if k not in ("answered_at",)} for r in rs]
        assert strip(rows(a, table)) == strip(rows(b, table))


def test_scripted_answers_reach_the_ideal(protocol: Protocol, data_dir: Path) -> None:
    outcome = scripted(protocol, data_dir, consistent_answers(protocol, IDEAL))
    assert outcome.status == "complete"
    tuned = {r["parameter"]: parse(r["value"]) for r in rows(outcome.info.path, "tuned.csv")}
    for name in protocol.order:
        assert tuned[name] == algorithm.walk_ideal(protocol.spec(name), parse(IDEAL[name])).result
    evaluation = rows(outcome.info.path, "evaluation.csv")
    assert [r["answer"] for r in evaluation] == ["1", "2", "1", "2", "1"]
    assert all(r["correct"] == str(r["answer"] == r["tuned_slot"]).lower() for r in evaluation)


def test_undo_asks_the_pair_again_and_is_logged(protocol: Protocol, data_dir: Path) -> None:
    answers = consistent_answers(protocol, IDEAL)
    first = answers[0]
    wrong = "1" if first == "2" else "2"
    # a mistyped first choice, undone, then the real one; an undo with nothing to undo is ignored
    lines = ["u", wrong, "u", *answers]
    outcome = scripted(protocol, data_dir, lines)
    assert outcome.status == "complete"
    choices = rows(outcome.info.path, "choices.csv")
    assert [(r["action"], r["choice"]) for r in choices[:3]] == [
        ("choose", wrong),
        ("undo", wrong),
        ("choose", first),
    ]
    assert choices[1]["comparison"] == choices[0]["comparison"] == "1"
    # the undone pair was asked again without running it again
    v_max = [r for r in rows(outcome.info.path, "handovers.csv") if r["parameter"] == "v_max"]
    assert sum(1 for r in v_max if r["comparison"] == "1") == 2
    tuned = {r["parameter"]: parse(r["value"]) for r in rows(outcome.info.path, "tuned.csv")}
    assert (
        tuned["v_max"] == algorithm.walk_ideal(protocol.spec("v_max"), parse(IDEAL["v_max"])).result
    )


def test_after_an_undo_the_next_pair_is_shown_whole(protocol: Protocol, data_dir: Path) -> None:
    # 2 then undo: comparison 2 was shown as (0.8, 0.45); after choosing 1 it is (0.1, 0.45),
    # which shares 0.45 in slot 2 but must still be shown from slot 1
    outcome = scripted(protocol, data_dir, ["2", "u", "1", "p"])
    comparison_2 = [
        (r["slot"], r["attempt"], r["v_max"])
        for r in rows(outcome.info.path, "handovers.csv")
        if r["phase"] == "tuning" and r["comparison"] == "2"
    ]
    assert comparison_2 == [
        ("1", "1", "0.8"),
        ("2", "1", "0.45"),
        ("1", "2", "0.1"),
        ("2", "2", "0.45"),
    ]


def test_show_again_runs_the_pair_again(protocol: Protocol, data_dir: Path) -> None:
    answers = consistent_answers(protocol, IDEAL)
    outcome = scripted(protocol, data_dir, ["r", *answers])
    path = outcome.info.path
    first_pair = [
        r
        for r in rows(path, "handovers.csv")
        if r["phase"] == "tuning" and r["comparison"] == "1" and r["parameter"] == "v_max"
    ]
    assert [(r["slot"], r["attempt"]) for r in first_pair] == [
        ("1", "1"),
        ("2", "1"),
        ("1", "2"),
        ("2", "2"),
    ]
    assert rows(path, "choices.csv")[0]["shown"] == "2"
    assert [e["event"] for e in rows(path, "events.csv")].count("repeat") == 1


def test_pause_and_resume_with_the_same_file(
    protocol: Protocol, data_dir: Path, tmp_path: Path
) -> None:
    answers = consistent_answers(protocol, IDEAL)
    lines = [*answers[:4], "p", *answers[4:]]
    first = scripted(protocol, data_dir, lines)
    assert first.status == "paused"
    assert storage.read_meta(first.info.path)["status"] == "paused"
    assert "--resume" in first.message
    resumed = scripted(protocol, data_dir, lines, resume=True)
    assert resumed.status == "complete"
    assert resumed.info.path == first.info.path
    straight = scripted(protocol, tmp_path / "straight", answers)
    for table in ("choices.csv", "tuned.csv", "evaluation.csv"):
        keep = lambda rs: [
            (
                r.get("parameter"),
                r.get("comparison"),
                r.get("choice"),
                r.get("value"),
                r.get("answer"),
            )
            for r in rs
        ]
        assert keep(rows(resumed.info.path, table)) == keep(rows(straight.info.path, table))
    assert len(rows(resumed.info.path, "handovers.csv")) == len(
        rows(straight.info.path, "handovers.csv")
    )


def test_a_file_that_runs_out_pauses_with_a_clear_message(
    protocol: Protocol, data_dir: Path
) -> None:
    answers = consistent_answers(protocol, IDEAL)
    with pytest.raises(OptoError, match="ran out after 3 answers") as info:
        scripted(protocol, data_dir, answers[:3])
    assert "--resume" in (info.value.hint or "")
    path = data_dir / "P01" / "S1"
    assert storage.read_meta(path)["status"] == "paused"
    done = scripted(protocol, data_dir, answers, resume=True)
    assert done.status == "complete"
    assert len(rows(path, "choices.csv")) == len(answers) - 5


def test_a_bad_line_in_the_answers_file(protocol: Protocol, data_dir: Path) -> None:
    with pytest.raises(OptoError, match=r"line 2: 'yes' is not an answer"):
        scripted(protocol, data_dir, ["1", "yes"])


def no_preference_answers(protocol: Protocol) -> list[str]:
    """A participant who never feels a difference: 0 at every pair, then the evaluation."""
    lines = []
    for name in protocol.order:
        state = algorithm.start(protocol.spec(name))
        while not state.done:
            state = state.choose(0)
            lines.append("0")
    return lines + ["1", "2", "1", "2", "1"]


def test_no_preference_is_recorded_as_its_own_answer(protocol: Protocol, data_dir: Path) -> None:
    answers = no_preference_answers(protocol)
    outcome = scripted(protocol, data_dir, answers)
    assert outcome.status == "complete"
    path = outcome.info.path
    choices = rows(path, "choices.csv")
    assert {r["choice"] for r in choices} == {"0"}  # never turned into a 1 or a 2
    assert {r["chosen"] for r in choices} == {""}  # neither option was chosen
    tuned = {r["parameter"]: r for r in rows(path, "tuned.csv")}
    for name in protocol.order:  # the incumbent kept every time: the minimum
        assert parse(tuned[name]["value"]) == protocol.parameters[name].minimum
        state = algorithm.replay(protocol.spec(name), effective_choices(records(choices), name))
        assert tuned[name]["comparisons"] == str(state.comparisons)
        assert tuned[name]["stop_reason"] == state.stop_reason == "converged"


def test_no_preference_undone_resumed_and_repeated(
    protocol: Protocol, data_dir: Path, tmp_path: Path
) -> None:
    answers = consistent_answers(protocol, IDEAL)
    mixed = [answers[0], "0", "u", "r", "0", "1", "p", "0"]
    first = scripted(protocol, data_dir, mixed)
    assert first.status == "paused"
    choices = rows(first.info.path, "choices.csv")
    assert [(r["action"], r["choice"], r["chosen"]) for r in choices[1:3]] == [
        ("choose", "0", ""),
        ("undo", "0", ""),  # the undo row repeats the 0 it cancels
    ]
    assert effective_choices(records(choices), "v_max") == [int(answers[0]), 0, 1]
    events = [(e["event"], e["answer"]) for e in rows(first.info.path, "events.csv")]
    assert ("repeat", "r") in events
    # resumed from the same file: the 0s replay, and the walk goes on where it stood; the rest
    # of the file answers 0 to the end of every walk
    rest = []
    for name in protocol.order:
        state = algorithm.replay(protocol.spec(name), effective_choices(records(choices), name))
        while not state.done:
            state = state.choose(0)
            rest.append("0")
    rest = rest[1:]  # the 0 after the p is in the file already
    lines = [*mixed, *rest, "1", "2", "1", "2", "1"]
    resumed = scripted(protocol, data_dir, lines, resume=True)
    assert resumed.status == "complete"
    straight = scripted(protocol, tmp_path / "straight", [x for x in lines if x != "p"])
    keep = lambda rs: [(r["parameter"], r["action"], r["choice"], r["chosen"]) for r in rs]
    assert keep(rows(resumed.info.path, "choices.csv")) == keep(
        rows(straight.info.path, "choices.csv")
    )
    tuned = lambda path: [
        (r["parameter"], r["value"], r["comparisons"]) for r in rows(path, "tuned.csv")
    ]
    assert tuned(resumed.info.path) == tuned(straight.info.path)


def test_a_simulated_participant_answers_no_preference_when_the_protocol_allows_it(
    protocol: Protocol, data_dir: Path, tmp_path: Path
) -> None:
    from opto_cli.protocol import load_protocol
    from opto_cli.simulation import algorithm_study

    text = protocol.path.read_text()
    path = tmp_path / "no-preference.toml"
    path.write_text(
        text.replace("[participant.choice]\n", "[participant.choice]\nno_preference = true\n")
    )
    allowing = load_protocol(path)
    outcome = simulate(allowing, data_dir, seed=2)
    assert outcome.status == "complete"
    choices = rows(outcome.info.path, "choices.csv")
    zeros = [r for r in choices if r["choice"] == "0"]
    assert zeros and all(r["chosen"] == "" for r in zeros)
    person = participant.draw(allowing, 2)
    tuned = {r["parameter"]: r["value"] for r in rows(outcome.info.path, "tuned.csv")}
    for name in allowing.order:  # the session answered through the same path as the study
        walk = algorithm_study.tune(allowing, person, name, allowing.reading)
        assert effective_choices(records(choices), name) == list(walk.choices)
        assert parse(tuned[name]) == walk.result
    # the paper's protocol (the switch absent): the same person keeps option 1 instead
    forced = simulate(protocol, tmp_path / "forced", seed=2)
    assert "0" not in {r["choice"] for r in rows(forced.info.path, "choices.csv")}


def test_no_preference_in_the_evaluation_is_refused_with_its_line(
    protocol: Protocol, data_dir: Path
) -> None:
    answers = consistent_answers(protocol, IDEAL)
    tuning = answers[:-5]
    with pytest.raises(OptoError, match=rf"line {len(tuning) + 2}: 0 \(no preference\)") as info:
        scripted(protocol, data_dir, [*tuning, "1", "0", "2", "1", "2"])
    assert "1 or 2" in (info.value.hint or "") and "--resume" in (info.value.hint or "")
    path = data_dir / "P01" / "S1"
    assert storage.read_meta(path)["status"] == "paused"
    assert len(rows(path, "evaluation.csv")) == 1  # the trial before it stands
    done = scripted(protocol, data_dir, [*tuning, "1", "1", "2", "1", "2"], resume=True)
    assert done.status == "complete"


def test_a_failed_tuning_handover_repeats_the_pair(protocol: Protocol, data_dir: Path) -> None:
    seen: set[str] = set()

    def fail_once_at_08(params, seed) -> bool:  # the first time 0.8 m/s is run
        key = f"{params['v_max']}"
        if params["v_max"] == 0.8 and key not in seen:
            seen.add(key)
            return True
        return False

    outcome = simulate(protocol, data_dir, robot=FakeRobot(fail_once_at_08))
    path = outcome.info.path
    first_pair = [
        r
        for r in rows(path, "handovers.csv")
        if r["phase"] == "tuning" and r["parameter"] == "v_max" and r["comparison"] == "1"
    ]
    assert [(r["slot"], r["attempt"], r["success"]) for r in first_pair] == [
        ("1", "1", "true"),
        ("2", "1", "false"),
        ("1", "2", "true"),
        ("2", "2", "true"),
    ]
    assert first_pair[1]["failure"] == "no_release"
    events = [e["event"] for e in rows(path, "events.csv")]
    assert "failed" in events and "gave_up" not in events
    assert outcome.status == "complete"


def test_a_failed_practice_handover_is_run_again(protocol: Protocol, data_dir: Path) -> None:
    """Issue 31.8: a failed practice handover counted as one of the five."""
    calls = {"n": 0}

    def fail_the_second(params, seed) -> bool:
        calls["n"] += 1
        return calls["n"] == 2

    outcome = simulate(protocol, data_dir, robot=FakeRobot(fail_the_second))
    practice = [
        r for r in rows(outcome.info.path, "handovers.csv") if r["phase"] == "practice_before"
    ]
    assert [(r["trial"], r["attempt"], r["success"]) for r in practice] == [
        ("1", "1", "true"),
        ("2", "1", "false"),
        ("2", "2", "true"),
        ("3", "1", "true"),
        ("4", "1", "true"),
        ("5", "1", "true"),
    ]
    assert outcome.status == "complete"


def test_a_pair_that_keeps_failing_is_asked_anyway(protocol: Protocol, data_dir: Path) -> None:
    outcome = simulate(protocol, data_dir, robot=FakeRobot(lambda p, s: p["v_max"] == 0.8))
    path = outcome.info.path
    events = [e["event"] for e in rows(path, "events.csv")]
    assert events.count("gave_up") >= 1
    assert outcome.status == "complete"
    practice_failures = [
        r
        for r in rows(path, "handovers.csv")
        if r["phase"].startswith("practice") and r["success"] == "false"
    ]
    assert practice_failures == []


def test_a_crash_resumes_without_duplicates(protocol: Protocol, tmp_path: Path) -> None:
    class Crash(Exception):
        pass

    calls = {"n": 0}

    def crash_at_20(params, seed) -> bool:
        calls["n"] += 1
        if calls["n"] == 20:
            raise Crash
        return False

    with pytest.raises(Crash):
        simulate(protocol, tmp_path / "d", robot=FakeRobot(crash_at_20))
    path = tmp_path / "d" / "P01" / "S1"
    assert storage.read_meta(path)["status"] == "paused"
    assert len(rows(path, "handovers.csv")) == 19
    resumed = simulate(protocol, tmp_path / "d", resume=True)
    straight = simulate(protocol, tmp_path / "s")
    for table in ("choices.csv", "tuned.csv", "evaluation.csv", "handovers.csv"):
        drop = ("answered_at", "started_at")
        clean = lambda rs: [{k: v for k, v in r.items() if k not in drop} for r in rs]
        assert clean(rows(resumed.info.path, table)) == clean(rows(straight.info.path, table)), (
            table
        )


def test_participant_ids_are_checked(protocol: Protocol, data_dir: Path) -> None:
    for bad in ("../x", "", "a b", "x/y", ".hidden", "P07;rm"):
        with pytest.raises(OptoError, match="participant id"):
            simulate(protocol, data_dir, pid=bad)
    assert not data_dir.exists() or not any(data_dir.iterdir())


def test_two_runs_on_one_participant_are_refused(protocol: Protocol, data_dir: Path) -> None:
    with storage.ParticipantLock(data_dir / "P01"), pytest.raises(OptoError, match="in use"):
        simulate(protocol, data_dir)


def test_an_unfinished_session_must_be_resumed_or_replaced(
    protocol: Protocol, data_dir: Path
) -> None:
    scripted(protocol, data_dir, ["1", "p"])
    with pytest.raises(OptoError, match="unfinished session S1") as info:
        scripted(protocol, data_dir, ["1"])
    assert "--resume" in (info.value.hint or "") and "--new-session" in (info.value.hint or "")
    fresh = simulate(protocol, data_dir, new_session=True)
    assert fresh.info.session == "S2"
    assert storage.read_meta(data_dir / "P01" / "S1")["status"] == "aborted"
    with pytest.raises(OptoError, match="no unfinished session"):
        simulate(protocol, data_dir, resume=True)


def test_a_complete_session_is_never_overwritten(protocol: Protocol, data_dir: Path) -> None:
    first = simulate(protocol, data_dir).info.path
    before = {p.name: p.read_bytes() for p in first.iterdir()}
    second = simulate(protocol, data_dir, new_session=True, reason="the robot was recalibrated")
    assert second.info.session == "S2"
    assert second.info.meta["new_session"] == {
        "after": ["S1"],
        "reason": "the robot was recalibrated",
    }
    assert {p.name: p.read_bytes() for p in first.iterdir()} == before


def test_a_finished_participant_is_not_tuned_again_unless_asked(
    protocol: Protocol, data_dir: Path
) -> None:
    simulate(protocol, data_dir)
    with pytest.raises(OptoError, match="P01 already has a complete tuning: S1") as caught:
        simulate(protocol, data_dir, seed=2)
    assert "--new-session" in (caught.value.hint or "")
    assert "opto evaluate --participant P01" in (caught.value.hint or "")
    assert [p.name for p in (data_dir / "P01").iterdir() if p.is_dir()] == ["S1"]


def test_an_id_that_differs_only_in_case_is_refused(protocol: Protocol, data_dir: Path) -> None:
    simulate(protocol, data_dir, pid="P01")
    for kind in ("full", "evaluation"):
        with pytest.raises(OptoError, match="p01 differs only in case from the existing") as e:
            simulate(protocol, data_dir, pid="p01", kind=kind, new_session=True)
        assert "Use P01" in (e.value.hint or "")
    assert sorted(p.name for p in data_dir.iterdir()) == ["P01"]


def test_resume_refuses_another_protocol_or_seed(
    protocol: Protocol, data_dir: Path, tmp_path: Path
) -> None:
    from opto_cli.protocol import load_protocol

    scripted(protocol, data_dir, ["1", "p"])
    other_file = tmp_path / "other.toml"
    other_file.write_text(protocol.path.read_text().replace("before = 5", "before = 4"))
    with pytest.raises(OptoError, match="different protocol"):
        scripted(load_protocol(other_file), data_dir, ["1"], resume=True)
    with pytest.raises(OptoError, match="--seed 3, not 4"):
        scripted(protocol, data_dir, ["1"], resume=True, seed=4)


def test_evaluate_runs_the_evaluation_on_the_latest_tuning(
    protocol: Protocol, data_dir: Path
) -> None:
    with pytest.raises(OptoError, match="no participant P01"):
        simulate(protocol, data_dir, kind="evaluation")
    assert not (data_dir / "P01").exists()  # a mistyped id leaves no folder or lock behind
    full = simulate(protocol, data_dir)
    tuned = {r["parameter"]: r["value"] for r in rows(full.info.path, "tuned.csv")}
    evaluation = simulate(protocol, data_dir, kind="evaluation", seed=5)
    assert evaluation.status == "complete"
    meta = storage.read_meta(evaluation.info.path)
    assert (meta["kind"], meta["source_session"], meta["tuned"]) == ("evaluation", "S1", tuned)
    handovers = rows(evaluation.info.path, "handovers.csv")
    assert {r["phase"] for r in handovers} == {"evaluation"} and len(handovers) == 10
    trials = rows(evaluation.info.path, "evaluation.csv")
    assert [t["tuned_value"] for t in trials] == [tuned[t["parameter"]] for t in trials]


def test_the_script_read_aloud_is_on_a_simulated_sessions_clock(
    protocol: Protocol, data_dir: Path
) -> None:
    """The experimenter reads each phase's script (and each parameter's sentence) aloud before
    its first handover: at `speaking_rate` words a minute, that time is on the session clock."""
    rate, reset = protocol.population.speaking_rate, protocol.population.reset_time
    assert rate > 0

    def read(text: str) -> float:
        return 60 * len(text.split()) / rate

    handovers = rows(simulate(protocol, data_dir).info.path, "handovers.csv")
    first = handovers[0]
    assert float(first["sim_start"]) == pytest.approx(
        read(protocol.scripts["practice_before"]), abs=0.01
    )
    last_practice = [h for h in handovers if h["phase"] == "practice_before"][-1]
    first_tuning = next(h for h in handovers if h["phase"] == "tuning")
    gap = float(first_tuning["sim_start"]) - (
        float(last_practice["sim_start"]) + float(last_practice["duration"]) + reset
    )
    say = f"We are now tuning {protocol.parameters[first_tuning['parameter']].say}."
    assert gap == pytest.approx(read(protocol.scripts["tuning"]) + read(say), abs=0.01)


class ByHand(FakeRobot):
    """A fake of the manual robot: another kind of robot than the simulated Sawyer."""

    name = "the experimenter (by hand)"
    backend = "manual"


class ByServer(FakeRobot):
    """A fake of a robot server: its address recorded in the run, as `RemoteRobot` does."""

    name = "a lab's arm"
    backend = "tcp"

    def provenance(self) -> dict[str, Any]:
        return {**super().provenance(), "address": "tcp://10.0.0.7:5757"}


LAB_ROBOTS = [
    (ByHand, "S1 ran on the experimenter (by hand) (manual)", "--robot manual"),
    (ByServer, "S1 ran on a lab's arm (tcp)", "--robot tcp://10.0.0.7:5757"),
]
"""The corpus of resumes without --robot (issue 31.2): the 2 robots that are not the default."""


@pytest.mark.parametrize(("robot", "said", "hint"), LAB_ROBOTS, ids=["manual", "tcp"])
def test_a_resume_never_switches_the_robot_without_a_word(
    protocol: Protocol, data_dir: Path, robot: type[FakeRobot], said: str, hint: str
) -> None:
    assert len(LAB_ROBOTS) == 2
    answers = consistent_answers(protocol, IDEAL)
    lines = [*answers[:4], "p", *answers[4:]]
    first = scripted(protocol, data_dir, lines, robot=robot())
    assert first.status == "paused"
    with pytest.raises(OptoError) as caught:
        scripted(protocol, data_dir, lines, resume=True)  # --robot left at its default
    assert said in str(caught.value)
    assert hint in (caught.value.hint or "")
    assert [r["backend"] for r in storage.read_meta(first.info.path)["runs"]] == [robot.backend]
    resumed = scripted(protocol, data_dir, lines, resume=True, robot=robot())
    assert resumed.status == "complete"


def test_an_r_is_for_the_pair_it_was_typed_at_not_the_one_an_undo_brings(
    protocol: Protocol, data_dir: Path
) -> None:
    # 2, r (for comparison 2's (0.8, 0.45)), u, 1: comparison 2 is now (0.1, 0.45), shown once
    outcome = scripted(protocol, data_dir, ["2", "r", "u", "1", "p"])
    path = outcome.info.path
    comparison_2 = [
        (r["slot"], r["attempt"], r["v_max"])
        for r in rows(path, "handovers.csv")
        if r["phase"] == "tuning" and r["comparison"] == "2"
    ]
    assert comparison_2 == [
        ("1", "1", "0.8"),
        ("2", "1", "0.45"),
        ("1", "2", "0.8"),
        ("2", "2", "0.45"),
        ("1", "3", "0.1"),
        ("2", "3", "0.45"),
    ]
    undo = [e for e in rows(path, "events.csv") if e["event"] == "undo"]
    assert [(e["phase"], e["parameter"], e["comparison"], e["answer"]) for e in undo] == [
        ("tuning", "v_max", "1", "")
    ]


UNDO_AFTER_REPEAT = [
    ["2", "r", "u", "1", "p"],  # the issue's: the r was for the undone pair
    ["2", "r", "1", "u", "r", "p"],
    ["r", "2", "u", "r", "1", "p"],
    ["1", "2", "r", "u", "u", "2", "p"],
    ["1", "r", "u", "r", "2", "r", "p"],
]
"""The corpus of undos after a repeat (issue 31.1): 5 answer files, each an `r` before or
after a `u`."""


@pytest.mark.parametrize("lines", UNDO_AFTER_REPEAT, ids=["".join(c) for c in UNDO_AFTER_REPEAT])
def test_a_pair_runs_again_only_when_an_r_asks_for_it(
    protocol: Protocol, data_dir: Path, lines: list[str]
) -> None:
    """Each choice puts up a pair (shown once), each `r` shows the pair on show again, and an
    undo goes back to the pair it asks about without running it: the tuning's handovers are
    two for the first pair and two per choice and per `r`, none for a `u`."""
    assert len(UNDO_AFTER_REPEAT) == 5
    outcome = scripted(protocol, data_dir, lines)
    assert outcome.status == "paused"
    tuning = [r for r in rows(outcome.info.path, "handovers.csv") if r["phase"] == "tuning"]
    chosen = sum(line in ("0", "1", "2") for line in lines)
    assert len(tuning) == 2 * (1 + chosen + lines.count("r")), [
        (r["comparison"], r["slot"], r["attempt"]) for r in tuning
    ]
    undone = [e for e in rows(outcome.info.path, "events.csv") if e["event"] == "undo"]
    assert len(undone) == lines.count("u")


def test_an_r_after_an_undo_back_to_the_same_pair_still_shows_it_again(
    protocol: Protocol, data_dir: Path
) -> None:
    # 2, r at comparison 2 (0.8, 0.45) shown twice; 1, u: comparison 2 again, the same pair,
    # asked without a rerun; r: shown a third time; the resumed file reads on where it stopped
    lines = ["2", "r", "1", "u", "r", "p", "1"]
    first = scripted(protocol, data_dir, lines)
    assert first.status == "paused"
    again = scripted(protocol, data_dir, [*lines, "p"], resume=True)
    comparison_2 = [
        (r["slot"], r["attempt"], r["v_max"])
        for r in rows(again.info.path, "handovers.csv")
        if r["phase"] == "tuning" and r["comparison"] == "2"
    ]
    assert [a for _, a, _ in comparison_2] == ["1", "1", "2", "2", "3", "3"]
    assert {v for _, _, v in comparison_2} == {"0.8", "0.45"}
