"""Failed handovers on record in events.csv: a `failed` row for each (written on a resume
when a kill came between the handover's row and its event), and a `gave_up` row when a pair's
handovers kept failing and it is asked about anyway."""

from __future__ import annotations

from opto_cli.rows import Handover
from opto_cli.session.display import Display
from opto_cli.session.log import SessionLog


def log_failure(log: SessionLog, row: Handover, note: str = "") -> None:
    """events.csv's `failed` row for a failed handover's row (once: see `log_missing_failure`)."""
    repeat = row.phase in ("tuning", "evaluation")
    log.event(
        "failed",
        phase=row.phase,
        parameter=row.parameter,
        comparison=row.comparison,
        trial=row.trial,
        detail=f"handover {row.handover}: {row.failure}"
        + (f" ({note})" if note else "")
        + ("; the pair is shown again" if repeat else ""),
    )


def log_missing_failure(log: SessionLog) -> None:
    """A run killed between a failed handover's row and its event: write the event now."""
    rows = log.records.handovers
    if not rows or rows[-1].success:
        return
    prefix = f"handover {rows[-1].handover}: "
    if not any(e.event == "failed" and e.detail.startswith(prefix) for e in log.records.events):
        log_failure(log, rows[-1])


def note_gave_up(
    log: SessionLog,
    display: Display,
    phase: str,
    parameter: str,
    comparison: int | None,
    trial: int | None,
) -> None:
    """Asked after the pair's handovers kept failing: on record once, on screen each time."""
    rows = log.records.handovers
    if not rows or rows[-1].success or rows[-1].phase != phase:
        return
    detail = f"after handover {rows[-1].handover}: the pair's handovers kept failing"
    if not any(e.event == "gave_up" and e.detail == detail for e in log.records.events):
        # once per pair, however often a resumed session comes back to this prompt
        log.event(
            "gave_up",
            phase=phase,
            parameter=parameter,
            comparison=comparison,
            trial=trial,
            detail=detail,
        )
    display.note("The handovers of this pair kept failing: asking anyway.")
