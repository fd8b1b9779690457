"""Setting values in a protocol file's tables while keeping every other byte of it.

The protocol is the study's record, with comments that cite the paper; a fit that writes its
values there (`opto simulate calibrate --joint --write`) changes only the `key = value` lines
it names and one `# fitted …` line under each table's header. Pure text in, text out; the
caller checks that the result still loads.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping

_HEADER = re.compile(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$")
_KEY = re.compile(r"^(\s*)([A-Za-z0-9_-]+)(\s*=\s*)([^#]*?)(\s*#.*)?$")
NOTE_PREFIX = "# fitted "


def toml_value(value: float | int | str) -> str:
    """A TOML literal: numbers as the shortest decimal that reads back the same."""
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value) if isinstance(value, float) else str(value)


def set_values(text: str, tables: Mapping[str, Mapping[str, float | int | str]], note: str) -> str:
    """`text` with each `tables[name][key]` set; a table or key not there yet is added.

    Under each named table's header a line `# fitted <note>` is put (replacing one already
    there). Raises ValueError when the result does not read back with the values asked for.
    """
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    out: list[str] = []
    table: str | None = None
    done: dict[str, set[str]] = {name: set() for name in tables}
    last_key_at: dict[str, int] = {}

    def close(name: str | None) -> None:
        if name is not None and name in tables:
            missing = [k for k in tables[name] if k not in done[name]]
            at = last_key_at.get(name, len(out))
            for key in reversed(missing):
                out.insert(at, f"{key} = {toml_value(tables[name][key])}\n")
                done[name].add(key)

    for line in lines:
        header = _HEADER.match(line)
        if header:
            close(table)
            table = header.group(1).strip()
            out.append(line)
            if table in tables:
                out.append(f"{NOTE_PREFIX}{note}\n")
                last_key_at[table] = len(out)
            continue
        if table is not None and table in tables:
            if line.startswith(NOTE_PREFIX):
                continue  # the previous fit's line: replaced by this one's
            key = _KEY.match(line.rstrip("\n"))
            if key and key.group(2) in tables[table]:
                name = key.group(2)
                indent, eq, comment = key.group(1), key.group(3), key.group(5) or ""
                line = f"{indent}{name}{eq}{toml_value(tables[table][name])}{comment}\n"
                done[table].add(name)
            if key:
                last_key_at[table] = len(out) + 1
        out.append(line)
    close(table)
    for name, values in tables.items():
        if name not in last_key_at:
            out.append(f"\n[{name}]\n{NOTE_PREFIX}{note}\n")
            out.extend(f"{k} = {toml_value(v)}\n" for k, v in values.items())
    result = "".join(out)
    _check(result, tables)
    return result


def _check(text: str, tables: Mapping[str, Mapping[str, float | int | str]]) -> None:
    data = tomllib.loads(text)
    for name, values in tables.items():
        node = data
        for part in name.split("."):
            node = node[part]
        for key, value in values.items():
            if node.get(key) != value:
                raise ValueError(f"{name}.{key} did not read back as {value!r}")
