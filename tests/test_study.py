"""Algorithm studies and the noise calibration (no robot)."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import pandas as pd
import pytest

from opto_cli.errors import OptoError
from opto_cli.simulation import algorithm_study, fit
from opto_cli.simulation.participant import draw
from tests.conftest import SPLIT_STUDY, SplitStudy, StudyOut


def totals(summary, reading: str) -> dict:
    row = summary[(summary["reading"] == reading) & (summary["parameter"] == "total")]
    return row.iloc[0].to_dict()


def test_calibration_lands_on_the_papers_scores(protocol) -> None:
    """The protocol's noise, on people other than those it was calibrated on (seed 2)."""
    rows = algorithm_study.calibration_table(protocol, participants=2000, seed=2)
    assert {r.parameter: r.target for r in rows} == {"v_max": 0.75, "f_min": 0.58, "x": 0.53}
    for r in rows:
        assert r.n >= 2000
        assert r.simulated == pytest.approx(r.target, abs=0.05), r


def test_a_worker_simulating_people_imports_no_pandas() -> None:
    """What a spawned worker of a study, a calibration or a fit imports to run its chunk of
    people: pandas is imported where a frame is made, in the driver (about 0.7 CPU s a worker)."""
    code = (
        "import sys; import opto_cli.simulation.algorithm_study, opto_cli.simulation.fit; "
        "print(sorted(m for m in ('pandas', 'numpy', 'scipy') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_y_and_z_take_the_location_noise(protocol) -> None:
    noise = draw(protocol, 1).noise
    assert noise["y"] == noise["z"] == noise["x"]


@pytest.mark.slow
def test_calibrate_finds_the_noise_for_a_target(protocol) -> None:
    # x's target (0.53) sits a hair above what the loudest noise reaches on 300 people: under
    # study-code-float the walks that stop a pair early leave it at 0.530, so the bisection is
    # checked on the exact walk
    protocol = replace(protocol, reading="study-code")
    rows = algorithm_study.calibrate(protocol, participants=300, seed=5, tolerance=0.02)
    by_name = {r.parameter: r for r in rows}
    assert by_name["x"].sigma > by_name["f_min"].sigma > by_name["v_max"].sigma > 0
    for r in rows:
        assert r.simulated == pytest.approx(r.target, abs=0.05)
    noise = algorithm_study.noise_for_protocol(rows, protocol)
    assert noise["y"] == noise["z"] == by_name["x"].sigma


def test_a_target_below_chance_is_refused(protocol, monkeypatch) -> None:
    monkeypatch.setattr(algorithm_study, "PAPER_IDENTIFICATION", {"x": 0.2})
    with pytest.raises(OptoError, match="outside what the noise can reach"):
        algorithm_study.calibrate(protocol, participants=50, seed=1)


def test_zero_noise_uniform_matches_the_design_figures(zero_noise_study: StudyOut) -> None:
    """DESIGN.md: printed 16.4 ± 3.0 and inclusive 19.9 ± 2.0 total comparisons (2,000 runs):
    the summary `opto simulate algorithm` wrote of that study (run once, shared with
    test_simulate_cli; its readings are the same people's each, with study-code beside)."""
    summary = pd.read_csv(zero_noise_study.out / "study_summary.csv")
    assert totals(summary, "printed")["comparisons_mean"] == pytest.approx(16.4, abs=0.3)
    assert totals(summary, "inclusive")["comparisons_mean"] == pytest.approx(19.9, abs=0.3)
    assert totals(summary, "printed")["comparisons_sd"] == pytest.approx(3.0, abs=0.3)
    assert totals(summary, "inclusive")["comparisons_sd"] == pytest.approx(2.0, abs=0.3)
    # the printed reading never shows the last neighbour: it ends further from the ideal
    assert (
        totals(summary, "printed")["distance_mean"] > totals(summary, "inclusive")["distance_mean"]
    )


def test_study_code_always_takes_twenty(protocol) -> None:
    config = algorithm_study.StudyConfig(("study-code",), 300, noise=1.0)
    row = totals(
        algorithm_study.summarise(algorithm_study.run_study(protocol, config)), "study-code"
    )
    assert row["comparisons_min"] == row["comparisons_max"] == 20


@pytest.mark.slow
def test_bayes_beats_inclusive_only_where_its_pairs_can_be_told_apart(protocol) -> None:
    """Item 5: nearer the ideal with fewer comparisons, under a discrimination threshold below a
    step; at the fitted threshold of a whole step its close pairs feel the same, the person keeps
    option 1, and bayes ends farther from the ideal (README, the algorithm study)."""

    def totals_at(threshold: float) -> tuple[dict, dict]:
        values = {**fit.current(protocol.population), "threshold": threshold}
        fitted = replace(protocol, population=fit.apply(protocol.population, values))
        config = algorithm_study.StudyConfig(("inclusive", "bayes"), 1000, seed=3)
        summary = algorithm_study.summarise(algorithm_study.run_study(fitted, config))
        return totals(summary, "inclusive"), totals(summary, "bayes")

    inclusive, bayes = totals_at(0.6)
    assert bayes["distance_mean"] < inclusive["distance_mean"] - 0.03
    assert bayes["comparisons_mean"] <= inclusive["comparisons_mean"]
    assert protocol.population.thresholds["v_max"] == 1.0
    inclusive, bayes = totals_at(1.0)
    assert bayes["distance_mean"] > inclusive["distance_mean"] + 0.1


@pytest.mark.slow
def test_allowing_no_preference_measured_on_the_same_people(protocol) -> None:
    """README, "No preference": the study's code walks a fixed path whatever the 0s (the same
    comparisons and results); inclusive walks on past the four-in-a-row stop; bayes, told
    where the pair feels alike, ends nearer the ideal with the same comparisons."""
    config = algorithm_study.StudyConfig(("study-code", "inclusive", "bayes"), 400, seed=1)
    forced = algorithm_study.run_study(protocol, replace(config, no_preference=False))
    allowed = algorithm_study.run_study(protocol, replace(config, no_preference=True))
    assert forced["no_preference"].sum() == 0 and allowed["no_preference"].sum() > 0
    table = algorithm_study.compare_no_preference(forced, allowed).set_index(
        ["reading", "parameter"]
    )
    assert list(table.reset_index().columns) == list(algorithm_study.NO_PREFERENCE_COLUMNS)
    code, inclusive, bayes = (table.loc[(r, "total")] for r in ("study-code", "inclusive", "bayes"))
    assert code["comparisons_allowed"] == code["comparisons_forced"] == 20
    same = ["result", "comparisons"]
    code_rows = lambda runs: runs[runs["reading"] == "study-code"][same].to_numpy().tolist()
    assert code_rows(forced) == code_rows(allowed)
    assert inclusive["comparisons_allowed"] > inclusive["comparisons_forced"] + 3
    assert bayes["comparisons_allowed"] == bayes["comparisons_forced"] == 18
    assert bayes["distance_allowed"] < bayes["distance_forced"] - 0.3
    per_person = allowed[allowed["reading"] == "bayes"].groupby("participant")["no_preference"]
    assert bayes["no_preference_mean"] == pytest.approx(per_person.sum().mean())
    # the protocol's own switch (absent: off) is what a config without one runs: its rows are
    # the forced run's, on the first 40 people (each person depends only on seed and index),
    # among whom the switch on does answer 0s
    first = allowed[allowed["participant"] < 40]
    assert first["no_preference"].sum() > 0
    default = algorithm_study.run_study(protocol, replace(config, participants=40))
    assert default.equals(forced[forced["participant"] < 40].reset_index(drop=True))


def test_noise_makes_tuning_worse(protocol) -> None:
    def distance(noise: float) -> float:
        config = algorithm_study.StudyConfig(("inclusive",), 300, seed=4, noise=noise)
        return totals(
            algorithm_study.summarise(algorithm_study.run_study(protocol, config)), "inclusive"
        )["distance_mean"]

    assert distance(0.0) < distance(0.5) < distance(1.0)


def test_stochastic_group_is_summarised_as_one_unit(protocol) -> None:
    config = algorithm_study.StudyConfig(("stochastic",), 100, seed=1)
    runs = algorithm_study.run_study(protocol, config)
    summary = algorithm_study.summarise(runs)
    rows = summary.set_index("parameter")
    assert list(rows.index) == ["v_max", "x", "y", "z", "x+y+z", "f_min", "total"]
    for member in ("x", "y", "z"):
        assert math.isnan(rows.loc[member, "comparisons_mean"])
    group = runs[runs["unit"] == "x+y+z"].drop_duplicates("participant")["comparisons"]
    assert rows.loc["x+y+z", "comparisons_mean"] == pytest.approx(group.mean())
    assert group.max() <= 12
    per_person = (
        runs.drop_duplicates(["participant", "unit"]).groupby("participant")["comparisons"].sum()
    )
    assert rows.loc["total", "comparisons_mean"] == pytest.approx(per_person.mean())


def test_rows_do_not_depend_on_the_number_of_processes(split_study: SplitStudy) -> None:
    # 201 people: three chunks of 100, 100 and 1 on two processes (one takes two, the last
    # a part), the fewest that show it (SPLIT_STUDY)
    assert SPLIT_STUDY[1] == 201
    assert algorithm_study.processes(201, 2) == 2
    assert sum(split_study.seen) == 201
    assert split_study.one.equals(split_study.two)


def test_bad_configurations_are_refused() -> None:
    with pytest.raises(OptoError, match="unknown reading 'fast'"):
        algorithm_study.StudyConfig(("inclusive", "fast"), 10)
    with pytest.raises(OptoError, match="participants must be at least 1"):
        algorithm_study.StudyConfig(("inclusive",), 0)
    with pytest.raises(OptoError, match="noise"):
        algorithm_study.StudyConfig(("inclusive",), 10, noise=-1)
