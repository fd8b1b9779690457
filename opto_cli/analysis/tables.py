"""Typed rows of one table from many CSV files, and the first problem of each bad file.

Each file's header must be the table's columns (`vocab.SCHEMAS`) in order; every cell is
checked by its column kind's rule (`rows`: the same rule the session's writer and its resume
apply) and converted to its column's type ("int", "decimal", "float", "bool", "str", "time"; a
trailing "?" allows an empty cell). A problem is reported as `<file>: row N (line L): what is
wrong`.

Speed: the files are read as bytes, concatenated and parsed with one
`pandas.read_csv(dtype=object)`, then converted column by column (no per-row Python); only a file
with quoted fields goes through the csv module.
"""

from __future__ import annotations

import csv
import io
import warnings
from collections.abc import Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd

from opto_cli.limits import csv_reader
from opto_cli.rows import DESCRIBE, INT_DIGITS, cell_ok, column_ok

NUMERIC = ("int", "float", "decimal")
"""The kinds whose distinct cells are checked and converted once each (`_convert`)."""
TEXT_SUFFIX = "_text"
"""A "decimal" column's exact text is kept beside its float value, as `<column>_text`."""


def read_table(
    files: Sequence[Path], columns: Mapping[str, str]
) -> tuple[pd.DataFrame, dict[int, str]]:
    """Typed rows of one table from many files, and the first problem of each bad file.

    Returns the rows of the good files (columns as typed, plus `_file`, the file's index in
    `files`, and `_row`, the data row number within it) and {file index: message}.
    """
    names = list(columns)
    header = ",".join(names)
    problems: dict[int, str] = {}
    plain: list[bytes] = []
    plain_ids: list[int] = []
    plain_rows: list[int] = []
    frames: list[pd.DataFrame] = []
    parsed: frozenset[str] = frozenset()  # the columns read as numbers (`_read_numbers`)
    for i, path in enumerate(files):
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            problems[i] = f"{path}: missing"
            continue
        except OSError as exc:
            problems[i] = f"{path}: cannot be read ({exc.strerror})"
            continue
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as exc:
            problems[i] = f"{path}: not UTF-8 text (byte {exc.start})"
            continue
        if data.startswith(b"\xef\xbb\xbf"):
            data = data[3:]
        first, _, body = data.partition(b"\n")
        got = first.decode("utf-8").rstrip("\r")
        if got != header:
            problems[i] = f"{path}: line 1: the header is {got!r}, expected {header!r}"
            continue
        if body and not body.endswith(b"\n"):
            last = body.count(b"\n") + 2
            problems[i] = (
                f"{path}: the last line (line {last}) is cut short (no "
                "newline): the run was stopped while writing it; `opto run … --resume` repairs it"
            )
            continue
        if b'"' in body or b"\r" in body:
            frame, problem = _read_quoted(path, body, names)
            if problem:
                problems[i] = problem
            else:
                frames.append(frame.assign(_file=i))
            continue
        plain.append(body)
        plain_ids.append(i)
        plain_rows.append(body.count(b"\n"))
    if plain:
        text = b"".join(plain)
        seps = _separators(text)
        counts = _field_counts(text, seps)
        bad_lines = np.flatnonzero(counts != len(names))
        if len(bad_lines):
            starts = np.cumsum([0, *plain_rows])
            which = np.searchsorted(starts, bad_lines, side="right") - 1
            keep = np.ones(len(plain), dtype=bool)
            for line, w in zip(bad_lines.tolist(), which.tolist(), strict=True):
                if keep[w]:
                    keep[w] = False
                    row = line - int(starts[w]) + 1
                    n = int(counts[line])
                    what = "is empty" if n == 1 and _line_empty(text, line) else f"has {n} fields"
                    problems[plain_ids[w]] = (
                        f"{files[plain_ids[w]]}: row {row} (line {row + 1}): the row {what}, "
                        f"expected {len(names)} ({', '.join(names)})"
                    )
            plain = [b for b, k in zip(plain, keep.tolist(), strict=True) if k]
            plain_ids = [p for p, k in zip(plain_ids, keep.tolist(), strict=True) if k]
            plain_rows = [r for r, k in zip(plain_rows, keep.tolist(), strict=True) if k]
            text = b"".join(plain)
            seps = _separators(text)
        if plain:
            numeric = _read_numbers(text, seps, columns) if not frames else None
            if numeric is not None:
                frame, parsed = numeric
            else:
                frame = _read_csv(text, names, dict.fromkeys(names, object), {})
            file_ids = np.repeat(np.asarray(plain_ids, dtype=np.int64), plain_rows)
            rows = np.concatenate([np.arange(1, n + 1) for n in plain_rows])
            frames.insert(0, frame.assign(_file=file_ids, _row=rows))
    if len(frames) == 1:  # in order: the files' rows, in file order
        raw = frames[0]
    elif frames:
        raw = pd.concat(frames, ignore_index=True).sort_values(["_file", "_row"], kind="stable")
        raw = raw.reset_index(drop=True)
    else:
        raw = pd.DataFrame({c: pd.Series([], dtype=object) for c in names})
        raw = raw.assign(_file=pd.Series([], dtype=np.int64), _row=pd.Series([], dtype=np.int64))
    typed, type_problems = _convert(raw, columns, files, parsed)
    for i, message in type_problems.items():
        problems.setdefault(i, message)
    if problems:  # else every row is kept, in order: no copy of the table
        typed = typed[~typed["_file"].isin(list(problems))].reset_index(drop=True)
    return typed, problems


