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

from opto_cli.session.outcome import Outcome
from opto_cli.session.run import run_session, run_simulated

__all__ = ["Outcome", "run_session", "run_simulated"]
