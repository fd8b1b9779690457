"""Every example the README and `--help` give works as typed, in the venv the README's set-up
makes: `.venv/bin/opto` with the venv not activated, from a folder laid out as the repository's
top level (its `protocols/` and `data/README.md`).

Each example is parsed as typed by the CLI itself (an unknown option, a bad value or a missing
argument fails here), and each one that finishes in seconds is run as typed and ends as the
README says (one of tens of seconds with one value smaller, listed in `SMALLER`). The rest (servers, sweeps of minutes, a Ray cluster, a second terminal) are listed
in `PARSED_ONLY` with the test that runs them smaller; an example in neither list fails, so a
new one is placed on purpose.
"""

from __future__ import annotations

import inspect
import json
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.main import get_command

from opto_cli.cli import app
from tests.brisk import brisk_protocol
from tests.conftest import _cli_output, once_per_run, use_fake_robot

pytestmark = pytest.mark.slow  # every test here runs the docs' commands as processes

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
OPTO = Path(sys.executable).parent / "opto"  # the venv's script, as `.venv/bin/opto`


def help_examples() -> list[str]:
    """Each command's `Example: opto …` (the last paragraph of its docstring)."""
    root: Any = get_command(app)
    found: list[str] = []

    def walk(cmd: Any, ctx: Any) -> None:
        if hasattr(cmd, "list_commands"):
            for name in cmd.list_commands(ctx):
                walk(cmd.get_command(ctx, name), ctx)
            return
        last = inspect.cleandoc(cmd.help or "").split("\n\n")[-1]
        found.extend(re.findall(r"Example: (opto [^\n]+)", last))

    ctx = root.make_context("opto", [], resilient_parsing=True)
    walk(root, ctx)
    return found


def readme_examples() -> list[str]:
    """The typed commands of the README and of docs/*.md: `$ opto …` in their code blocks and
    their indented `opto …`."""
    found: list[str] = []
    for page in [README, *sorted((ROOT / "docs").glob("*.md"))]:
        fenced = False
        for line in page.read_text(encoding="utf-8").splitlines():
            if line.startswith("```"):
                fenced = not fenced
            elif fenced and line.startswith("$ opto "):
                found.append(line[2:])
            elif not fenced and line.startswith("    opto "):
                found.append(line.strip())
    return found


def words(example: str) -> list[str]:
    """The example as the shell splits it (a trailing `&` and `# comment` are the shell's)."""
    argv = shlex.split(example, comments=True)
    if argv and argv[-1] == "&":
        argv = argv[:-1]
    assert argv[0] == "opto", example
    return argv[1:]


# Examples not run here, each with why and where it runs (smaller or as a process).
PARSED_ONLY = {
    "opto robot check tcp://127.0.0.1:5757": "asks before moving the arm; run with --yes below",
    "opto robot serve --port 5757": "a server (runs until stopped); started in the robot example",
    "opto robot ros-bridge --arm protocols/arms/sawyer.toml --port 5757": (
        "a ROS node: needs a ROS master (tests/robot/ros)"
    ),
    "opto robot ros-sim --arm protocols/arms/sawyer.toml --rate 10": (
        "a ROS node: needs a ROS master (tests/robot/ros)"
    ),
    "opto simulate replicate --participants 30 --cohorts 5 --seed 1 --out replication": (
        "minutes of simulated sessions (tests/test_replicate.py runs it small)"
    ),
    "opto simulate power --participants 10,20,30,40 --cohorts 10 --seed 1 --out power": (
        "minutes of simulated sessions (tests/test_power.py runs it small)"
    ),
    "opto simulate cohort --participants 30 --seed 1 --data sim-data": (
        "30 simulated sessions (tests/test_cohort.py runs cohorts of a few)"
    ),
    "opto simulate calibrate --joint --write fitted.toml": (
        "a fit of minutes (tests/test_fit.py fits small)"
    ),
    "opto simulate cohort --participants 300 --data sim-data --engine ray --address auto": (
        "needs a running Ray cluster (tests/test_engine_ray.py runs a local one)"
    ),
    "opto simulate cohort --participants 3000 --seed 1 --data sim-data --engine ray --address auto": (
        "needs a running Ray cluster (docs/ray.md; tests/test_engine_ray.py runs a local one)"
    ),
    "opto run --participant P07 --robot manual:/dev/pts/3   # a second person sets the robot": (
        "a second person's terminal (tests/robot/test_manual.py)"
    ),
}


def all_examples() -> list[str]:
    return list(dict.fromkeys([*help_examples(), *readme_examples()]))