def _read_csv(
    text: bytes, names: list[str], dtype: dict[str, Any], na: dict[str, list[str]]
) -> pd.DataFrame:
    """Unquoted CSV rows, each cell of the type `dtype` names (an `object` cell: its Python
    str; `na`: the columns whose empty cell is NA)."""
    with warnings.catch_warnings():  # "invalid value encountered in cast": a cell refused
        warnings.simplefilter("ignore", RuntimeWarning)
        return pd.read_csv(
            io.BytesIO(text),
            header=None,
            names=names,
            dtype=dtype,
            keep_default_na=False,
            na_values=na or [],
            skip_blank_lines=False,
            index_col=False,
            encoding="utf-8",
        )


def _read_numbers(
    text: bytes, seps: np.ndarray, columns: Mapping[str, str]
) -> tuple[pd.DataFrame, frozenset[str]] | None:
    """The rows with their int and float columns read by pandas' C parser straight to numbers
    (no Python str per cell: most of a large table's cells), and those columns' names; None
    when a cell of them is not plainly valid (`rows.PLAIN`), for the text path to judge. Every
    line has exactly one field per column (checked before); `seps`: where its commas and
    newlines are."""
    names = list(columns)
    kinds = {c: spec.removesuffix("?") for c, spec in columns.items()}
    numbers = [c for c in names if kinds[c] in ("int", "float")]
    if not numbers:
        return None
    dtype: dict[str, Any] = dict.fromkeys(names, object)
    for c in numbers:
        optional = columns[c].endswith("?")
        dtype[c] = np.float64 if kinds[c] == "float" else "Int64" if optional else np.int64
    try:
        frame = _read_csv(text, names, dtype, {c: [""] for c in numbers if columns[c] != kinds[c]})
    except (ValueError, TypeError, OverflowError):  # not a number: the text path names it
        return None
    arr = np.frombuffer(text, dtype=np.uint8)
    lengths = (seps - np.concatenate(([-1], seps[:-1])) - 1).reshape(-1, len(names))
    at = [names.index(c) for c in numbers]
    if _odd_columns(text, arr, seps, len(names)).intersection(at):
        return None
    for c, i in zip(numbers, at, strict=True):
        values = frame[c].to_numpy(
            dtype=np.float64 if kinds[c] == "float" else np.int64, na_value=0
        )
        written = lengths[:, i] > 0
        if kinds[c] == "float":
            if not np.isfinite(values[written]).all():
                return None
            continue
        # `rows.PLAIN`'s int, written as Python writes it: no "+", ".", leading zero or "-0"
        digits = np.searchsorted(_POWERS_OF_TEN, np.abs(values), side="right")
        canonical = np.maximum(digits, 1) + (values < 0)
        if (digits > INT_DIGITS).any() or (canonical != lengths[:, i])[written].any():
            return None
    return frame, frozenset(numbers)


