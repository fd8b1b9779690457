"""The analysis's tables as files others can read: summary.csv and trials.csv, described by a
Frictionless Data Package (`datapackage.json`), and trials.sav for SPSS.

Every CSV column holds one unit and its name says which where the name alone would not
(`success_pct`, `h_idle_before_pct`); measurements are written with at most 4 decimals
(`storage.fmt_float`, as data/README.md says for measurements); exact parameter values keep
their text. Field types come from `vocab.SCHEMAS` (or the column's dtype), units from `UNITS`
and descriptions from `DESCRIPTIONS`, each declared once for every file.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from opto_cli.analysis import fluency
from opto_cli.protocol import Parameter
from opto_cli.session.storage import fmt_float
from opto_cli.vocab import CHOICES, OBJECT, PARAMETERS, PHASES, SCHEMAS, handover_schema

SUMMARY = "summary.csv"
TRIALS = "trials.csv"
DATAPACKAGE = "datapackage.json"
SAV = "trials.sav"

FRICTIONLESS_TYPES = {
    "int": "integer",
    "decimal": "number",
    "float": "number",
    "bool": "boolean",
    "str": "string",
    "time": "datetime",
}
"""`vocab` column types as Table Schema field types."""

UNITS: dict[str, str] = {
    "duration": "s",
    "sim_start": "s",
    "peak_speed": "m/s",
    "release_force": "N",
    "reached_x": "m",
    "reached_y": "m",
    "reached_z": "m",
    "robot_active": "s",
    "person_active": "s",
    "seconds": "s",
    "session_minutes": "min",
    "pct": "%",
}
"""Units of measured columns (a parameter's unit comes from the protocol; `pct` is a suffix)."""

DESCRIPTIONS: dict[str, str] = {
    "participant": "participant id",
    "session": "session id (S1, S2, …)",
    "sessions": "the participant's sessions used, separated by ;",
    "pilot": "a pilot (--pilot, or answered by a simulated participant), not study data",
    "answers": "who answered: keyboard, file or simulated (+-joined when it changed)",
    "session_minutes": "the tuning session at the console, over all its runs (pauses left out)",
    "handover": "handover number within the session, in the order run",
    "phase": "practice_before, tuning, practice_after or evaluation",
    "parameter": "tuning: the parameter tuned; evaluation: the one moved",
    "comparison": "tuning: the comparison number within the parameter (1 = min vs max)",
    "trial": "practice: handover number in the block; evaluation: trial number",
    "slot": "1 or 2: first or second handover of the pair",
    "attempt": "1, then 2, 3 … when the pair was shown again",
    "success": "the object reached the person",
    "failure": "why the handover failed (no_trajectory, no_release, drop)",
    "duration": "pick-up to retract, simulation clock",
    "sim_start": "the session's simulation clock when the handover started",
    "peak_speed": "end-effector peak speed during the reach",
    "release_force": "the pull on the object when the robot let go",
    "reached_x": "where the end effector stopped, x",
    "reached_y": "where the end effector stopped, y",
    "reached_z": "where the end effector stopped, z",
    "robot_active": "time the robot spent in activities other than wait",
    "person_active": "time the person spent in activities other than wait",
    "started_at": "wall clock when the handover started (UTC)",
    "object": "the object handed over (the protocol's [objects.NAME]); in summary.csv the "
    "row's figures are that object's block alone",
    "choice": "the slot the participant named (tuning: preferred, 0 = no preference; "
    "evaluation: their own)",
    "chosen": "this handover is the one named (the last showing of the pair; false for both "
    "of a no-preference answer)",
    "tuned_handover": "evaluation: this handover has the participant's tuned values",
    "handovers": "handovers run, every phase",
    "failed": "failed handovers, every phase",
    "success_pct": "handovers that succeeded, of all the participant's handovers",
    "comparisons_total": "effective choices over every parameter (all parameters finished)",
    "no_preference_total": "of those, answers of 0 (no preference), every parameter",
    "seconds_total": "tuning time over every parameter (all parameters finished)",
    "evaluation_trials": "evaluation trials",
    "evaluation_correct": "evaluation trials in which the participant named their own handover",
}
"""What each column holds, for every file that has it."""

_PATTERNS: tuple[tuple[str, str], ...] = (
    (r"comparisons_(?P<p>.+)", "effective choices it took to tune {p}"),
    (r"no_preference_(?P<p>.+)", "of those, answers of 0 (no preference) while tuning {p}"),
    (r"seconds_(?P<p>.+)", "time tuning {p} takes: handover durations plus response times"),
    (r"tuned_(?P<p>.+)", "the tuned value of {p}"),
    (r"(?P<m>[a-z_]+)_(?P<b>before|after)_pct", "{m} in the {b} block, share of task time"),
    (r"(?P<m>[a-z_]+)_change_pct", "{m} after − before, percentage points of task time"),
    (r"q_(?P<s>.+)", "questionnaire scale {s}: mean of its items after reverse scoring"),
)

_SUFFIXES = {"pct": "%"}


# -- the tables ----------------------------------------------------------------------------


def summary_table(per_participant: pd.DataFrame) -> pd.DataFrame:
    """summary.csv: the per-participant table with every share in percent, named `_pct`."""
    out = per_participant.copy()
    shares = ["success_rate"] + [
        f"{m}_{part}" for m in fluency.METRICS for part in ("before", "after", "change")
    ]
    renames = {}
    for column in shares:
        if column in out.columns:
            out[column] = out[column] * 100.0
            renames[column] = column.removesuffix("_rate") + "_pct"
    return out.rename(columns=renames)


def trials_table(
    handovers: pd.DataFrame,
    choices: pd.DataFrame,
    evaluation: pd.DataFrame,
    labels: pd.DataFrame | None = None,
    parameters: Sequence[str] = PARAMETERS,
    groups: Mapping[str, Sequence[str]] | None = None,
) -> pd.DataFrame:
    """trials.csv: one row per handover, with the answer given about its pair (a column per
    protocol parameter, as in handovers.csv).

    Tuning: the effective choice of its comparison; evaluation: the slot named as one's own
    (a group's handovers, which name the group, take its last parameter's choice: the group's
    answer is one choices.csv row per parameter). `chosen` marks the named slot's last showing
    (a pair shown again has earlier rows).
    """
    keys = ["participant", "session"]
    # an objects study: comparisons and trials are numbered within each object's block
    block = [OBJECT] if OBJECT in handovers.columns else []
    h = handovers.copy()
    c = choices.loc[:, [*keys, *block, "parameter", "comparison", "choice"]]
    for name, members in (groups or {}).items():
        mine = c[c["parameter"] == members[-1]].assign(parameter=name)
        c = pd.concat([c, mine], ignore_index=True)
    h = h.merge(
        c.astype({"comparison": "Int64"}),
        on=[*keys, *block, "parameter", "comparison"],
        how="left",
    )
    e = evaluation.loc[:, [*keys, *block, "trial", "answer", "tuned_slot"]]
    e = e.astype({"trial": "Int64"}).assign(phase="evaluation")
    h = h.merge(e, on=[*keys, *block, "phase", "trial"], how="left")
    tuning = h["phase"] == "tuning"
    h["choice"] = h["choice"].where(tuning, h["answer"]).astype("Int64")
    pair = [*keys, *block, "phase", "parameter", "comparison", "trial", "slot"]
    last = h.groupby(pair, dropna=False)["handover"].transform("max")
    answered = h["choice"].notna()
    named = (answered & (h["slot"] == h["choice"]) & (h["handover"] == last)).astype("boolean")
    h["chosen"] = named.mask(~answered)
    own = (h["slot"] == h["tuned_slot"]).astype("boolean")
    h["tuned_handover"] = own.mask(h["tuned_slot"].isna())
    for name in parameters:
        h[name] = h[f"{name}_text"]
    h["started_at"] = _iso(h["started_at"])
    schema = list(handover_schema(parameters))
    columns = [
        *keys,
        *schema[: schema.index("success")],
        "choice",
        "chosen",
        "tuned_handover",
        *schema[schema.index("success") :],
        *block,
    ]
    out = h.loc[:, columns].astype({"chosen": "boolean", "tuned_handover": "boolean"})
    if labels is not None:  # whether a pilot, and who answered: beside the ids
        out = out.merge(labels.loc[:, ["participant", "pilot", "answers"]], on="participant")
        out = out.loc[:, [*keys, "pilot", "answers", *columns[2:]]]
    return out.sort_values([*keys, "handover"], kind="stable").reset_index(drop=True)


def _iso(times: pd.Series) -> pd.Series:
    """ISO 8601 text with milliseconds and the UTC offset, as the session files write it."""
    # numpy writes the UTC wall time to the millisecond in C (`strftime` costs a call per cell)
    wall = np.datetime_as_string(times.dt.tz_localize(None).to_numpy(), unit="ms")
    text = pd.Series(wall, index=times.index, name=times.name, dtype=str) + "+00:00"
    return text.mask(times.isna())


def csv_text(frame: pd.DataFrame) -> str:
    """CSV with floats as short decimal text (at most 4 decimals) and empty cells for missing."""
    out = frame.copy()
    for column in out.columns:
        series = out[column]
        if pd.api.types.is_float_dtype(series):
            out[column] = [("" if np.isnan(v) else fmt_float(float(v))) for v in series]
        elif pd.api.types.is_bool_dtype(series):
            out[column] = series.map({True: "true", False: "false"}).astype(object)
    return str(out.to_csv(index=False, lineterminator="\n"))


# -- the descriptor ------------------------------------------------------------------------


def field(column: str, series: pd.Series, parameters: Mapping[str, Parameter]) -> dict[str, Any]:
    """A Table Schema field: name, type, unit (where it has one) and description."""
    base = column
    for prefix in ("tuned_", "comparisons_", "seconds_"):
        if column.startswith(prefix) and column.removeprefix(prefix) in parameters:
            base = column.removeprefix(prefix)
    types = {**handover_schema(parameters), "choice": SCHEMAS[CHOICES]["choice"]}
    if column in types:
        kind = FRICTIONLESS_TYPES[types[column].rstrip("?")]
    elif column.startswith("tuned_") and base in parameters:
        kind = "number"  # exact decimal text
    elif pd.api.types.is_bool_dtype(series):
        kind = "boolean"
    elif pd.api.types.is_integer_dtype(series):
        kind = "integer"
    elif pd.api.types.is_float_dtype(series):
        kind = "number"
    else:
        kind = "string"
    out: dict[str, Any] = {
        "name": column,
        "type": kind,
        "description": describe(column, parameters),
    }
    unit = _unit(column, base, parameters)
    if unit:
        out["unit"] = unit
    return out


def _unit(column: str, base: str, parameters: Mapping[str, Parameter]) -> str | None:
    if column.startswith("seconds_") or column in UNITS:
        return UNITS.get(column, "s")
    if column.endswith("_pct"):
        return _SUFFIXES["pct"]
    if base in parameters and not column.startswith("comparisons_"):
        return parameters[base].unit
    return None


def describe(column: str, parameters: Mapping[str, Parameter]) -> str:
    """A column's description from `DESCRIPTIONS`, a parameter's label or a column pattern."""
    if column in DESCRIPTIONS:
        return DESCRIPTIONS[column]
    if column in parameters:
        return f"the handover's {parameters[column].label.lower()} ({column})"
    for pattern, text in _PATTERNS:
        match = re.fullmatch(pattern, column)
        if match:
            names = {
                k: (parameters[v].label.lower() if v in parameters else v)
                for k, v in match.groupdict().items()
            }
            if "m" in names:
                names["m"] = fluency.LABELS.get(names["m"], names["m"])
            return text.format(**names)
    return column


def datapackage(
    tables: Mapping[str, pd.DataFrame], parameters: Mapping[str, Parameter]
) -> dict[str, Any]:
    """The Data Package descriptor of the CSV files written (name -> the frame written)."""
    resources = []
    for name, frame in tables.items():
        resources.append(
            {
                "name": name.removesuffix(".csv"),
                "path": name,
                "profile": "tabular-data-resource",
                "format": "csv",
                "mediatype": "text/csv",
                "encoding": "utf-8",
                "schema": {
                    "fields": [field(c, frame[c], parameters) for c in frame.columns],
                    "missingValues": [""],
                },
            }
        )
    return {
        "name": "opto-analysis",
        "title": "opto analyze: per-participant results and every handover",
        "profile": "tabular-data-package",
        "resources": resources,
    }


def datapackage_json(
    tables: Mapping[str, pd.DataFrame], parameters: Mapping[str, Parameter]
) -> str:
    return json.dumps(datapackage(tables, parameters), indent=2, ensure_ascii=False) + "\n"


# -- SPSS ----------------------------------------------------------------------------------


SAV_VARIABLE_LABEL_BYTES = 256
SAV_VALUE_LABEL_BYTES = 120
"""SPSS's limits on a label, in UTF-8 bytes: a longer one is cut (with `…`) and said."""


def fit_label(text: str, limit: int) -> str:
    """`text` if it fits `limit` UTF-8 bytes, else its start (whole characters) and `…`."""
    if len(text.encode("utf-8")) <= limit:
        return text
    room = limit - len("…".encode())
    return text.encode("utf-8")[:room].decode("utf-8", errors="ignore") + "…"


def write_sav(
    trials: pd.DataFrame,
    path: Path,
    parameters: Mapping[str, Parameter],
    order: Sequence[str],
    notes: list[str] | None = None,
) -> Path:
    """trials.sav: trials.csv with variable labels, and codes with value labels for phase,
    parameter and the yes/no columns (SPSS labels numbers, not strings).

    A label beyond SPSS's limit (256 bytes for a variable's, 120 for a value's) is cut, ending
    in `…`, and `notes` gets a line naming it."""
    phases = {i + 1: p for i, p in enumerate(PHASES)}
    names = {i + 1: p for i, p in enumerate(order)}
    df = trials.copy()
    df["phase"] = df["phase"].map({v: k for k, v in phases.items()}).astype(float)
    df["parameter"] = df["parameter"].map({v: k for k, v in names.items()}).astype(float)
    yes_no = {0.0: "no", 1.0: "yes"}
    labels: dict[str, dict[float, str]] = {
        "phase": {float(k): v for k, v in phases.items()},
        "parameter": {float(k): f"{parameters[v].label} ({v})" for k, v in names.items()},
    }
    for column in df.columns:
        series = df[column]
        if column in ("success", "chosen", "tuned_handover", "pilot"):
            df[column] = series.astype("Float64").astype(float)
            labels[column] = yes_no
        elif column in parameters:
            df[column] = pd.to_numeric(series).astype(float)
        elif pd.api.types.is_integer_dtype(series) or pd.api.types.is_float_dtype(series):
            df[column] = series.astype("Float64").astype(float)
        else:
            df[column] = series.astype(object).where(series.notna(), "")
    column_labels: dict[str, str | None] = {}
    for column in df.columns:
        unit = _unit(column, column, parameters)
        text = describe(column, parameters)
        column_labels[column] = f"{text} ({unit})" if unit else text
    cut: list[str] = []
    for column, label in column_labels.items():
        if label is not None and fit_label(label, SAV_VARIABLE_LABEL_BYTES) != label:
            column_labels[column] = fit_label(label, SAV_VARIABLE_LABEL_BYTES)
            cut.append(f"the variable label of {column}")
    for column, values in labels.items():
        for code, label in values.items():
            if fit_label(label, SAV_VALUE_LABEL_BYTES) != label:
                values[code] = fit_label(label, SAV_VALUE_LABEL_BYTES)
                cut.append(f"the value label {code:g} of {column}")
    if cut and notes is not None:
        notes.append(
            f"{path.name}: SPSS holds labels of at most {SAV_VARIABLE_LABEL_BYTES} bytes "
            f"(variables) and {SAV_VALUE_LABEL_BYTES} (values); cut, ending in …: " + ", ".join(cut)
        )
    import pyreadstat  # only when --spss asks for it

    pyreadstat.write_sav(
        df,
        str(path),
        column_labels=column_labels,
        variable_value_labels=labels,
    )
    return path
