"""Tables in plain text, drawn the way rich draws them, for the commands that must start fast:
`opto protocol show` and `trace` (rich's default HEAVY_HEAD box) and `opto sessions` (its
SIMPLE_HEAD, statuses in colour at a terminal).

Importing rich and laying out its tables was 37 ms of the 65 ms `protocol show` spent above a
minimal typer app (`bench/bench_startup.py --breakdown`), which alone kept it over issue 20's
1.3x; `sessions` paid the same for its listing. These tables are small and plain (a colour per
cell at most), so drawing them is string work: widths shared out as rich shares them (the
widest columns give way first), words wrapped where rich wraps them. Where rich would cut a
word short with an ellipsis, boxes narrows another column first or folds the word, so no
character is ever lost. `tests/test_boxes.py` holds every table equal to rich's own rendering,
character for character, wherever rich keeps every word whole, and to its width everywhere.
The other commands' tables stay rich's.
"""

from __future__ import annotations

import functools
import itertools
import os
import re
import shutil
import unicodedata
from collections.abc import Sequence
from typing import TextIO

from opto_cli.commands.common import visible

LEFT, RIGHT, CENTER = "left", "right", "center"
HEAVY, SIMPLE = "heavy", "simple"
COLOURS = {"red": "31", "green": "32", "yellow": "33", "cyan": "36", "white": "37", "italic": "3"}
"""The colours a cell may carry, as their SGR codes."""
Cell = str | tuple[str, str]
"""A cell: its text, or its text and colour."""
_WORD = re.compile(r"\s*\S+\s*")


def width_of(text: str) -> int:
    """Columns `text` takes at a terminal: wide East Asian characters 2, combining marks 0
    (the sum of its characters' widths)."""
    if text.isascii():
        return len(text)
    return sum(map(_char_width, text))


@functools.lru_cache(maxsize=4096)
def _char_width(char: str) -> int:
    """One character's columns, remembered: a table's text repeats few characters."""
    if unicodedata.combining(char):
        return 0
    return 2 if unicodedata.east_asian_width(char) in ("W", "F") else 1


def terminal_width() -> int:
    """The terminal's width in columns (COLUMNS first; 80 when the output is not a terminal)."""
    return shutil.get_terminal_size((80, 24)).columns


def draw(
    headers: Sequence[str],
    rows: Sequence[Sequence[Cell]],
    *,
    justify: Sequence[str] | None = None,
    title: str | None = None,
    width: int | None = None,
    box: str = HEAVY,
    keep: Sequence[int] = (),
    whole_headers: bool = False,
    colour: bool = False,
) -> str:
    """The table as text: `title` on its own line, then the header and rows, at most `width`
    columns wide (the terminal's by default).

    `justify` gives each column's alignment (`left`, `right` or `center`; left by default).
    `box` is HEAVY (rich's default box, one space of padding in each cell) or SIMPLE (rich's
    SIMPLE_HEAD without edges or padding: one space between columns, a rule under the header).
    The columns in `keep` are never narrowed (rich's `no_wrap`); with `whole_headers`, none is
    narrower than its header (rich's `min_width`), even where the table then runs wider than
    `width`. A cell is a string, or a (string, colour) pair whose colour (`COLOURS`) is drawn
    when `colour` is true."""
    columns = len(headers)
    justify = list(justify or [LEFT] * columns)
    grid = [[visible(c) for c in headers]] + [[visible(_text(c)) for c in r] for r in rows]
    if any(len(r) != columns for r in grid):
        raise ValueError("every row needs one cell per column")
    pad = 2 if box == HEAVY else 0
    room = (width or terminal_width()) - (columns + 1 if box == HEAVY else columns - 1)
    natural = [max(_widest_line(r[i]) for r in grid) for i in range(columns)]
    words = [max(_longest_word(r[i]) for r in grid) for i in range(columns)]
    least = [max(_widest_char(r[i]) for r in grid) for i in range(columns)]
    for i in keep:
        words[i] = least[i] = natural[i]
    if whole_headers:
        least = [max(n, width_of(h)) for n, h in zip(least, grid[0], strict=True)]
        words = [max(n, w) for n, w in zip(words, least, strict=True)]
    widths = _fit(natural, room, words, least, pad)
    laid = [[_wrap(cell, widths[i], justify[i]) for i, cell in enumerate(r)] for r in grid]
    if colour:
        for row, cells in zip(laid[1:], rows, strict=True):
            for i, cell in enumerate(cells):
                if isinstance(cell, tuple):
                    row[i] = [paint(line, cell[1]) for line in row[i]]
    out = [visible(title)] if title else []
    if box == HEAVY:
        out.append(_rule("┏", "━", "┳", "┓", widths))
        out += _lines(laid[0], widths, "┃")
        out.append(_rule("┡", "━", "╇", "┩", widths))
        for row in laid[1:]:
            out += _lines(row, widths, "│")
        out.append(_rule("└", "─", "┴", "┘", widths))
    else:
        out += _lines(laid[0], widths, "")
        out.append("─" * (sum(widths) + columns - 1))
        for row in laid[1:]:
            out += _lines(row, widths, "")
    return "\n".join(out)


def paint(text: str, colour: str) -> str:
    """`text` in `colour` (one of `COLOURS`; any other name leaves it as it is)."""
    code = COLOURS.get(colour)
    return f"\x1b[{code}m{text}\x1b[0m" if code else text


def _text(cell: Cell) -> str:
    return cell[0] if isinstance(cell, tuple) else cell


def wants_colour(stream: TextIO) -> bool:
    """Whether to colour what goes to `stream`: a terminal, unless NO_COLOR is set or TERM is
    dumb; FORCE_COLOR colours anything (the conventions rich follows)."""
    if os.environ.get("NO_COLOR"):
        return False
    if os.environ.get("FORCE_COLOR"):
        return True
    return os.environ.get("TERM") != "dumb" and stream.isatty()


