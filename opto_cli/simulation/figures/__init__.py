"""The simulate commands' figures, one module a family (`study`, `replicate`, `power`).

Each draws what its library module has computed (`study_run.StudyFigure`,
`replicate.Figure`, power's report) and computes nothing itself. matplotlib is imported inside
the function that draws, after `agg`, so that the library modules that write the figures cost
none of it until a figure is drawn.
"""

from __future__ import annotations

from opto_cli.outfolder import quiet_matplotlib


def agg() -> None:
    """matplotlib on the Agg backend (no display), its config and cache out of the home folder;
    call it before importing pyplot."""
    quiet_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
