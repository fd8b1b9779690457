"""No traceback from any output stream (issue 31, point 6).

A console that cannot encode UTF-8 gets plain characters (`streams.plain`); a closed, full or
broken stdout ends the command with one line on stderr (none for a pipe whose reader left), and
a session it stops is paused, to be resumed. The real console script runs in a child process,
since only a real file descriptor can be closed or full.

The corpus: 3 consoles that cannot encode UTF-8 (ascii, latin-1, POSIX) × 6 commands, and a
closed and a full stdout × 9 commands (`every_command`), a pipe whose reader left.
"""

from __future__ import annotations

import errno
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli import streams
from opto_cli.cli import app
from opto_cli.testing.fakes import FakeRobot
from tests.brisk import brisk_protocol

ROOT = Path(__file__).resolve().parent.parent
OPTO = Path(sys.executable).with_name("opto")
STUDY = ROOT / "tests" / "fixtures" / "study"


def _characters() -> set[str]:
    """Every non-ASCII character in opto's own text (its source and its protocols)."""
    files = [*(ROOT / "opto_cli").rglob("*.py"), *(ROOT / "protocols").rglob("*.toml")]
    return {c for f in files for c in f.read_text(encoding="utf-8") if not c.isascii()}


def test_every_character_opto_writes_has_a_plain_stand_in() -> None:
    chars = _characters()
    assert len(chars) > 40  # the corpus: box lines, marks, Greek letters, hostile digits
    for c in chars:
        stand_in = streams.plain(c)
        assert stand_in.isascii() and stand_in and stand_in != "?", (c, stand_in)


@pytest.mark.parametrize(
    ("char", "stand_in"),
    [("┳", "+"), ("─", "-"), ("│", "|"), ("═", "="), ("½", "1/2"), ("é", "e"), ("٥", "5")],
)
def test_box_joints_lines_fractions_accents_and_digits(char: str, stand_in: str) -> None:
    assert streams.plain(char) == stand_in


def test_a_character_without_a_stand_in_and_a_lone_surrogate_are_a_question_mark() -> None:
    assert streams.plain("中") == "?"
    assert streams.plain("\udcff") == "?"  # a file name's undecodable byte


def test_the_handler_writes_what_the_encoding_cannot() -> None:
    raw = io.BytesIO()
    text = io.TextIOWrapper(raw, encoding="ascii", errors=streams.ERRORS)
    text.write("┌─┐ 0.5 ± 0.1 · α ≥ 2 · 中")
    text.flush()
    assert raw.getvalue() == b"+-+ 0.5 +/- 0.1 . alpha >= 2 . ?"


def test_a_lost_stream_is_not_an_oserror_so_no_disk_full_message_names_it() -> None:
    class Full(io.StringIO):
        def write(self, s: str) -> int:
            raise OSError(errno.ENOSPC, "No space left on device")

    guarded = streams.GuardedStream(Full(), "standard output")
    with pytest.raises(streams.OutputLostError, match="standard output: No space left") as lost:
        guarded.write("x")
    assert not isinstance(lost.value, OSError)
    closed = io.StringIO()
    closed.close()
    with pytest.raises(streams.OutputLostError):
        streams.GuardedStream(closed, "standard output").write("x")


def opto(
    *args: str, env: dict[str, str] | None = None, stdout: int | None = None, cwd: Path
) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [str(OPTO), *args],
        env={**os.environ, "COLUMNS": "80", **(env or {})},
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE if stdout is None else stdout,
        stderr=subprocess.PIPE,
        cwd=cwd,
        timeout=300,
    )


ASCII = {"PYTHONIOENCODING": "ascii"}
LATIN_1 = {"PYTHONIOENCODING": "latin-1"}
POSIX = {"LC_ALL": "POSIX", "LANG": "", "PYTHONUTF8": "0", "PYTHONIOENCODING": ""}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "env", "encoding"),
    [("ascii", ASCII, "ascii"), ("latin-1", LATIN_1, "latin-1"), ("POSIX", POSIX, "ascii")],
)
def test_a_console_that_cannot_encode_utf8_gets_plain_text(
    name: str, env: dict[str, str], encoding: str, tmp_path: Path
) -> None:
    data, brisk = tmp_path / "data", brisk_protocol(tmp_path)  # its physics: not judged
    commands = [
        ["run", "--participant", "P01", "--data", str(data), "--simulated", "--seed", "1"],
        ["sessions", str(data)],
        ["protocol", "show"],
        ["analyze", str(STUDY), "--protocol", str(STUDY.parent / "protocol.toml")],
        ["simulate", "algorithm", "--participants", "20", "--readings", "printed"],
        ["questionnaire", "--participant", "P01", "--when", "pre", "--data", str(data)],
    ]
    commands[0] += ["-p", str(brisk)]
    if name != "ascii":
        commands = [["sessions", str(STUDY)], *commands[2:4]]  # the run once: the same lines
    for args in commands:
        done = opto(*args, env=env, cwd=tmp_path)
        out, err = done.stdout.decode(encoding), done.stderr.decode(encoding)  # it encodes
        assert "Traceback" not in out + err, (args, err)
        # at the end of input: 3 a session paused, 130 the questionnaire stopped (saved)
        assert done.returncode in (0, 3, 130), (args, done.returncode, err)
        assert out.strip(), args
    if name == "ascii":
        meta = json.loads((data / "P01" / "S1" / "session.json").read_text(encoding="utf-8"))
        assert meta["status"] == "complete"


