"""`--engine ray`: the same files as the process engine, the driver as the only writer, and
faults (a worker SIGKILLed mid-task, a participant that raises, Ctrl-C) kept to one participant.

One local Ray for the whole module (2 CPUs, no dashboard), shut down at the end; the commands
and `run_cohort` find it initialised and use it. The cohorts compared run with the simulated
robot's extrapolated pull (`--pull extrapolated`): what is judged is which engine wrote the
files, not the physics of the pulls, and each session costs a fifth. The process engine's
files they are compared with are `power_run`'s first cohort (seed 5, 3 people, extrapolated,
2 processes), which the suite makes once anyway: `opto simulate power` runs its cohorts as
`opto simulate cohort` runs one (`cohort.run_cohorts`, the same sessions).
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import Protocol
from opto_cli.session import storage
from opto_cli.simulation import algorithm_study, cohort, fit
from opto_cli.simulation.engine import Engine, RayPool, SerialPool, pool, ray_completed
from opto_cli.simulation.rerun import session_pull
from opto_cli.testing.ray_faults import DieOnce, Raises
from opto_cli.vocab import SCHEMAS, TABLES

from .conftest import POWER_ARGS, SPLIT_STUDY, PowerRun, SplitStudy

runner = CliRunner()
WALL_CLOCK = {"started_at", "updated_at", "ended_at", "answered_at", "at", "elapsed"}


@pytest.fixture(scope="module")
def ray_local() -> Iterator[Any]:
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


EXTRAPOLATED_ARGS = ["simulate", "cohort", "-n", "3", "--seed", "5", "--pull", "extrapolated"]
"""The cohort both engines run here: 3 people; on 2 CPUs the third starts after another ends.
The process engine's run of it is `POWER_ARGS`'s first cohort (`process_extrapolated`)."""


@pytest.fixture(scope="module")
def process_extrapolated(power_run: PowerRun) -> Path:
    """The data folder of `EXTRAPOLATED_ARGS -w 2` on the process engine: `power_run`'s first
    cohort (its seed, size, pull and process count), the reference the Ray runs are compared
    with; each of its members has one session, complete. Read only."""
    data = power_run.out / "cohort_1"
    assert POWER_ARGS[POWER_ARGS.index("--seed") + 1] == "5"
    assert "--pull" not in POWER_ARGS  # power's default pull: extrapolated
    for member in cohort.members(3, 5):
        assert [s.status for s in storage.sessions(data / member.participant)] == ["complete"]
    return data


def contents(data: Path, participant: str) -> dict[str, Any]:
    """A participant's only complete session: every table and session.json, minus wall-clock
    columns (`SCHEMAS` type "time") and the session's own bookkeeping."""
    (info,) = [s for s in storage.sessions(data / participant) if s.status == "complete"]
    out: dict[str, Any] = {}
    for table in TABLES:
        timed = {c for c, kind in SCHEMAS[table].items() if kind == "time"}
        with (info.path / table).open(newline="") as handle:
            rows = list(csv.reader(handle))
        keep = [i for i, c in enumerate(rows[0]) if c not in timed]
        out[table] = [[row[i] for i in keep] for row in rows]
    meta = json.loads((info.path / "session.json").read_text())
    out["session.json"] = {
        k: without_wall_clock(v)
        for k, v in meta.items()
        if k not in WALL_CLOCK | {"session", "id"}  # id: a random token made with the session
    }
    assert re.fullmatch(r"[0-9a-f]{12}", meta["id"]), meta.get("id")
    return out


def without_wall_clock(value: Any) -> Any:
    """`value` with every wall-clock key dropped, at any depth (`runs` holds a start each)."""
    if isinstance(value, dict):
        return {k: without_wall_clock(v) for k, v in value.items() if k not in WALL_CLOCK}
    if isinstance(value, list):
        return [without_wall_clock(v) for v in value]
    return value


class FakeRay:
    """`ray.wait` over refs that finish in the order they were started; no `cancel` at all, so
    a caller that tried to cancel would fail here."""

    def __init__(self) -> None:
        self.started: list[int] = []
        self.most_in_flight = 0

    def start(self, item: int) -> str:
        self.started.append(item)
        return f"ref{item}"

    def wait(self, refs: list[str], num_returns: int) -> tuple[list[str], list[str]]:
        self.most_in_flight = max(self.most_in_flight, len(refs))
        return refs[:num_returns], refs[num_returns:]


def test_ray_tasks_are_started_a_window_at_a_time_and_none_after_an_interrupt() -> None:
    fake = FakeRay()
    heard = [item for item, _ in ray_completed(fake, fake.start, range(10), window=3)]
    assert heard == list(range(10)) and fake.most_in_flight == 3
    stopped = FakeRay()
    with pytest.raises(KeyboardInterrupt):
        for item, _ in ray_completed(stopped, stopped.start, range(10), window=3):
            if item == 1:
                raise KeyboardInterrupt
    assert stopped.started == [0, 1, 2, 3, 4]  # two finished, three left in flight, no more


