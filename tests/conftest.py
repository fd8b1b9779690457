"""Shared fixtures: the paper's protocol, a throwaway data folder, the fake robot."""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from filelock import FileLock
from hypothesis import HealthCheck, settings

from opto_cli.protocol import Protocol, load_protocol
from opto_cli.testing.fakes import FakeRobot

# No property test is a timed test: on a shared or loaded machine an example may take seconds,
# and hypothesis's default 200 ms deadline would fail it for the machine's load, not the code.
settings.register_profile(
    "opto", deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True
)
settings.load_profile("opto")

RAM = Path("/dev/shm")
RAM_FREE = 4 << 30  # bytes /dev/shm must have free to hold a run's folders (a run uses < 1 GiB)


def pytest_configure(config: pytest.Config) -> None:
    """Temporary folders in memory (Linux's tmpfs) unless TMPDIR or --basetemp says where.

    Every row a session writes is fsynced; on a disk those fsyncs were most of the suite's
    time. On tmpfs the same calls are made and return at once, and what the tests read back
    (the files, their bytes, their mtimes) is the same. Subprocesses inherit TMPDIR, so theirs
    go there too. xdist's workers get their folders under the controller's, set here."""
    if os.environ.get("TMPDIR") or config.option.basetemp or not sys.platform.startswith("linux"):
        return
    if not (RAM.is_dir() and os.access(RAM, os.W_OK)) or shutil.disk_usage(RAM).free < RAM_FREE:
        return
    os.environ["TMPDIR"] = str(RAM)
    tempfile.tempdir = None  # gettempdir() reads TMPDIR again


ROOT = Path(__file__).resolve().parent.parent
PROTOCOL = ROOT / "protocols" / "handover.toml"


def once_per_run(
    factory: pytest.TempPathFactory, name: str, make: Callable[[Path], str]
) -> tuple[Path, str]:
    """`make(folder)` run once in the whole test run, however many xdist workers ask for it:
    its folder and the text it returned (a command's output, say).

    A session fixture is made once per process, and each xdist worker is one: on 2 workers
    a cohort that tests of both need was simulated twice. The first worker to ask makes it in
    the run's shared temporary folder (the parent of every worker's), under a file lock (the
    pytest-xdist docs' pattern); the others wait for it and read what it wrote. What `make`
    writes is read only to the tests: a test that writes works on a copy of its own. A `make`
    that fails leaves nothing marked done, so each asker fails as it would alone."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:  # one process: nothing to share
        folder = factory.mktemp(name)
        return folder, make(folder)
    root = factory.getbasetemp().parent
    folder, done = root / name, root / f"{name}.done"
    with FileLock(str(root / f"{name}.lock")):
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)  # what a failed attempt left
            folder.mkdir()
            done.write_text(make(folder), encoding="utf-8", newline="")
    with done.open(encoding="utf-8", newline="") as f:  # a "\r" in the text stays one
        return folder, f.read()


@pytest.fixture(scope="session")
def protocol() -> Protocol:
    return load_protocol(PROTOCOL)


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data"


@pytest.fixture(autouse=True)
def not_under_make(monkeypatch: pytest.MonkeyPatch) -> None:
    """`make test` runs the suite under make, whose MAKELEVEL would make every printed
    continue-command read `make run …`; tests that want that set it themselves."""
    monkeypatch.delenv("MAKELEVEL", raising=False)


@pytest.fixture(autouse=True)
def console_reads_columns_per_print() -> None:
    """The CLI's consoles are made once per process, at the first command a test runs; rich
    would keep that command's COLUMNS for every later one. Read it per print instead, as a
    terminal's size is read, so each `CliRunner.invoke(env={"COLUMNS": ...})` gets its width."""
    from opto_cli.commands import common

    for console in (common.console, common.err_console):
        console._width = None