_POWERS_OF_TEN: Final = 10 ** np.arange(19, dtype=np.int64)
_SPACE: Final = np.isin(np.arange(256), list(b" \t\x0b\x0c"))
_SIGN_OR_DIGIT: Final = np.isin(np.arange(256), list(b"+-0123456789"))
_LETTER: Final = np.isin(
    np.arange(256), list(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz")
)


def _odd_columns(text: bytes, arr: np.ndarray, seps: np.ndarray, width: int) -> set[int]:
    """The columns (of `width`) with a cell holding a space or an exponent (an e or E before a
    sign or a digit), or ending in a letter: pandas' parser reads " 1", "1e2", "1E00005",
    "true" and "inf" as numbers that `rows.CELL` does not take as ints (or, the last three, as
    floats)."""
    spaced = any(space in text for space in (b" ", b"\t", b"\x0b", b"\x0c"))  # at C speed
    odd = np.flatnonzero(_SPACE[arr]) if spaced else np.empty(0, dtype=np.int64)
    e = np.flatnonzero((arr | 0x20) == ord("e"))  # e or E
    e = e[e + 1 < len(arr)]
    odd = np.concatenate((odd, e[_SIGN_OR_DIGIT[arr[e + 1]]]))
    columns = set((np.searchsorted(seps, odd) % width).tolist())
    worded = _LETTER[arr[seps - 1]].reshape(-1, width).any(axis=0)
    return columns | set(np.flatnonzero(worded).tolist())


def _separators(text: bytes) -> np.ndarray:
    """Where the commas and newlines of unquoted CSV text are."""
    arr = np.frombuffer(text, dtype=np.uint8)
    return np.flatnonzero((arr == ord(",")) | (arr == ord("\n")))


def _line_empty(text: bytes, line: int) -> bool:
    lines = text.split(b"\n", line + 1)
    return line < len(lines) and lines[line].strip() == b""


def _field_counts(text: bytes, seps: np.ndarray) -> np.ndarray:
    """Fields per line of unquoted CSV text (its separators, `_separators`), vectorised."""
    newlines = np.flatnonzero(np.frombuffer(text, dtype=np.uint8)[seps] == ord("\n"))
    return np.diff(newlines, prepend=-1)


def _read_quoted(path: Path, body: bytes, names: list[str]) -> tuple[pd.DataFrame, str | None]:
    """The slow, exact path for a file with quoted fields (csv module)."""
    reader = csv_reader(io.StringIO(body.decode("utf-8"), newline=""))
    rows: list[list[str]] = []
    try:
        for n, row in enumerate(reader, start=1):
            if len(row) != len(names):
                what = "is empty" if not row else f"has {len(row)} fields"
                return pd.DataFrame(), (
                    f"{path}: row {n} (line {reader.line_num + 1}): the row {what}, expected "
                    f"{len(names)} ({', '.join(names)})"
                )
            rows.append(row)
    except csv.Error as exc:
        return pd.DataFrame(), f"{path}: line {reader.line_num + 1}: {exc}"
    frame = pd.DataFrame(rows, columns=names, dtype=object)
    return frame.assign(_row=np.arange(1, len(rows) + 1)), None


def _convert(
    raw: pd.DataFrame,
    columns: Mapping[str, str],
    files: Sequence[Path],
    parsed: frozenset[str] = frozenset(),
) -> tuple[pd.DataFrame, dict[int, str]]:
    """Each column checked by its kind's rule (`rows.cell_ok`, the one the session's writer and
    its resume apply) and converted to its type; the first bad cell of each file as a message.

    Vectorised: a column's distinct cells (`pandas.factorize`) are checked and converted once
    each (`rows.column_ok`, one C-speed match of them all; cell by cell only when one is bad),
    then spread back to the rows.
    """
    problems: dict[int, tuple[int, str]] = {}
    out: dict[str, Any] = {"_file": raw["_file"].to_numpy(), "_row": raw["_row"].to_numpy()}

    def flag(bad: np.ndarray, column: str, kind: str) -> None:
        if not bad.any():
            return
        hits = raw.loc[bad, ["_file", "_row", column]].drop_duplicates("_file")
        for f, row, value in hits.itertuples(index=False):
            f, row = int(f), int(row)
            expected = f"a value ({DESCRIBE[kind]})" if value == "" else DESCRIBE[kind]
            if f not in problems or row < problems[f][0]:
                problems[f] = (
                    row,
                    f"{files[f]}: row {row} (line {row + 1}): column {column!r}: expected "
                    f"{expected}, got {value!r}",
                )

    for column, spec in columns.items():
        kind = spec.removesuffix("?")
        if column in parsed:  # read as numbers, each cell valid (`_read_numbers`)
            series = raw[column]
            out[column] = series.array if spec == "int?" else series.to_numpy()
            continue
        texts = raw[column].to_numpy(dtype=object)
        if kind not in NUMERIC:  # few distinct cells (str, bool) or all distinct (time)
            if not column_ok(spec, texts):
                good = np.fromiter(map(partial(cell_ok, spec), texts), bool, len(texts))
                flag(~good, column, kind)
            if kind == "str":
                out[column] = texts
            elif kind == "bool":
                out[column] = texts == "true"
            else:
                out[column] = pd.to_datetime(
                    pd.Series(texts).where(texts != "", None),
                    format="ISO8601",
                    utc=True,
                    errors="coerce",
                ).array
            continue
        codes, distinct = pd.factorize(texts)
        cells: list[str] = distinct.tolist()
        if column_ok(spec, cells):
            good = np.ones(len(cells), dtype=bool)
        else:
            good = np.fromiter(map(partial(cell_ok, spec), cells), bool, len(cells))
            flag(~good[codes], column, kind)
        usable = good & (distinct != "")  # a cell that converts (not empty, not bad)
        if kind == "int":
            whole = np.zeros(len(cells), dtype=np.int64)
            whole[usable] = distinct[usable].astype(np.int64)  # int() of each, in C
            if spec.endswith("?"):
                out[column] = pd.array(whole[codes], dtype="Int64")
                out[column][~usable[codes]] = pd.NA
            else:
                out[column] = whole[codes]
        else:  # float, decimal
            numbers = np.full(len(cells), np.nan)
            numbers[usable] = distinct[usable].astype(np.float64)  # float() of each, in C
            out[column] = numbers[codes]
            if kind == "decimal":
                out[column + TEXT_SUFFIX] = texts
    frame = pd.DataFrame(out)
    return frame, {f: message for f, (_, message) in problems.items()}