def _widest_line(cell: str) -> int:
    return max((width_of(line) for line in cell.split("\n")), default=0)


def _longest_word(cell: str) -> int:
    return max((width_of(word) for word in cell.split()), default=0)


def _widest_char(cell: str) -> int:
    return 1 if cell.isascii() else max((width_of(c) for c in cell), default=1)


def _fit(natural: list[int], room: int, words: list[int], least: list[int], pad: int) -> list[int]:
    """Each column's width, within its padding (`pad` in all), together at most `room`.

    Shared out as rich does (`Table._collapse_widths`): the widest columns give way first, down
    to the next widest, and so on; but a column gives way only down to its longest word
    (`words`), where rich goes on and cuts words short. When every column is down to its
    longest word, the widest give way again, now folding words, down to their widest character
    (`least`), so that a long header folds before a short number does and no character is
    lost."""
    widths = [max(min(w + pad, room), 1) for w in natural]
    for floor in (words, least):
        floors = [min(n + pad, w) for n, w in zip(floor, widths, strict=True)]
        widths = _collapse(widths, floors, room)
    return [max(w - pad, n) for w, n in zip(widths, least, strict=True)]


def _collapse(widths: list[int], floor: list[int], room: int) -> list[int]:
    """`widths` narrowed toward `room`, the widest first, none below its `floor`."""
    excess = sum(widths) - room
    while excess > 0:
        free = [w > f for w, f in zip(widths, floor, strict=True)]
        if not any(free):
            break
        widest = max(w for w, ok in zip(widths, free, strict=True) if ok)
        second = max(
            (w for w, ok in zip(widths, free, strict=True) if ok and w != widest), default=0
        )
        ratios = [1 if ok and w == widest else 0 for w, ok in zip(widths, free, strict=True)]
        most = [min(excess, widest - second, w - f) for w, f in zip(widths, floor, strict=True)]
        widths = _ratio_reduce(excess, ratios, most, widths)
        excess = sum(widths) - room
    return widths


def _ratio_reduce(total: int, ratios: list[int], most: list[int], values: list[int]) -> list[int]:
    """`values` less `total` in all, shared by `ratios`, no value losing more than `most`."""
    ratios = [r if m else 0 for r, m in zip(ratios, most, strict=True)]
    left, share = total, sum(ratios)
    out = []
    for ratio, cap, value in zip(ratios, most, values, strict=True):
        if ratio and share > 0:
            taken = min(cap, round(ratio * left / share))
            out.append(value - taken)
            left -= taken
            share -= ratio
        else:
            out.append(value)
    return out


def _wrap(cell: str, width: int, how: str) -> list[str]:
    """`cell`'s lines, each exactly `width` wide: broken after the last word that fits, a word
    wider than `width` folded, then aligned (`Text.wrap`'s rules, for plain text)."""
    out: list[str] = []
    for line in cell.split("\n"):
        for piece in _divide(line, width):
            if how != LEFT:
                piece = piece.rstrip()
            piece = _crop(piece, width)
            space = width - width_of(piece)
            before = space if how == RIGHT else space // 2 if how == CENTER else 0
            out.append(" " * before + piece + " " * (space - before))
    return out


def _divide(line: str, width: int) -> list[str]:
    """`line` in pieces at most `width` wide where it can be (`rich._wrap.divide_line`): a word
    carries the spaces after it, and whitespace beyond the width is dropped from a piece."""
    breaks: list[int] = []
    at = 0
    for match in _WORD.finditer(line):
        start, word = match.start(), match.group()
        length = width_of(word.rstrip())
        if width - at >= length:
            at += width_of(word)
        elif length > width:
            folded = _chop(word, width)
            for n, part in enumerate(folded):
                if start:
                    breaks.append(start)
                if n == len(folded) - 1:
                    at = width_of(part)
                else:
                    start += len(part)
        elif at and start:
            breaks.append(start)
            at = width_of(word)
    edges = [0, *breaks, len(line)]
    pieces = [line[a:b] for a, b in itertools.pairwise(edges)]
    for n, piece in enumerate(pieces):
        excess = len(piece) - width
        trailing = len(piece) - len(piece.rstrip())
        if excess > 0 and trailing:
            pieces[n] = piece[: len(piece) - min(trailing, excess)]
    return pieces


def _chop(word: str, width: int) -> list[str]:
    """`word` in pieces at most `width` wide, a character at a time."""
    pieces, current, used = [], "", 0
    for char in word:
        columns = width_of(char)
        if current and used + columns > width:
            pieces.append(current)
            current, used = "", 0
        current += char
        used += columns
    return [*pieces, current] if current else pieces


def _crop(text: str, width: int) -> str:
    while width_of(text) > width:
        text = text[:-1]
    return text


def _rule(left: str, line: str, cross: str, right: str, widths: Sequence[int]) -> str:
    return left + cross.join(line * (w + 2) for w in widths) + right


def _lines(cells: list[list[str]], widths: Sequence[int], bar: str) -> list[str]:
    """A row's lines: each cell's line (or blank where it has fewer) between bars with a space
    of padding (HEAVY: `│ a │ b │`), or, with no bar, one space between cells (SIMPLE: `a b`)."""
    height = max(len(c) for c in cells)
    blank = [" " * w for w in widths]
    pad = " " if bar else ""
    between = bar or " "
    return [
        bar
        + between.join(
            f"{pad}{c[at] if at < len(c) else b}{pad}" for c, b in zip(cells, blank, strict=True)
        )
        + bar
        for at in range(height)
    ]
