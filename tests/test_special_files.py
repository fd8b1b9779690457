"""Special files and sizes (issue 21, class 8): every file argument is a regular file of a
bounded size, or a clear refusal; every large request refuses beyond a stated limit.

The corpus: every file argument (a protocol for `protocol validate`, `show`, `trace`, `run` and
`analyze`; `--choices`; `--robot-log`; `--questionnaires` for `questionnaire` and `analyze`;
`questionnaire --import`; `robot serve --journal`) × a FIFO with no writer, /dev/zero, a folder
and a file one byte over its limit (sparse); both TOML files × nesting 50,000 deep; every count
option × one over its limit. Each case must end (a watchdog thread: a FIFO once hung forever),
exit 2 with one message and no Traceback. `test_the_corpus_size` states its size.
"""

from __future__ import annotations

import os
import shutil
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner, Result

from opto_cli import limits
from opto_cli.cli import app

from .conftest import once_per_run

runner = CliRunner()
HANG = 120.0
"""Seconds after which a case counts as hung (a guard against blocking forever, not a speed goal)."""


def invoke(args: list[str]) -> Result:
    box: dict[str, Result] = {}
    worker = threading.Thread(target=lambda: box.update(r=runner.invoke(app, args)), daemon=True)
    worker.start()
    worker.join(HANG)
    assert not worker.is_alive(), f"{args} did not end: it blocks on the file"
    return box["r"]


def one_refusal(result: Result, *wanted: str) -> str:
    output = result.output
    assert "Traceback" not in output, output
    assert result.exit_code == 2, output
    assert output.count("Error") == 1, output
    flat = " ".join(output.split())
    for text in wanted:
        assert text in flat, (text, output)
    return output


def fifo(tmp: Path) -> Path:
    path = tmp / "pipe"
    os.mkfifo(path)
    return path


def zero(tmp: Path) -> Path:
    return Path("/dev/zero")


def folder(tmp: Path) -> Path:
    path = tmp / "folder.toml"
    path.mkdir()
    return path


def huge(limit: int) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        path = tmp / "huge"
        with path.open("wb") as handle:
            handle.truncate(limit + 1)  # sparse: no disk used
        return path

    return make


SPECIALS: dict[str, tuple[Callable[[Path], Path] | None, str]] = {
    "fifo": (fifo, "is a FIFO (named pipe), not a regular file"),
    "/dev/zero": (zero, "is a device, not a regular file"),
    "folder": (folder, "is a folder"),
    "huge": (None, "at most"),
}

ARGS = ("--data", "data")


def _simulated(*more: str) -> list[str]:
    return ["run", "--participant", "P01", "--simulated", "--seed", "1", *ARGS, *more]


FILE_ARGUMENTS: dict[str, tuple[int, Callable[[Path], list[str]]]] = {
    "protocol validate FILE": (limits.PROTOCOL_BYTES, lambda f: ["protocol", "validate", str(f)]),
    "protocol show FILE": (limits.PROTOCOL_BYTES, lambda f: ["protocol", "show", str(f)]),
    "protocol trace --protocol": (
        limits.PROTOCOL_BYTES,
        lambda f: ["protocol", "trace", "v_max", "--ideal", "0.3", "--protocol", str(f)],
    ),
    "run --protocol": (limits.PROTOCOL_BYTES, lambda f: _simulated("--protocol", str(f))),
    "run --choices": (
        limits.SCRIPT_BYTES,
        lambda f: ["run", "--participant", "P01", *ARGS, "--choices", str(f)],
    ),
    "run --robot-log": (
        limits.SCRIPT_BYTES,
        lambda f: _simulated("--robot", "manual", "--robot-log", str(f)),
    ),
    "questionnaire --questionnaires": (
        limits.QUESTIONNAIRES_BYTES,
        lambda f: [
            *("questionnaire", "--participant", "P01", "--when", "pre", *ARGS),
            *("--questionnaires", str(f)),
        ],
    ),
    "questionnaire --import": (
        limits.IMPORT_BYTES,
        lambda f: ["questionnaire", "--import", str(f), *ARGS],
    ),
    "analyze --questionnaires": (
        limits.QUESTIONNAIRES_BYTES,
        lambda f: ["analyze", "data", "--include-pilot", "--questionnaires", str(f)],
    ),
    "analyze --protocol": (
        limits.PROTOCOL_BYTES,
        lambda f: ["analyze", "data", "--include-pilot", "--protocol", str(f)],
    ),
    "robot serve --journal": (
        limits.JOURNAL_BYTES,
        lambda f: ["robot", "serve", "--port", "0", "--journal", str(f)],
    ),
}


