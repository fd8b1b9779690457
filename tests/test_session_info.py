"""Session information: declared by the protocol, given with --info (or asked at the
keyboard), stored per participant and per session, and reported as the paper's sample."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import DEFAULT_INFO, InfoField, load_protocol
from opto_cli.session import storage
from opto_cli.session.provenance import check_info

runner = CliRunner()


pytestmark = pytest.mark.usefixtures("fake_robot")  # conftest: no physics here


def test_fields_check_their_values() -> None:
    age, gender = DEFAULT_INFO[1], DEFAULT_INFO[2]
    assert age.check(" 28 ") == "28"
    with pytest.raises(ValueError, match="outside 18–99"):
        age.check("7")
    with pytest.raises(ValueError, match="not a whole number"):
        age.check("twenty")
    for spelled in ("0_45", "+45", "٤٥", "４５", "45.0", "4.5e1", "inf"):
        with pytest.raises(ValueError, match="not a whole number written with the digits 0-9"):
            age.check(spelled)
    assert gender.check("Female") == "female"
    with pytest.raises(ValueError, match="not one of"):
        gender.check("x")


def test_a_choice_is_typed_by_its_first_letters() -> None:
    protocol = load_protocol()
    given = {"gender": "f", "handedness": "A"}
    assert check_info(protocol, given) == {"gender": "female", "handedness": "ambidextrous"}
    assert check_info(protocol, {"gender": "Non"}) == {"gender": "non-binary"}
    choice = InfoField("colour", "Colour", "session", "choice", choices=("red", "rose"))
    assert choice.check("rE") == "red"
    with pytest.raises(ValueError, match="it begins red and rose"):
        choice.check("r")


def test_info_is_checked_against_the_protocol() -> None:
    protocol = load_protocol()
    assert check_info(protocol, {"age": "30", "experimenter": "AG"}) == {
        "age": "30",
        "experimenter": "AG",
    }
    with pytest.raises(OptoError, match="asks no such information"):
        check_info(protocol, {"shoe_size": "44"})


def test_a_protocol_declares_its_own_fields(tmp_path: Path) -> None:
    text = (Path(__file__).parent.parent / "protocols" / "handover.toml").read_text()
    path = tmp_path / "p.toml"
    path.write_text(
        text + '\n[info.site]\nlabel = "Lab"\nscope = "session"\n'
        '[info.age]\nscope = "participant"\ntype = "int"\nmin = 18\nmax = 40\n'
    )
    protocol = load_protocol(path)
    assert [f.name for f in protocol.info] == ["site", "age"]
    path.write_text(text + '\n[info.age]\ntype = "int"\nmin = 99\nmax = 18\n')
    with pytest.raises(OptoError, match=r"info\.age\.min: expected min ≤ max"):
        load_protocol(path)
    path.write_text(text + '\n[info.age]\ntype = "int"\nmax = 10000000000\n')
    with pytest.raises(OptoError, match=r"info\.age\.max"):
        load_protocol(path)
    path.write_text(text + '\n[info.age]\nscope = "everyone"\n')
    with pytest.raises(OptoError, match=r"info\.age\.scope"):
        load_protocol(path)


@pytest.mark.parametrize(
    ("field", "key", "needs"),
    [
        ('[info.gender]\nchoices = ["f", "m"]', "gender.choices", "choice"),
        ('[info.gender]\ntype = "int"\nchoices = ["f", "m"]', "gender.choices", "choice"),
        ("[info.age]\nmin = 18", "age.min", "int"),
        ('[info.age]\ntype = "choice"\nchoices = ["a"]\nmax = 9', "age.max", "int"),
    ],
)
def test_a_key_another_type_takes_is_refused_not_ignored(
    tmp_path: Path, field: str, key: str, needs: str
) -> None:
    """`choices` on a text field (or `min` on a choice) would do nothing: the field would take
    any answer while the protocol's author thinks it is checked."""
    text = (Path(__file__).parent.parent / "protocols" / "handover.toml").read_text()
    path = tmp_path / "p.toml"
    path.write_text(text + "\n" + field + "\n")
    with pytest.raises(OptoError, match=rf'info\.{key}: only a type = "{needs}" field takes'):
        load_protocol(path)


