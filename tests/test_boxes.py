"""`boxes`: plain-text tables that look as rich draws them, checked against rich itself."""

from __future__ import annotations

import functools
import io

from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console
from rich.table import Table
from rich.text import Text

from opto_cli.commands import boxes

JUSTIFY = st.sampled_from([boxes.LEFT, boxes.RIGHT, boxes.CENTER])
NARROW = "abcdefghijklmnopqrstuvwxyz0123456789.–-_(),;:"
WIDE = NARROW + "名前éü"  # two columns each, and letters with accents


def words(alphabet: str) -> st.SearchStrategy[str]:
    return st.text(alphabet=alphabet, min_size=1, max_size=12)


def cells(alphabet: str) -> st.SearchStrategy[str]:
    return st.lists(words(alphabet), max_size=8).map(" ".join)


def by_rich(
    headers: list[str], rows: list[list[str]], justify: list[str], title: str | None, width: int
) -> str:
    """The same table drawn by rich, as `opto protocol show` drew it before (a soft-wrapping
    console with no markup, highlighting or emoji, each cell a Text)."""
    table = Table(title=title, title_justify="left")
    for header, how in zip(headers, justify, strict=True):
        table.add_column(header, justify=how)  # type: ignore[arg-type]
    for row in rows:
        table.add_row(*(Text(c) for c in row))
    out = io.StringIO()
    console = Console(
        file=out, width=width, soft_wrap=True, highlight=False, markup=False, emoji=False
    )
    console.print(table)
    return out.getvalue().rstrip("\n")


Drawn = tuple[list[str], list[list[str]], list[str], str | None]


Parts = tuple[
    st.SearchStrategy[list[str]],
    st.SearchStrategy[list[list[str]]],
    st.SearchStrategy[list[str]],
    st.SearchStrategy[str | None],
]


@functools.cache
def _parts(alphabet: str, columns: int) -> Parts:
    """The strategies of a table's headers, rows, justifications and title, built once per
    alphabet and column count: hypothesis validates a strategy the first time it draws from
    it, and building them anew for every example made that most of the examples' cost. The
    draws, and so the examples, are those of strategies built per example."""
    row = st.lists(cells(alphabet), min_size=columns, max_size=columns)
    return (
        st.lists(words(alphabet), min_size=columns, max_size=columns),
        st.lists(row, max_size=6),
        st.lists(JUSTIFY, min_size=columns, max_size=columns),
        st.none() | cells(alphabet),
    )


@st.composite
def tables(draw: st.DrawFn, alphabet: str = NARROW) -> Drawn:
    columns = draw(st.integers(1, 6))
    headers, rows, justify, title = _parts(alphabet, columns)
    return draw(headers), draw(rows), draw(justify), draw(title)


@functools.cache
def _kept(columns: int) -> st.SearchStrategy[list[int]]:
    """The no_wrap columns of a table of `columns`, a strategy built once (see `_parts`)."""
    return st.lists(st.integers(0, columns - 1), unique=True)


@settings(max_examples=500, deadline=None)
@given(tables(), st.integers(10, 160), st.data())
def test_both_boxes_are_drawn_as_rich_draws_them_unless_rich_would_cut_a_word(
    table: Drawn, width: int, data: st.DataObject
) -> None:
    """Each table drawn in both boxes, the heavy one (`_heavy_box_is_rich`) and `opto sessions`'
    simple one (`_simple_box_is_rich`): one test, as drawing the tables was most of the cost of
    each (two tests drew 500 and 300 of the same strategies; now 500 serve both)."""
    _heavy_box_is_rich(table, width)
    _simple_box_is_rich(table, width, data.draw(_kept(len(table[0]))))


def _heavy_box_is_rich(table: Drawn, width: int) -> None:
    """Wherever rich keeps every word whole, the table is rich's to the character, wrapped at
    the same words. Where rich cuts a word short with an ellipsis (and loses the rest of it, or
    draws empty columns), boxes narrows another column first, or folds the word onto the next
    line: every character is shown, in order, and the table stays within the width."""
    headers, rows, justify, title = table
    lines = _checked(headers, rows, justify, title, width)
    columns = [[headers[c], *(r[c] for r in rows)] for c in range(len(headers))]
    longest = [
        max((boxes.width_of(w) for cell in cells for w in cell.split()), default=0)
        for cells in columns
    ]
    theirs = by_rich(headers, rows, justify, title, width)
    top = theirs.split("\n")[1 if title else 0]
    widths = [len(part) - 2 for part in top[1:-1].split("┳")]
    if len(top) <= width and all(n <= w for n, w in zip(longest, widths, strict=True)):
        assert "\n".join([title, *lines] if title else lines) == theirs


@settings(max_examples=300, deadline=None)
@given(tables(WIDE), st.integers(10, 100))
def test_wide_characters_are_drawn_whole_within_the_width(table: Drawn, width: int) -> None:
    """Where a character takes two columns, rich's rendering and boxes' may wrap differently
    (rich's measure is by grapheme); boxes still shows all of it, in a box of even lines."""
    _checked(*table, width)