@pytest.fixture(scope="session")
def one_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The data folder of one simulated session (`_simulated`'s on the manual robot), run once
    per test run (`once_per_run`): what `a_session` copies."""

    def make(folder: Path) -> str:
        args = ["run", "--participant", "P01", "--simulated", "--seed", "1"]
        args += ["--data", str(folder / "data"), "--robot", "manual"]
        result = runner.invoke(app, [*args, "--robot-log", str(ok_log(folder))])
        assert result.exit_code == 0, result.output
        return ""

    return once_per_run(tmp_path_factory, "special-files-session", make)[0] / "data"


@pytest.fixture
def a_session(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, one_session: Path) -> Path:
    """A folder with one simulated session, for the commands that read one (`analyze`): the
    shared one (`one_session`) copied, as if run there."""
    monkeypatch.chdir(tmp_path)
    shutil.copytree(one_session, tmp_path / "data")
    return tmp_path


def ok_log(tmp: Path) -> Path:
    path = tmp / "ok.log"
    path.write_text("ok\n" * 400, encoding="utf-8")
    return path


@pytest.mark.parametrize("special", SPECIALS)
@pytest.mark.parametrize("argument", FILE_ARGUMENTS)
def test_every_file_argument_refuses_a_special_or_huge_file(
    argument: str, special: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, request: Any
) -> None:
    if argument.startswith("analyze"):
        request.getfixturevalue("a_session")
    monkeypatch.chdir(tmp_path)
    limit, build = FILE_ARGUMENTS[argument]
    make, said = SPECIALS[special]
    path = (make or huge(limit))(tmp_path)
    result = invoke(build(path))
    if argument == "analyze --protocol":  # passed over for the protocol the sessions recorded
        assert result.exit_code == 0 and "Traceback" not in result.output, result.output
        return
    one_refusal(result, said)


def deep(tmp: Path) -> Path:
    path = tmp / "deep.toml"
    path.write_text("a = " + "[" * 50_000 + "]" * 50_000 + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "build",
    [
        lambda f: ["protocol", "validate", str(f)],
        lambda f: ["protocol", "show", str(f)],
        lambda f: _simulated("--protocol", str(f)),
        lambda f: [
            *("questionnaire", "--participant", "P01", "--when", "pre", *ARGS),
            *("--questionnaires", str(f)),
        ],
    ],
    ids=["validate", "show", "run", "questionnaire"],
)
def test_toml_nested_50000_deep_is_refused(build: Any, tmp_path: Path) -> None:
    one_refusal(invoke(build(deep(tmp_path))), limits.TOO_DEEP)


COUNTS = {
    "simulate cohort -n": (["simulate", "cohort", *ARGS, "-n"], limits.MAX_COHORT),
    "simulate cohort --workers": (["simulate", "cohort", *ARGS, "--workers"], limits.MAX_WORKERS),
    "simulate replicate -n": (["simulate", "replicate", "-n"], limits.MAX_COHORT),
    "simulate replicate -k": (["simulate", "replicate", "-k"], limits.MAX_COHORTS),
    "simulate algorithm -n": (["simulate", "algorithm", "-n"], limits.MAX_SIMULATED),
    "simulate calibrate -n": (["simulate", "calibrate", "-n"], limits.MAX_SIMULATED),
    "simulate calibrate --rounds": (
        ["simulate", "calibrate", "--joint", "--rounds"],
        limits.MAX_ROUNDS,
    ),
}


@pytest.mark.parametrize("count", COUNTS)
def test_every_count_refuses_beyond_its_stated_limit(count: str, tmp_path: Path) -> None:
    args, limit = COUNTS[count]
    for n in (limit + 1, 1_000_000_000):
        result = invoke([*args, str(n)])
        assert result.exit_code == 2 and "Traceback" not in result.output, result.output
        assert f"{limit}" in result.output.replace(",", ""), result.output
    assert not (tmp_path / "data").exists()


def test_read_input_reads_a_regular_file_up_to_its_limit(tmp_path: Path) -> None:
    path = tmp_path / "f"
    path.write_bytes(b"x" * 10)
    assert limits.read_input(path, 10) == b"x" * 10
    with pytest.raises(limits.UnreadableError, match="at most 9 bytes"):
        limits.read_input(path, 9)


def test_the_corpus_size() -> None:
    """The size the issue's note states."""
    assert len(FILE_ARGUMENTS) * len(SPECIALS) == 44
    assert len(COUNTS) * 2 == 14
