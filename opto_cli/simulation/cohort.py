"""Simulated cohorts: the full protocol for many simulated participants, in parallel processes.

Each participant `SIM001`, `SIM002`, ... runs `opto_cli.session.run_simulated` in a worker
process of its own (pybullet keeps one physics server per process) with the seed
`participant.seed_for(cohort_seed, index)`, the same person as index `index` of an algorithm
study with that seed. A participant whose folder already holds a complete session is skipped,
an unfinished one is resumed, and a failure in one participant (a user-fixable `OptoError`, any
other exception, even a worker process that dies) is recorded and the others go on.

With `engine=Engine("ray", ...)` each participant is one Ray task (`run_in_memory`): the worker
runs the session in a temporary folder of its own, with its own pybullet client, and returns
every table's rows and `session.json`; the driver writes them into the data folder through
`storage.SessionWriter` (`write_session`), so storage stays the only writer and the files are
the ones the process engine writes (wall-clock columns aside). A worker that dies is retried
by Ray (`MAX_RETRIES`) and the retry shows in the result (`attempts`). Under Ray an unfinished
session is not resumed but aborted (as `--new-session` does) and the participant run anew; so
is, under either engine, a session whose import by the driver was cut short (`IMPORTING`).
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import tempfile
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.robot import Robot
from opto_cli.robot.types import Controls, HandoverResult, PersonTiming, RobotConfig
from opto_cli.session import storage
from opto_cli.simulation.engine import (
    Engine,
    import_ray,
    process_pool,
    ray_completed,
    ray_cpus,
    ray_session,
)
from opto_cli.simulation.participant import seed_for
from opto_cli.simulation.rerun import IMPORTING as IMPORTING  # the key is the rerun check's too
from opto_cli.simulation.rerun import Planned, check_rerun
from opto_cli.vocab import EVENTS_TABLE, PARAMETERS, SCHEMAS, TABLES

Status = Literal["complete", "skipped", "failed"]
PREFIX = "SIM"


@dataclass(frozen=True)
class Member:
    """One simulated participant of a cohort."""

    index: int  # 0-based; the id is numbered from 1
    participant: str
    seed: int


@dataclass(frozen=True)
class MemberResult:
    """What happened to one participant: complete (run now), skipped (done before) or failed."""

    participant: str
    seed: int
    status: Status
    seconds: float = 0.0
    session: str = ""
    error: str = ""
    attempts: int = 1  # > 1: its Ray worker died and the task was run again


@dataclass(frozen=True)
class SessionRows:
    """A whole session as a Ray worker returns it: `session.json` and every table's rows."""

    meta: dict[str, Any]
    tables: dict[str, list[dict[str, str]]] = field(default_factory=dict)
    parameters: tuple[str, ...] = PARAMETERS
    """The protocol's parameters: handovers.csv's parameter columns."""


MAX_RETRIES = 3
"""Ray runs a task again this many times when its worker process dies."""


def members(participants: int, seed: int) -> list[Member]:
    """The cohort's participants: SIM001... (wider when there are more than 999)."""
    if participants < 1:
        raise OptoError(f"a cohort needs at least 1 participant, got {participants}")
    width = max(3, len(str(participants)))
    return [Member(i, f"{PREFIX}{i + 1:0{width}d}", seed_for(seed, i)) for i in range(participants)]


def check_folder(
    protocol: Protocol,
    data_dir: Path,
    cohort: Iterable[Member],
    how: str = "",
    pull: str | None = None,
) -> None:
    """Refuse a cohort whose folder holds sessions of another run (opto_cli.simulation.rerun)."""
    planned = [Planned(m.participant, m.seed, pull) for m in cohort]
    check_rerun(data_dir, protocol, planned, how=how)


def completed_session(data_dir: Path, participant: str) -> storage.SessionInfo | None:
    """The participant's complete full-protocol session, if there is one."""
    for info in storage.sessions(data_dir / participant):
        if info.kind == "full" and info.status == "complete":
            return info
    return None