@pytest.mark.slow
def test_a_ray_cohort_writes_the_files_the_process_engine_writes(
    ray_local: Any, process_extrapolated: Path, tmp_path: Path
) -> None:
    """`--pull extrapolated` reaches both engines' workers: session.json's runs record it."""
    reference = process_extrapolated
    data = tmp_path / "data"
    args = [*EXTRAPOLATED_ARGS, "--data", str(data), "-w", "2"]
    result = runner.invoke(app, [*args, "--engine", "ray"])
    assert result.exit_code == 0, result.output
    assert "3 run, 0 already complete, 0 failed" in result.output
    for member in cohort.members(3, 5):
        assert contents(data, member.participant) == contents(reference, member.participant)
        assert not list((data / member.participant).glob("S*/.*.tmp"))
        (info,) = storage.sessions(data / member.participant)
        assert session_pull(info.meta) == "extrapolated"
    again = runner.invoke(app, [*args, "--engine", "ray"])
    assert "0 run, 3 already complete, 0 failed" in again.output
    stepped = [a for a in args if a not in ("--pull", "extrapolated")]
    refused = runner.invoke(app, [*stepped, "--engine", "ray"])
    assert refused.exit_code == 2 and "--pull it was made with" in refused.output


@pytest.mark.slow
def test_a_worker_killed_mid_task_costs_a_retry_not_a_participant(
    ray_local: Any, process_extrapolated: Path, protocol: Protocol, tmp_path: Path
) -> None:
    marker = tmp_path / "killed-once"
    heard: list[cohort.MemberResult] = []
    results = cohort.run_cohort(
        protocol,
        tmp_path / "data",
        cohort.members(2, 5),
        workers=2,
        engine=Engine("ray", 2),
        on_result=heard.append,
        work=DieOnce("SIM002", marker, "extrapolated"),
        pull="extrapolated",
    )
    assert marker.exists()  # the worker did SIGKILL itself
    by_id = {r.participant: r for r in results}
    assert {r.status for r in results} == {"complete"}
    assert by_id["SIM001"].attempts == 1
    assert by_id["SIM002"].attempts == 2
    assert sorted(r.participant for r in heard) == ["SIM001", "SIM002"]
    for p in ("SIM001", "SIM002"):
        assert contents(tmp_path / "data", p) == contents(process_extrapolated, p)


def test_a_participant_that_raises_is_reported_and_the_others_go_on(
    ray_local: Any, protocol: Protocol, tmp_path: Path
) -> None:
    data = tmp_path / "data"

    def run() -> dict[str, cohort.MemberResult]:
        results = cohort.run_cohort(
            protocol,
            data,
            cohort.members(3, 1),
            workers=2,
            engine=Engine("ray", 2),
            work=Raises("SIM002"),
        )
        return {r.participant: r for r in results}

    first = run()
    assert first["SIM002"].status == "failed"
    assert "RuntimeError: the simulated robot of SIM002 fell over" in first["SIM002"].error
    assert first["SIM001"].status == first["SIM003"].status == "complete"
    assert [s.status for s in storage.sessions(data / "SIM001")] == ["complete"]
    assert not (data / "SIM002").exists()  # nothing is written for a failed participant
    counter = cohort._COUNTERS.copy()
    again = run()
    assert again["SIM001"].status == again["SIM003"].status == "skipped"
    assert again["SIM002"].status == "failed"
    # one try counter for the runs on a Ray they did not start, each run's tries its own
    assert counter == cohort._COUNTERS and len(counter) == 1
    assert first["SIM002"].attempts == again["SIM002"].attempts == 1


def test_ctrl_c_stops_the_driver_and_keeps_what_finished(
    ray_local: Any, protocol: Protocol, tmp_path: Path
) -> None:
    data = tmp_path / "data"
    heard: list[str] = []

    def interrupt(result: cohort.MemberResult) -> None:
        heard.append(result.participant)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        cohort.run_cohort(
            protocol,
            data,
            cohort.members(6, 1),
            workers=2,
            engine=Engine("ray", 2),
            on_result=interrupt,
            work=Raises("nobody"),
        )
    (first,) = heard
    assert [s.status for s in storage.sessions(data / first)] == ["complete"]
    assert ray_local.is_initialized()  # a Ray it did not start is left running