def parse(argv: list[str]) -> Any:
    """The command's context for `argv`, parsed as `opto` would (nothing is run)."""
    cmd: Any = get_command(app)
    name, parent = "opto", None
    while True:
        ctx = cmd.make_context(name, list(argv), parent=parent)
        if not hasattr(cmd, "resolve_command"):
            return ctx
        rest = [*getattr(ctx, "_protected_args", []), *ctx.args]
        name, cmd, argv = cmd.resolve_command(ctx, rest)
        parent = ctx


def test_the_examples_are_found() -> None:
    helps, readme = help_examples(), readme_examples()
    assert len(set(helps)) == len(helps) >= 19  # one per command (tests/test_cli.py: each has)
    assert "opto run --participant P07" in helps
    assert "opto run --participant P07 --seed 7" in readme
    assert "opto robot serve --port 5757 &" in readme


@pytest.mark.parametrize("example", all_examples())
def test_every_example_parses_as_typed(example: str) -> None:
    try:
        parse(words(example))
    except Exception as exc:  # click's usage errors, as `opto` would print them
        format_message = getattr(exc, "format_message", None)
        message = format_message() if callable(format_message) else str(exc)
        pytest.fail(f"{example!r} does not parse as typed: {message}")


def test_parse_catches_what_would_fail_as_typed() -> None:
    for wrong, says in (
        ("handover --v-max fast", "Invalid value for '--v-max'"),
        ("run --participant P07 --nope", "No such option: --nope"),
        ("simulate powr", "No such command 'powr'"),
    ):
        with pytest.raises(Exception) as caught:
            parse(shlex.split(wrong))
        assert says in caught.value.format_message()  # type: ignore[attr-defined]


# -- run as typed --------------------------------------------------------------------------


def shell_env(home: Path) -> dict[str, str]:
    """The README's shell after `make`: the venv not activated, no display, no input, a home
    folder of its own (made here) and no matplotlib or XDG folder set (an analyze in this
    process sets MPLCONFIGDIR)."""
    drop = ("OPTO_", "VIRTUAL_ENV", "MPL", "XDG_")
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    home.mkdir(exist_ok=True)
    env.update(PATH="/usr/bin:/bin", HOME=str(home), COLUMNS="80")
    env.pop("DISPLAY", None)
    return env


def layout(where: Path) -> Path:
    """A folder laid out as the repository's top level, with nothing recorded yet."""
    where.mkdir(parents=True, exist_ok=True)
    shutil.copytree(ROOT / "protocols", where / "protocols")
    (where / "data").mkdir()
    shutil.copy(ROOT / "data" / "README.md", where / "data" / "README.md")
    return where


def typed(example: str, cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(OPTO), *as_run(example)],
        cwd=cwd,
        env=shell_env(cwd / ".home"),
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="session")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A lab folder where P07 is tuned and evaluated, from a file of answers (not simulated),
    run in this process on the stand-in robot (`use_fake_robot`; as a process on the simulated
    Sawyer it cost 1.3 CPU s, here 0.2): the examples run on it judge what they say and their
    exit, not the session's handovers. Made once per test run (`once_per_run`: the examples on
    it may run on several xdist workers). Read only."""

    def make(folder: Path) -> str:
        where = layout(folder / "opto")
        (where / "ones.txt").write_text("1\n" * 200, encoding="utf-8")
        brisk_protocol(where)
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(where)
            use_fake_robot(mp)
            args = ["run", "--participant", "P07", "--choices", "ones.txt"]
            output = _cli_output([*args, "--protocol", "brisk.toml"], columns=80)
        assert "Session complete" in output, output
        return ""

    return once_per_run(tmp_path_factory, "examples-lab", make)[0] / "opto"


@pytest.fixture
def lab(tuned: Path, tmp_path: Path) -> Iterator[Path]:
    """A fresh copy of the tuned folder for one example (examples write into it)."""
    copy = tmp_path / "opto"
    shutil.copytree(tuned, copy, symlinks=True)
    yield copy


@pytest.fixture
def fresh(tmp_path: Path) -> Path:
    return layout(tmp_path / "opto")


def no_traceback(done: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in done.stderr + done.stdout, done.stderr


# example → (folder, exit code, what the output says). 3: a session paused for want of input
# (stdin is closed), its continue command printed; 130: the questionnaire stopped, its answers
# saved.
RUN = {
    "opto run --participant P07": ("fresh", 3, "--resume"),
    "opto run --participant P07 --seed 7": ("fresh", 3, "--resume"),
    "opto evaluate --participant P07": ("lab", 3, "--resume"),
    "opto questionnaire --participant P07 --when post": ("lab", 130, "rerun to continue"),
    "opto sessions data/": ("lab", 0, "P07"),
    "opto analyze data/ --out results/": ("lab", 0, "Wrote"),
    "opto protocol validate protocols/objects.toml": ("fresh", 0, "OK protocols/objects.toml"),
    "opto protocol show": ("fresh", 0, "v_max"),
    "opto protocol trace v_max --ideal 0.2 --reading printed": ("fresh", 0, "v_max"),
    "opto handover --v-max 0.6": ("fresh", 0, "0.6"),
    "opto handover --v-max 0.6 --x 0.85 --json": ("fresh", 0, '"success"'),
    "opto render --out handover.png --v-max 0.6 --z 0.2": ("fresh", 0, "handover.png"),
    "opto simulate algorithm --participants 10000 --readings printed,inclusive": (
        "fresh",
        0,
        "inclusive",
    ),
}
ROBOT = [e for e in readme_examples() if "5757" in e and "manual:" not in e]

SMALLER = {
    "opto simulate algorithm --participants 10000 --readings printed,inclusive": (
        "--participants",
        "10000",
        "200",
    ),
}
"""Examples run as typed but for one value, with why: 10,000 people are about 27 CPU s, 200
about 3 (1,000 about 5), on the same processes (two chunks of people, two workers), with the
same table (the typed words parse above)."""


def as_run(example: str) -> list[str]:
    """The example's words as run here: as typed, or with its `SMALLER` value."""
    argv = words(example)
    if example in SMALLER:
        option, typed_value, run_value = SMALLER[example]
        at = argv.index(option) + 1
        assert argv[at] == typed_value, example
        argv[at] = run_value
    return argv


