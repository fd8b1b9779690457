"""Simulated cohorts: ids and seeds, skipping finished participants, failures kept apart, and one
real 4-participant cohort on the simulated Sawyer read by `opto analyze`."""

from __future__ import annotations

import functools
import os
import shutil
from decimal import Decimal
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import Protocol
from opto_cli.session import storage
from opto_cli.simulation import algorithm_study, cohort
from opto_cli.simulation.participant import draw, seed_for

from .cohort_fakes import fake_runner, pid_runner
from .conftest import PROCESS_COHORT_ARGS, StudyOut

runner = CliRunner()


def test_members_are_numbered_and_seeded_from_the_cohort_seed() -> None:
    members = cohort.members(3, seed=1)
    assert [m.participant for m in members] == ["SIM001", "SIM002", "SIM003"]
    assert [m.seed for m in members] == [seed_for(1, i) for i in range(3)]
    assert cohort.members(1000, 1)[-1].participant == "SIM1000"
    assert cohort.members(1000, 1)[0].participant == "SIM0001"


@pytest.mark.slow
def test_a_failing_participant_does_not_stop_the_others(protocol, tmp_path) -> None:
    heard: list[str] = []
    results = cohort.run_cohort(
        protocol,
        tmp_path,
        cohort.members(5, 1),
        workers=2,
        on_result=lambda r: heard.append(r.participant),
        runner=fake_runner,
    )
    by_id = {r.participant: r for r in results}
    assert [r.participant for r in results] == ["SIM001", "SIM002", "SIM003", "SIM004", "SIM005"]
    assert sorted(heard) == sorted(by_id)
    assert {p for p, r in by_id.items() if r.status == "complete"} == {"SIM001", "SIM003", "SIM005"}
    assert by_id["SIM002"].status == "failed"
    assert "the simulated robot fell over" in by_id["SIM002"].error
    assert by_id["SIM004"].status == "failed"
    assert "process died" in by_id["SIM004"].error


@pytest.mark.slow
def test_a_sweep_of_cohorts_runs_in_one_pool_and_hears_each_cohort_once(protocol, tmp_path) -> None:
    sweep = [
        cohort.Cohort(tmp_path / f"cohort_{k}", cohort.members(3, 10 + k), f"cohort {k}")
        for k in range(3)
    ]
    heard: list[tuple[int, list[str]]] = []
    results = cohort.run_cohorts(
        protocol,
        sweep,
        workers=2,
        runner=pid_runner,
        on_cohort=lambda k, rs: heard.append((k, [r.participant for r in rs])),
    )
    assert sorted(heard) == [(k, ["SIM001", "SIM002", "SIM003"]) for k in range(3)]
    pids = set()
    for c, rows in zip(sweep, results, strict=True):
        assert [r.seed for r in rows] == [m.seed for m in c.members]
        for r in rows:
            folder, pid = r.session.split("|")
            assert folder == str(c.data_dir)
            pids.add(pid)
    assert len(pids) <= 2  # 9 sessions, and no new worker for a new cohort


def test_a_failing_on_cohort_stops_the_sweep_without_running_the_rest(protocol, tmp_path) -> None:
    ran: list[int] = []

    def stop(k: int, results: list[cohort.MemberResult]) -> None:
        ran.append(k)
        raise RuntimeError("the analysis broke")

    sweep = [cohort.Cohort(tmp_path / f"c{k}", cohort.members(2, k)) for k in range(6)]
    with pytest.raises(RuntimeError, match="the analysis broke"):
        cohort.run_cohorts(protocol, sweep, workers=1, runner=pid_runner, on_cohort=stop)
    assert ran == [0]
    marks = list(tmp_path.glob("c*/*.ran"))
    assert 2 <= len(marks) < 6  # the queued cohorts were cancelled, not run to the end


def test_bad_sizes_are_refused(protocol, tmp_path) -> None:
    from opto_cli.errors import OptoError

    with pytest.raises(OptoError):
        cohort.members(0, 1)
    with pytest.raises(OptoError):
        cohort.run_cohort(protocol, tmp_path, cohort.members(1, 1), workers=0)


