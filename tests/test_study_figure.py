"""The algorithm study's figure: both panels with what they say, readable at its size."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from opto_cli.cli import app


def test_the_study_figure_opens_at_its_size(tmp_path: Path) -> None:
    import matplotlib.image

    args = ["simulate", "algorithm", "--participants", "40", "--readings", "printed,inclusive"]
    result = CliRunner().invoke(app, [*args, "--workers", "1", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    image = matplotlib.image.imread(tmp_path / "study.png")
    assert image.shape[:2] == (540, 1440)