@pytest.fixture
def fake_robot(monkeypatch: pytest.MonkeyPatch) -> FakeRobot:
    """The stand-in robot (no physics) for every session the test runs in this process: where
    the session opens the simulated Sawyer (`opto_cli.session.run`, bound at its import), where
    a command or a cohort's member opens it itself (`opto_cli.robot.open_robot`, imported when
    it runs), the cohort's kept robots emptied for the test (none kept from before, none of
    the fake's after). For tests of what a session does and records, not of the physics."""
    return use_fake_robot(monkeypatch)


def use_fake_robot(monkeypatch: pytest.MonkeyPatch) -> FakeRobot:
    """`fake_robot`'s stand-in, set with `monkeypatch` (a session fixture's own context)."""
    import opto_cli.robot
    import opto_cli.session.run
    from opto_cli.robot.types import RobotConfig
    from opto_cli.simulation import cohort

    robot = FakeRobot()

    def open_robot(config: RobotConfig, gui: bool = False, pull: str = "stepped") -> FakeRobot:
        return robot

    monkeypatch.setattr(opto_cli.robot, "open_robot", open_robot)
    monkeypatch.setattr(opto_cli.session.run, "open_robot", open_robot)
    monkeypatch.setattr(cohort, "_KEPT", {})
    return robot


POWER_ARGS = ["simulate", "power", "-n", "3,2", "-k", "2", "--seed", "5", "--workers", "2"]
"""A small `opto simulate power`: 2 cohorts (seeds 5 and 6) of sizes 2 and 3, 2 processes."""


@dataclass(frozen=True)
class PowerRun:
    """What `POWER_ARGS --out out` printed (at 100 columns) and the folder it wrote."""

    output: str
    out: Path


def _cli_output(args: list[str], columns: int) -> str:
    """What `opto ARGS` printed, run in this process at `columns` as a test runs it (MAKELEVEL
    unset, the consoles' width read per print: the autouse fixtures above, which a session
    fixture's `make` runs without); the command must succeed."""
    from typer.testing import CliRunner

    from opto_cli.cli import app
    from opto_cli.commands import common

    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MAKELEVEL", raising=False)
        for console in (common.console, common.err_console):
            mp.setattr(console, "_width", None)
        result = CliRunner().invoke(app, args, env={"COLUMNS": str(columns)})
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="session")
def power_run(tmp_path_factory: pytest.TempPathFactory) -> PowerRun:
    """`POWER_ARGS` run once per test run (its sessions take most of a minute; `once_per_run`):
    the report test_power checks and the process engine's reference test_engine_ray compares
    Ray with. A test that writes into the folder works on a copy of its own."""

    def make(folder: Path) -> str:
        return _cli_output([*POWER_ARGS, "--out", str(folder / "power")], columns=100)

    folder, output = once_per_run(tmp_path_factory, "power-run", make)
    return PowerRun(output, folder / "power")


ZERO_NOISE_ARGS = ["simulate", "algorithm", "--noise", "0", "--population", "uniform"]
ZERO_NOISE_ARGS += ["--participants", "2000"]
ZERO_NOISE_ARGS += ["--readings", "printed,inclusive,study-code,study-code-float,bayes"]
"""DESIGN.md's study: 2,000 people of uniform ideals answering without noise (seed 1), as the
README's readings table gives its command (test_readme checks the two are the same words)."""


@dataclass(frozen=True)
class StudyOut:
    """What a command printed and the folder it wrote (its --out or --data)."""

    output: str
    out: Path


@pytest.fixture(scope="session")
def zero_noise_study(tmp_path_factory: pytest.TempPathFactory) -> StudyOut:
    """`ZERO_NOISE_ARGS --out study` run once per test run, at 200 columns (2,000 people take
    most of the study tests' time; `once_per_run`): test_simulate_cli judges its output and
    files, test_study its summary against DESIGN.md's figures, test_readme the README's
    readings table against what it printed. Read only."""

    def make(folder: Path) -> str:
        return _cli_output([*ZERO_NOISE_ARGS, "--out", str(folder / "study")], columns=200)

    folder, output = once_per_run(tmp_path_factory, "zero-noise-study", make)
    return StudyOut(output, folder / "study")


