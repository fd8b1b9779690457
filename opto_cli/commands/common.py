"""What every command shares: the console and turning library errors into clean CLI errors."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import wraps
from pathlib import Path
from typing import ParamSpec, TypeVar

import typer
from rich.console import Console

from opto_cli.errors import OptoError

console = Console(highlight=False, soft_wrap=True)
err_console = Console(stderr=True, highlight=False)

DEFAULT_PROTOCOL = Path("protocols/handover.toml")

P = ParamSpec("P")
R = TypeVar("R")


def fail(message: str, hint: str | None = None) -> typer.Exit:
    """Print an error the way every command does and return the exit to raise."""
    err_console.print(f"[bold red]Error:[/] {message}", markup=True, soft_wrap=True)
    if hint:
        err_console.print(hint, markup=False, soft_wrap=True)
    return typer.Exit(2)


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn an OptoError raised by the library into exit 2 with its message."""
    try:
        yield
    except OptoError as exc:
        raise fail(_escape(exc.message), exc.hint) from None


def clean_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Decorator form of `user_errors` for a command function."""

    @wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with user_errors():
            return func(*args, **kwargs)

    return wrapper


def _escape(text: str) -> str:
    return text.replace("[", "\\[")
