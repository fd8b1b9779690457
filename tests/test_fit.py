"""The joint fit (`opto_cli.simulation.fit`): its figures against hand counts, its stated loss, a search
that only ever improves, and its values written into a protocol file that still loads."""

from __future__ import annotations

import datetime as dt
import difflib
import math
import re
import statistics
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.simulation import fit


def person(total: tuple[int, int, int, int, int], right: int, centre: bool, dominant: bool):
    names = ("v_max", "x", "y", "z", "f_min")
    correct = {"v_max": min(right, 2), "f_min": max(0, min(right - 2, 2)), "x": int(right == 5)}
    return fit.Person(
        dict(zip(names, total, strict=True)),
        correct,
        {"v_max": 2, "f_min": 2, "x": 1},
        centre,
        dominant,
    )


def test_figures_are_the_hand_counts() -> None:
    people = [
        person((4, 5, 3, 5, 3), 5, True, False),
        person((4, 4, 4, 4, 3), 2, False, True),
        person((3, 5, 3, 4, 4), 3, False, False),
    ]
    figures = fit.figures(people)
    assert figures["comparisons_total_mean"] == statistics.fmean([20, 19, 19])
    assert figures["comparisons_total_sd"] == pytest.approx(statistics.stdev([20, 19, 19]))
    assert (figures["comparisons_z_mean"], figures["comparisons_y_mean"]) == (13 / 3, 10 / 3)
    assert figures["evaluation_score_mean"] == pytest.approx(10 / 3)
    assert figures["identified_v_max"] == 6 / 6  # 2 + 2 + 2 of 6 trials
    assert figures["identified_f_min"] == 3 / 6
    assert figures["identified_x"] == 1 / 3
    assert figures["side_centre_share"] == 1 / 3
    assert figures["side_dominant_share"] == 1 / 2  # of the two off the centre


def test_a_term_is_below_one_exactly_inside_the_papers_band() -> None:
    inside = dict.fromkeys((t.name for t in fit.FIT_TARGETS), 0.0)
    for t in fit.FIT_TARGETS:
        inside[t.name] = t.paper
    assert fit.loss(inside) == 0
    total = next(t for t in fit.FIT_TARGETS if t.name == "comparisons_total_mean")
    assert total.paper == 19.2 and total.scale == 1.5
    near = {**inside, "comparisons_total_mean": 20.6}
    far = {**inside, "comparisons_total_mean": 20.8}
    assert fit.terms(near)["comparisons_total_mean"] < 1 < fit.terms(far)["comparisons_total_mean"]
    assert fit.loss({**inside, "identified_x": math.nan}) == 0  # unmeasured: left out


PARTS = ["recognition_v_max", "p_centre"]
"""The small search the tests share: two parts, 150 people of seed 4, 2 rounds of 5 points."""


@dataclass(frozen=True)
class Searched:
    """`fit.fit` of the protocol as it ships over `PARTS`, and every candidate it heard."""

    result: fit.FitResult
    heard: list[tuple[str, float, float]]


@pytest.fixture(scope="module")
def searched(protocol: Protocol) -> Searched:
    """The shared search, run once for the module: the tests that judge its end, its
    independence from the values it replaces and its fixed point start from it."""
    heard: list[tuple[str, float, float]] = []
    result = fit.fit(
        protocol,
        people=150,
        seed=4,
        parts=PARTS,
        rounds=2,
        points=5,
        progress=lambda *step: heard.append(step),
    )
    return Searched(result, heard)


@pytest.mark.slow
def test_the_search_never_ends_worse_than_it_started_and_stays_in_its_spans(
    searched: Searched,
) -> None:
    result, heard = searched.result, searched.heard
    assert result.loss <= result.start_loss
    assert result.loss == pytest.approx(fit.loss(result.figures))
    assert min(loss for _, _, loss in heard) == pytest.approx(result.loss)
    for part, value, _ in heard:
        assert fit.PARTS[part].low <= value <= fit.PARTS[part].high
    untouched = set(fit.PARTS) - {"recognition_v_max", "p_centre"}
    assert all(result.values[k] == result.start_values[k] for k in untouched)


@pytest.mark.slow
def test_fitting_recognition_alone_meets_the_speed_score(protocol: Protocol) -> None:
    """From no recognition noise (everyone names their own), the search finds the noise at
    which about 75% of speed trials are named right, as the paper's participants did."""
    base = fit.apply(
        protocol.population, {**fit.current(protocol.population), "recognition_v_max": 0.0}
    )
    start = fit.measure(protocol, base, 300, 2)["identified_v_max"]
    result = fit.fit(protocol, people=300, seed=2, parts=["recognition_v_max"], rounds=3)
    assert start > 0.75
    assert result.figures["identified_v_max"] == pytest.approx(0.75, abs=0.03)