PROCESS_COHORT_ARGS = ["simulate", "cohort", "-n", "4", "--seed", "1", "-w", "2"]
"""A cohort of 4 on the process engine, 2 processes: each runs more than one session."""


@pytest.fixture(scope="session")
def process_cohort_run(tmp_path_factory: pytest.TempPathFactory) -> StudyOut:
    """`PROCESS_COHORT_ARGS --data data` on the process engine, never interrupted, run once
    per test run (its sessions take tens of seconds; `once_per_run`): what it printed and
    its data folder, which test_cohort analyzes and reruns (on a copy of its own) and whose
    SIM001 is tests/robot's `default_session`. Read only."""

    def make(folder: Path) -> str:
        from typer.testing import CliRunner

        from opto_cli.cli import app

        with pytest.MonkeyPatch.context() as mp:
            mp.delenv("MAKELEVEL", raising=False)
            result = CliRunner().invoke(app, [*PROCESS_COHORT_ARGS, "--data", str(folder / "data")])
        assert result.exit_code == 0, result.output
        return result.output

    folder, output = once_per_run(tmp_path_factory, "process", make)
    return StudyOut(output, folder / "data")


@pytest.fixture(scope="session")
def process_cohort(process_cohort_run: StudyOut) -> Path:
    """`process_cohort_run`'s data folder: the reference files test_processes compares a
    killed and resumed run's with. Read only."""
    return process_cohort_run.out


EXTRAPOLATED_ARGS = ["simulate", "replicate", "-n", "1", "-k", "1", "--workers", "1"]
EXTRAPOLATED_ARGS += ["--seed", PROCESS_COHORT_ARGS[PROCESS_COHORT_ARGS.index("--seed") + 1]]
EXTRAPOLATED_ARGS += ["--pull", "extrapolated"]
"""A replication of one cohort of one person on the extrapolated pull, of the process cohort's
seed: its cohort_1/SIM001 is `process_cohort_run`'s SIM001 with each pull's end extrapolated."""


@pytest.fixture(scope="session")
def extrapolated_run(tmp_path_factory: pytest.TempPathFactory) -> StudyOut:
    """`EXTRAPOLATED_ARGS --out fast` run once per test run (`once_per_run`), its figure left
    blank (test_replicate draws and judges one elsewhere): test_replicate judges the pull its
    report records, test_sim_pull compares its session with the stepped pull's. Read only."""
    from opto_cli.simulation.figures import replicate as replicate_figure

    def make(folder: Path) -> str:
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(replicate_figure, "draw", lambda figure, path: path.touch())
            return _cli_output([*EXTRAPOLATED_ARGS, "--out", str(folder / "fast")], columns=160)

    folder, output = once_per_run(tmp_path_factory, "extrapolated-run", make)
    return StudyOut(output, folder / "fast")


FIXTURE_STUDY = ROOT / "tests" / "fixtures" / "study"
FIXTURE_PROTOCOL = ROOT / "tests" / "fixtures" / "protocol.toml"