class _Lent(Robot):
    """The process's kept simulated robot, lent to one session: its close keeps the robot."""

    def __init__(self, robot: Robot) -> None:
        self._robot = robot
        self.name = robot.name
        self.backend = robot.backend
        self.controls = robot.controls

    def provenance(self) -> dict[str, Any]:
        return self._robot.provenance()  # its pull too, in session.json `runs`

    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        return self._robot.handover(params, person, seed)


_KEPT: dict[tuple[RobotConfig, str], Robot] = {}


def kept_robot(config: RobotConfig, gui: bool = False, pull: str = "stepped") -> Robot:
    """This process's one simulated robot for `config` (and `pull`: see opto_cli.robot.sim),
    built on first use and lent to every session the process runs after (`Robot.handover`'s
    result depends only on its arguments and the config, and a handover starts from the
    scene's saved state; tests/test_cohort.py checks that a session on a lent robot records
    what it records on a new one). It saves loading the scene and planning the same reaches
    again for each participant."""
    from opto_cli.robot import open_robot

    if gui:
        return open_robot(config, gui=True)
    robot = _KEPT.get((config, pull))
    if robot is None:
        robot = _KEPT[(config, pull)] = open_robot(config, pull=pull)
        atexit.register(robot.close)
    return _Lent(robot)


def run_member(
    protocol: Protocol, data_dir: Path, member: Member, pull: str = "stepped"
) -> MemberResult:
    """Run (or resume) one participant; never raises (the error is in the result)."""
    from opto_cli import session  # imported in the worker: it brings the robot along

    start = time.perf_counter()
    try:
        with storage.regenerable():  # its rows come back exactly from its seed: fsync batched
            info = session.run_simulated(
                protocol,
                data_dir,
                member.participant,
                member.seed,
                robot_factory=functools.partial(kept_robot, pull=pull),
            )
    except OptoError as exc:
        message = exc.message
    except Exception as exc:
        last = traceback.extract_tb(exc.__traceback__)[-1]
        where = f" ({Path(last.filename).name}:{last.lineno})"
        message = f"{type(exc).__name__}: {exc}{where}"
    else:
        return MemberResult(
            member.participant,
            member.seed,
            "complete",
            time.perf_counter() - start,
            str(info.path),
        )
    return MemberResult(
        member.participant, member.seed, "failed", time.perf_counter() - start, error=message
    )


def run_cohort(
    protocol: Protocol,
    data_dir: Path,
    cohort: Iterable[Member],
    *,
    workers: int,
    on_result: Callable[[MemberResult], None] | None = None,
    runner: Callable[[Protocol, Path, Member], MemberResult] | None = None,
    engine: Engine | None = None,
    work: Callable[[Protocol, Member], tuple[MemberResult, SessionRows | None]] | None = None,
    how: str = "",
    pull: str = "stepped",
    on_start: Callable[[], None] | None = None,
) -> list[MemberResult]:
    """Every member's result, in cohort order; `on_result` hears each as it comes in, and
    `on_start` that the folder is this run's (its lock held) and checked.

    Members with a complete session are skipped without starting a process or task. With the
    process engine (the default) the rest run in a pool of `workers` spawned processes. A
    worker that dies breaks the pool and every member still in it; those are run again, each
    in a process of its own (`workers` at a time), so only the one that kills its process
    counts as failed. With `engine.name == "ray"` each runs as a Ray task (`work`, by default
    `run_in_memory`) and the driver writes what it returns (`write_session`). A folder holding
    sessions of another run (seed, protocol, participant model) is refused before anything
    runs (`check_folder`; `how` names the run in the message).
    """
    (results,) = run_cohorts(
        protocol,
        [Cohort(data_dir, list(cohort), how)],
        workers=workers,
        on_result=on_result,
        runner=runner,
        engine=engine,
        work=work,
        pull=pull,
        on_start=on_start,
    )
    return results