def test_every_example_is_run_or_says_why_not() -> None:
    placed = set(RUN) | set(PARSED_ONLY) | set(ROBOT)
    unplaced = [e for e in all_examples() if e not in placed]
    assert not unplaced, f"examples neither run nor listed in PARSED_ONLY: {unplaced}"
    stale = [e for e in [*RUN, *PARSED_ONLY] if e not in all_examples()]
    assert not stale, f"no longer in the README, docs/ or --help: {stale}"


@pytest.mark.parametrize("example", sorted(RUN))
def test_the_example_runs_as_typed(example: str, request: pytest.FixtureRequest) -> None:
    folder, code, says = RUN[example]
    where: Path = request.getfixturevalue(folder)
    done = typed(example, where)
    no_traceback(done)
    assert done.returncode == code, (done.stdout[-2000:], done.stderr[-2000:])
    assert says in done.stdout + done.stderr
    if "--json" in example:
        assert json.loads(done.stdout)["success"] is True
    if "--out" in example:
        out = where / words(example)[words(example).index("--out") + 1]
        assert out.exists()
    if words(example)[0] == "analyze":  # its figures: matplotlib writes nothing under home
        assert (out / "tuned_values.png").exists()
        home = where / ".home"
        assert [str(p.relative_to(home)) for p in home.rglob("*")] == []
    if example in SMALLER:
        _, _, value = SMALLER[example]
        assert f"Algorithm study: {value} simulated participants" in done.stdout, done.stdout
    hints = re.findall(r"(\S*opto) (?:run|evaluate|questionnaire) ", done.stdout + done.stderr)
    assert all(h == str(OPTO) for h in hints), hints  # a hint names the opto that works here


def _free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def test_the_robot_example_runs_as_typed(fresh: Path) -> None:
    """The README's lines in order: a server in the background, the check, a session on it."""
    serve, check, run = ROBOT
    if not _free(5757):
        pytest.skip("port 5757 is in use here (the README's example needs it)")
    env = shell_env(fresh / ".home")
    server = subprocess.Popen(
        [str(OPTO), *words(serve)],
        cwd=fresh,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while _free(5757):
            assert server.poll() is None, server.communicate()[0]
            assert time.monotonic() < deadline, "the server did not listen within 120 s"
            time.sleep(0.2)
        checked = typed(check, fresh)
        no_traceback(checked)
        assert checked.returncode == 0, checked.stdout + checked.stderr
        session = typed(run, fresh)
        no_traceback(session)
        assert session.returncode == 3, session.stdout + session.stderr  # paused: no input
        meta = json.loads((fresh / "data" / "P07" / "S1" / "session.json").read_text())
        assert "tcp://127.0.0.1:5757" in json.dumps(meta)
    finally:
        server.terminate()
        server.wait(timeout=30)
