"""Setting values in a protocol file's tables while keeping every other byte of it.

The protocol is the study's record, with comments that cite the paper; a fit that writes its
values there (`opto simulate calibrate --joint --write FILE`) changes only the values it names
and one `# fitted …` line under each table's header. The TOML is edited by tomlkit, which keeps
comments, order and form (quoted keys, inline tables, dotted keys) and any valid TOML, not a
line pattern; line endings stay the file's. Pure text in, text out: a result that does not read
back as the input with exactly the asked-for values changed is refused (ValueError), so an edit
tomlkit gets wrong never reaches a file.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Mapping
from typing import Any

import tomlkit
import tomlkit.exceptions
from tomlkit.container import Container

Value = float | int | str
_HEADER = re.compile(r"^[ \t]*\[[^\[].*$")
NOTE_PREFIX = "# fitted "


def toml_value(value: Value) -> str:
    """A TOML literal: numbers as the shortest decimal that reads back the same."""
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value) if isinstance(value, float) else str(value)


def set_values(text: str, tables: Mapping[str, Mapping[str, Value]], note: str) -> str:
    """`text` with each `tables[name][key]` set; a table or key not there yet is added.

    `name` is a dotted path of bare keys (`participant.noise`). Under the header of each named
    table (or of the nearest enclosing table that has one, for an inline or dotted table) a line
    `# fitted <note>` is put, replacing one already there. Raises ValueError when the text is
    not TOML or the result does not read back as the input with only these values changed.
    """
    try:
        before = tomllib.loads(text)
        doc = tomlkit.parse(text)
    except (tomllib.TOMLDecodeError, tomlkit.exceptions.TOMLKitError) as exc:
        raise ValueError(f"not valid TOML ({exc})") from None
    for name, values in tables.items():
        node: Any = doc
        parts = name.split(".")
        for n, part in enumerate(parts, start=1):
            if part not in node:
                node[part] = tomlkit.table(is_super_table=n < len(parts))
            node = node[part]
            if not isinstance(node, Container | Mapping):
                raise ValueError(f"{name}: {part} is a {type(node).__name__}, not a table")
        for key, value in values.items():
            node[key] = value
    try:
        result = _with_notes(tomlkit.dumps(doc), tables, note)
    except tomlkit.exceptions.TOMLKitError as exc:
        raise ValueError(f"cannot edit it in its form ({exc})") from None
    if "\r\n" in text and "\n" not in text.replace("\r\n", ""):
        result = re.sub(r"(?<!\r)\n", "\r\n", result)
    _check(result, before, tables)
    return result


def _header_path(line: str) -> tuple[str, ...] | None:
    """The table a `[header]` line opens, as its keys (quotes and spaces read as TOML does)."""
    if not _HEADER.match(line):
        return None
    try:
        data: Any = tomllib.loads(line.strip())
    except tomllib.TOMLDecodeError:
        return None  # a line of a multi-line string or array that starts with [
    path: list[str] = []
    while isinstance(data, dict) and len(data) == 1:
        key = next(iter(data))
        path.append(key)
        data = data[key]
    return tuple(path) if data == {} else None


def _with_notes(text: str, tables: Mapping[str, Mapping[str, Value]], note: str) -> str:
    lines = text.splitlines(keepends=True)
    headers = {path: i for i, line in enumerate(lines) if (path := _header_path(line))}
    at: set[int] = set()
    for name in tables:
        parts = tuple(name.split("."))
        for n in range(len(parts), 0, -1):
            if parts[:n] in headers:
                at.add(headers[parts[:n]])
                break
        else:
            at.add(-1)  # no header of its own or above: the note goes first in the file
    out: list[str] = []
    if -1 in at:
        out.append(f"{NOTE_PREFIX}{note}\n")
    skipping = False
    for i, line in enumerate(lines):
        if skipping and line.startswith(NOTE_PREFIX):
            continue  # the previous fit's line: replaced by this one's
        skipping = False
        out.append(line if line.endswith("\n") else line + "\n")
        if i in at:
            out.append(f"{NOTE_PREFIX}{note}\n")
            skipping = True
    return "".join(out)


def _check(text: str, before: dict[str, Any], tables: Mapping[str, Mapping[str, Value]]) -> None:
    """`text` reads back as `before` with exactly `tables` set (and nothing else changed)."""
    want = copy.deepcopy(before)
    for name, values in tables.items():
        node = want
        for part in name.split("."):
            node = node.setdefault(part, {})
        node.update(values)
    try:
        got = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"cannot edit it in its form (the result would not read: {exc})") from None
    if got != want:
        raise ValueError("cannot edit it in its form (the result would change other values)")