def simulate(
    protocol: Protocol,
    data_dir: Path,
    participants: int,
    seed: int,
    engine: Engine,
    *,
    on_start: Callable[[], None] | None = None,
    on_result: Callable[[MemberResult], None] | None = None,
    pull: str = "stepped",
) -> list[MemberResult]:
    """`opto simulate cohort`: the cohort of `participants` people of `seed` run (or resumed)
    into `data_dir` on `engine` with the simulated robot's `pull` (opto_cli.robot.sim), every
    member's result in cohort order. The folder is checked first (`check_folder`, under its
    lock); `on_start` hears that the run begins (a second run into the folder is refused
    before it: it announced its cohort first), `on_result` each result."""
    return run_cohort(
        protocol,
        data_dir,
        members(participants, seed),
        workers=engine.workers,
        on_result=on_result,
        engine=engine,
        how=f"--seed {seed}",
        pull=pull,
        on_start=on_start,
    )


@dataclass(frozen=True)
class Cohort:
    """One cohort of a sweep: its data folder, its members, and how the run names it."""

    data_dir: Path
    members: list[Member]
    how: str = ""


def run_cohorts(
    protocol: Protocol,
    cohorts: Sequence[Cohort],
    *,
    workers: int,
    on_result: Callable[[MemberResult], None] | None = None,
    on_cohort: Callable[[int, list[MemberResult]], None] | None = None,
    runner: Callable[[Protocol, Path, Member], MemberResult] | None = None,
    engine: Engine | None = None,
    work: Callable[[Protocol, Member], tuple[MemberResult, SessionRows | None]] | None = None,
    pull: str = "stepped",
    on_start: Callable[[], None] | None = None,
) -> list[list[MemberResult]]:
    """`run_cohort` for several cohorts at once, in one pool of workers (or one Ray session).

    Every folder is checked before anything runs. The workers, and the simulated robot each
    keeps (`kept_robot`), last the whole sweep: a cohort's start costs no new processes, and
    no worker waits for the last session of a cohort while the next cohort's are queued.
    `on_cohort(k, results)` hears each cohort as soon as all its members are done (in the
    driver, while the workers go on with the next cohorts: a power run analyses there).
    Members are queued in cohort order, so cohorts finish about in order. `pull` is the
    simulated robot's (opto_cli.robot.sim) for the default `runner` and `work`, and the folders
    must hold no session run with the other.
    """
    if workers < 1:
        raise OptoError(f"--workers must be at least 1, got {workers}")
    with contextlib.ExitStack() as held:
        for c in cohorts:  # each folder one run's until the sweep ends, checked under its lock
            held.enter_context(storage.cohort_lock(c.data_dir))
            check_folder(protocol, c.data_dir, c.members, c.how, pull)
        if on_start:
            on_start()
        return _run_cohorts(
            protocol, cohorts, workers, on_result, on_cohort, runner, engine, work, pull
        )


