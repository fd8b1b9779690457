"""The `bayes` reading: hand-worked traces, its belief, and what a consistent participant gets."""

from __future__ import annotations

from decimal import Decimal as D
from fractions import Fraction as F

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opto_cli import algorithm
from opto_cli.algorithm import bayes
from opto_cli.protocol import Protocol


def trace(spec: algorithm.Spec, choices: list[int]) -> list[tuple[str, str, int]]:
    state = algorithm.replay(spec, choices)
    return [(str(c.option_1), str(c.option_2), c.choice) for c in state.history]


# Range 0..2, step 1: values 0, 1, 2 (the midpoint is on the grid); budget ⌈log2 3⌉ = 2.
# After (0, 2) -> 0, the belief is ∝ P(0 chosen over 2 | ideal t) = 1/2 + Δ/(2|Δ| + 1) with
# Δ = |t - 2| - |t - 0|: 9/10, 1/2, 1/10, i.e. (3/5, 1/3, 1/15). For the last comparison each
# pair (a, b) costs Σ_t w_t [p_t |t - a| + (1 - p_t) |t - b|], the expected distance of the option
# then chosen: (0, 1): 1/10 + 1/18 + 7/90 = 21/90; (0, 2): 0.12 + 1/3 + 1/75 = 42/90;
# (1, 2): 0.7 + 1/18 + 1/90 = 69/90. So (0, 1) is shown, and the option chosen is the result.
# The other side mirrors it.
SMALL = algorithm.Spec(D(0), D(1), D(2), "bayes")


@pytest.mark.parametrize(
    ("choices", "expected", "result"),
    [
        ([1, 1], [("0", "2", 1), ("0", "1", 1)], "0"),
        ([1, 2], [("0", "2", 1), ("0", "1", 2)], "1"),
        ([2, 1], [("0", "2", 2), ("1", "2", 1)], "1"),
        ([2, 2], [("0", "2", 2), ("1", "2", 2)], "2"),
    ],
)
def test_hand_worked_small_range(choices, expected, result) -> None:
    state = algorithm.replay(SMALL, choices)
    assert trace(SMALL, choices) == expected
    assert state.done and state.stop_reason == "converged"
    assert state.result == D(result)


def test_belief_after_one_choice_by_hand() -> None:
    # Range 0..4: after (0, 4) -> 0, P(0 chosen | t) with Δ = 4 - 2t: 17/18, 9/10, 1/2, 1/10,
    # 1/18, summing to 5/2, so the belief is (17/45, 9/25, 1/5, 1/25, 1/45).
    spec = algorithm.Spec(D(0), D(1), D(4), "bayes")
    belief = bayes.posterior(spec, algorithm.replay(spec, [1]).history)
    expected = [F(17, 45), F(9, 25), F(1, 5), F(1, 25), F(1, 45)]
    assert belief == pytest.approx([float(f) for f in expected], abs=1e-12)


def test_no_preference_is_evidence_that_the_ideal_lies_between() -> None:
    # (0, 2) -> 0 on range 0..2: L(0 | t) = 1/(2|Δ| + 1), Δ = |t - 2| - |t - 0| = 2, 0, -2:
    # 1/5, 1, 1/5, so the belief is (1/7, 5/7, 1/7): the value between them, 1, most likely.
    belief = bayes.posterior(SMALL, algorithm.replay(SMALL, [0]).history)
    assert belief == pytest.approx([1 / 7, 5 / 7, 1 / 7], abs=1e-12)
    # Range 0..4, (0, 4) -> 0: Δ = 4 - 2t: 1/9, 1/5, 1, 1/5, 1/9 (sum 73/45).
    spec = algorithm.Spec(D(0), D(1), D(4), "bayes")
    belief = bayes.posterior(spec, algorithm.replay(spec, [0]).history)
    expected = [F(5, 73), F(9, 73), F(45, 73), F(9, 73), F(5, 73)]
    assert belief == pytest.approx([float(f) for f in expected], abs=1e-12)
    # it is the same update as a 1 or a 2: 1/(2|Δ| + 1) = 1 - |P(1) - P(2)|
    one = bayes.posterior(spec, algorithm.replay(spec, [1]).history)
    assert one != belief


