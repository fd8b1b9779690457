"""Setting values in a protocol's tables: only the named lines change, comments stay, and the
result reads back with the values asked for."""

from __future__ import annotations

import tomllib

from opto_cli.protocol_edit import set_values, toml_value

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