def _run_cohorts(
    protocol: Protocol,
    cohorts: Sequence[Cohort],
    workers: int,
    on_result: Callable[[MemberResult], None] | None,
    on_cohort: Callable[[int, list[MemberResult]], None] | None,
    runner: Callable[[Protocol, Path, Member], MemberResult] | None,
    engine: Engine | None,
    work: Callable[[Protocol, Member], tuple[MemberResult, SessionRows | None]] | None,
    pull: str,
) -> list[list[MemberResult]]:
    runner = runner or functools.partial(run_member, pull=pull)
    work = work or functools.partial(run_in_memory, pull=pull)
    engine = engine or Engine("process", workers)
    results: dict[tuple[int, str], MemberResult] = {}
    left = [len(c.members) for c in cohorts]
    pending: list[Job] = []

    def record(job: Job, result: MemberResult) -> None:
        results[(job.cohort, result.participant)] = result
        if on_result:
            on_result(result)
        left[job.cohort] -= 1
        if left[job.cohort] == 0 and on_cohort:
            on_cohort(job.cohort, collect(job.cohort))

    def collect(k: int) -> list[MemberResult]:
        return [results[(k, m.participant)] for m in cohorts[k].members]

    for k, c in enumerate(cohorts):
        for member in c.members:
            job = Job(k, c.data_dir, member)
            done = completed_session(c.data_dir, member.participant)
            if done is None:
                pending.append(job)
            else:
                record(
                    job,
                    MemberResult(
                        member.participant, member.seed, "skipped", session=str(done.path)
                    ),
                )
    for k, c in enumerate(cohorts):
        if not c.members and on_cohort:
            on_cohort(k, [])
    if pending and engine.name == "ray":
        _run_ray(protocol, pending, engine, record, work)
    elif pending:
        for job in list(pending):
            try:
                abort_unfinished(job.data_dir / job.member.participant, torn_only=True)
            except OptoError as exc:
                record(job, _failed(job.member, exc))
        pending = [j for j in pending if (j.cohort, j.member.participant) not in results]
        _run_processes(protocol, pending, workers, record, runner)
    return [collect(k) for k in range(len(cohorts))]


@dataclass(frozen=True)
class Job:
    """One member to run: which cohort (its index in the sweep) and where its data goes."""

    cohort: int
    data_dir: Path
    member: Member

    @property
    def key(self) -> str:
        """The job's name in the Ray try counter: unique in the sweep."""
        return f"{self.cohort}/{self.member.participant}"


def _run_processes(
    protocol: Protocol,
    pending: list[Job],
    workers: int,
    record: Callable[[Job, MemberResult], None],
    runner: Callable[[Protocol, Path, Member], MemberResult],
) -> None:
    suspects: list[Job] = []
    if pending:
        with process_pool(min(workers, len(pending))) as pool:
            futures = {pool.submit(runner, protocol, j.data_dir, j.member): j for j in pending}
            try:
                for future in as_completed(futures):
                    job = futures[future]
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        suspects.append(job)
                    except Exception as exc:
                        record(job, _failed(job.member, exc))
                    else:
                        record(job, result)
            except BaseException:  # Ctrl-C, or a caller's on_cohort that failed: run no more
                for future in futures:
                    future.cancel()
                raise
    if suspects:
        with ThreadPoolExecutor(min(workers, len(suspects))) as threads:
            isolated = {
                threads.submit(_isolated, runner, protocol, j.data_dir, j.member): j
                for j in sorted(suspects, key=lambda j: (j.cohort, j.member.index))
            }
            for done_future in as_completed(isolated):
                record(isolated[done_future], done_future.result())


# --- Ray ------------------------------------------------------------------------------------


def run_in_memory(
    protocol: Protocol, member: Member, pull: str = "stepped"
) -> tuple[MemberResult, SessionRows | None]:
    """Run one participant in a temporary folder; the result and, if complete, its rows."""
    with tempfile.TemporaryDirectory(prefix=f"opto-{member.participant}-") as tmp:
        result = run_member(protocol, Path(tmp), member, pull)
        if result.status != "complete":
            return result, None
        path = Path(result.session)
        rows = SessionRows(
            dict(storage.read_meta(path)),
            {t: storage.read_rows(path, t) for t in TABLES},
            tuple(protocol.parameters),
        )
        return replace(result, session=""), rows