def test_an_unfinished_session_is_aborted_and_redone(
    ray_local: Any, protocol: Protocol, tmp_path: Path
) -> None:
    data = tmp_path / "data"
    torn = {"participant": "SIM001", "kind": "full", "seed": 1, cohort.IMPORTING: True}
    storage.SessionWriter.create(data / "SIM001", torn).close()
    (result,) = cohort.run_cohort(
        protocol,
        data,
        cohort.members(1, 1),
        workers=1,
        engine=Engine("ray", 1),
        work=Raises("nobody"),
    )
    assert result.status == "complete"
    old, new = storage.sessions(data / "SIM001")
    assert (old.status, new.status) == ("aborted", "complete")
    assert cohort.IMPORTING not in old.meta and cohort.IMPORTING not in new.meta
    events = storage.read_rows(old.path, "events.csv")
    assert events[-1]["event"] == "abort"
    assert events[-1]["detail"] == "an import cut short"


@pytest.mark.slow
def test_the_algorithm_study_and_calibration_are_the_same_on_every_engine(
    ray_local: Any, protocol: Protocol, split_study: SplitStudy
) -> None:
    """The study test_study runs on one process and on two (`split_study`), on Ray."""
    readings, people, seed = SPLIT_STUDY
    config = algorithm_study.StudyConfig(readings, people, seed=seed)
    serial, processes = split_study.one, split_study.two
    done: list[int] = []
    with pool(Engine("ray", 2)) as ray_pool:
        assert isinstance(ray_pool, RayPool)
        on_ray = algorithm_study.run_study(protocol, config, pool=ray_pool, progress=done.append)
        shares = algorithm_study.identification(protocol, "v_max", 1.6, 120, 1, pool=ray_pool)
        fit_on_ray = fit.measure(protocol, protocol.population, 300, 1, pool=ray_pool)
    assert sum(done) == 201 and len(done) == 3  # one progress step per chunk (task)
    pd.testing.assert_frame_equal(serial, processes)
    pd.testing.assert_frame_equal(serial, on_ray)
    assert shares == algorithm_study.identification(protocol, "v_max", 1.6, 120, 1)
    assert shares == algorithm_study.identification(
        protocol, "v_max", 1.6, 120, 1, pool=SerialPool()
    )
    assert fit_on_ray == fit.measure(protocol, protocol.population, 300, 1)  # joint-fit figures


@pytest.mark.slow
def test_algorithm_and_calibrate_commands_run_on_ray(ray_local: Any, tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["simulate", "algorithm", "-n", "120", "--readings", "inclusive", "--engine", "ray"]
    )
    assert result.exit_code == 0, result.output
    assert "Ray, 2 CPUs" in result.output
    # seed 3: on 200 people x's target is within sampling noise of the loudest noise's share
    # under study-code-float, so not every seed brackets it (as in test_simulate_cli)
    args = ["-n", "200", "--seed", "3", "--engine", "ray", "--out", str(tmp_path)]
    result = runner.invoke(app, ["simulate", "calibrate", *args])
    assert result.exit_code == 0, result.output
    assert "[participant.recognition]" in result.output


def test_a_sweep_of_cohorts_on_ray_counts_each_cohorts_tries_apart(
    ray_local: Any, protocol: Protocol, tmp_path: Path
) -> None:
    """The same ids in two cohorts (SIM001 in each) are two tasks: one try each, each written
    into its own cohort's folder."""
    sweep = [cohort.Cohort(tmp_path / f"cohort_{k}", cohort.members(2, k + 1)) for k in range(2)]
    heard: list[int] = []
    results = cohort.run_cohorts(
        protocol,
        sweep,
        workers=2,
        engine=Engine("ray", 2),
        work=Raises("nobody"),
        on_cohort=lambda k, rows: heard.append(k),
    )
    assert sorted(heard) == [0, 1]
    for c, rows in zip(sweep, results, strict=True):
        assert [(r.status, r.attempts) for r in rows] == [("complete", 1)] * 2
        for r in rows:
            assert Path(r.session).parent.parent == c.data_dir


@pytest.mark.slow
def test_power_on_ray_gives_the_process_engines_report(
    ray_local: Any, power_run: PowerRun, tmp_path: Path
) -> None:
    """`opto simulate power --engine ray`, as the issue states: the same power.json as the
    process engine (`power_run`, the default engine) on the same seeds (its cohort folders
    hold the same sessions)."""
    out = tmp_path / "ray"
    result = runner.invoke(app, [*POWER_ARGS, "--engine", "ray", "--out", str(out)])
    assert result.exit_code == 0, result.output
    reports = {
        engine: json.loads((folder / "power.json").read_text())
        for engine, folder in (("ray", out), ("process", power_run.out))
    }
    assert reports["ray"] == reports["process"]
    for k in (1, 2):
        for member in cohort.members(3, 5 + k - 1):
            ray_rows = contents(out / f"cohort_{k}", member.participant)
            assert ray_rows == contents(power_run.out / f"cohort_{k}", member.participant)
