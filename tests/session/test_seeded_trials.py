"""A session's evaluation trials are the ones its recorded seed draws (`plan.evaluation_trials`):
an edit of the seed or of the trials is refused naming the file and the row, by the resume
(exit 2, nothing written) and by `opto analyze` (refused, or the session skipped by name with
--skip-bad), through the one validator (`session.replay`).

The corpus: 5 edits (the seed in session.json, two trials swapped, a moved value changed, a
trial dropped, a trial's side shown flipped) × the resume and the analysis, and a complete
session's last trial dropped (the analysis; a resume runs it again).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.analysis import load
from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import load_protocol
from opto_cli.session import run_session
from opto_cli.session.answers import FileAnswers, SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot
from opto_cli.testing.synthetic import write_participant
from opto_cli.vocab import EVALUATION, META, UNSEEDED

runner = CliRunner()
Edit = Callable[[Path], None]


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines(keepends=True)


def _seed(session: Path) -> None:
    meta = json.loads((session / META).read_text(encoding="utf-8"))
    meta["seed"] += 1
    (session / META).write_text(json.dumps(meta), encoding="utf-8")


def _swap(session: Path) -> None:
    lines = _lines(session / EVALUATION)
    lines[2], lines[3] = lines[3], lines[2]  # trials 2 and 3
    (session / EVALUATION).write_text("".join(lines), encoding="utf-8")


def _cell(column: str, value: Callable[[str], str], row: int = 1) -> Edit:
    def edit(session: Path) -> None:
        lines = _lines(session / EVALUATION)
        header = lines[0].rstrip("\n").split(",")
        cells = lines[row].split(",")
        at = header.index(column)
        cells[at] = value(cells[at])
        lines[row] = ",".join(cells)
        (session / EVALUATION).write_text("".join(lines), encoding="utf-8")

    return edit


def _drop(row: int) -> Edit:
    def edit(session: Path) -> None:
        lines = _lines(session / EVALUATION)
        del lines[row]
        (session / EVALUATION).write_text("".join(lines), encoding="utf-8")

    return edit


def _flip_side(session: Path) -> None:
    """Trial 1's tuned handover said shown on the other side, `correct` to match: a row whose
    cells agree, which only the seed's draw tells apart."""
    _cell("tuned_slot", lambda s: str(3 - int(s)), 1)(session)
    _cell("correct", lambda s: "false" if s == "true" else "true", 1)(session)


def _moved(text: str) -> str:
    return str(round(float(text) + (0.05 if float(text) < 0.5 else -0.05), 3)).rstrip("0")


SEED_GIVES = "but the tuned values and the seed give"
EDITS: dict[str, tuple[Edit, tuple[str, ...]]] = {
    "the seed edited": (_seed, ("row ", SEED_GIVES)),  # the first trial it draws otherwise
    "two trials swapped": (
        _swap,
        ("row 2 (line 3): trial 3 after trial 1: the session runs trial 2 next",),
    ),
    "a moved value changed": (
        _cell("moved_value", _moved, 2),
        ("row 2 (line 3): trial 2 of", SEED_GIVES),
    ),
    "a trial dropped": (
        _drop(2),
        ("row 2 (line 3): trial 3 ", "trial 2 "),  # the resume: "after trial 1 … runs trial 2
    ),  # next"; a complete session: "where trial 2 is due: … holds 4 of … 5 evaluation trials"
    "a side shown flipped": (_flip_side, ("row 1 (line 2): trial 1 of", SEED_GIVES)),
}
"""Each edit and what the refusal says of evaluation.csv, after its name and ': '."""


