"""Typer's coercion of option values without pydantic, where the result is plainly the same.

typer 0.29 coerces every option value, the defaults too, through a pydantic `TypeAdapter`
built per option: importing pydantic and building the adapters was about 40% of the CPU an
`opto run` spent before its session started. `install()` makes each typer parameter coerce the
common cases itself with typer's own helpers: a `str`, a `Path` (`coerce_cli_path`, given the
`Path` pydantic would have made), a plain decimal `int` or `float` within its range, a member
or name of an `Enum` (`coerce_cli_choice`) and a list of `str`. Anything else (another type, a
value in another form, a value out of range, an error of any kind) goes to typer's own adapter,
so every message and every unusual value is exactly typer's (tests/test_cli.py compares the two
over every option of every command).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, get_args, get_origin

from typer import _click
from typer._coercion import RuntimeParam, TypeDescriptor, build_runtime_param
from typer._param_types import coerce_cli_choice, coerce_cli_path
from typer.core import _TyperParameter

_INT = re.compile(r"-?[0-9]{1,18}")
_FLOAT = re.compile(r"-?(?:[0-9]{1,20}(?:\.[0-9]{0,20})?|\.[0-9]{1,20})(?:[eE][-+]?[0-9]{1,3})?")
"""The plain decimal forms whose `int()` / `float()` pydantic's lax parse equals (any other
form, such as `+1`, `1_0` or `inf`, goes to pydantic)."""


class NotPlainError(Exception):
    """Not one of the plain cases: typer's own adapter coerces this value."""


def quick(descriptor: TypeDescriptor, value: Any, ctx: _click.Context | None) -> Any:
    """`value` coerced as typer's adapter for `descriptor` would; `NotPlainError` where it is
    not one of the plain cases (an error of typer's helpers is left to typer's path too)."""
    info = descriptor.parameter_info
    annotation: Any = descriptor.annotation
    if (
        descriptor.validation_annotation is not annotation
        or descriptor.file_annotation is not None
        or info.parser is not None
    ):
        raise NotPlainError
    if get_origin(annotation) is list:
        listed = get_args(annotation) == (str,) and isinstance(value, (list, tuple))
        if listed and all(type(item) is str for item in value):
            return list(value)
        raise NotPlainError
    if not isinstance(annotation, type) or annotation is bool:
        raise NotPlainError
    if issubclass(annotation, Enum):
        return coerce_cli_choice(
            value, choices=list(annotation), case_sensitive=info.case_sensitive, ctx=ctx
        )
    if annotation is str:
        if type(value) is str:
            return value
        raise NotPlainError
    if annotation in (int, float):
        if info.clamp:
            raise NotPlainError
        if type(value) is annotation:
            number = value
        elif type(value) is str and (_INT if annotation is int else _FLOAT).fullmatch(value):
            number = annotation(value)
        else:
            raise NotPlainError
        if (info.min is not None and not number >= info.min) or (
            info.max is not None and not number <= info.max
        ):
            raise NotPlainError  # typer's message for a value out of range
        return number
    if issubclass(annotation, Path) and info.path_type is None:
        if isinstance(value, annotation):
            path = value
        elif type(value) is str:
            path = annotation(value)  # what pydantic's lax Path makes of a str
        else:
            raise NotPlainError
        return coerce_cli_path(path, info, path_type=annotation, ctx=ctx)
    raise NotPlainError


@dataclass(frozen=True)
class QuickParam(RuntimeParam):
    """A parameter's coercion: `quick` where it applies, else typer's own (built when first
    needed, and kept)."""

    descriptor: TypeDescriptor

    @functools.cached_property
    def typers(self) -> RuntimeParam:
        return build_runtime_param(self.descriptor)

    def _coerce_value(self, value: Any, param: _TyperParameter, ctx: _click.Context) -> Any:
        try:
            return quick(self.descriptor, value, ctx)
        except Exception:  # NotPlainError, or an error whose message typer's own path words
            return self.typers._coerce_value(value, param=param, ctx=ctx)


def _runtime_param(self: _TyperParameter) -> RuntimeParam:
    if self._runtime_param is None:
        descriptor = self.type_descriptor
        self._runtime_param = QuickParam(
            parameter_info=descriptor.parameter_info,
            annotation=descriptor.annotation,
            descriptor=descriptor,
        )
    return self._runtime_param


def install() -> None:
    """Every typer parameter coerces through `QuickParam` (from its next first use)."""
    _TyperParameter.get_runtime_param = _runtime_param  # type: ignore[method-assign]