@pytest.mark.slow
def test_info_lands_in_the_participant_and_session_files_and_the_sample(tmp_path: Path) -> None:
    data = tmp_path / "data"
    choices = tmp_path / "c.txt"
    choices.write_text("1\n" * 80)
    for pid, age, gender in (("P01", "24", "female"), ("P02", "33", "male")):
        args = ["run", "--participant", pid, "--seed", "1", "--data", str(data)]
        args += ["--choices", str(choices), "--info", f"age={age}", "--info", f"gender={gender}"]
        args += ["--info", "experimenter=AG", "--info", "handedness=Right"]
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
    assert storage.participant_info(data / "P01") == {
        "age": "24",
        "gender": "female",
        "handedness": "right",
    }
    meta = json.loads((data / "P01" / "S1" / "session.json").read_text())
    assert meta["info"] == {"experimenter": "AG"}

    out = tmp_path / "out"
    result = runner.invoke(app, ["analyze", str(data), "--out", str(out)])
    assert result.exit_code == 0, result.output
    sample = json.loads((out / "stats.json").read_text())["sample"]
    assert sample["n"] == 2 and sample["age"]["mean"] == 28.5 and sample["age"]["min"] == 24
    assert sample["gender"] == {"female": 1, "male": 1}
    assert "Participants" in (out / "report.md").read_text()


def test_a_bad_info_pair_is_one_message(tmp_path: Path) -> None:
    args = ["run", "--participant", "P01", "--simulated", "--seed", "1"]
    result = runner.invoke(app, [*args, "--data", str(tmp_path), "--info", "age=7"])
    assert result.exit_code == 2 and "--info age: 7 is outside 18–99" in result.output
    assert not (tmp_path / "P01").exists()


def _run(data: Path, choices: Path, *extra: str):  # type: ignore[no-untyped-def]
    args = ["run", "--participant", "P01", "--seed", "1", "--data", str(data)]
    return runner.invoke(app, [*args, "--choices", str(choices), *extra])


def test_information_over_sessions_keeps_its_history_and_says_so(tmp_path: Path) -> None:
    data, choices = tmp_path / "data", tmp_path / "c.txt"
    choices.write_text("1\n" * 80)
    first = _run(data, choices, "--info", "age=44", "--info", "experimenter=AG")
    assert first.exit_code == 0, first.output
    assert "replaces" not in first.output
    second = _run(data, choices, "--new-session", "--info", "age=45")
    assert second.exit_code == 0, second.output
    shown = " ".join(second.output.split())
    assert "age: 45 replaces 44, recorded for P01 before; both are kept" in shown
    assert storage.participant_info(data / "P01") == {"age": "45"}
    s1 = json.loads((data / "P01" / "S1" / "session.json").read_text())
    s2 = json.loads((data / "P01" / "S2" / "session.json").read_text())
    assert s1["participant_info"] == {"age": "44"} and "info_replaced" not in s1
    assert s2["participant_info"] == {"age": "45"} and s2["info_replaced"] == {"age": "44"}
    same = _run(data, choices, "--new-session", "--info", "age=45")
    assert same.exit_code == 0 and "replaces" not in same.output  # the same value: no word


def test_resume_with_info_records_it(tmp_path: Path) -> None:
    data, choices = tmp_path / "data", tmp_path / "c.txt"
    choices.write_text("1\n" * 3)  # runs out: the session pauses
    first = _run(data, choices, "--info", "experimenter=AG")
    assert first.exit_code == 2 and "ran out after 3 answers" in first.output
    choices.write_text("1\n" * 80)
    resumed = _run(data, choices, "--resume", "--info", "experimenter=BK", "--info", "age=30")
    assert resumed.exit_code == 0, resumed.output
    assert "experimenter: BK replaces AG for this session" in " ".join(resumed.output.split())
    meta = json.loads((data / "P01" / "S1" / "session.json").read_text())
    assert meta["status"] == "complete"
    assert meta["info"] == {"experimenter": "BK"}
    assert meta["info_replaced"] == {"session.experimenter": "AG"}
    assert meta["participant_info"] == {"age": "30"}
    assert storage.participant_info(data / "P01") == {"age": "30"}


@pytest.mark.parametrize("value", ["inf", "1e3", "nan", "0_5", "+5", "٥", "５", "1" * 10, "5.0"])
def test_a_custom_number_without_bounds_takes_only_plain_whole_numbers(
    tmp_path: Path, value: str
) -> None:
    text = (Path(__file__).parent.parent / "protocols" / "handover.toml").read_text()
    path = tmp_path / "p.toml"
    path.write_text(text + '\n[info.age]\ntype = "int"\nscope = "participant"\n')
    args = ["run", "--participant", "P01", "--simulated", "--seed", "1", "-p", str(path)]
    result = runner.invoke(app, [*args, "--data", str(tmp_path / "d"), "--info", f"age={value}"])
    assert result.exit_code == 2, result.output
    assert "--info age:" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "d").exists()