@pytest.fixture(scope="session")
def fixture_study_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`opto analyze` of the committed fixture study with `--spss --out`, run once per test
    run (its figures take seconds; `once_per_run`): the files test_analysis_export reads, and
    the first run test_outfolder reruns over (on a copy of its own)."""

    def make(folder: Path) -> str:
        from typer.testing import CliRunner

        from opto_cli.cli import app

        args = ["analyze", str(FIXTURE_STUDY), "--protocol", str(FIXTURE_PROTOCOL), "--spss"]
        result = CliRunner().invoke(app, [*args, "--out", str(folder / "results")])
        assert result.exit_code == 0, result.output
        return ""

    return once_per_run(tmp_path_factory, "fixture-study-out", make)[0] / "results"


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session: pytest.Session) -> None:
    """Under xdist, the controller writes the assertion-rewritten pycs of the test modules and
    conftests before its workers start, so that the rewrite (12 of a collection's 22 CPU s) is
    paid once, not once per worker, even in a fresh clone. Only where bytecode may be written
    (`make test` and `make check` allow it for their run); the workers then read those pycs, or
    rewrite a module themselves if its pyc is missing, stale or of another pytest. Hypothesis's
    Unicode tables are made beside them (`_unicode_tables_made_beside`)."""
    config = session.config
    if not config.pluginmanager.has_plugin("dsession"):
        return
    _unicode_tables_made_beside(config)
    if sys.dont_write_bytecode:
        return
    try:  # pytest's own rewriting, not a public API: without it the workers rewrite as before
        from _pytest.assertion.rewrite import (
            PYC_TAIL,
            _read_pyc,
            _rewrite_test,
            _write_pyc_fp,
            get_cache_dir,
        )
    except ImportError:
        return
    patterns = [*config.getini("python_files"), "conftest.py"]
    tops = [config.invocation_params.dir / arg.partition("::")[0] for arg in config.args]
    files = {f for top in tops for f in ([top] if top.is_file() else top.rglob("*.py"))}
    stale = []
    for path in sorted(files):
        if not any(fnmatch.fnmatch(path.name, pattern) for pattern in patterns):
            continue
        pyc = get_cache_dir(path) / (path.name[:-3] + PYC_TAIL)
        if _read_pyc(path, pyc) is None:
            stale.append((path, pyc))

    def rewrite(todo: list[tuple[Path, Path]]) -> None:
        for path, pyc in todo:
            try:
                source_hash, code = _rewrite_test(path, config)
            except SyntaxError:  # the worker that imports it reports it, as without this pass
                continue
            pyc.parent.mkdir(exist_ok=True)
            partial = pyc.with_name(f"{pyc.name}.{os.getpid()}")
            with partial.open("wb") as out:
                _write_pyc_fp(out, source_hash, code)
            partial.replace(pyc)  # atomic, as pytest's own: a reader never sees half a pyc

    # In a fresh clone all of them (4.5 CPU s, before any worker starts): every other one in a
    # forked copy of this process, on the other core
    child = os.fork() if len(stale) > 1 and (os.cpu_count() or 1) > 1 else -1
    if child == 0:
        try:
            rewrite(stale[1::2])
        finally:
            os._exit(0)
    rewrite(stale if child < 0 else stale[::2])
    if child > 0:
        os.waitpid(child, 0)


def _unicode_tables_made_beside(config: pytest.Config) -> None:
    """Hypothesis's tables of Unicode (each character's category, what UTF-8 encodes), made in
    a process of their own beside the workers' collection: in a fresh clone, whose .hypothesis
    lacks them, every worker made both itself, 2 CPU s each, at its first text strategy (the
    process reads them in 0.2 s where they are made). The workers then read the files
    (hypothesis writes them whole, by a rename). Asked for in a process of its own, not here:
    hypothesis warns of storage read while plugins start."""
    make = (
        "from hypothesis.internal import charmap as c; c.charmap(); c.intervals_from_codec('utf-8')"
    )
    config.add_cleanup(subprocess.Popen([sys.executable, "-c", make]).wait)


def figures_copied_from(
    mp: pytest.MonkeyPatch,
    folder: Path,
    names: Sequence[str] | None = None,
    notes: Sequence[str] = (),
) -> None:
    """`figures.draw_all` copies the figures `folder` holds, as `opto analyze --out` of the
    same study drew them there (`fixture_study_out`, say), and gives their `notes`, instead of
    drawing them again: for a test of an analyze whose figures it does not judge (a figure it
    does judge, such as `--participant`'s, is still drawn). `names`: the figures drawn there,
    in order; by default the five of a study without objects (asserted)."""
    from opto_cli.analysis import figures, report
    from opto_cli.analysis.results import Results

    def copy(results: Results, out: Path, given: list[str] | None = None) -> list[Path]:
        if names is None:
            assert not results.objects, "a study with objects draws a set per object"
        if given is not None:
            given.extend(notes)
        drawn = report.FIGURES if names is None else names
        return [Path(shutil.copyfile(folder / name, out / name)) for name in drawn]

    mp.setattr(figures, "draw_all", copy)


# -- test_markup's and test_hostile_smaller's plain session and its figures, made once a run --


def robot_log(folder: Path, note: str = "") -> Path:
    path = folder / "robot.log"
    lines = ["ok"] * 400
    if note:
        lines[0] = f"fail drop {note}"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def session_args(data: Path, protocol: Path | None, log: Path, pid: str = "P01") -> list[str]:
    chosen = ["--protocol", str(protocol)] if protocol else []
    return ["run", "--participant", pid, "--data", str(data), *chosen, "--simulated"] + [
        "--seed",
        "1",
        "--robot",
        "manual",
        "--robot-log",
        str(log),
        "--view",
        "none",
    ]


@pytest.fixture(scope="session")
def plain_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's protocol run once per test run (`session_args` without a protocol: P01,
    seed 1; `once_per_run`): the data folder test_markup's subscale, `sessions` and `--out`
    cases and test_hostile_smaller's SPSS case read, each from a copy of its own."""

    def make(tmp: Path) -> str:
        from typer.testing import CliRunner

        from opto_cli.cli import app

        result = CliRunner().invoke(app, session_args(tmp / "data", None, robot_log(tmp)))
        assert result.exit_code == 0, result.output
        return ""

    return once_per_run(tmp_path_factory, "markup-session", make)[0] / "data"


@dataclass(frozen=True)
class Drawn:
    """Figures drawn once (`plain_figures`): their folder, names in drawing order, notes."""

    folder: Path
    names: list[str]
    notes: list[str]


@pytest.fixture(scope="session")
def plain_figures(tmp_path_factory: pytest.TempPathFactory, plain_session: Path) -> Drawn:
    """`analyze --include-pilot --out` of `plain_session`, run once per test run: the figures
    it drew (in order) and its figure notes, which each `--out path` case's analyze, of the
    same session, copies (`figures_copied_from`) instead of drawing them again: what those cases judge
    is the folder's path on the screen, not the figures (tests/analysis draws and reads them).
    """
    from typer.testing import CliRunner

    from opto_cli.analysis import figures
    from opto_cli.analysis.results import Results
    from opto_cli.cli import app

    def make(folder: Path) -> str:
        drawn: list[str] = []
        notes: list[str] = []
        real = figures.draw_all

        def recording(results: Results, out: Path, given: list[str] | None = None) -> list[Path]:
            paths = real(results, out, notes)
            drawn.extend(p.name for p in paths)
            if given is not None:
                given.extend(notes)
            return paths

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(figures, "draw_all", recording)
            args = ["analyze", str(plain_session), "--include-pilot", "--out", str(folder / "out")]
            result = CliRunner().invoke(app, args)
        assert result.exit_code == 0, result.output
        assert drawn, result.output
        return json.dumps({"names": drawn, "notes": notes})

    folder, text = once_per_run(tmp_path_factory, "markup-figures", make)
    made = json.loads(text)
    return Drawn(folder / "out", made["names"], made["notes"])


# -- xdist: a module that shares processes across its tests runs on one worker ---------------

# Modules whose tests share a module's processes (a ROS rig: master, ros-sim and bridge; a Ray
# cluster) or that run longest, costliest first. xdist's worksteal cuts the collection by count,
# into one run of tests per worker and then the tail of a worker's run for a worker gone idle, so
# a module cut in two starts its processes twice (a rig ~5-10 CPU s: test_ros_controls', now
# test_ros_coarse's, in 3 runs of 3 at stop 43). Each of these goes first in a worker's run,
# which nothing steals from.
FRONT_MODULES = (
    "tests/robot/ros/test_ros.py",
    "tests/robot/ros/test_ros_coarse.py",
    "tests/test_engine_ray.py",
    "tests/robot/ros/test_ros_stops.py",
    "tests/robot/ros/test_sim_messages.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under xdist, put FRONT_MODULES at the start of the runs worksteal first hands out (the
    k-th to the k-th worker, round robin), the other tests in their order between them."""
    workers = getattr(config, "workerinput", {}).get("workercount")
    if not workers:
        return
    fronts: list[list[pytest.Item]] = [[] for _ in range(workers)]
    rest = []
    for item in items:
        module = item.nodeid.partition("::")[0]
        if module in FRONT_MODULES:
            fronts[FRONT_MODULES.index(module) % workers].append(item)
        else:
            rest.append(item)
    ordered: list[pytest.Item] = []
    left = len(items)
    for worker, front in enumerate(fronts):
        size = left // (workers - worker)  # worksteal's first share: what is left over the idle
        left -= size
        ordered += front
        ordered += rest[: max(0, size - len(front))]
        del rest[: max(0, size - len(front))]
    items[:] = ordered + rest


# -- signal dispositions: each test starts with the ones the run started with ----------------

_STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
_found_signals: dict[str, object] = {}


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> object:
    """Note the stop signals' handlers before the test (and the fixtures it sets up)."""
    import signal

    if not _found_signals:
        _found_signals.update({n: signal.getsignal(getattr(signal, n)) for n in _STOP_SIGNALS})
    return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> object:
    """Put back a stop signal a test (or a fixture it tore down) left changed: an ignored
    SIGINT is inherited by every process a later test starts, and a cohort's Ctrl-C test then
    saw its driver ignore Ctrl-C while its workers paused (exit 1, not 130). A test that leaves
    one ignored is named in a warning."""
    import signal
    import warnings

    result = yield
    for name, handler in _found_signals.items():
        number = getattr(signal, name)
        now = signal.getsignal(number)
        if now != handler:
            signal.signal(number, handler)  # type: ignore[arg-type]
            if now == signal.SIG_IGN:
                warnings.warn(f"{item.nodeid} left {name} ignored", stacklevel=1)
    return result


# --- one algorithm study on one process and on two (test_study, test_engine_ray) -------------

if TYPE_CHECKING:
    import pandas as pd

SPLIT_STUDY = ("inclusive", "stochastic"), 201, 9
"""Readings, people and seed: 201 people are three chunks of 100, 100 and 1 on two processes or
CPUs (one takes two, the last a part), the fewest that show it."""


@dataclass(frozen=True)
class SplitStudy:
    """`SPLIT_STUDY`'s rows in one process, on two, and the progress steps the two heard."""

    one: pd.DataFrame
    two: pd.DataFrame
    seen: list[int]


@pytest.fixture(scope="session")
def split_study(tmp_path_factory: pytest.TempPathFactory, protocol: Protocol) -> SplitStudy:
    """`SPLIT_STUDY` run once per test run (`once_per_run`: on 2 workers the two tests were
    apart, and each worker ran it, two spawned processes included), its rows kept as pickles
    (a DataFrame read back the same, dtypes and index too): test_study judges the two process
    counts against each other, test_engine_ray Ray against them. Read only."""
    import pandas as pd

    from opto_cli.simulation import algorithm_study

    def make(folder: Path) -> str:
        readings, people, seed = SPLIT_STUDY
        config = algorithm_study.StudyConfig(readings, people, seed=seed)
        seen: list[int] = []
        one = algorithm_study.run_study(protocol, config, workers=1)
        two = algorithm_study.run_study(protocol, config, workers=2, progress=seen.append)
        one.to_pickle(folder / "one.pkl")
        two.to_pickle(folder / "two.pkl")
        return json.dumps(seen)

    folder, seen = once_per_run(tmp_path_factory, "split-study", make)
    one, two = (pd.read_pickle(folder / f"{n}.pkl") for n in ("one", "two"))
    return SplitStudy(one, two, json.loads(seen))
