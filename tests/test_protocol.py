"""The protocol loader: the paper's file loads as Table I says; every bad file gets one message
that names the file, the key and what was expected."""

from __future__ import annotations

from decimal import Decimal as D
from pathlib import Path

import pytest

from opto_cli.protocol import Protocol, ProtocolError, load_protocol

PROTOCOL = Path(__file__).resolve().parent.parent / "protocols" / "handover.toml"

TEXT = PROTOCOL.read_text(encoding="utf-8")


def test_the_paper_protocol_is_table_I(protocol: Protocol) -> None:
    table = {n: (p.minimum, p.step, p.maximum) for n, p in protocol.parameters.items()}
    assert table == {
        "v_max": (D("0.1"), D("0.1"), D("0.8")),
        "x": (D("0.8"), D("0.025"), D("1.0")),
        "y": (D("-0.2"), D("0.075"), D("0.2")),
        "z": (D("0.15"), D("0.025"), D("0.35")),
        "f_min": (D("13"), D("2"), D("23")),
    }
    assert protocol.order == ("v_max", "x", "y", "z", "f_min")
    assert protocol.reading == "study-code-float"
    assert protocol.same_choice_limit == 4
    assert (protocol.practice_before, protocol.practice_after) == (5, 5)
    assert len(protocol.evaluation.trials) == 5
    assert all(p.minimum <= p.practice <= p.maximum for p in protocol.parameters.values())
    assert len(protocol.sha256) == 64


def test_practice_values_become_robot_parameters(protocol: Protocol) -> None:
    params = protocol.practice_params()
    assert (params["v_max"], params["x"], params["y"], params["z"], params["f_min"]) == (
        0.4,
        0.9,
        0.0,
        0.25,
        17.0,
    )


def test_comparison_range_for_a_consistent_participant(protocol: Protocol) -> None:
    assert protocol.comparison_range("v_max") == (4, 4)
    assert protocol.comparison_range("v_max", "inclusive") == (3, 5)
    assert protocol.comparison_range("v_max", "printed") == (2, 5)  # 0.45 itself takes 5


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    return path


def error_for(tmp_path: Path, text: str) -> str:
    path = write(tmp_path, text)
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    message = str(info.value)
    assert str(path) in message
    return message


BAD = [
    # (what to replace, with what, words the message must hold)
    ('min = "0.8"\nstep = "0.025"', 'step = "0.025"', ["parameters.x.min", "missing key"]),
    ('min = "13"', 'min = "30"', ["parameters.f_min.min", "min < max", "30", "23"]),
    ('step = "0.1"', 'step = "0.5"', ["parameters.v_max.step", "half the range"]),
    ('step = "0.1"', 'step = "-0.1"', ["parameters.v_max.step", "positive"]),
    ('step = "0.1"', 'step = "0.0001"', ["parameters.v_max.step", "at most 1000 steps"]),
    (
        'order = ["v_max", "x", "y", "z", "f_min"]',
        'order = ["v_max", "x", "w"]',
        ["oa.order", "unknown parameter 'w'"],
    ),
    (
        'order = ["v_max", "x", "y", "z", "f_min"]',
        'order = ["v_max", "x", "x"]',
        ["oa.order", "twice"],
    ),
    ('max = "0.35"', 'max = "high"', ["parameters.z.max", "decimal number", "'high'"]),
    ('max = "0.35"', "max = 0.35", ["parameters.z.max", "float", "quotes"]),
    (
        'reading = "study-code-float"',
        'reading = "loose"',
        ["oa.reading", "printed, inclusive, study-code"],
    ),
    ("same_choice_limit = 4", "same_choice_limit = 1", ["oa.same_choice_limit", "≥ 2"]),
    ("before = 5", "before = -1", ["practice.before", "≥ 0"]),
    ("before = 5", 'before = "five"', ["practice.before", "whole number"]),
    ('practice = "0.4"', 'practice = "0.9"', ["parameters.v_max.practice", "[0.1, 0.8]"]),
    (
        '{ parameter = "x", steps = "2" }',
        '{ parameter = "q", steps = "2" }',
        ["evaluation.trials[0].parameter", "unknown parameter 'q'"],
    ),
    (
        'position = "random"',
        'position = "middle"',
        ["evaluation.position", "random, first or second"],
    ),
    ("move_speed = 0.4", 'move_speed = "fast"', ["robot.move_speed", "number"]),
    ("move_speed = 0.4", "top_speed = 0.4", ["robot.top_speed", "unknown key"]),
    ("reaction_time = 0.6", "reaction_time = -1", ["person.reaction_time", "≥ 0"]),
    ("p_centre = 0.699", "p_centre = 7.3", ["participant.ideal.y.p_centre", "probability"]),
    ("speaking_rate = 150", "speaking_rate = -150", ["participant.session.speaking_rate", "≥ 0"]),
    (
        "speaking_rate = 150",
        "speaking_rat = 150",
        ["participant.session.speaking_rat", "unknown key"],
    ),
    ("[practice]", "[practise]\n[practice]", ["practise", "unknown key"]),
    (
        "[practice]",
        '[oa.grups.position]\nparameters = ["x", "y"]\n\n[practice]',
        ["oa.grups", "unknown key", "reading, same_choice_limit, order, stochastic, groups"],
    ),
    (
        '[parameters.f_min]\nlabel = "Grip"',
        '[parameters.force]\nlabel = "Grip"',
        # a parameter of its own name sets the control of that name: there is no "force"
        ["parameters.force", "unknown robot control 'force'", "v_max, x, y, z, f_min"],
    ),
]


@pytest.mark.parametrize(("old", "new", "words"), BAD)
def test_a_bad_protocol_names_the_key_and_what_was_expected(tmp_path, old, new, words) -> None:
    assert old in TEXT
    message = error_for(tmp_path, TEXT.replace(old, new, 1))
    for word in words:
        assert word in message, message


def test_toml_syntax_error_gives_its_line(tmp_path: Path) -> None:
    message = error_for(tmp_path, TEXT.replace('unit = "m/s"', 'unit = "m/s', 1))
    assert "not valid TOML" in message
    line = TEXT.splitlines().index('unit = "m/s"') + 1
    assert f"line {line}" in message


def test_missing_table(tmp_path: Path) -> None:
    text = TEXT.replace("[oa]", "[oa_]", 1)
    message = error_for(tmp_path, text)
    assert "oa_" in message  # an unknown table is reported before the missing one


def test_missing_file_and_folder(tmp_path: Path) -> None:
    with pytest.raises(ProtocolError, match="no such file"):
        load_protocol(tmp_path / "nope.toml")
    with pytest.raises(ProtocolError, match="is a folder"):
        load_protocol(tmp_path)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin.toml"
    path.write_bytes(b"\xff\xfe[study]")
    with pytest.raises(ProtocolError, match="UTF-8"):
        load_protocol(path)


def test_the_hash_tells_protocols_apart(tmp_path: Path, protocol: Protocol) -> None:
    other = load_protocol(write(tmp_path, TEXT.replace("before = 5", "before = 4", 1)))
    assert other.sha256 != protocol.sha256
    assert other.practice_before == 4


def test_a_range_too_fine_for_the_reading_is_refused_at_load(tmp_path: Path) -> None:
    text = TEXT.replace('reading = "study-code-float"', 'reading = "bayes"').replace(
        'step = "0.025"\nmax = "1.0"', 'step = "0.005"\nmax = "1.0"'
    )
    message = error_for(tmp_path, text)
    assert "parameters.x" in message and "at most 33 values" in message
