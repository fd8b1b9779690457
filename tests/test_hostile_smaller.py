"""The smaller hostile cases (issue 21, class 12): SPSS labels cut with a note, Ctrl-D at the
session-information prompt, a protocol saved with a byte-order mark, and matplotlib's
warnings from long or CJK labels said as plain notes."""

from __future__ import annotations

import json
import shutil
import types
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from opto_cli.analysis.export import SAV_VALUE_LABEL_BYTES, SAV_VARIABLE_LABEL_BYTES, fit_label
from opto_cli.cli import app
from opto_cli.session import storage

from .conftest import PROTOCOL, Drawn, figures_copied_from

runner = CliRunner()
ROOT = Path(__file__).resolve().parent.parent
CJK_LABEL = "速度" * 40 + " of the arm as it comes toward the participant"  # 286 bytes


@given(st.text(max_size=200), st.integers(min_value=3, max_value=300))
def test_a_fitted_label_is_whole_characters_within_its_bytes(text: str, limit: int) -> None:
    shown = fit_label(text, limit)
    assert len(shown.encode("utf-8")) <= limit
    assert shown == text or (shown.endswith("…") and text.startswith(shown[:-1]))


def labelled_protocol(folder: Path, label: str) -> Path:
    text = PROTOCOL.read_text(encoding="utf-8").replace('label = "Speed"', f'label = "{label}"', 1)
    path = folder / "p.toml"
    path.write_text(text, encoding="utf-8")
    return path


def a_session(tmp: Path, protocol: Path | None = None) -> Path:
    log = tmp / "ok.log"
    log.write_text("ok\n" * 400, encoding="utf-8")
    data = tmp / "data"
    args = ["run", "--participant", "P01", "--simulated", "--seed", "1", "--data", str(data)]
    args += ["--robot", "manual", "--robot-log", str(log)]
    if protocol is not None:
        args += ["--protocol", str(protocol)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return data


def test_spss_labels_beyond_their_limit_are_cut_with_a_note_and_cjk_gives_no_warning(
    tmp_path: Path,
) -> None:
    import pyreadstat

    data = a_session(tmp_path, labelled_protocol(tmp_path, CJK_LABEL))
    out = tmp_path / "out"
    args = ["analyze", str(data), "--include-pilot", "--out", str(out), "--spss"]
    result = runner.invoke(app, [*args, "--participant", "P01"])
    assert result.exit_code == 0, result.output
    assert "Warning" not in result.output and ".py:" not in result.output, result.output
    assert "are not in the figure font" in result.output
    assert result.output.count("are not in the figure font") == 1
    assert f"SPSS holds labels of at most {SAV_VARIABLE_LABEL_BYTES} bytes" in result.output
    assert "the value label 1 of parameter" in result.output
    _, meta = pyreadstat.read_sav(str(out / "trials.sav"))
    label = meta.variable_value_labels["parameter"][1.0]
    assert label.endswith("…") and len(label.encode("utf-8")) <= SAV_VALUE_LABEL_BYTES
    assert CJK_LABEL.startswith(label[:-1])


def test_labels_within_the_limits_are_whole_and_no_note_is_given(
    tmp_path: Path, plain_session: Path, plain_figures: Drawn, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The paper's protocol's session (`plain_session`, as `a_session` runs it), its figures
    copied with the notes their drawing gave (`plain_figures`: drawn once a run)."""
    data = tmp_path / "data"
    shutil.copytree(plain_session, data)
    figures_copied_from(monkeypatch, plain_figures.folder, plain_figures.names, plain_figures.notes)
    args = ["analyze", str(data), "--include-pilot", "--out", str(tmp_path / "o"), "--spss"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "SPSS holds" not in result.output and "figures:" not in result.output


def test_ctrl_d_at_the_information_prompt_keeps_what_was_typed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from opto_cli.commands import run

    monkeypatch.setattr(
        run, "sys", types.SimpleNamespace(stdin=types.SimpleNamespace(isatty=lambda: True))
    )
    log = tmp_path / "ok.log"
    log.write_text("ok\n" * 400, encoding="utf-8")
    data = tmp_path / "data"
    args = ["run", "--participant", "P01", "--data", str(data), "--view", "none"]
    args += ["--robot", "manual", "--robot-log", str(log)]
    result = runner.invoke(app, args, input="AG\n28\n")  # experimenter, age, then end of input
    assert "Aborted" not in result.output and "Traceback" not in result.output, result.output
    assert "the remaining questions are skipped" in result.output
    assert result.exit_code == 3, result.output  # a paused session (end of input) exits 3
    meta = json.loads((data / "P01" / "S1" / "session.json").read_text(encoding="utf-8"))
    assert meta["info"]["experimenter"] == "AG"
    assert storage.participant_info(data / "P01")["age"] == "28"


@pytest.mark.parametrize("command", ["validate", "show"])
def test_a_protocol_with_a_byte_order_mark_is_read(command: str, tmp_path: Path) -> None:
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + PROTOCOL.read_bytes())
    result = runner.invoke(app, ["protocol", command, str(path)])
    assert result.exit_code == 0, result.output


def test_a_session_runs_under_a_protocol_with_a_byte_order_mark(tmp_path: Path) -> None:
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + PROTOCOL.read_bytes())
    data = a_session(tmp_path, path)
    meta = json.loads((data / "P01" / "S1" / "session.json").read_text(encoding="utf-8"))
    assert meta["protocol"]["text"] == path.read_text(encoding="utf-8")  # the file's, exactly
    result = runner.invoke(app, ["analyze", str(data), "--include-pilot"])
    assert result.exit_code == 0, result.output


def test_questionnaires_with_a_byte_order_mark_are_read(tmp_path: Path) -> None:
    path = tmp_path / "q.toml"
    path.write_bytes(b"\xef\xbb\xbf" + (ROOT / "protocols" / "questionnaires.toml").read_bytes())
    args = ["questionnaire", "--participant", "P01", "--when", "pre", "--instrument", "tap"]
    args += ["--questionnaires", str(path), "--data", str(tmp_path / "data")]
    result = runner.invoke(app, args, input="4\n" * 14)
    assert result.exit_code == 0, result.output
