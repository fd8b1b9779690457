"""`opto analyze` of a simulated cohort of protocols/objects.toml (issue 29.5): the results per
object, and each parameter's tuned values compared between the objects, recomputed here with
scipy straight from the sessions' tuned.csv files.

The cohort is 6 participants (seed 1), not 4: with fewer than 6 non-zero differences the
analysis reports no p (`inferential.MIN_USED`), and these 6 give grip force 6.
"""

from __future__ import annotations

import csv
import json
from decimal import Decimal
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
from scipy import stats
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import load_protocol
from opto_cli.testing.fakes import FakeRobot
from tests.conftest import once_per_run

if TYPE_CHECKING:
    from matplotlib.figure import Figure

pytestmark = pytest.mark.slow  # every test here analyses a cohort of whole sessions

ROOT = Path(__file__).resolve().parent.parent.parent
OBJECTS = ROOT / "protocols" / "objects.toml"
PARAMETERS = ("v_max", "x", "y", "z", "f_min")
BLOCKS = ("light", "heavy")


@pytest.fixture(scope="session")
def objects_cohort(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """The cohort's data folder, `opto analyze --out --participant SIM001` of it and its
    console, run once per test run (`once_per_run`: this file's tests may be on two workers).

    Its members are run in this process on the stand-in robot (no physics: these tests judge
    what the analysis makes of the sessions' records, recomputed from their tuned.csv files),
    each as a cohort's worker runs it (`cohort.run_member`, the robot it lends replaced). Each
    figure is plotted but its PNG left empty (`unrendered`): rendering was two thirds of the
    file's time, and these tests judge which figures are written, not their pixels
    (test_analysis_figures renders and reads them)."""

    def make(base: Path) -> str:
        from opto_cli.analysis import figures
        from opto_cli.simulation import cohort

        robot = FakeRobot()
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(cohort, "kept_robot", lambda config, gui=False, pull="stepped": robot)
            protocol = load_protocol(OBJECTS)
            results = [cohort.run_member(protocol, base / "data", m) for m in cohort.members(6, 1)]
        assert [r.status for r in results] == ["complete"] * 6, results
        args = ["analyze", str(base / "data"), "--out", str(base / "results")]
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(figures, "_save", unrendered)
            result = CliRunner().invoke(app, [*args, "--participant", "SIM001"])
        assert result.exit_code == 0, result.output
        return result.output

    base, output = once_per_run(tmp_path_factory, "objects", make)
    return base / "data", base / "results", output


def unrendered(fig: Figure, path: Path, obj: str | None = None) -> Path:
    """`figures._save` without the rendering: the figure, plotted, is written as an empty
    PNG of its name."""
    path.touch()
    return path


def _tuned(data: Path) -> dict[tuple[str, str, str], str]:
    """(participant, object, parameter) -> the tuned value's text, from every tuned.csv."""
    out = {}
    for path in sorted(data.glob("*/S1/tuned.csv")):
        with path.open(newline="") as f:
            for row in csv.DictReader(f):
                out[(path.parent.parent.name, row["object"], row["parameter"])] = row["value"]
    return out


def test_every_handover_row_names_an_object(objects_cohort: tuple[Path, Path, str]) -> None:
    data, out, _ = objects_cohort
    for path in data.glob("*/S1/handovers.csv"):
        with path.open(newline="") as f:
            objects = {row["object"] for row in csv.DictReader(f)}
        assert objects == {"light", "heavy"}, path
    with (out / "trials.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows and {r["object"] for r in rows} == {"light", "heavy"}
    handovers = sum(len(p.read_text().splitlines()) - 1 for p in data.glob("*/S1/handovers.csv"))
    assert len(rows) == handovers  # no comparison or trial joined across the two blocks


def test_between_objects_p_is_scipys_on_the_tuned_csvs(
    objects_cohort: tuple[Path, Path, str],
) -> None:
    data, out, console = objects_cohort
    tuned = _tuned(data)
    people = sorted({p for p, _, _ in tuned})
    assert len(people) == 6
    report: dict[str, Any] = json.loads((out / "stats.json").read_text())
    between = {b["parameter"]: b for b in report["between_objects"]}
    assert list(between) == list(PARAMETERS)
    computed = 0
    for name in PARAMETERS:
        b = between[name]
        assert b["objects"] == ["light", "heavy"]
        d = [
            float(Decimal(tuned[(p, "heavy", name)]) - Decimal(tuned[(p, "light", name)]))
            for p in people
        ]
        used = sum(x != 0 for x in d)
        assert (b["test"]["n"], b["test"]["n_used"]) == (6, used)
        if used < 6:
            assert b["test"]["p"] is None and b["test"]["too_few"]
            continue
        expected = stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided")
        assert b["test"]["p"] == pytest.approx(float(expected.pvalue), rel=1e-12)
        assert b["test"]["statistic"] == float(expected.statistic)
        computed += 1
    assert computed >= 1  # grip force: every participant's heavy value differs from the light
    said = " ".join(console.split())
    assert "Tuned values between objects" in said and "heavy − light" in said
    md = (out / "report.md").read_text()
    assert "Tuned values between objects" in md
    assert "Tuned values against the range's midpoint: object heavy" in md
    assert "tuned Grip (f_min): heavy − light" in md  # in Holm's family


def test_figures_are_drawn_per_object(objects_cohort: tuple[Path, Path, str]) -> None:
    _, out, _ = objects_cohort
    stems = ("tuned_values", "tuning_paths", "evaluation", "fluency", "comparisons")
    drawn = {p.name for p in out.glob("*.png")}
    assert drawn == {f"{s}_{o}.png" for s in [*stems, "tuning_paths_SIM001"] for o in BLOCKS}
    md = (out / "report.md").read_text()
    assert "cf. the paper's Fig. 2): object heavy](tuned_values_heavy.png)" in md


def test_tuned_values_per_object_match_the_tuned_csvs(
    objects_cohort: tuple[Path, Path, str],
) -> None:
    data, out, _ = objects_cohort
    tuned = _tuned(data)
    report: dict[str, Any] = json.loads((out / "stats.json").read_text())
    assert list(report["objects"]) == ["light", "heavy"]
    for pooled in ("comparisons", "tuned", "evaluation", "fluency"):  # one person, two values
        assert report[pooled] is None, pooled
    assert "not independent" in report["pooled"]
    for obj in ("light", "heavy"):
        for name in PARAMETERS:
            values = [float(v) for (_, o, n), v in tuned.items() if o == obj and n == name]
            got = report["objects"][obj]["tuned"][name]
            assert got["n"] == 6
            assert got["mean"] == pytest.approx(sum(values) / len(values))
    with (out / "summary.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["participant"], r["object"]) for r in rows][:2] == [
        ("SIM001", "light"),
        ("SIM001", "heavy"),
    ]
    assert len(rows) == 12
    for r in rows:
        for name in PARAMETERS:
            assert r[f"tuned_{name}"] == tuned[(r["participant"], r["object"], name)]


def test_power_on_it_tests_each_parameter_between_the_objects(
    objects_cohort: tuple[Path, Path, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`opto simulate power` on an objects protocol (issue 29.5): the effects are the paired
    signed-rank tests between the objects, their p the analysis's; the cohort run above is the
    power's cohort 1 of seed 1 (a rerun resumes it: nothing runs again). Its figure is left
    blank (test_power draws and judges one)."""
    import shutil

    from opto_cli.simulation import power
    from opto_cli.simulation.figures import power as power_figure

    monkeypatch.setattr(power_figure, "draw", lambda report, target, path: path.touch())

    data, out, _ = objects_cohort
    protocol = load_protocol(OBJECTS)
    effects = power.object_effects(protocol)
    assert [e.name for e in effects] == [f"{p}_heavy_vs_light" for p in PARAMETERS]
    assert {e.name: e.sign for e in effects} == {
        "v_max_heavy_vs_light": -1,  # [objects.heavy] ideal_shift: slower, nearer, lower, firmer
        "x_heavy_vs_light": -1,
        "y_heavy_vs_light": 0,  # no shift: either direction, the false-positive rate
        "z_heavy_vs_light": -1,
        "f_min_heavy_vs_light": 1,
    }
    assert power.applicable(protocol) == effects
    report: dict[str, Any] = json.loads((out / "stats.json").read_text())
    analysed = {b["parameter"]: b["test"]["p"] for b in report["between_objects"]}
    folder = tmp_path / "power" / "cohort_1"
    shutil.copytree(data, folder)
    args = ["simulate", "power", "-n", "6", "-k", "1", "--seed", "1", "-w", "1", "--pull"]
    args += ["stepped", "--out", str(tmp_path / "power"), "-p", str(OBJECTS)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "f_min: heavy − light" in result.output
    written: dict[str, Any] = json.loads((tmp_path / "power" / "power.json").read_text())
    assert list(written["effects"]) == [e.name for e in effects]
    assert "joint" not in written  # the paper's tests together: none of them applies
    for name in PARAMETERS:
        p = written["effects"][f"{name}_heavy_vs_light"]["sizes"]["6"]["p"]
        assert p == [analysed[name]]
