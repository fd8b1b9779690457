"""`opto simulate cohort | algorithm | calibrate` on the command line: algorithm studies,
calibration and bad flags (a cohort on the robot: tests/test_cohort.py)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner, Result

from opto_cli.cli import app
from opto_cli.commands.simulate import algorithm as algorithm_command
from opto_cli.protocol import load_protocol
from opto_cli.simulation import algorithm_study, fit, study_run
from tests.conftest import StudyOut

runner = CliRunner()
ROOT = Path(__file__).resolve().parent.parent


def simulate(*args: str) -> Result:
    return runner.invoke(app, ["simulate", *args])


def test_algorithm_study_at_zero_noise_matches_the_design_figures(
    zero_noise_study: StudyOut,
) -> None:
    """`ZERO_NOISE_ARGS --out` (run once, shared with test_study)."""
    result, out = zero_noise_study.output, zero_noise_study.out
    assert "Algorithm study: 2000 simulated participants" in result
    assert "No noise (perfectly consistent)" in result
    summary = pd.read_csv(out / "study_summary.csv")
    total = summary[summary["parameter"] == "total"].set_index("reading")
    assert total.loc["printed", "comparisons_mean"] == pytest.approx(16.4, abs=0.3)
    assert total.loc["inclusive", "comparisons_mean"] == pytest.approx(19.9, abs=0.3)
    assert total.loc["study-code", "comparisons_mean"] == 20
    runs = pd.read_csv(out / "study_runs.csv")
    assert len(runs) == 2000 * 5 * 5  # people × readings × parameters
    assert (out / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_algorithm_study_with_and_without_no_preference(tmp_path: Path) -> None:
    out = tmp_path / "np"
    args = ["algorithm", "-n", "60", "--readings", "inclusive,bayes", "--no-preference"]
    result = runner.invoke(app, ["simulate", *args, "--out", str(out)], env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    assert "No preference, forced → allowed: 60 simulated participants" in result.output
    assert "The same 60 people both times" in result.output
    table = pd.read_csv(out / study_run.NO_PREFERENCE_FILE)
    assert list(table.columns) == list(algorithm_study.NO_PREFERENCE_COLUMNS)
    assert set(table["reading"]) == {"inclusive", "bayes"}
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / study_run.NO_PREFERENCE_FILE).write_text("the user's own\n")
    refused = simulate(*args, "--out", str(mine))  # a file opto did not write: refused
    assert refused.exit_code == 2 and "Traceback" not in refused.output
    assert (mine / study_run.NO_PREFERENCE_FILE).read_text() == "the user's own\n"


def test_algorithm_study_table_shows_every_reading_and_the_time() -> None:
    result = simulate("algorithm", "-n", "50", "--readings", "inclusive,bayes,stochastic")
    assert result.exit_code == 0, result.output
    for text in ("inclusive", "bayes", "stochastic", "x+y+z", "(group)", "total", "min"):
        assert text in result.output
    assert "comparisons × 50 s" in result.output


def test_calibrate_prints_the_table_and_the_protocol_lines(tmp_path: Path) -> None:
    # on 200 people x's 0.53 lies within sampling noise of what the loudest noise gives
    # (Φ(2/40) = 0.52), so not every seed brackets it (the refusal is tested in test_study)
    args = ("--participants", "200", "--seed", "3", "-w", "1", "--out", str(tmp_path))
    result = simulate("calibrate", *args)
    assert result.exit_code == 0, result.output
    for text in (
        "target",
        "simulated",
        "sigma",
        "0.75",
        "0.58",
        "0.53",
        "[participant.recognition]",
    ):
        assert text in result.output
    table = pd.read_csv(tmp_path / "calibration.csv")
    assert set(table["parameter"]) == {"v_max", "f_min", "x"}
    assert (table["n"] >= 200).all()


def test_the_command_in_a_fitted_line_gives_its_values_back(tmp_path: Path) -> None:
    """The `# fitted` line records the start, the people, the rounds and the points: its
    command, run on the file it wrote (whose values it would otherwise start from), writes
    the same values and the same line."""
    path = tmp_path / "handover.toml"
    path.write_text((ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8"))
    first = tmp_path / "first.toml"
    args = ["calibrate", "--joint", "-n", "20", "--rounds", "1", "--points", "3", "-w", "1"]
    made = simulate(
        *args, "--start", "noise=1.5,p_centre=0.9", "-p", str(path), "--write", str(first)
    )
    assert made.exit_code == 0, made.output
    shown = " ".join(made.output.split())
    assert "The search started from noise=1.5,threshold=1,lapse=0.05," in shown
    assert "on people 0–19 of seed 1, 1 rounds of 3 points" in shown
    line = re.search(r"# fitted [0-9-]+: opto (.*) \(loss ([0-9.]+)\)", first.read_text())
    assert line is not None
    recorded = line.group(1).split()
    assert "--start" in recorded and "noise=1.5,threshold=1,lapse=0.05," in " ".join(recorded)
    at = recorded.index("--protocol")
    again = tmp_path / "again.toml"
    rerun = recorded[:at] + ["--protocol", str(first)] + recorded[at + 2 :]
    redone = runner.invoke(app, [*rerun, "-w", "1", "--write", str(again)])
    assert redone.exit_code == 0, redone.output
    ours, theirs = load_protocol(first).population, load_protocol(again).population
    assert fit.current(ours) == fit.current(theirs)
    assert ours != load_protocol(path).population  # the values did move
    notes = [
        re.sub(r" --protocol \S+", "", n) for n in re.findall("# fitted .*", again.read_text())
    ]
    assert set(notes) == {re.sub(r" --protocol \S+", "", line.group(0))}


def test_a_profile_shows_which_parts_the_figures_pin_down(tmp_path: Path) -> None:
    out = tmp_path / "fit"
    args = ["calibrate", "--joint", "-n", "10", "--rounds", "1", "--points", "2", "-w", "1"]
    shown = runner.invoke(
        app, ["simulate", *args, "--profile", "--out", str(out)], env={"COLUMNS": "150"}
    )
    assert shown.exit_code == 0, shown.output
    text = " ".join(shown.output.split())
    assert "Identifiability: the loss along each part" in text
    assert "Pinned down by the paper's figures: " in text and "Not pinned" in text
    assert "p_centre: side_" in text
    table = pd.read_csv(out / "profile.csv")
    assert list(table["part"].unique()) == [p.name for p in fit.FIT_PARTS]
    assert len(table) >= fit.PROFILE_POINTS * len(fit.FIT_PARTS)
    assert {f"term_{t.name}" for t in fit.FIT_TARGETS} <= set(table.columns)
    fitted = pd.read_csv(out / "fit.csv")["term_after"].sum()
    assert table["loss"].min() <= fitted + 1e-9


JOINT_ONLY = "--write, --in-place, --rounds, --points, --start and --profile are for --joint"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["algorithm", "--readings", "inclusive,fast"], "unknown reading 'fast'"),
        (["algorithm", "--readings", ","], "no reading given"),
        (["algorithm", "--participants", "0"], "Invalid value for '--participants' / '-n'"),
        (["cohort", "--participants", "0"], "Invalid value for '--participants' / '-n'"),
        (["calibrate", "-n", "0"], "Invalid value for '--participants' / '-n'"),
        (["algorithm", "--workers", "0"], "Invalid value for '--workers' / '-w'"),
        (["cohort", "-w", "0"], "Invalid value for '--workers' / '-w'"),
        (["algorithm", "--noise", "-1"], "Invalid value for '--noise'"),
        (["algorithm", "--noise", "nan"], "Invalid value for '--noise'"),
        (["algorithm", "--noise", "inf"], "must be a finite number"),
        # Each command takes its own options only.
        (["cohort", "--readings", "inclusive"], "No such option: --readings"),
        (["cohort", "--out", "x"], "No such option: --out"),
        (["calibrate", "--noise", "0"], "No such option: --noise"),
        (["algorithm", "--data", "x"], "No such option: --data"),
        (["--algorithm-only"], "No such option: --algorithm-only"),
        (["calibrate", "--write", "f.toml"], JOINT_ONLY),
        (["calibrate", "--in-place"], JOINT_ONLY),
        (["calibrate", "--rounds", "2"], JOINT_ONLY),
        (["calibrate", "--points", "5"], JOINT_ONLY),
        (["calibrate", "--start", "protocol"], JOINT_ONLY),
        (["calibrate", "--profile"], JOINT_ONLY),
        (["calibrate", "--joint", "--points", "1"], "Invalid value for '--points'"),
        (["calibrate", "--joint", "--start", "noise=9"], "span 0–2"),
        (["calibrate", "--joint", "--start", "fast"], "expected mid, protocol or NAME=VALUE"),
        (["calibrate", "--joint", "--in-place", "--write", "f.toml"], "not both"),
        (["calibrate", "--joint", "--rounds", "0"], "Invalid value for '--rounds'"),
    ],
)
def test_bad_flags_get_a_clear_message(args: list[str], message: str) -> None:
    result = simulate(*args)
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert "Traceback" not in result.output


def test_an_unwritable_out_folder_is_a_clean_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = simulate("algorithm", "-n", "5", "--readings", "inclusive", "--out", str(blocker))
    assert result.exit_code == 2, result.output
    assert "exists and is not a folder" in " ".join(result.output.split())
    assert "Name a folder." in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    ("args", "shown"),
    [
        (["algorithm", "-n", "5", "--readings", "inclusive"], "Algorithm study: 5 simulated"),
        (["algorithm", "-n", "5", "--readings", "inclusive", "--no-preference"], "No preference"),
        (["calibrate", "-n", "100"], "[participant.recognition]"),
        (["calibrate", "-n", "10", "--joint", "--rounds", "1", "--points", "2"], "Fitted parts"),
    ],
    ids=["algorithm", "no-preference", "calibrate", "joint"],
)
def test_an_out_folder_that_cannot_be_made_loses_no_result(
    tmp_path: Path, args: list[str], shown: str
) -> None:
    """--out under a file: the folder check passes (nothing is there yet), the work runs, and
    its tables are shown before the error that kept them from being written."""
    (tmp_path / "file").write_text("")
    result = simulate(*args, "-w", "1", "--out", str(tmp_path / "file" / "out"))
    assert result.exit_code == 2, result.output
    assert shown in result.output
    error = result.output.index("cannot write to")
    assert result.output.index(shown) < error
    assert "Wrote" not in result.output and "Traceback" not in result.output


def test_a_protocol_file_that_appears_during_the_fit_is_refused_after_the_tables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--write FILE, and someone makes FILE while the fit runs: the fit is shown, fit.csv
    written, the file left as it is, and the error said last."""
    dest = tmp_path / "fitted.toml"
    real = fit.write_protocol

    def racing(target: fit.Target, *args: Any) -> str:
        dest.write_text("someone else's\n")
        return real(target, *args)

    monkeypatch.setattr(fit, "write_protocol", racing)
    out = tmp_path / "out"
    args = ["-n", "10", "--joint", "--rounds", "1", "--points", "2", "-w", "1"]
    args += ["--write", str(dest)]
    result = simulate("calibrate", *args, "--out", str(out))
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert text.index("Fitted parts") < text.index("Wrote") < text.index("appeared while the fit")
    assert (out / "fit.csv").is_file() and dest.read_text() == "someone else's\n"


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["algorithm", "-n", "5", "--readings", "inclusive"], "study.png"),
        (["algorithm", "-n", "5", "--no-preference"], "no_preference.csv"),
        (["calibrate", "-n", "5"], "calibration.csv"),
        (["calibrate", "-n", "5", "--joint"], "fit.csv"),
    ],
    ids=["algorithm", "no-preference", "calibrate", "joint"],
)
def test_a_refused_out_folder_prints_nothing_but_the_error(
    tmp_path: Path, args: list[str], name: str
) -> None:
    """Refused before any work: no progress bar was started, so none leaves a blank line."""
    (tmp_path / name).write_text("the user's own\n")
    result = simulate(*args, "--out", str(tmp_path))
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    assert result.output.startswith("Error: ") and "nothing is overwritten" in result.output


