"""No text from outside is ever parsed as rich markup (issue 21, class 3).

The corpus: every external string source (a protocol's title, a parameter's label, unit and
`say`, an `[info.*]` label and its choices, a questionnaire's title and subscale, a typed
questionnaire answer, a typed note, a `--robot-log` note, the `--protocol`, `--data` and `--out`
paths, `robot serve --host`, a robot server's error message) × every command that shows it ×
every payload below. Each case asserts no Traceback, the exit code the command gives without
the payload, and the payload shown literally. `test_the_corpus_size` states its size.
"""

from __future__ import annotations

import json
import shutil
import socket
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.commands import common
from opto_cli.robot.server import RobotServer, serve_in_thread, simulated_workspace
from opto_cli.testing.fakes import FakeRobot

from .conftest import PROTOCOL, figures_copied_from, robot_log, session_args

runner = CliRunner()

PAYLOADS = ("[/]", "[bold]", "[red]r[/red]", "\\[i]", ":smile:", "\x1b[2J\x07")
"""Markup, an escaped bracket, an emoji code, and control characters (an escape sequence that
would clear the screen, and a bell): the last is shown as its codes, `\\x1b[2J\\x07`."""
ROOT = Path(__file__).resolve().parent.parent
QUESTIONNAIRES = ROOT / "protocols" / "questionnaires.toml"


@given(st.text(st.characters(blacklist_categories=("Cc", "Cs"))))
def test_styled_shows_every_value_as_it_is(text: str) -> None:
    assert common.styled("[bold]{}[/] and {}", text, text).plain == f"{text} and {text}"


def toml(text: str) -> str:
    return json.dumps(text)  # a TOML basic string: the same escapes as JSON's for these


def hostile_protocol(folder: Path, mark: str) -> Path:
    """The paper's protocol with `mark` in its title, v_max's label, unit and say, and an
    [info.group] whose label and choices carry it."""
    text = PROTOCOL.read_text(encoding="utf-8")
    swaps = {
        'title = "Optometrist': f"title = {toml('T' + mark)[:-1]} Optometrist",
        'label = "Speed"': f"label = {toml('Speed' + mark)}",
        'unit = "m/s"': f"unit = {toml('m/s' + mark)}",
        'say = "how fast the robot\'s arm comes toward you"': f"say = {toml('how fast' + mark)}",
    }
    for old, new in swaps.items():
        assert old in text
        text = text.replace(old, new, 1)
    text += (
        f'\n[info.group]\nlabel = {toml("Group" + mark)}\nscope = "session"\n'
        'type = "choice"\n'
        f'choices = [{toml("a" + mark)}, "b"]\n'
    )
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "hostile.toml"
    path.write_text(text, encoding="utf-8")
    return path


def hostile_questionnaires(folder: Path, mark: str) -> Path:
    text = QUESTIONNAIRES.read_text(encoding="utf-8")
    text = text.replace(
        'title = "Technology Adoption Propensity"', f"title = {toml('TAP' + mark)}", 1
    )
    text = text.replace('subscale = "optimism"', f"subscale = {toml('optimism' + mark)}")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "q.toml"
    path.write_text(text, encoding="utf-8")
    return path


def copy_session(mp: pytest.MonkeyPatch, data: Path) -> None:
    """The shared session (see `plain_session`) copied to `data`, as if run there."""
    shutil.copytree(mp.plain_session, data)  # type: ignore[attr-defined]


@dataclass
class Case:
    """One source shown by one command: `build(tmp, mark)` gives args, input and what must
    appear literally."""

    source: str
    command: str
    build: Callable[[Path, str, pytest.MonkeyPatch], tuple[list[str], str | None, list[str]]]
    code: int = 0
    session: bool = False  # reads the shared session (`plain_session`)
    figures: bool = False  # analyze --out of that session: its figures drawn once a run
    study_figure: bool = False  # simulate algorithm --out: its study.png left blank