class Attempts:
    """A Ray actor counting the tries of each task: a second try means a worker died."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}

    def start(self, key: str) -> int:
        self.counts[key] = self.counts.get(key, 0) + 1
        return self.counts[key]

    def count(self, key: str) -> int:
        return self.counts.get(key, 0)

    def forget(self, run: str) -> None:
        """Drop the tries of one run (keys `run/…`): its results are in."""
        self.counts = {k: n for k, n in self.counts.items() if not k.startswith(f"{run}/")}


_COUNTERS: dict[str, Any] = {}
"""The try counter of the Ray this process runs cohorts on but did not start (by the driver's
node): one actor for all its runs, each run's keys apart, instead of an actor process started
(and its Python imported) for every run."""


def _counter(ray: Any, borrowed: bool) -> Any:
    """An `Attempts` actor for one run: a new one on a Ray this run started (shut down after
    it), else the Ray's kept one while it answers (one that died is replaced)."""

    def new() -> Any:
        return ray.remote(num_cpus=0)(Attempts).remote()

    if not borrowed:
        return new()
    try:
        node = str(ray.get_runtime_context().get_node_id())
    except Exception:  # a Ray that does not say (its client, say): a counter of the run's own
        return new()
    actor = _COUNTERS.get(node)
    if actor is not None:
        try:
            ray.get(actor.count.remote(""))
        except ray.exceptions.RayError:
            actor = None
    if actor is None:
        _COUNTERS.clear()  # another Ray's (shut down since), or one that died
        actor = _COUNTERS[node] = new()
    return actor


def ray_member(
    protocol: Protocol,
    member: Member,
    attempts: Any,
    work: Callable[[Protocol, Member], tuple[MemberResult, SessionRows | None]],
    key: str = "",
) -> tuple[MemberResult, SessionRows | None]:
    """One Ray task: a participant run by `work` in this worker, its try counted first (under
    `key`, by default the participant's id; a sweep of cohorts names the cohort too)."""
    attempt = int(import_ray().get(attempts.start.remote(key or member.participant)))
    result, rows = work(protocol, member)
    return replace(result, attempts=attempt), rows


def _run_ray(
    protocol: Protocol,
    pending: list[Job],
    engine: Engine,
    record: Callable[[Job, MemberResult], None],
    work: Callable[[Protocol, Member], tuple[MemberResult, SessionRows | None]],
) -> None:
    borrowed = import_ray().is_initialized()  # a Ray this run did not start, kept after it
    with ray_session(engine) as ray:
        attempts = _counter(ray, borrowed)
        run = uuid.uuid4().hex
        task = ray.remote(max_retries=MAX_RETRIES, num_cpus=1)(ray_member)
        shared = ray.put(protocol)

        def start(job: Job) -> Any:
            return task.remote(shared, job.member, attempts, work, f"{run}/{job.key}")

        try:
            for job, ref in ray_completed(ray, start, pending, 2 * ray_cpus(ray)):
                record(job, _collect(ray, ref, job, attempts, f"{run}/{job.key}"))
        finally:
            if borrowed:
                attempts.forget.remote(run)


def _collect(ray: Any, ref: Any, job: Job, attempts: Any, key: str) -> MemberResult:
    """A finished task's result, its session written into the job's folder by this driver
    (`key`: its name in the try counter)."""
    member, data_dir = job.member, job.data_dir
    try:
        got: tuple[MemberResult, SessionRows | None] = ray.get(ref)
    except ray.exceptions.RayError as exc:
        tries = _tries(ray, attempts, key)
        if isinstance(exc, ray.exceptions.WorkerCrashedError | ray.exceptions.NodeDiedError):
            why = f"its Ray worker died ({tries} {'try' if tries == 1 else 'tries'})"
        else:
            cause = getattr(exc, "cause", None) or exc
            why = f"{type(cause).__name__}: {cause}".strip().splitlines()[0]
        return MemberResult(
            member.participant, member.seed, "failed", error=why, attempts=max(tries, 1)
        )
    result, rows = got
    if rows is None:
        return result
    start = time.perf_counter()
    try:
        info = write_session(data_dir, rows)
    except OptoError as exc:
        return replace(result, status="failed", error=exc.message)
    except OSError as exc:
        return replace(result, status="failed", error=f"writing its session: {exc}")
    return replace(
        result, seconds=result.seconds + time.perf_counter() - start, session=str(info.path)
    )