def test_unknown_parts_and_a_search_without_points_are_refused(protocol: Protocol) -> None:
    with pytest.raises(OptoError, match="unknown fit part 'speed'"):
        fit.fit(protocol, people=10, parts=["speed"])
    with pytest.raises(OptoError, match="at least 1 round and 2 points"):
        fit.fit(protocol, people=10, points=1)


def test_the_fit_is_written_into_the_protocol_and_nothing_else_changes(
    protocol: Protocol, tmp_path: Path
) -> None:
    path = tmp_path / "handover.toml"
    text = protocol.path.read_text(encoding="utf-8")
    path.write_text(text, encoding="utf-8")
    values = {**fit.current(protocol.population), "noise": 0.8, "lapse": 0.013, "p_centre": 0.71}
    result = fit.FitResult(values, {}, 3.0, {}, {}, 5.0, 10, 400, 7, 2, 5, dict(values))
    fit.write_protocol(
        fit.check_target(load_protocol(path), None), result, protocol, dt.date(2026, 12, 13)
    )
    written = load_protocol(path)
    pop = written.population
    assert set(pop.noise.values()) == {0.8} and pop.lapse == 0.013
    assert pop.ideal["y"].p_centre == 0.71
    assert pop.recognition_noise["y"] == pop.recognition_noise["x"]
    new = path.read_text(encoding="utf-8")
    note = "# fitted 2026-12-13: opto simulate calibrate --joint --participants 400 --seed 7"
    assert new.count(note) == 5  # one under each fitted table
    start = ",".join(f"{p.name}={values[p.name]:g}" for p in fit.FIT_PARTS)
    assert new.count(f"--seed 7 --rounds 2 --points 5 --start {start} (loss 3)") == 5
    diff = difflib.ndiff(text.splitlines(), new.splitlines())
    changed = [line[2:] for line in diff if line[:2] in ("- ", "+ ")]
    assert changed and all(re.match(r"(# fitted |[a-z_]+ = [0-9.]+$)", line) for line in changed)
    assert written.parameters == protocol.parameters and written.order == protocol.order


def _with(protocol: Protocol, **values: float) -> Protocol:
    return replace(
        protocol,
        population=fit.apply(protocol.population, {**fit.current(protocol.population), **values}),
    )


@pytest.mark.slow
def test_the_fit_does_not_depend_on_the_values_it_replaces(
    protocol: Protocol, searched: Searched
) -> None:
    """Two protocols that differ only in the fitted parts' values give the same fit: the search
    starts mid-span, so the README's values come back from its command whatever the file held.
    The one as it ships (`searched`) and one with other values in both parts."""
    a = searched.result
    b = fit.fit(
        _with(protocol, recognition_v_max=20.0, p_centre=1.0),
        150,
        4,
        parts=PARTS,
        rounds=2,
        points=5,
    )
    assert a.search_start is None and b.search_start is None  # both from mid-span
    assert a.values == b.values and a.loss == b.loss
    assert a.start_values != b.start_values


@pytest.mark.slow
def test_a_fit_run_on_what_it_wrote_gives_the_same_values(
    protocol: Protocol, searched: Searched
) -> None:
    """The fixed point: the same command on the fitted protocol returns its values exactly."""
    first = searched.result
    again = fit.fit(_with(protocol, **first.values), 150, 4, parts=PARTS, rounds=2, points=5)
    assert again.values == first.values
    assert again.loss == first.loss


def test_the_file_s_values_are_never_kept_unless_searched_from(protocol: Protocol) -> None:
    """A protocol fitted on a finer grid, better than a coarse search's end, does not replace
    that end (its values were kept before issue 32: not found); searched from (`start`), the
    search never ends worse than them."""
    parts = ["p_centre"]
    fine = fit.fit(_with(protocol, p_centre=0.5), 150, 4, parts=parts, rounds=2, points=5)
    coarse = fit.fit(_with(protocol, **fine.values), 150, 4, parts=parts, rounds=1, points=2)
    assert coarse.start_values == fine.values and coarse.start_loss == fine.loss
    assert coarse.loss > fine.loss and coarse.values != fine.values
    start = {"p_centre": fine.values["p_centre"]}
    onward = fit.fit(
        _with(protocol, p_centre=0.5), 150, 4, parts=parts, rounds=1, points=2, start=start
    )
    assert onward.loss <= fine.loss
    assert onward.search_start is not None and onward.search_start["p_centre"] == start["p_centre"]


