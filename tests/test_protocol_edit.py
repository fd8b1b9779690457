"""Setting values in a protocol's tables: only the named lines change, comments stay, and the
result reads back with the values asked for."""

from __future__ import annotations

import tomllib

import pytest

from opto_cli.protocol.edit import set_values, toml_value

TEXT = """# the study
[participant.noise]  # tuning noise
v_max = 0.5  # steps
x = 0.5

[participant.choice]
# fitted 2026-01-01: an older fit
lapse = 0.02
p_right = 0.9
"""


def test_named_values_change_and_every_other_line_stays() -> None:
    new = set_values(TEXT, {"participant.noise": {"v_max": 0.75}}, "2026-12-13: a fit")
    assert new.splitlines() == [
        "# the study",
        "[participant.noise]  # tuning noise",
        "# fitted 2026-12-13: a fit",
        "v_max = 0.75  # steps",
        "x = 0.5",
        "",
        "[participant.choice]",
        "# fitted 2026-01-01: an older fit",
        "lapse = 0.02",
        "p_right = 0.9",
    ]


def test_a_previous_fit_line_is_replaced_and_missing_keys_and_tables_are_added() -> None:
    tables = {
        "participant.choice": {"lapse": 0.011, "extra": 2},
        "participant.session": {"reset_time": 2.5},
    }
    new = set_values(TEXT, tables, "2026-12-13: b")
    assert "an older fit" not in new
    data = tomllib.loads(new)
    assert data["participant"]["choice"] == {"lapse": 0.011, "p_right": 0.9, "extra": 2}
    assert data["participant"]["session"] == {"reset_time": 2.5}
    assert new.count("# fitted 2026-12-13: b") == 2
    assert set_values(new, tables, "2026-12-13: b") == new  # the same fit again: no change


def test_values_are_written_as_toml_reads_them() -> None:
    assert [toml_value(v) for v in (0.1, 14.77, 2, 'a "b"')] == ["0.1", "14.77", "2", '"a \\"b\\""']


@pytest.mark.parametrize(
    "text",
    [
        '[participant."noise"]\nv_max = 0.5\n"x" = 0.5  # kept\n[participant.choice]\n"lapse" = 0.1\n',
        "[participant]\nnoise = { v_max = 0.5, x = 0.5 }\nchoice.lapse = 0.1\n",
        "participant.noise.v_max = 0.5\nparticipant.choice.lapse = 0.1\n",
        "[participant.noise]\r\nv_max = 0.5\r\n\r\n[participant.choice]\r\nlapse = 0.1\r\n",
    ],
    ids=["quoted", "inline", "dotted", "crlf"],
)
def test_any_valid_toml_form_is_edited_in_its_form(text: str) -> None:
    tables = {
        "participant.noise": {"v_max": 0.75, "y": 1.25},
        "participant.choice": {"lapse": 0.011},
    }
    new = set_values(text, tables, "n")
    data = tomllib.loads(new)["participant"]
    assert data["noise"] == {"v_max": 0.75, "x": 0.5, "y": 1.25} or data["noise"] == {
        "v_max": 0.75,
        "y": 1.25,
    }
    assert data["choice"] == {"lapse": 0.011}
    assert ("\r\n" in new) == ("\r\n" in text) and new.count("\r\n") in (0, new.count("\n"))
    assert "# kept" in new or "# kept" not in text


def test_an_edit_that_would_not_read_back_is_refused() -> None:
    """Dotted keys at the top and a table to add: tomlkit would put a key after the new
    header, where it means that table. Read back before anything is written."""
    text = "participant.noise.v_max = 0.5\nparticipant.noise.x = 0.5\n"
    with pytest.raises(ValueError, match="cannot edit it in its form"):
        set_values(
            text, {"participant.noise": {"v_max": 0.7}, "participant.choice": {"lapse": 0.1}}, "n"
        )


def test_text_that_is_not_toml_is_refused() -> None:
    with pytest.raises(ValueError, match="not valid TOML"):
        set_values("[a\n", {"a": {"b": 1}}, "n")