@pytest.fixture(scope="module")
def paused(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """P01's S1 complete, and its `opto evaluate` S2 paused after 3 of its 5 trials."""
    protocol = load_protocol()
    data = tmp_path_factory.mktemp("seeded") / "data"
    who = participant.draw(protocol, 3)
    run_session(
        protocol, data, "P01", lambda skip: SimulatedAnswers(who), seed=3, robot_factory=FakeRobot()
    )
    answers = data.parent / "answers.txt"
    answers.write_text("1\n2\n1\np\n", encoding="utf-8")
    outcome = run_session(
        protocol,
        data,
        "P01",
        lambda skip: FileAnswers(answers, skip),
        seed=4,
        kind="evaluation",
        robot_factory=FakeRobot(),
    )
    assert outcome.status == "paused"
    assert len(_lines(data / "P01" / "S2" / EVALUATION)) == 4  # 3 trials
    return data


@pytest.mark.parametrize("what", list(EDITS))
def test_a_resume_refuses_trials_its_seed_does_not_draw(
    paused: Path, tmp_path: Path, what: str
) -> None:
    assert len(EDITS) == 5
    data = tmp_path / "data"
    shutil.copytree(paused, data)
    session = data / "P01" / "S2"
    edit, said = EDITS[what]
    edit(session)
    before = {p.name: p.read_bytes() for p in session.iterdir()}
    answers = tmp_path / "more.txt"
    answers.write_text("1\n2\n", encoding="utf-8")
    args = ["evaluate", "--participant", "P01", "--data", str(data), "--resume"]
    result = runner.invoke(app, [*args, "--choices", str(answers)])
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert f"{session / EVALUATION}: {said[0]}" in text and said[-1] in text, text
    assert {p.name: p.read_bytes() for p in session.iterdir()} == before  # nothing written


def test_the_unedited_paused_evaluation_resumes(paused: Path, tmp_path: Path) -> None:
    data = tmp_path / "data"
    shutil.copytree(paused, data)
    answers = tmp_path / "answers.txt"
    answers.write_text("1\n2\n1\np\n1\n2\n", encoding="utf-8")  # the same file, read on
    args = ["evaluate", "--participant", "P01", "--data", str(data), "--resume"]
    result = runner.invoke(app, [*args, "--choices", str(answers)])
    assert result.exit_code == 0, result.output
    assert len(_lines(data / "P01" / "S2" / EVALUATION)) == 6


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two complete synthetic sessions, their trials drawn from their seeds as a session's."""
    protocol = load_protocol()
    root = tmp_path_factory.mktemp("seeded-study") / "study"
    for n in (1, 2):
        write_participant(root, protocol, f"P0{n}", 40 + n)
    return root


CASES = {
    **EDITS,
    "the last trial dropped": (
        _drop(5),
        ("the session is complete but holds 4 of its protocol's 5 evaluation trials",),
    ),
}


@pytest.mark.parametrize("what", list(CASES))
def test_analyze_refuses_or_skips_by_name_trials_the_seed_does_not_draw(
    study: Path, tmp_path: Path, what: str
) -> None:
    assert len(CASES) == 6
    root = tmp_path / "study"
    shutil.copytree(study, root)
    load.load_study(root)  # untouched: every trial the seed's
    edit, said = CASES[what]
    edit(root / "P02" / "S1")
    with pytest.raises(OptoError) as refused:
        load.load_study(root)
    message = refused.value.message
    assert f"P02/S1/{EVALUATION}: {said[0]}" in message and said[-1] in message, message
    skipped = load.load_study(root, skip_bad=True)
    assert [s.what for s in skipped.skipped] == ["P02/S1"]
    assert said[0] in skipped.skipped[0].problem
    assert list(skipped.participants) == ["P01"]


def test_a_session_that_says_why_its_trials_are_not_the_seeds_is_replayed_for_its_values(
    study: Path, tmp_path: Path
) -> None:
    """The committed fixture's shape (`vocab.UNSEEDED`): the side shown is not checked, what
    the choices give still is; the reason must be a text."""
    root = tmp_path / "study"
    shutil.copytree(study, root)
    session = root / "P02" / "S1"
    _flip_side(session)
    meta = json.loads((session / META).read_text(encoding="utf-8"))
    for reason, loads in (("", False), (7, False), ("made by an older generator", True)):
        (session / META).write_text(json.dumps({**meta, UNSEEDED: reason}), encoding="utf-8")
        if loads:
            load.load_study(root)
        else:
            with pytest.raises(OptoError, match=f"session.json: {UNSEEDED}: expected the reason"):
                load.load_study(root)
    lines = _lines(session / EVALUATION)
    header = lines[0].rstrip("\n").split(",")
    moved = lines[1].split(",")[header.index("moved_value")]
    _cell("tuned_value", lambda s: moved, 1)(session)  # in range, not what the choices give
    with pytest.raises(OptoError, match=r"evaluation.csv: row 1 \(line 2\).*its choices give"):
        load.load_study(root)
