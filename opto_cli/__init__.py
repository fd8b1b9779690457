"""opto: an experiment runner for personalizing robot handovers with the Optometrist's Algorithm."""

__version__ = "0.1.0"

HOLD_SIGNALS_AT_EXIT = False
"""Set by the `opto` console script (`cli.run`), whose process ends with its command: once a
session has stopped, later SIGINT, SIGTERM and SIGHUP are ignored to the end, so none can kill
the process after its pause was saved and change its exit code (`session.signals.StopSignals`). In
process (tests, a library caller) the guard restores the handlers it found."""