@pytest.mark.slow
def test_a_cohort_runs_through_analyze(
    protocol: Protocol, process_cohort_run: StudyOut, tmp_path: Path
) -> None:
    """The shared cohort of 4 (`PROCESS_COHORT_ARGS`, run once for this and test_engine_ray's
    and test_processes's references), analyzed and rerun on a copy of its own."""
    assert "4 run, 0 already complete, 0 failed" in process_cohort_run.output
    data = tmp_path / "data"
    shutil.copytree(process_cohort_run.out, data)
    for member in cohort.members(4, 1):
        sessions = storage.sessions(data / member.participant)
        assert [s.status for s in sessions] == ["complete"]

    analyzed = runner.invoke(app, ["analyze", str(data)])
    assert analyzed.exit_code == 0, analyzed.output
    assert "Participants: 4" in analyzed.output

    args = [*PROCESS_COHORT_ARGS[:-2], "--data", str(data)]
    again = runner.invoke(app, [*args, "--workers", "1"])
    assert again.exit_code == 0, again.output
    assert "0 run, 4 already complete, 0 failed" in again.output
    other = [a if a != "1" else "2" for a in args]  # --seed 2 over seed 1's sessions
    refused = runner.invoke(app, other)
    assert refused.exit_code == 2, refused.output
    assert "differs in its seed" in refused.output and "already complete" not in refused.output

    # The algorithm study with the cohort's seed is the same people answering the same way.
    for member in cohort.members(4, 1):
        person = draw(protocol, member.seed)
        (session,) = storage.sessions(data / member.participant)
        tuned = {
            row["parameter"]: Decimal(row["value"])
            for row in storage.read_rows(session.path, "tuned.csv")
        }
        assert tuned == {
            n: algorithm_study.tune(protocol, person, n, protocol.reading).result
            for n in protocol.order
        }


def test_an_import_cut_short_is_aborted_before_the_process_engine_runs(protocol, tmp_path) -> None:
    # A Ray driver that died while writing SIM001's session left it marked IMPORTING.
    torn = {"participant": "SIM001", "kind": "full", "seed": 1, cohort.IMPORTING: True}
    storage.SessionWriter.create(tmp_path / "SIM001", torn).close()
    paused = {"participant": "SIM003", "kind": "full", "seed": 1}
    storage.SessionWriter.create(tmp_path / "SIM003", paused).close()
    results = cohort.run_cohort(
        protocol, tmp_path, cohort.members(1, 1), workers=1, runner=fake_runner
    )
    assert [r.status for r in results] == ["complete"]
    (old,) = storage.sessions(tmp_path / "SIM001")
    assert old.status == "aborted"
    assert storage.read_rows(old.path, "events.csv")[-1]["detail"] == "an import cut short"
    # An ordinary unfinished session is the process engine's to resume: left alone.
    assert [s.status for s in storage.sessions(tmp_path / "SIM003")] == ["running"]


def test_write_session_writes_what_a_worker_returned(tmp_path) -> None:
    meta = {"format": 1, "participant": "SIM001", "kind": "full", "seed": 7, "phase": "done"}
    meta |= {"session": "S1", "status": "complete", "started_at": "then", "ended_at": "later"}
    meta |= {"updated_at": "later", "late_key": 1}
    event = dict.fromkeys(storage.SCHEMAS["events.csv"], "")
    event |= {"event": "abort", "detail": 'a, quoted "detail"', "at": storage.now()}
    rows = cohort.SessionRows(meta, {"events.csv": [event]})
    info = cohort.write_session(tmp_path, rows)
    again = cohort.write_session(tmp_path, rows)
    assert (info.session, again.session) == ("S1", "S2")
    written = dict(storage.read_meta(info.path))
    assert list(written) == list(meta)  # the worker's keys, in its order
    assert {k: v for k, v in written.items() if k != "updated_at"} == {
        k: v for k, v in meta.items() if k != "updated_at"
    }
    assert storage.read_rows(info.path, "events.csv") == rows.tables["events.csv"]
    assert storage.read_rows(info.path, "choices.csv") == []


def recorded(data: Path, participant: str) -> dict[str, list[list[str]]]:
    """A participant's complete session, every table, without its wall-clock columns."""
    import csv

    from opto_cli.vocab import SCHEMAS, TABLES

    (info,) = [s for s in storage.sessions(data / participant) if s.status == "complete"]
    out = {}
    for table in TABLES:
        timed = {c for c, kind in SCHEMAS[table].items() if kind == "time"}
        with (info.path / table).open(newline="") as handle:
            rows = list(csv.reader(handle))
        keep = [i for i, c in enumerate(rows[0]) if c not in timed]
        out[table] = [[row[i] for i in keep] for row in rows]
    return out


