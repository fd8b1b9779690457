"""opto: an experiment runner for personalizing robot handovers with the Optometrist's Algorithm."""

from pathlib import Path

__version__ = "0.1.0"


def shipped_file(*parts: str) -> Path | None:
    """A file of the project's `protocols/` folder: the checkout's, or the copy installed inside
    the package (pyproject's force-include); None when neither is there. One lookup for every
    module, wherever it sits in the package."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "protocols", here / "protocols"):
        if (candidate.joinpath(*parts)).is_file():
            return candidate.joinpath(*parts)
    return None


HOLD_SIGNALS_AT_EXIT = False
"""Set by the `opto` console script (`cli.run`), whose process ends with its command: once a
session has stopped, later SIGINT, SIGTERM and SIGHUP are ignored to the end, so none can kill
the process after its pause was saved and change its exit code (`session.signals.StopSignals`). In
process (tests, a library caller) the guard restores the handlers it found."""
