"""Whether each session's answers follow from its choices: the resume's own check
(`session.replay`), applied to the rows the loader read.

A tuned value edited by hand, a choice deleted or an evaluation row changed reads as a valid
cell of a valid row; only replaying the choices shows it (issue 31.3: analyze accepted a tuned
value the choices do not replay to). The loader's typed tables are turned into the records the
replay reads, each session's once, so the rule is the one `opto run --resume` applies, not a
copy of it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from opto_cli.analysis.rules import Problems
from opto_cli.analysis.tables import TEXT_SUFFIX
from opto_cli.protocol import Protocol
from opto_cli.rows import RECORD_OF, SCHEMA
from opto_cli.session import replay
from opto_cli.session.plan import Records, design_of
from opto_cli.vocab import CHOICES, EVALUATION, META, OBJECT, TUNED, UNSEEDED

Session = tuple[Protocol, Mapping[str, Any]]
"""A session's protocol and its session.json."""


def check_replay(
    folders: Sequence[Path],
    sessions: Sequence[Session],
    tables: Mapping[str, pd.DataFrame],
    problems: Mapping[str, Problems],
) -> None:
    """The first row of each session's choices.csv, tuned.csv or evaluation.csv that its
    choices and seed do not give (an evaluation trial the seed does not draw, one left out),
    into `problems` as the resume words it; a session with a problem already is not replayed."""
    bad = {i for found in problems.values() for i in found}
    rows = {table: _records(tables[table], _rows(table)) for table in (CHOICES, TUNED, EVALUATION)}
    for i, (protocol, meta) in enumerate(sessions):
        if i in bad:
            continue
        try:
            design = design_of(meta)
        except (KeyError, TypeError, ValueError, ArithmeticError):
            problems[EVALUATION][i] = (
                f"{folders[i] / META}: its seed {meta.get('seed')!r} is not a whole "
                "number: the session's evaluation trials cannot be replayed"
            )
            continue
        records = Records(
            choices=rows[CHOICES].get(i, []),
            tuned=rows[TUNED].get(i, []),
            evaluation=rows[EVALUATION].get(i, []),
        )
        seeded = UNSEEDED not in meta  # (checked a reason by select.check_meta)
        found = replay.check(protocol, records, design, handovers=False, seeded=seeded)
        if found is not None:
            problems[found.table][i] = found.at(folders[i])


def _records(
    frame: pd.DataFrame, make: Callable[[pd.DataFrame], list[Any]]
) -> dict[int, list[Any]]:
    """A table's rows as records, by file index (the frame is in file order)."""
    if frame.empty:
        return {}
    made = make(frame)
    files, starts = np.unique(frame["_file"].to_numpy(), return_index=True)
    ends = [*starts[1:].tolist(), len(made)]
    return {
        int(f): made[a:b] for f, a, b in zip(files.tolist(), starts.tolist(), ends, strict=True)
    }


def _column(frame: pd.DataFrame, name: str) -> list[Any]:
    return frame[name].tolist()


def _decimals(frame: pd.DataFrame, name: str) -> list[Decimal | None]:
    """A decimal column's exact values, from its text (None: an empty cell): each distinct
    text converted once (a few grid values over the rows of a thousand sessions)."""
    texts = frame[name + TEXT_SUFFIX].tolist()
    exact = {t: Decimal(t) if t else None for t in set(texts)}
    return [exact[t] for t in texts]


def _objects(frame: pd.DataFrame) -> list[str]:
    return _column(frame, OBJECT) if OBJECT in frame.columns else [""] * len(frame)


def _optional(values: list[Any]) -> list[Any]:
    """NaN (an empty optional number) as None, as a record holds it."""
    return [None if v != v else v for v in values]


def _rows(table: str) -> Callable[[pd.DataFrame], list[Any]]:
    """A maker of `table`'s records from the loader's frame, column by column as its schema
    (`rows.SCHEMA`) has them: a decimal from its text, an empty optional number as None, a
    time (which the replay does not read, and the loader keeps as a time) as ""."""
    record = RECORD_OF[table]

    def make(frame: pd.DataFrame) -> list[Any]:
        columns: list[list[Any]] = []
        for name, spec in SCHEMA[table].items():
            kind = spec.removesuffix("?")
            if kind == "decimal":
                columns.append(_decimals(frame, name))
            elif kind == "time":
                columns.append([""] * len(frame))
            elif spec.endswith("?") and kind != "str":
                columns.append(_optional(_column(frame, name)))
            else:
                columns.append(_column(frame, name))
        columns.append(_objects(frame))
        return [record._make(fields) for fields in zip(*columns, strict=True)]

    return make
