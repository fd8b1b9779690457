"""One rule per column kind (`rows`): the writer, the resume and the analysis loader agree on
every cell, and a row read back is its typed record."""

from __future__ import annotations

import csv
import tempfile
from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opto_cli import rows, vocab
from opto_cli.analysis import tables
from opto_cli.errors import OptoError
from opto_cli.session import storage

GOOD_CELLS = {
    "int": ["0", "3", "-12", "007", "9" * rows.INT_DIGITS],
    "decimal": ["0.25", "-0.125", "5", "1.", ".5", "+2", "25e-2", "1E+3", "0e9999"],
    "float": ["1.5", "0", "-0", "12.3457", "1e300"],
    "bool": ["true", "false"],
    "str": ["any text", " ", "a,b", 'say "x"', "two\nlines"],
    "time": [
        "2026-01-01T00:00:00+00:00",
        "2026-12-23T21:27:17.123+00:00",
        "2026-01-01 10:00",
        "2026-01-01T10:00:00.5Z",
        "2026-01-01T10:00:00",
    ],
}
BAD_CELLS = {
    "int": ["", "2.5", "two", "+1", " 1", "1_0", "٥", "1e3", "9" * (rows.INT_DIGITS + 1)],
    "decimal": ["", "0.2.5", "1e", "nan", "inf", "٥", " 1", "1_0", ".", "1e99999", "1e400"],
    "float": ["", "inf", "-inf", "nan", "1.5.2", "0x10", "1e309", "１"],
    "bool": ["", "True", "yes", "1", "false "],
    "str": [""],
    "time": [
        "",
        "yesterday",
        "2026-02-30T00:00:00+00:00",
        "2026-01-01T25:00:00+00:00",
        "2026-01-01",
        "2026-01-01T00:00:00.1234567+00:00",
        "2026-01-01T00:00:00+24:00",
    ],
}


@pytest.mark.parametrize("kind", sorted(GOOD_CELLS))
def test_each_kind_takes_its_good_cells_and_refuses_the_bad(kind: str) -> None:
    for text in GOOD_CELLS[kind]:
        assert rows.cell_ok(kind, text), (kind, text)
        assert rows.cell_ok(kind + "?", text), (kind, text)
    for text in BAD_CELLS[kind]:
        assert not rows.cell_ok(kind, text), (kind, text)
        assert rows.cell_ok(kind + "?", text) == (text == ""), (kind, text)
    assert rows.column_ok(kind, GOOD_CELLS[kind])
    for text in BAD_CELLS[kind]:
        column = [*GOOD_CELLS[kind], text]
        assert not rows.column_ok(kind, column)
        assert rows.first_bad(kind, column) == len(column) - 1


def test_every_table_has_its_record_with_its_columns_in_order() -> None:
    assert set(rows.RECORD_OF) == {*vocab.TABLES, vocab.QUESTIONNAIRE_FILE}
    for table, record in rows.RECORD_OF.items():
        fields = list(record._fields)
        if record is rows.Handover:  # `values` stands for the protocol's parameter columns
            at = fields.index("values")
            fields[at : at + 1] = vocab.PARAMETERS
        if table in vocab.OBJECT_TABLES:  # `object`: a column where the protocol has objects
            assert fields[-1] == vocab.OBJECT, table
            assert fields == list(rows.schema(table, vocab.PARAMETERS, objects=True)), table
            fields = fields[:-1]
        assert fields == list(rows.SCHEMA[table]), table


def test_a_protocol_with_objects_ends_its_tables_in_the_object_column() -> None:
    names = ("speed", "x")
    for table in vocab.OBJECT_TABLES:
        plain, held = rows.schema(table, names), rows.schema(table, names, objects=True)
        assert list(held) == [*plain, "object"], table
        good = [GOOD_CELLS[spec.removesuffix("?")][0] for spec in held.values()]
        record = rows.parse_row(table, good, names, objects=True)
        assert record.object == GOOD_CELLS["str"][0]  # type: ignore[union-attr]
        without = rows.parse_row(table, good[:-1], names)
        assert without.object == ""  # type: ignore[union-attr]
        assert rows.parse(rows.RECORD_OF[table], [good], names, objects=True) == [record]
    assert rows.schema(vocab.ACTIVITIES, names, objects=True) == rows.SCHEMA[vocab.ACTIVITIES]
    header = list(rows.schema(vocab.HANDOVERS, names, objects=True))
    assert rows.parameters_of(header) == names
    assert "object" in vocab.RESERVED_COLUMNS


