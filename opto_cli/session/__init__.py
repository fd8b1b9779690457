"""The study session: practice, tuning, practice, evaluation, as one crash-safe runner.

`run_session` is the imperative shell around `opto_cli.session.plan`: it asks the plan what to do
next, does it (a handover on the robot, a question to whoever answers), writes the row through
`opto_cli.session.storage`, and asks again. Everything the plan needs is on disk after every step,
so a paused or killed session resumes where it stopped.

The modules: `run` (the session opened, run and closed), `runner` (the loop over the plan's
steps) and a handler for each step (`handover`, `pair`, `own`, `tuned`, the read-aloud `gate`,
`endings`), over the session's `log`, its simulated `clock` and its `progress`; `start` (when a
session may start, and resume), `signals` (the stop signals' guard), `safety` (the robot's
rules) and `provenance` (session information and the robot of each run).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from opto_cli.session.outcome import Outcome
    from opto_cli.session.run import run_session, run_simulated

__all__ = ["Outcome", "run_session", "run_simulated"]


def __getattr__(name: str) -> Any:
    """The runner's names, imported when first asked for: `opto analyze` reads session files
    (`session.storage`, `session.replay`) and never needs the runner and its robot modules
    (0.3 s of imports)."""
    if name == "Outcome":
        from opto_cli.session.outcome import Outcome

        return Outcome
    if name == "run_session":
        from opto_cli.session.run import run_session

        return run_session
    if name == "run_simulated":
        from opto_cli.session.run import run_simulated

        return run_simulated
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