def _tries(ray: Any, attempts: Any, key: str) -> int:
    try:
        return int(ray.get(attempts.count.remote(key)))
    except Exception:
        return MAX_RETRIES + 1


# --- the driver's writes ----------------------------------------------------------------------

_OWN = ("format", "session", "status", "started_at", "updated_at", "ended_at")


def write_session(data_dir: Path, rows: SessionRows) -> storage.SessionInfo:
    """Write a session a worker returned into `data_dir/<participant>/S<next>` via storage.

    The participant folder is locked meanwhile and any unfinished session in it is aborted
    first. Each table's rows go in with one durable write; `session.json` carries `IMPORTING`
    until the last row is down, then becomes the worker's own (its session id renumbered), so
    a driver that dies mid-write leaves a session that the next run aborts and redoes.
    """
    meta = rows.meta
    participant = storage.check_participant_id(str(meta["participant"]))
    participant_dir = data_dir / participant
    with storage.ParticipantLock(participant_dir):
        abort_unfinished(participant_dir, torn_only=False, locked=True)
        head = {k: v for k, v in meta.items() if k not in _OWN}
        with storage.SessionWriter.create(
            participant_dir, {**head, IMPORTING: True}, rows.parameters
        ) as writer:
            for table in TABLES:
                writer.append_many(table, rows.tables.get(table, []))
            final = {**meta, "session": writer.meta["session"]}
            writer.meta.clear()
            writer.meta.update(final)
            writer.update()
            return storage.SessionInfo(writer.path, dict(writer.meta))


def abort_unfinished(participant_dir: Path, *, torn_only: bool, locked: bool = False) -> int:
    """Mark the participant's unfinished sessions aborted; how many. With `torn_only`, only
    those that cannot be resumed: an import cut short, and a session still running when the
    machine went down (last written before it booted: a worker's rows are not fsynced one by
    one, `storage.regenerable`). As `opto run --new-session` does: an `abort` event, then
    status aborted. The participant then runs anew from the seed, to the same rows."""
    if not participant_dir.is_dir():
        return 0
    infos = [
        info
        for info in storage.sessions(participant_dir)
        if info.status in ("running", "paused") and (not torn_only or _cannot_resume(info))
    ]
    if not infos:
        return 0
    if locked:
        _abort(infos)
    else:
        with storage.ParticipantLock(participant_dir):
            _abort(infos)
    return len(infos)


def _cannot_resume(info: storage.SessionInfo) -> bool:
    if IMPORTING in info.meta:
        return True
    return info.status == "running" and storage.written_before_boot(info.path)


def _abort(infos: list[storage.SessionInfo]) -> None:
    for info in infos:
        if IMPORTING in info.meta:
            why = "an import cut short"
        elif info.status == "running" and storage.written_before_boot(info.path):
            why = "running when the machine went down: redone from its seed"
        else:
            why = "redone by the Ray engine"
        with storage.SessionWriter.reopen(info.path) as old:
            row: dict[str, Any] = dict.fromkeys(SCHEMAS[EVENTS_TABLE], "")
            row.update(event="abort", detail=why, at=storage.now())
            old.append(EVENTS_TABLE, row)
            old.meta.pop(IMPORTING, None)
            old.update(status="aborted")


def _isolated(
    runner: Callable[[Protocol, Path, Member], MemberResult],
    protocol: Protocol,
    data_dir: Path,
    member: Member,
) -> MemberResult:
    """Run one member in a process of its own: a dying process then names its member."""
    with process_pool(1) as pool:
        try:
            return pool.submit(runner, protocol, data_dir, member).result()
        except BrokenProcessPool:
            return MemberResult(
                member.participant, member.seed, "failed", error="its worker process died"
            )
        except Exception as exc:
            return _failed(member, exc)


def _failed(member: Member, exc: BaseException) -> MemberResult:
    return MemberResult(
        member.participant, member.seed, "failed", error=f"{type(exc).__name__}: {exc}"
    )