def test_a_calibration_target_out_of_reach_is_a_clean_error() -> None:
    # 3 people are too few: even without noise they name their own speed in only half the
    # trials (at a threshold of a step the tuned and moved speeds can feel the same), not 0.75.
    result = simulate("calibrate", "-n", "3", "-w", "1")  # one process: the error is judged
    assert result.exit_code == 2, result.output
    assert "v_max: target 0.75 is outside what the noise can reach" in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize("command", ["cohort", "algorithm", "calibrate"])
def test_a_bad_protocol_is_a_clean_error(tmp_path: Path, command: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (ROOT / "protocols" / "handover.toml").read_text() + "\n[oa.stochastic]\nscale = 0\n"
    )
    data = ["--data", str(tmp_path / "data")] if command == "cohort" else []
    result = simulate(command, "-n", "5", "--protocol", str(bad), *data)
    assert result.exit_code == 2
    assert "oa.stochastic.scale" in result.output
    assert "Traceback" not in result.output


def test_the_help_lists_every_reading_the_study_runs() -> None:
    assert algorithm_study.study_readings() == algorithm_command.STUDY_READINGS
    assert study_run.NO_PREFERENCE_FILE == algorithm_command.NO_PREFERENCE_FILE
    result = runner.invoke(app, ["simulate", "algorithm", "--help"], env={"COLUMNS": "200"})
    assert ",".join(algorithm_study.study_readings()) in result.output