def test_a_handover_carries_the_protocols_parameter_columns() -> None:
    names = ("speed", "x", "grip")
    columns = vocab.handover_schema(names)
    assert (
        list(columns)[7:10] == list(names) and len(columns) == len(rows.SCHEMA["handovers.csv"]) - 2
    )
    assert rows.parameters_of(list(columns)) == names
    assert rows.parameters_of(list(rows.SCHEMA["handovers.csv"])) == vocab.PARAMETERS
    assert rows.parameters_of(["handover", "phase"]) is None
    good = [GOOD_CELLS[spec.removesuffix("?")][0] for spec in columns.values()]
    handover = rows.parse_row(vocab.HANDOVERS, good, names)
    assert isinstance(handover, rows.Handover)
    assert dict(handover.values) == dict.fromkeys(names, Decimal("0.25"))
    assert handover.value("grip") == Decimal("0.25") and handover.success is True


def test_a_row_is_parsed_once_into_typed_values() -> None:
    cells = {
        "parameter": "v_max",
        "comparison": "3",
        "action": "choose",
        "option_1": "0.1",
        "option_2": "0.30",
        "choice": "0",
        "chosen": "",
        "shown": "1",
        "response_time": "",
        "answered_at": "2026-01-01T00:00:00+00:00",
    }
    (choice,) = rows.parse(rows.Choice, [list(cells.values())])
    assert choice == rows.Choice(
        "v_max",
        3,
        "choose",
        Decimal("0.1"),
        Decimal("0.30"),
        0,
        None,
        1,
        None,
        cells["answered_at"],
    )
    assert str(choice.option_2) == "0.30"  # the exact text's value, never a float
    good = [GOOD_CELLS[spec.removesuffix("?")][0] for spec in rows.SCHEMA[vocab.HANDOVERS].values()]
    handover = rows.parse_row(vocab.HANDOVERS, good)
    assert isinstance(handover, rows.Handover)
    assert (handover.handover, handover.success, handover.value("v_max")) == (
        0,
        True,
        Decimal("0.25"),
    )
    assert isinstance(handover.duration, float) and handover.value("x") == Decimal("0.25")


CELLS = st.one_of(
    *(st.sampled_from(cells) for cells in (*GOOD_CELLS.values(), *BAD_CELLS.values())),
    st.from_regex(rows.NUMBER, fullmatch=True),
    st.from_regex(rows.TIME, fullmatch=True),
    st.text(alphabet="0123456789.+-eE:TZ _truefalsn", max_size=12),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=6),
)
COLUMNS = [(name, spec) for name, spec in vocab.SCHEMAS[vocab.HANDOVERS].items()]


def _file(path: Path, table: str, lines: list[list[str]]) -> None:
    with path.open("w", encoding="utf-8", newline="") as handle:
        csv.writer(handle, lineterminator="\n").writerows([list(rows.SCHEMA[table]), *lines])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(column=st.sampled_from(COLUMNS), text=CELLS)
def test_the_writer_the_resume_and_the_analysis_agree_on_every_cell(
    column: tuple[str, str], text: str
) -> None:
    """A cell the writer accepts reads back on resume and loads in the analysis; a cell it
    refuses, written by someone else, is refused by both."""
    name, spec = column
    table = vocab.HANDOVERS
    good = {c: GOOD_CELLS[s.removesuffix("?")][0] for c, s in rows.SCHEMA[table].items()}
    row = {**good, name: text}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        writer = storage.SessionWriter(folder, {})
        try:
            written = writer.append(table, row)
        except ValueError:
            written = None
        finally:
            writer.close()
        _file(folder / table, table, [list(row.values())])
        try:
            (resumed,) = storage.read_records(folder, rows.Handover)
        except OptoError:
            resumed = None
        frame, problems = tables.read_table([folder / table], rows.SCHEMA[table])
    accepted = rows.cell_ok(spec, text)
    assert (written is not None) == accepted
    assert (resumed is not None) == accepted
    assert (not problems) == accepted, problems
    if accepted:
        assert resumed == written
        if spec.removesuffix("?") == "time":
            assert not frame[name].isna().any()