@pytest.mark.slow
def test_a_session_on_the_kept_robot_records_what_a_new_robot_records(protocol, tmp_path) -> None:
    """The fast path of a cohort's worker (one robot lent to each session it runs, its plans
    kept) against the full set-up (a new robot per session), on the same seeds: every table
    (outcomes, the handovers' timelines, from which fluency is computed) is the same. On the
    extrapolated pull (power's and replicate's, a quarter of the stepped pull's CPU): what is
    kept from one session for the next is the same whichever pull the robot has."""
    from opto_cli import session
    from opto_cli.robot import open_robot

    first, second = cohort.members(2, 11)
    fresh = functools.partial(open_robot, pull="extrapolated")  # a new robot per session
    session.run_simulated(protocol, tmp_path / "new", second.participant, second.seed, fresh)
    lent = [cohort.kept_robot(protocol.robot, pull="extrapolated") for _ in range(2)]
    assert lent[0]._robot is lent[1]._robot  # one robot per process, lent to each session
    for member in (first, second):  # the kept robot has run another person's session first
        done = cohort.run_member(protocol, tmp_path / "kept", member, "extrapolated")
        assert done.status == "complete"
    new = recorded(tmp_path / "new", second.participant)
    kept = recorded(tmp_path / "kept", second.participant)
    assert new == kept
    for folder in ("new", "kept"):
        (info,) = storage.sessions(tmp_path / folder / second.participant)
        assert [run["pull"] for run in info.meta["runs"]] == ["extrapolated"], folder
    assert len(new["handovers.csv"]) > 50 and len(new["activities.csv"]) > 500


def test_a_session_running_when_the_machine_went_down_is_redone_not_resumed(
    tmp_path: Path,
) -> None:
    """A worker's rows are fsynced only when its session stops: one still running at a crash
    of the machine (last written before it booted) may have lost rows, so the next run aborts
    it and runs the participant anew; one cut short by a kill, since the boot, is resumed."""
    participant_dir = tmp_path / "SIM001"
    crashed = storage.SessionWriter.create(participant_dir, {"participant": "SIM001"})
    booted = storage.boot_time()
    assert booted is not None
    for f in crashed.path.iterdir():
        os.utime(f, (booted - 60, booted - 60))
    killed = storage.SessionWriter.create(participant_dir, {"participant": "SIM001"})
    assert cohort.abort_unfinished(participant_dir, torn_only=True) == 1
    status = {info.path.name: info.status for info in storage.sessions(participant_dir)}
    assert status == {crashed.path.name: "aborted", killed.path.name: "running"}
    events = (crashed.path / "events.csv").read_text()
    assert "running when the machine went down" in events


IN_USE = [
    (["simulate", "cohort", "-n", "2", "--seed", "2", "--data", "{out}"], ""),
    (["simulate", "cohort", "-n", "2", "--seed", "1", "--data", "{out}"], ""),  # same seed too
    (["simulate", "replicate", "-n", "2", "-k", "1", "--out", "{out}"], "cohort_1"),
    (["simulate", "power", "-n", "2", "-k", "1", "--out", "{out}"], "cohort_1"),
]
"""The corpus of concurrent cohorts (issue 31.7): 4 runs into a cohort folder another run is
writing (the seed it has, another seed; replicate's and power's cohort folders)."""


@pytest.mark.parametrize(("args", "folder"), IN_USE, ids=["seed2", "seed1", "replicate", "power"])
def test_a_second_cohort_into_a_folder_in_use_is_refused_naming_the_first(
    tmp_path: Path, args: list[str], folder: str
) -> None:
    """Two runs of different seeds into one folder left it mixed: the folder is one cohort
    run's while it runs (checked under its lock), and a second is refused at once, without the
    heading that said it began."""
    assert len(IN_USE) == 4
    out = tmp_path / "data"
    data = out / folder if folder else out
    with storage.cohort_lock(data):
        command = [a.format(out=out) for a in args]
        result = CliRunner().invoke(app, [*command, "-w", "1"])
        assert result.exit_code == 2, result.output
        assert f"another simulated cohort is being written into {data} (process {os.getpid()})" in (
            " ".join(result.output.split())
        )
        assert not [p for p in data.iterdir() if not p.name.startswith(".")]  # nothing written
        assert "Cohort of" not in result.output  # refused before announcing a cohort
    assert not (data / storage.COHORT_LOCK).exists()  # a clean end leaves no lock file