@pytest.mark.slow
def test_the_same_start_seed_people_and_search_give_the_same_values(protocol: Protocol) -> None:
    """Determinism: from one recorded start, on protocols whose fitted values differ, serial
    and on two worker processes, the search ends at the same values with the same loss."""
    from opto_cli.simulation.engine import Engine, pool

    start = {"noise": 1.2, "recognition_v_max": 4.0, "p_centre": 0.6}
    parts = ["noise", "recognition_v_max", "p_centre"]
    a = fit.fit(_with(protocol, noise=0.1), 40, 3, parts=parts, rounds=2, points=3, start=start)
    b = fit.fit(_with(protocol, noise=1.9), 40, 3, parts=parts, rounds=2, points=3, start=start)
    with pool(Engine("process", 2)) as workers:
        c = fit.fit(protocol, 40, 3, parts=parts, rounds=2, points=3, start=start, pool=workers)
    assert a.values == b.values == c.values and a.loss == b.loss == c.loss
    assert a.figures == c.figures
    other = fit.fit(protocol, 40, 3, parts=parts, rounds=2, points=3)  # from mid-span
    assert other.search_start is None and a.search_start is not None
    assert a.search_start["noise"] == 1.2 and a.search_start["threshold"] == 1.0  # mid-span


def test_a_start_is_mid_the_protocol_or_named_values_in_their_spans(protocol: Protocol) -> None:
    assert fit.parse_start("mid", protocol) is None
    own = fit.parse_start("protocol", protocol)
    assert own is not None and own["lapse"] == protocol.population.lapse
    given = fit.parse_start("noise=0.75, lapse=0.008", protocol)
    assert given == {**fit.middle(), "noise": 0.75, "lapse": 0.008}
    assert fit.middle()["recognition_x"] == 10.0 and fit.middle()["p_centre"] == 0.75
    for text, message in (
        ("noise", "expected mid, protocol or NAME=VALUE"),
        ("noise=fast", "expected mid, protocol or NAME=VALUE"),
        ("noise=nan", "expected mid, protocol or NAME=VALUE"),
        ("speed=1", "unknown fit part 'speed'"),
        ("noise=2.5", "span 0–2"),
        ("lapse=0.0125", "at most 3 decimals"),
    ):
        with pytest.raises(OptoError, match=message):
            fit.parse_start(text, protocol)


def test_the_profile_holds_the_fitted_loss_and_a_region_around_it(protocol: Protocol) -> None:
    """Each part's profile runs across its whole span with the others held; at the fitted
    value it is the fit's own loss; its region is the grid values next to it within
    PROFILE_RISE; a part no target depends on is flat (not pinned, moved by nothing)."""
    result = fit.fit(protocol, 40, 5, parts=["p_centre"], rounds=1, points=3)
    profiles = fit.loss_profiles(protocol, result.values, 40, 5, points=5)
    assert [p.part for p in profiles] == [p.name for p in fit.FIT_PARTS]
    for p in profiles:
        part = fit.PARTS[p.part]
        assert p.values[0] == part.low and p.values[-1] == part.high
        assert p.values == tuple(sorted(p.values)) and p.fitted in p.values
        assert p.losses[p.values.index(p.fitted)] == result.loss
        assert p.low <= p.fitted <= p.high
        assert all(
            x <= result.loss + fit.PROFILE_RISE
            for v, x in zip(p.values, p.losses, strict=True)
            if p.low <= v <= p.high
        )
        lo, hi = p.values.index(p.low), p.values.index(p.high)
        assert lo == 0 or p.losses[lo - 1] > result.loss + fit.PROFILE_RISE
        assert hi == len(p.values) - 1 or p.losses[hi + 1] > result.loss + fit.PROFILE_RISE
        assert p.share == pytest.approx((p.high - p.low) / (part.high - part.low))
        assert p.pinned == (p.share <= fit.PINNED_SHARE)
    by = {p.part: p for p in profiles}
    flat = [p for p in profiles if len(set(p.losses)) == 1]
    assert all(not p.pinned and p.movers() == [] for p in flat)
    assert by["p_centre"].movers()[0][0].startswith("side_")


def test_the_readme_s_check_cohorts_hold_none_of_the_fit_s_people() -> None:
    """The shipped fit used people 0–999 of seed 1 (its `# fitted` note); the README's and the
    docs' replicate check, --seed 2 --cohorts 5, runs seeds 2–6: none of them is in the fit,
    while cohort 1 of seed 1 is its first 30."""
    from opto_cli.simulation import cohort
    from opto_cli.simulation.participant import seed_for

    fitted = {seed_for(1, i) for i in range(1000)}
    assert all(not fitted & {m.seed for m in cohort.members(30, s)} for s in range(2, 7))
    assert {m.seed for m in cohort.members(30, 1)} <= fitted