@pytest.mark.parametrize(
    ("choices", "expected", "result"),
    [
        # a 0 on neighbours (0, 1) says nothing about the grid: the belief stays (1/7, 5/7,
        # 1/7) and of the last pair 1 is nearer (expected distance 2/7 against 1)
        ([0, 0], [("0", "2", 0), ("0", "1", 0)], "1"),
        ([0, 1], [("0", "2", 0), ("0", "1", 1)], "0"),
        ([1, 0], [("0", "2", 1), ("0", "1", 0)], "0"),  # (3/5, 1/3, 1/15): 0 is nearer
        ([2, 0], [("0", "2", 2), ("1", "2", 0)], "2"),
    ],
)
def test_no_preference_last_stops_on_the_nearer_of_the_pair(choices, expected, result) -> None:
    state = algorithm.replay(SMALL, choices)
    assert trace(SMALL, choices) == expected
    assert state.done and state.stop_reason == "converged"
    assert state.result == D(result)
    assert algorithm.replay(SMALL, state.choices) == state


def test_budget_is_the_information_bound(protocol: Protocol) -> None:
    # v_max: 0.1..0.8 and 0.45 (9 values) -> 4; y: 7 grid values and 0 -> 3; force: 6 and 18 -> 3.
    budgets = {name: bayes.budget(protocol.spec(name, "bayes")) for name in protocol.order}
    assert budgets == {"v_max": 4, "x": 4, "y": 3, "z": 4, "f_min": 3}
    assert sum(budgets.values()) == 18


def test_first_pair_is_min_against_max_and_values_include_the_midpoint(
    protocol: Protocol,
) -> None:
    spec = protocol.spec("v_max", "bayes")
    assert algorithm.start(spec).pair == (D("0.1"), D("0.8"))
    assert D("0.45") in bayes.values(spec)


def test_a_consistent_participant_gets_their_value(protocol: Protocol) -> None:
    """An ideal at any value the reading shows ends there (y's 0.175 vs 0.2: a third of a step)."""
    for name in protocol.order:
        spec = protocol.spec(name, "bayes")
        for ideal in bayes.values(spec):
            result = algorithm.walk_ideal(spec, ideal).result
            assert abs(result - ideal) <= spec.step / 2, (name, ideal, result)
            if name != "y":
                assert result == ideal


def test_paper_x_trace(protocol: Protocol) -> None:
    state = algorithm.walk_ideal(protocol.spec("x", "bayes"), D("0.95"))
    assert trace(state.spec, list(state.choices)) == [
        ("0.8", "1.0", 2),
        ("0.900", "1.000", 1),
        ("0.825", "1.000", 2),
        ("0.925", "0.950", 2),
    ]
    assert state.result == D("0.950")


def test_too_many_values_are_refused() -> None:
    with pytest.raises(ValueError, match="bayes reading takes at most"):
        algorithm.Spec(D(0), D(1), D(100), "bayes")
    algorithm.Spec(D(0), D(1), D(100), "inclusive")  # other readings are not limited


@settings(max_examples=60, deadline=None)
@given(
    steps=st.integers(min_value=2, max_value=14),
    extra=st.sampled_from(["0", "0.5"]),
    choices=st.lists(st.sampled_from([0, 1, 2]), min_size=5, max_size=5),
)
def test_any_answers_end_after_the_budget_in_range(steps, extra, choices) -> None:
    spec = algorithm.Spec(D(0), D("0.1"), D(steps) * D("0.1") + D(extra) * D("0.1"), "bayes")
    state = algorithm.start(spec)
    used = []
    for choice in choices:
        if state.done:
            break
        o1, o2 = state.pair
        assert spec.minimum <= o1 < o2 <= spec.maximum
        state = state.choose(choice)
        used.append(choice)
    assert state.done
    assert state.comparisons == bayes.budget(spec)
    last = state.history[-1]
    if last.choice == 0:  # no preference last: the nearer of the pair under the belief
        assert state.result in (last.option_1, last.option_2)
    else:
        assert state.result == last.chosen
    assert sum(bayes.posterior(spec, state.history)) == pytest.approx(1.0)
    assert algorithm.replay(spec, used) == state
