"""Tables in plain text, drawn the way rich draws its default box (HEAVY_HEAD), for the commands
that must start fast: `opto protocol show` and `opto protocol trace`.

Importing rich and laying out its tables is 37 ms of the 65 ms `protocol show` spends above a
minimal typer app (`bench/bench_startup.py --breakdown`), which alone keeps it over issue 20's
1.3x. These tables are small and plain (no styles, no nesting), so the drawing is a few lines of
string work: widths from the cells, the widest column narrowed first when the terminal is too
narrow, words wrapped (and a word wider than its column folded). `tests/test_boxes.py` holds it
equal to rich's own rendering of the same table wherever it fits the width, and to its width
everywhere. Every other table stays rich's.
"""

from __future__ import annotations

import itertools
import re
import shutil
import unicodedata
from collections.abc import Sequence

from opto_cli.commands.common import visible

LEFT, RIGHT, CENTER = "left", "right", "center"
_WORD = re.compile(r"\s*\S+\s*")


def width_of(text: str) -> int:
    """Columns `text` takes at a terminal: wide East Asian characters 2, combining marks 0."""
    if text.isascii():
        return len(text)
    total = 0
    for char in text:
        if unicodedata.combining(char):
            continue
        total += 2 if unicodedata.east_asian_width(char) in ("W", "F") else 1
    return total


def terminal_width() -> int:
    """The terminal's width in columns (COLUMNS first; 80 when the output is not a terminal)."""
    return shutil.get_terminal_size((80, 24)).columns


def draw(
    headers: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    justify: Sequence[str] | None = None,
    title: str | None = None,
    width: int | None = None,
) -> str:
    """The table as text: `title` on its own line, then the boxed header and rows, at most
    `width` columns wide (the terminal's by default). `justify` gives each column's alignment
    (`left`, `right` or `center`; left by default)."""
    columns = len(headers)
    justify = list(justify or [LEFT] * columns)
    grid = [[visible(str(c)) for c in headers]] + [[visible(str(c)) for c in r] for r in rows]
    if any(len(r) != columns for r in grid):
        raise ValueError("every row needs one cell per column")
    natural = [max(_widest_line(r[i]) for r in grid) for i in range(columns)]
    words = [max(_longest_word(r[i]) for r in grid) for i in range(columns)]
    least = [max(_widest_char(r[i]) for r in grid) for i in range(columns)]
    widths = _fit(natural, (width or terminal_width()) - columns - 1, words, least)
    laid = [[_wrap(cell, widths[i], justify[i]) for i, cell in enumerate(r)] for r in grid]
    out = [visible(title)] if title else []
    out.append(_rule("┏", "━", "┳", "┓", widths))
    out += _lines(laid[0], widths, "┃")
    out.append(_rule("┡", "━", "╇", "┩", widths))
    for row in laid[1:]:
        out += _lines(row, widths, "│")
    out.append(_rule("└", "─", "┴", "┘", widths))
    return "\n".join(out)


def _widest_line(cell: str) -> int:
    return max((width_of(line) for line in cell.split("\n")), default=0)


def _longest_word(cell: str) -> int:
    return max((width_of(word) for word in cell.split()), default=0)


def _widest_char(cell: str) -> int:
    return 1 if cell.isascii() else max((width_of(c) for c in cell), default=1)


def _fit(natural: list[int], room: int, words: list[int], least: list[int]) -> list[int]:
    """Each column's width, within its one space of padding either side, together at most `room`.

    Shared out as rich does (`Table._collapse_widths`): the widest columns give way first, down
    to the next widest, and so on; but a column gives way only down to its longest word
    (`words`), where rich goes on and cuts words short. When every column is down to its
    longest word, the widest give way again, now folding words, down to their widest character
    (`least`), so that a long header folds before a short number does and no character is
    lost."""
    widths = [max(min(w + 2, room), 1) for w in natural]
    for floor in (words, least):
        widths = _collapse(
            widths, [min(n + 2, w) for n, w in zip(floor, widths, strict=True)], room
        )
    return [max(w - 2, n) for w, n in zip(widths, least, strict=True)]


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
    pieces, current = [], ""
    for char in word:
        if current and width_of(current + char) > width:
            pieces.append(current)
            current = ""
        current += char
    return [*pieces, current] if current else pieces


def _crop(text: str, width: int) -> str:
    while width_of(text) > width:
        text = text[:-1]
    return text


def _rule(left: str, line: str, cross: str, right: str, widths: Sequence[int]) -> str:
    return left + cross.join(line * (w + 2) for w in widths) + right


def _lines(cells: list[list[str]], widths: Sequence[int], bar: str) -> list[str]:
    height = max(len(c) for c in cells)
    blank = [" " * w for w in widths]
    return [
        bar
        + bar.join(f" {c[at] if at < len(c) else b} " for c, b in zip(cells, blank, strict=True))
        + bar
        for at in range(height)
    ]