def _show(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    path = hostile_protocol(tmp, mark)
    return ["protocol", "show", str(path)], None, [f"T{mark} Opt", f"Speed{mark}: how fast{mark}"]


def _show_cells(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    mp.setenv("COLUMNS", "200")  # wide enough for whole cells
    path = hostile_protocol(tmp, mark)
    return ["protocol", "show", str(path)], None, [f"Speed{mark} ", f"m/s{mark} "]


def _trace(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    path = hostile_protocol(tmp, mark)
    args = ["protocol", "trace", "v_max", "--protocol", str(path), "--ideal", "0.35"]
    return args, None, [f"m/s{mark} after"]


def _run(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    path = hostile_protocol(tmp, mark)
    args = session_args(tmp / "data", path, robot_log(tmp))
    return args, None, [f"Speed{mark} comparison 1", f"We are now tuning how fast{mark}."]


def _analyze(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    """A session of the hostile protocol written as a synthetic participant's (`synthetic`,
    a tenth of `opto run`'s CPU): what analyze shows of its protocol is the case; how `run`
    shows it, `_run`'s."""
    from opto_cli.protocol import load_protocol
    from opto_cli.testing import synthetic

    path = hostile_protocol(tmp, mark)
    synthetic.write_participant(tmp / "data", load_protocol(path), "P01", 1)
    return ["analyze", str(tmp / "data"), "--include-pilot"], None, [f"Speed{mark} (v_max)"]


def _info_prompt(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], str, list[str]]:
    """The keyboard asks the session information on a terminal: the label and choices."""
    from opto_cli.commands import run

    tty = types.SimpleNamespace(stdin=types.SimpleNamespace(isatty=lambda: True))
    mp.setattr(run, "sys", tty)
    path = hostile_protocol(tmp, mark)
    args = [a for a in session_args(tmp / "data", path, robot_log(tmp)) if a != "--simulated"]
    typed = "zz\n\np\n"  # a group that is not a choice, then skipped; paused at the first gate
    return args, typed, [f"Group{mark} [a{mark}/b]: ", f"a{mark}, b"]


def _note(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], str, list[str]]:
    """A note typed at the prompt (`n`), shown when the session is resumed... and the
    experimenter's own typing: the prompt echo. Here: the note is confirmed on screen."""
    args = ["run", "--participant", "P01", "--data", str(tmp / "data"), "--view", "none"]
    args += ["--robot", "manual", "--robot-log", str(robot_log(tmp))]
    return args, f"n\nnote{mark}\np\n", ["Note saved."]


def _robot_log_note(
    tmp: Path, mark: str, mp: pytest.MonkeyPatch
) -> tuple[list[str], None, list[str]]:
    args = session_args(tmp / "data", None, robot_log(tmp, f"slipped{mark}"))
    return args, None, [f"slipped{mark}"]


def _questionnaire_title(
    tmp: Path, mark: str, mp: pytest.MonkeyPatch
) -> tuple[list[str], str, list[str]]:
    q = hostile_questionnaires(tmp, mark)
    args = ["questionnaire", "--participant", "P01", "--when", "pre", "--instrument", "tap"]
    args += ["--questionnaires", str(q), "--data", str(tmp / "data")]
    return args, f"{mark}\n", [f"TAP{mark} (", repr(mark)]


def _questionnaire_subscale(
    tmp: Path, mark: str, mp: pytest.MonkeyPatch
) -> tuple[list[str], None, list[str]]:
    mp.setattr(common.console, "_width", 200)  # wide enough for whole cells
    q = hostile_questionnaires(tmp, mark)
    data = tmp / "data"
    copy_session(mp, data)
    csv = tmp / "export.csv"
    rows = ["participant,instrument,item,score"] + [f"P01,tap,tap_{i:02d},4" for i in range(1, 15)]
    csv.write_text("\n".join(rows) + "\n")
    imported = runner.invoke(
        app,
        ["questionnaire", "--import", str(csv), "--questionnaires", str(q), "--data", str(data)],
    )
    assert imported.exit_code == 0, imported.output
    return (
        ["analyze", str(data), "--include-pilot", "--questionnaires", str(q)],
        None,
        [f"optimism{mark}"],
    )


def _protocol_path(
    command: str,
) -> Callable[[Path, str, pytest.MonkeyPatch], tuple[list[str], None, list[str]]]:
    def build(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
        folder = tmp / f"p{mark}q"
        folder.mkdir(parents=True)
        path = folder / "handover.toml"
        path.write_bytes(PROTOCOL.read_bytes())
        return ["protocol", command, str(path)], None, [str(path)]

    return build


def _bad_protocol_path(
    tmp: Path, mark: str, mp: pytest.MonkeyPatch
) -> tuple[list[str], None, list[str]]:
    path = tmp / f"missing{mark}.toml"
    return ["protocol", "validate", str(path)], None, [f"missing{mark}.toml"]


def _data_run(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    data = tmp / f"d{mark}x"
    return session_args(data, None, robot_log(tmp)), None, [f"Data in {data}"]


def _data_sessions(
    tmp: Path, mark: str, mp: pytest.MonkeyPatch
) -> tuple[list[str], None, list[str]]:
    mp.setattr(common.console, "_width", 300)
    data = tmp / f"d{mark}x"
    copy_session(mp, data)
    return ["sessions", str(data)], None, [f"Sessions in {data}"]


def _data_questionnaire(
    tmp: Path, mark: str, mp: pytest.MonkeyPatch
) -> tuple[list[str], str, list[str]]:
    data = tmp / f"d{mark}x"
    args = ["questionnaire", "--participant", "P01", "--when", "pre", "--instrument", "tap"]
    return [*args, "--data", str(data)], "4\n" * 16, [f"to {data}"]


def _out_analyze(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    data = tmp / "data"
    copy_session(mp, data)
    out = tmp / f"o{mark}x"
    return ["analyze", str(data), "--include-pilot", "--out", str(out)], None, [f"to {out}"]


ALGORITHM = ["simulate", "algorithm", "-n", "4", "--readings", "printed", "--workers", "1"]


def _out_algorithm(
    tmp: Path, mark: str, mp: pytest.MonkeyPatch
) -> tuple[list[str], None, list[str]]:
    out = tmp / f"o{mark}x"
    return [*ALGORITHM, "--out", str(out)], None, [str(out / "study_summary.csv")]


def study_figure_left_blank(mp: pytest.MonkeyPatch) -> None:
    """`simulate algorithm --out` writes its study.png empty, not drawn (~0.7 CPU s a drawing):
    what each `--out path` case judges is the folder's path on the screen (the figure is
    drawn and judged in test_simulate_cli and test_study_figure)."""
    from opto_cli.simulation import study_run

    def blank(figure: study_run.StudyFigure, path: Path) -> None:
        path.touch()

    mp.setattr(study_run.study_drawing, "draw", blank)


def _host(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
    host = f"h{mark}.invalid"
    return ["robot", "serve", "--host", host, "--port", "1"], None, [f"{host}:1"]


class Refusing(RobotServer):
    """A robot server whose every answer is an error whose message carries the mark."""

    mark = ""

    def reply_to(self, message: dict[str, Any], conn: object = None) -> dict[str, Any]:
        return {
            "id": message.get("id"),
            "type": "error",
            "error": "robot_error",
            "message": f"refused{self.mark}",
        }


@pytest.fixture
def refusing() -> Iterator[Refusing]:
    server = Refusing(FakeRobot(), "127.0.0.1", 0, name="x", workspace=simulated_workspace())
    serve_in_thread(server)
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()


def _server_message(command: str) -> Callable[..., tuple[list[str], None, list[str]]]:
    def build(tmp: Path, mark: str, mp: pytest.MonkeyPatch) -> tuple[list[str], None, list[str]]:
        server: Refusing = mp.refusing  # type: ignore[attr-defined]
        server.mark = mark
        host, port = server.server_address[:2]
        url = f"tcp://{host}:{port}"
        if command == "robot check":
            return ["robot", "check", url, "--yes"], None, [f"refused{mark}"]
        args = ["run", "--participant", "P01", "--data", str(tmp / "data"), "--simulated"]
        return [*args, "--seed", "1", "--robot", url], None, [f"refused{mark}"]

    return build


CASES = [
    Case("protocol title", "protocol show", _show),
    Case("parameter label, say", "protocol show", _show),
    Case("parameter label, unit (table cells)", "protocol show", _show_cells),
    Case("parameter unit", "protocol trace", _trace),
    Case("parameter label, say", "run", _run),
    Case("parameter label", "analyze", _analyze),
    Case(
        "[info.*] label and choices", "run (keyboard)", _info_prompt, code=3
    ),  # paused at the prompt
    Case("typed note", "run (keyboard)", _note, code=3),  # paused at the prompt
    Case("--robot-log note", "run", _robot_log_note),
    Case("questionnaire title, typed answer", "questionnaire", _questionnaire_title, code=130),
    Case("questionnaire subscale", "analyze", _questionnaire_subscale, session=True),
    Case("--protocol path", "protocol show", _protocol_path("show")),
    Case("--protocol path", "protocol validate", _protocol_path("validate")),
    Case("--protocol path (missing)", "protocol validate", _bad_protocol_path, code=2),
    Case("--data path", "run", _data_run),
    Case("--data path", "sessions", _data_sessions, session=True),
    Case("--data path", "questionnaire", _data_questionnaire),
    Case("--out path", "analyze", _out_analyze, session=True, figures=True),
    Case("--out path", "simulate algorithm", _out_algorithm, study_figure=True),
    Case("robot serve --host", "robot serve", _host, code=2),
    Case("robot server error message", "robot check", _server_message("robot check"), code=2),
    Case("robot server error message", "run", _server_message("run"), code=2),
]


@pytest.mark.parametrize("mark", PAYLOADS)
@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c.source} x {c.command}")
def test_external_text_is_shown_as_it_is(
    case: Case,
    mark: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    request: pytest.FixtureRequest,
) -> None:
    monkeypatch.chdir(tmp_path)
    if "server" in case.source:
        monkeypatch.refusing = request.getfixturevalue("refusing")  # type: ignore[attr-defined]
    if case.session:
        session = request.getfixturevalue("plain_session")
        monkeypatch.plain_session = session  # type: ignore[attr-defined]
    if case.figures:
        drawn = request.getfixturevalue("plain_figures")
        figures_copied_from(monkeypatch, drawn.folder, drawn.names, drawn.notes)
    if case.study_figure:
        study_figure_left_blank(monkeypatch)
    args, typed, shown = case.build(tmp_path, mark, monkeypatch)
    result = runner.invoke(app, args, input=typed)
    output = result.output
    assert "Traceback" not in output and not isinstance(result.exception, KeyError), output
    assert result.exit_code == case.code, output
    echoed = output
    for typed_line in (typed or "").splitlines():  # the test runner echoes what is typed
        echoed = echoed.replace(typed_line, "", 1)
    assert not any(c in echoed for c in "\x1b\x07"), output
    flat = " ".join(output.split())  # a long line may wrap
    for text in (common.visible(t) for t in shown):
        assert text in output or " ".join(text.split()) in flat, (text, output)


def test_the_corpus_size() -> None:
    """The size the issue's note states: sources × commands × payloads."""
    assert len(CASES) * len(PAYLOADS) == 132


def test_the_port_is_closed_for_the_host_case() -> None:
    """robot serve --host h[/].invalid must fail to resolve, not listen: the name is invalid."""
    with pytest.raises(OSError):
        socket.getaddrinfo("h[/].invalid", 1)