def _checked(
    headers: list[str], rows: list[list[str]], justify: list[str], title: str | None, width: int
) -> list[str]:
    """The table's lines under its title, checked: all as wide as each other, within `width`
    (or one character a column, when the width is too narrow for that), every character of
    every cell shown in its column, in order."""
    lines = boxes.draw(headers, rows, justify=justify, title=title, width=width).split("\n")
    if title:
        assert lines.pop(0) == title  # a title is one line, as the console soft-wraps it
    columns = [[headers[c], *(r[c] for r in rows)] for c in range(len(headers))]
    assert len({boxes.width_of(line) for line in lines}) == 1
    least = [max((boxes.width_of(c) for c in "".join(cells)), default=1) for cells in columns]
    assert boxes.width_of(lines[0]) <= max(width, sum(n + 3 for n in least) + 1)
    text = [line[1:-1].split(line[0]) for line in lines if line[0] in "┃│"]
    for column, cells in enumerate(columns):
        shown = "".join(parts[column] for parts in text)
        assert "".join(shown.split()) == "".join("".join(cells).split())  # all of it, in order
    return lines


def test_the_protocol_tables_are_rich_tables_at_80_and_120_columns() -> None:
    """`opto protocol show`'s phase table wraps at 80 columns and not at 120, as rich's did."""
    headers = ["phase", "what", "handovers"]
    rows = [
        ["practice", "before tuning, at the fixed practice values", "5"],
        ["tuning", "OA (study-code-float), v_max, x, y, z, f_min; 2 per comparison", "36–40"],
        ["evaluation", "5 trials: tuned vs one parameter moved (x 2 steps, v_max 2 steps)", "10"],
    ]
    justify = [boxes.LEFT, boxes.LEFT, boxes.RIGHT]
    for width in (60, 80, 120):
        drawn = boxes.draw(headers, rows, justify=justify, title="Phases", width=width)
        assert drawn == by_rich(headers, rows, justify, "Phases", width)


def test_control_characters_are_shown_as_their_codes() -> None:
    assert boxes.visible("Sp\x1b[31meed\x07") == "Sp\\x1b[31meed\\x07"
    assert boxes.visible("two\nlines – ok") == "two\nlines – ok"
    drawn = boxes.draw(["a\x1b"], [["\x9b2J"]], width=40)
    assert "\x1b" not in drawn and "\x9b" not in drawn
    assert "a\\x1b" in drawn and "\\x9b2J" in drawn


def test_emoji_codes_and_markup_are_drawn_as_typed_in_both_boxes() -> None:
    """A protocol's or participant's text like `:a:` or `[b]` is shown as it is, never as
    rich's emoji or style, in the protocol tables' box and in `opto sessions`' simple box."""
    for box in (boxes.HEAVY, boxes.SIMPLE):
        lines = boxes.draw([":a:", "[b]x"], [[":smile:", "[/]"]], box=box, width=40).split("\n")
        text = "\n".join(lines)
        assert ":a:" in text and ":smile:" in text and "[b]x" in text and "[/]" in text, text


def test_wide_characters_take_two_columns() -> None:
    drawn = boxes.draw(["名前", "x"], [["ab", "é"]], width=40).split("\n")
    assert len({boxes.width_of(line) for line in drawn}) == 1
    assert boxes.width_of("名前") == 4 and boxes.width_of("e\u0301") == 1


def by_rich_simple(
    headers: list[str], rows: list[list[str]], justify: list[str], keep: list[int], width: int
) -> str:
    """The same table as `opto sessions` drew it with rich: SIMPLE_HEAD without edges or
    padding, the `keep` columns no_wrap, every column at least as wide as its header (a console
    with no markup, highlighting or emoji, as `by_rich`: a header `:a:` is not rich's 🅰)."""
    from rich import box

    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, padding=0)
    for i, (header, how) in enumerate(zip(headers, justify, strict=True)):
        table.add_column(header, justify=how, no_wrap=i in keep, min_width=len(header))  # type: ignore[arg-type]
    for row in rows:
        table.add_row(*(Text(c) for c in row))
    out = io.StringIO()
    Console(
        file=out, width=width, soft_wrap=True, highlight=False, markup=False, emoji=False
    ).print(table)
    return out.getvalue().rstrip("\n")


def _simple_box_is_rich(table: Drawn, width: int, keep: list[int]) -> None:
    """`opto sessions`' box, the `keep` columns no_wrap: equal to rich's SIMPLE_HEAD wherever
    rich keeps every word whole; otherwise every character is still shown in its column."""
    headers, rows, justify, _ = table
    drawn = boxes.draw(
        headers, rows, justify=justify, box=boxes.SIMPLE, keep=keep, whole_headers=True, width=width
    )
    lines = drawn.split("\n")
    assert set(lines[1]) == {"─"} and len({boxes.width_of(line) for line in lines}) == 1
    theirs = by_rich_simple(headers, rows, justify, keep, width)
    if "…" not in theirs and len(theirs.split("\n")[0]) == len(lines[0]):  # rich cut nothing
        assert drawn == theirs


def test_colours_are_drawn_only_when_asked_and_take_no_width() -> None:
    rows: list[list[boxes.Cell]] = [["P01", ("complete", "green")], ["P02", ("aborted", "red")]]
    plain = boxes.draw(["who", "status"], rows, box=boxes.SIMPLE, width=40)
    coloured = boxes.draw(["who", "status"], rows, box=boxes.SIMPLE, width=40, colour=True)
    assert "\x1b" not in plain
    assert "\x1b[32mcomplete\x1b[0m" in coloured and "\x1b[31maborted \x1b[0m" in coloured
    assert coloured.replace("\x1b[32m", "").replace("\x1b[31m", "").replace("\x1b[0m", "") == plain
