"""The one exception type the library raises for anything a user can fix."""

from __future__ import annotations


class OptoError(Exception):
    """A problem the user can act on: the message says what is wrong and, where known, what to do.

    The CLI turns it into a one-paragraph error and exit status 2, never a traceback.
    """

    def __init__(self, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return self.message if not self.hint else f"{self.message}\n{self.hint}"