@pytest.mark.parametrize("command", ["cohort", "algorithm", "calibrate"])
def test_help_ends_with_an_example(command: str) -> None:
    result = runner.invoke(app, ["simulate", command, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert f"Example: opto simulate {command}" in result.output


@pytest.mark.parametrize("command", ["cohort", "algorithm", "calibrate"])
def test_engine_ray_without_ray_says_how_to_install_it(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, command: str
) -> None:
    import importlib

    from opto_cli.simulation import engine

    real = importlib.import_module

    def no_ray(name: str, package: str | None = None) -> object:
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real(name, package)

    monkeypatch.setattr(engine.importlib, "import_module", no_ray)
    data = ["--data", str(tmp_path / "data")] if command == "cohort" else []
    result = simulate(command, "-n", "5", "--engine", "ray", *data)
    assert result.exit_code == 2, result.output
    assert "--engine ray needs Ray" in result.output
    assert "pip install -e '.[ray]'" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "data").exists()


@pytest.mark.parametrize("command", ["cohort", "algorithm", "calibrate"])
def test_address_needs_engine_ray(tmp_path: Path, command: str) -> None:
    result = simulate(command, "-n", "5", "--address", "auto", "--data", str(tmp_path))
    if command != "cohort":
        result = simulate(command, "-n", "5", "--address", "auto")
    assert result.exit_code == 2, result.output
    assert "--address is for --engine ray" in result.output


def test_engine_is_process_or_ray() -> None:
    result = simulate("cohort", "--engine", "dask")
    assert result.exit_code == 2
    assert "Invalid value for '--engine'" in " ".join(result.output.split())


def test_a_joint_fit_prints_its_table_and_writes_the_protocol(tmp_path: Path) -> None:
    path = tmp_path / "handover.toml"
    path.write_text((ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8"))
    # 10 people, 2 points a part: what is judged is the command (its table, its files, the
    # values given back), which any size shows; the fit's quality is test_fit's
    args = ["calibrate", "--joint", "-n", "10", "--rounds", "1", "--points", "2", "-w", "1"]
    args += ["-p", str(path)]
    shown = simulate(*args, "--out", str(tmp_path / "fit"))
    assert shown.exit_code == 0, shown.output
    for text in ("Joint fit: 10 simulated participants", "comparisons_y_mean", "loss", "p_centre"):
        assert text in shown.output
    assert "To keep them: the same command with --write FILE" in " ".join(shown.output.split())
    table = pd.read_csv(tmp_path / "fit" / "fit.csv")
    assert len(table) == len(fit.FIT_TARGETS)
    assert (table["term_after"].sum()) <= table["term_before"].sum()
    original = (ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8")
    assert path.read_text(encoding="utf-8") == original  # not written without --write
    new = tmp_path / "fitted.toml"
    written = simulate(*args, "--write", str(new))
    assert written.exit_code == 0, written.output
    assert "is unchanged" in " ".join(written.output.split())
    assert path.read_text(encoding="utf-8") == original  # the input is never rewritten
    text = new.read_text(encoding="utf-8")
    assert f"--participants 10 --seed 1 --rounds 1 --points 2 --start mid --protocol {path}" in text
    again = simulate(*args, "--write", str(new))
    assert again.exit_code == 2 and "exists" in again.output and new.read_text() == text
    in_place = simulate(*args, "--in-place")
    assert in_place.exit_code == 0, in_place.output
    # the same seed from the same start: the same values, in place as in the new file
    assert path.read_text(encoding="utf-8").replace(f" --protocol {path}", "") == text.replace(
        f" --protocol {path}", ""
    )
    path = new
    assert (
        simulate("algorithm", "-n", "5", "--readings", "inclusive", "-p", str(path)).exit_code == 0
    )


PROGRESS_ARGS = ["simulate", "algorithm", "-n", "200", "--readings", "printed", "--workers", "1"]
"""A study of two chunks of people: the bar advances twice."""


@pytest.mark.slow
def test_a_long_run_with_stdout_into_a_file_shows_its_progress_on_a_terminal_s_stderr(
    tmp_path: Path,
) -> None:
    """`opto simulate algorithm -n 1000000 > log.txt` showed nothing for minutes: the bar is
    drawn on stderr when stdout is not a terminal and stderr is, and the file gets the same
    lines as a pipe does (no bar, no escape); into pipes alone nothing is drawn."""
    import shlex

    import pexpect

    from tests.test_console import ANSI
    from tests.test_session_e2e import ENV, OPTO

    env = {**ENV, "TERM": "xterm", "NO_COLOR": "1", "COLUMNS": "100"}
    piped = subprocess.run([OPTO, *PROGRESS_ARGS], env=env, capture_output=True, text=True)
    assert piped.returncode == 0, piped.stderr
    assert piped.stderr == ""  # no bar, nor the blank line a stopped one left:
    assert piped.stdout.startswith("Algorithm study: 200 simulated participants\n")
    log = tmp_path / "log.txt"
    command = (
        " ".join(shlex.quote(a) for a in [OPTO, *PROGRESS_ARGS]) + f" > {shlex.quote(str(log))}"
    )
    child = pexpect.spawn("bash", ["-c", command], env=env, encoding="utf-8", timeout=120)
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    screen = ANSI.sub("", child.before)
    assert "participants" in screen and "200/200" in screen
    assert "participants: done, summarising" in screen
    written = log.read_text()
    assert "\x1b" not in written and "participants: done" not in written
    assert _timeless(written) == _timeless(piped.stdout)


def _timeless(text: str) -> str:
    """A run's output without its seconds and speed (they differ from run to run)."""
    return re.sub(r"in \d+\.\d s \(\d+ participants/s", "in # s (# participants/s", text)


def test_the_bar_is_drawn_on_stdout_at_a_terminal_on_stderr_else_and_not_into_pipes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from opto_cli.commands import common
    from opto_cli.commands.simulate.shared import progress

    for out, err, on in [(True, True, "out"), (True, False, "out"), (False, True, "err")]:
        monkeypatch.setattr(common.console, "_force_terminal", out)
        monkeypatch.setattr(common.err_console, "_force_terminal", err)
        with progress() as bar:
            assert bar.console is (common.console if on == "out" else common.err_console)
            assert bar.live._redirect_stdout is (on == "out")
