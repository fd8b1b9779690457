"""`opto_cli.quick_params`: every option of every command coerces a value as typer's own
pydantic adapter does, or leaves it to that adapter."""

from __future__ import annotations

import enum
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer
from typer import _click
from typer._coercion import build_runtime_param
from typer.core import TyperGroup, _TyperParameter

from opto_cli import quick_params
from opto_cli.cli import app

ROOT = Path(__file__).resolve().parent.parent

WORDS = [
    *["0", "7", "-1", "007", "-0", "65535", "65536", "99999999999999999999", "+1", "1_0"],
    *["0.6", "-0.25", "1.", ".5", "-.5", "1e3", "1.5E-2", "1e400", "inf", "nan", " 1"],
    *["", "abc", "tcp://127.0.0.1:5757", "-", "~", "a/", "./x", "/tmp//x", str(ROOT)],
    str(ROOT / "no such file"),
    str(ROOT / "README.md"),
]
"""Values as typed: plain numbers, the forms only pydantic reads, words, paths."""


def leaf_params() -> Iterator[tuple[str, _TyperParameter, _click.Context]]:
    root = typer.main.get_command(app)
    ctx = typer.Context(root)

    def walk(cmd: Any, path: list[str]) -> Iterator[tuple[str, _TyperParameter, _click.Context]]:
        if isinstance(cmd, TyperGroup):
            for name in cmd.list_commands(ctx):
                yield from walk(cmd.get_command(ctx, name), [*path, name])
            return
        for param in cmd.params:
            if isinstance(param, _TyperParameter):
                yield " ".join([*path, param.name or ""]), param, _click.Context(cmd)

    yield from walk(root, [])


def values(param: _TyperParameter) -> list[Any]:
    annotation = param.type_descriptor.annotation
    out: list[Any] = [*WORDS, ("a", "b"), [], ["x"], (1,), 3, 0.5, True, Path("p")]
    if param.default is not None:
        out.append(param.default)
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        for member in annotation:
            out += [member, member.name, str(member.value), str(member.value).upper()]
    return out


def coerced(run: Any) -> tuple[str, Any]:
    try:
        value = run()
    except Exception as exc:
        return ("error", (type(exc), str(exc)))
    return ("value", (type(value), repr(value)))  # repr: nan is nan, -0.0 is not 0.0


def test_every_option_coerces_as_typers_own_adapter_or_leaves_it_to_it() -> None:
    quick = slow = 0
    for where, param, ctx in leaf_params():
        descriptor = param.type_descriptor
        typers = build_runtime_param(descriptor)
        mine = quick_params.QuickParam(
            parameter_info=descriptor.parameter_info,
            annotation=descriptor.annotation,
            descriptor=descriptor,
        )
        for value in values(param):
            expected = coerced(lambda: typers.coerce(value, param=param, ctx=ctx))
            assert coerced(lambda: mine.coerce(value, param=param, ctx=ctx)) == expected, (
                where,
                value,
            )
            try:
                got = quick_params.quick(descriptor, value, ctx)
            except quick_params.NotPlainError:
                slow += 1
                continue
            except Exception:  # an error: typer's own path words it (asserted above)
                assert expected[0] == "error", (where, value)
                continue
            quick += 1
            assert ("value", (type(got), repr(got))) == expected, (where, value)
    assert quick > 2000 and slow > 2000  # both paths taken, over every option


def test_the_console_script_coerces_through_quick_params() -> None:
    param = next(p for w, p, _ in leaf_params() if w == "run participant_id")
    param._runtime_param = None
    assert isinstance(param.get_runtime_param(), quick_params.QuickParam)


@pytest.mark.parametrize("typed", ["fast", "1_0x", ""])
def test_a_value_typer_refuses_reads_as_typers_message(typed: str) -> None:
    from typer.testing import CliRunner

    result = CliRunner().invoke(app, ["handover", "--v-max", typed])
    assert result.exit_code == 2
    assert "Invalid value for '--v-max'" in result.output