@pytest.mark.slow
def test_a_closed_stdout_runs_nothing_and_says_so(tmp_path: Path) -> None:
    done = subprocess.run(
        f"exec >&-; {OPTO} run --participant P01 --data data --simulated --seed 1",
        shell=True,
        cwd=tmp_path,
        capture_output=False,
        stderr=subprocess.PIPE,
        timeout=300,
    )
    assert done.returncode == 2
    assert done.stderr.decode().strip() == (
        "opto: standard output is closed: nothing was run (open it, or > FILE)"
    )
    assert not (tmp_path / "data").exists()


@pytest.mark.slow
def test_a_pipe_whose_reader_left_ends_quietly(tmp_path: Path) -> None:
    done = subprocess.run(
        f"set -o pipefail; {OPTO} protocol show | true",  # the reader gone before it writes
        shell=True,
        executable="/bin/bash",
        cwd=tmp_path,
        stderr=subprocess.PIPE,
        timeout=300,
    )
    assert done.returncode == 1
    assert done.stderr == b""


def every_command(data: Path) -> list[list[str]]:
    """One invocation of each command that writes to stdout (the corpus of closed and full
    stdouts: 9 commands)."""
    return [
        ["run", "--participant", "P09", "--data", str(data), "--simulated", "--seed", "1"],
        ["sessions", str(STUDY)],
        ["protocol", "show"],
        ["protocol", "validate", str(ROOT / "protocols" / "handover.toml")],
        ["analyze", str(STUDY), "--protocol", str(STUDY.parent / "protocol.toml")],
        ["simulate", "algorithm", "--participants", "20", "--readings", "printed"],
        ["questionnaire", "--participant", "P09", "--when", "pre", "--data", str(data)],
        ["handover", "--seed", "1"],
        ["--help"],
    ]


@pytest.mark.slow
def test_a_closed_or_full_stdout_is_one_line_on_stderr_from_every_command(
    tmp_path: Path, fake_robot: FakeRobot, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each command is the real console script; the resume of the session its full stdout
    paused, whose streams are not the point, runs in this process on the stand-in robot."""
    commands = every_command(tmp_path / "data")
    assert len(commands) == 9
    closed_line = "opto: standard output is closed: nothing was run (open it, or > FILE)\n"
    full_line = "opto: standard output: No space left on device: output stopped\n"
    with Path("/dev/full").open("wb") as full:
        for args in commands:
            closed = subprocess.run(
                [str(OPTO), *args],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                cwd=tmp_path,
                timeout=300,
                preexec_fn=lambda: os.close(1),
            )
            assert (closed.returncode, closed.stderr.decode()) == (2, closed_line), args
            filled = opto(*args, stdout=full.fileno(), cwd=tmp_path)
            said = filled.stderr.decode()  # analyze's notes on stderr come first
            assert filled.returncode == 1 and said.endswith(full_line), (args, said)
            assert "Traceback" not in said and said.count("No space") == 1, args
            if args[0] in ("run", "sessions"):  # the line alone: not "free some disk space"
                assert said == full_line, (args, said)
    assert not (tmp_path / "data" / "P09" / "questionnaires.csv").exists()
    session = tmp_path / "data" / "P09" / "S1"
    meta = json.loads((session / "session.json").read_text())
    assert meta["status"] == "paused"  # the run stopped by its full stdout: resumable
    events = (session / "events.csv").read_text(encoding="utf-8")
    assert "the terminal's output was closed" in events
    monkeypatch.chdir(tmp_path)
    args = ["run", "--participant", "P09", "--data", "data", "--resume", "--simulated"]
    resumed = CliRunner().invoke(app, [*args, "--seed", "1"])
    assert resumed.exit_code == 0, resumed.output
    assert fake_robot.calls  # the resume ran its handovers here
    meta = json.loads((session / "session.json").read_text(encoding="utf-8"))
    assert meta["status"] == "complete"
