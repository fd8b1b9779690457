"""The OA against hand-worked traces (worked on paper from Algorithm 1 and DESIGN.md), and its
invariants over every choice sequence (exhaustively on the paper's parameters, by hypothesis on
random specs)."""

from __future__ import annotations

from decimal import Decimal as D

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opto_cli import algorithm

TABLE_I = {
    "v_max": ("0.1", "0.1", "0.8"),
    "x": ("0.8", "0.025", "1.0"),
    "y": ("-0.2", "0.075", "0.2"),
    "z": ("0.15", "0.025", "0.35"),
    "f_min": ("13", "2", "23"),
}


def spec(name: str, reading: str) -> algorithm.Spec:
    lo, step, hi = TABLE_I[name]
    return algorithm.Spec(D(lo), D(step), D(hi), reading)


def pairs(state: algorithm.State) -> list[tuple[str, str, int]]:
    return [(str(c.option_1), str(c.option_2), c.choice) for c in state.history]


# (parameter, reading, ideal, expected pairs as (option 1, option 2, choice), result, reason)
HAND_TRACES = [
    # printed: the last neighbour is never shown, so an ideal of 0.2 m/s ends on 0.1
    ("v_max", "printed", "0.2", [("0.1", "0.8", 1), ("0.1", "0.45", 1)], "0.1", "converged"),
    (
        "v_max",
        "inclusive",
        "0.2",
        [("0.1", "0.8", 1), ("0.1", "0.45", 1), ("0.1", "0.2", 2)],
        "0.2",
        "converged",
    ),
    # four wins in a row for 0.8 (the L-vs-H comparison counts)
    (
        "v_max",
        "inclusive",
        "0.8",
        [("0.1", "0.8", 2), ("0.8", "0.45", 1), ("0.8", "0.7", 1), ("0.8", "0.6", 1)],
        "0.8",
        "same_choice",
    ),
    # the off-grid midpoint 0.45 can win and be the tuned value
    (
        "v_max",
        "inclusive",
        "0.45",
        [
            ("0.1", "0.8", 1),
            ("0.1", "0.45", 2),
            ("0.45", "0.2", 1),
            ("0.45", "0.7", 1),
            ("0.45", "0.2", 1),
        ],
        "0.45",
        "same_choice",
    ),
    # a tie goes to the option shown first; the pair (0.9, 0.825) comes back
    (
        "x",
        "inclusive",
        "0.9",
        [
            ("0.8", "1.0", 1),
            ("0.8", "0.9", 2),
            ("0.9", "0.825", 1),
            ("0.9", "0.975", 1),
            ("0.9", "0.825", 1),
        ],
        "0.9",
        "same_choice",
    ),
    ("z", "printed", "0.35", [("0.15", "0.35", 2), ("0.35", "0.25", 1)], "0.35", "converged"),
    (
        "f_min",
        "inclusive",
        "13",
        [("13", "23", 1), ("13", "18", 1), ("13", "15", 1), ("13", "17", 1)],
        "13",
        "same_choice",
    ),
    # study-code: the midpoint plays the boundaries, closing in by k steps after its k-th win
    (
        "y",
        "study-code",
        "0",
        [("-0.2", "0.2", 1), ("-0.2", "0", 2), ("0", "0.125", 1)],
        "0",
        "converged",
    ),
    (
        "f_min",
        "study-code",
        "18",
        [("13", "23", 1), ("13", "18", 2), ("18", "21", 1)],
        "18",
        "converged",
    ),
    # printed: the step from L lands on 0.825 and stops; an ideal of 0.85 ends on 0.8
    ("x", "printed", "0.85", [("0.8", "1.0", 1), ("0.8", "0.9", 1)], "0.8", "converged"),
    ("y", "printed", "0.2", [("-0.2", "0.2", 2), ("0.2", "0", 1)], "0.2", "converged"),
    # printed: 20 N is set up as the next challenger but never shown; ends on 21
    (
        "f_min",
        "printed",
        "20",
        [("13", "23", 2), ("23", "18", 2), ("18", "21", 2)],
        "21",
        "converged",
    ),
    (
        "y",
        "inclusive",
        "-0.1",
        [("-0.2", "0.2", 1), ("-0.2", "0", 1), ("-0.2", "-0.125", 2)],
        "-0.125",
        "converged",
    ),
    (
        "z",
        "inclusive",
        "0.3",
        [("0.15", "0.35", 2), ("0.35", "0.25", 1), ("0.35", "0.325", 2)],
        "0.325",
        "converged",
    ),
    (
        "x",
        "study-code",
        "0.95",
        [
            ("0.8", "1.0", 2),
            ("1.0", "0.9", 1),
            ("1.0", "0.925", 2),
            ("0.925", "0.975", 1),
            ("0.925", "0.95", 2),
        ],
        "0.95",
        "converged",
    ),
    # study-code has no run-of-wins rule but the midpoint's: the challenger walks in one step
    (
        "z",
        "study-code",
        "0.15",
        [
            ("0.15", "0.35", 1),
            ("0.15", "0.25", 1),
            ("0.15", "0.225", 1),
            ("0.15", "0.2", 1),
            ("0.15", "0.175", 1),
        ],
        "0.15",
        "converged",
    ),
    # study-code never shows 0.2 here: an ideal of 0.2 m/s ends on 0.25
    (
        "v_max",
        "study-code",
        "0.2",
        [("0.1", "0.8", 1), ("0.1", "0.45", 1), ("0.1", "0.35", 1), ("0.1", "0.25", 2)],
        "0.25",
        "converged",
    ),
]


@pytest.mark.parametrize(("name", "reading", "ideal", "expected", "result", "reason"), HAND_TRACES)
def test_hand_worked_traces(name, reading, ideal, expected, result, reason) -> None:
    state = algorithm.walk_ideal(spec(name, reading), D(ideal))
    assert [(D(a), D(b), c) for a, b, c in pairs(state)] == [
        (D(a), D(b), c) for a, b, c in expected
    ]
    assert state.result == D(result)
    assert state.stop_reason == reason
    assert state.comparisons == len(expected)


def test_first_pair_is_min_against_max() -> None:
    for name in TABLE_I:
        for reading in algorithm.READINGS:
            s = spec(name, reading)
            assert algorithm.start(s).pair == (s.minimum, s.maximum)


def test_same_choice_limit_comes_from_the_spec() -> None:
    s = algorithm.Spec(D("13"), D("2"), D("23"), "inclusive", same_choice_limit=3)
    assert algorithm.walk_ideal(s, D("13")).comparisons == 3


def test_choices_other_than_0_1_and_2_are_refused() -> None:
    for bad in (3, -1, True):
        with pytest.raises(ValueError, match="1, 2 or 0"):
            algorithm.start(spec("x", "inclusive")).choose(bad)


# -- no preference (0) ------------------------------------------------------------------------


@pytest.mark.parametrize("reading", ["printed", "inclusive", "study-code", "study-code-float"])
def test_no_preference_on_the_first_pair_keeps_the_minimum(reading) -> None:
    s = spec("v_max", reading)
    state = algorithm.start(s).choose(0)
    assert state.pair == algorithm.start(s).choose(1).pair == (D("0.1"), D("0.45"))
    assert state.history[0].choice == 0
    assert state.history[0].chosen is None  # neither was chosen


def test_no_preference_moves_the_bounds_as_a_1_but_ends_the_same_choice_run() -> None:
    s = spec("v_max", "inclusive")
    four = algorithm.replay(s, [1, 1, 1, 1])  # 0.1 wins four in a row: the same-choice stop
    assert four.stop_reason == "same_choice" and four.result == D("0.1")
    kept = algorithm.replay(s, [1, 1, 1, 0])  # the 4th kept, not chosen: the walk goes on
    assert pairs(kept)[-1] == ("0.1", "0.3", 0)
    assert not kept.done and kept.pair == (D("0.1"), D("0.4"))  # L stayed, the bound moved
    assert kept.low == four.low and kept.high == four.high
    assert kept.streak == 0
    again = algorithm.replay(s, [1, 1, 1, 0, 1, 1, 1])  # the run starts again at 1
    assert not again.done and again.streak == 3
    assert again.choose(1).stop_reason == "same_choice"


def test_a_walk_of_no_preference_converges_on_the_minimum() -> None:
    """Every answer 0: the incumbent (the minimum) stays and H closes in to it, step by step."""
    for reading in ("printed", "inclusive", "study-code", "study-code-float"):
        s = spec("v_max", reading)
        state = algorithm.start(s)
        while not state.done:
            state = state.choose(0)
        assert state.stop_reason == "converged", reading
        assert state.result == D("0.1"), reading
        assert algorithm.replay(s, state.choices) == state


def test_study_code_no_preference_keeps_the_midpoint_and_ends_its_run() -> None:
    s = spec("v_max", "study-code")
    won = algorithm.replay(s, [1, 2, 1])  # the midpoint won as option 2, then as option 1
    assert won.midpoint_run == 1 and won.midpoint_wins == 2
    kept = algorithm.replay(s, [1, 2, 0])  # kept as option 1: a midpoint win for the boundaries
    assert pairs(kept)[-1] == ("0.45", "0.7", 0)
    assert kept.pair == won.pair == (D("0.45"), D("0.3"))  # the low boundary closed in by 2
    assert kept.midpoint_wins == 2 and kept.midpoint_run == 0


def test_no_preference_replays_and_undoes_like_any_choice() -> None:
    s = spec("x", "study-code-float")
    state = algorithm.replay(s, [2, 0, 1])
    assert state.choices == (2, 0, 1)
    assert algorithm.undo(state) == algorithm.replay(s, [2, 0])
    assert algorithm.fewest_to_finish(algorithm.replay(s, [0])) == algorithm.fewest_to_finish(
        algorithm.replay(s, [1])
    )


def test_a_done_tuner_takes_no_more_choices() -> None:
    state = algorithm.walk_ideal(spec("z", "printed"), D("0.35"))
    with pytest.raises(ValueError):
        state.choose(1)
    with pytest.raises(ValueError):
        algorithm.replay(state.spec, [*state.choices, 1])


def test_undo_returns_the_previous_pair() -> None:
    s = spec("v_max", "inclusive")
    state = algorithm.replay(s, [1, 2, 1])
    back = algorithm.undo(state)
    assert back == algorithm.replay(s, [1, 2])
    assert back.pair == (D("0.45"), D("0.2"))
    assert algorithm.undo(algorithm.start(s)) == algorithm.start(s)


def test_fewest_to_finish() -> None:
    s = spec("v_max", "inclusive")
    assert algorithm.fewest_to_finish(algorithm.walk_ideal(s, D("0.2"))) == 0
    # 1, 1 gives (0.1, 0.2): one step apart, shown
    assert algorithm.fewest_to_finish(algorithm.start(s)) == 3
    assert algorithm.fewest_to_finish(algorithm.start(spec("z", "printed"))) == 2


def all_walks(s: algorithm.Spec, answers: tuple[int, ...] = (1, 2)) -> list[algorithm.State]:
    done, stack = [], [algorithm.start(s)]
    while stack:
        state = stack.pop()
        if state.done:
            done.append(state)
            continue
        assert state.comparisons <= s.max_comparisons
        stack += [state.choose(a) for a in answers]
    return done


@pytest.mark.parametrize("answers", [(1, 2), (0, 2)], ids=["1-2", "0-2"])
@pytest.mark.parametrize("reading", algorithm.READINGS)
@pytest.mark.parametrize("name", list(TABLE_I))
def test_every_choice_sequence_ends_in_range_on_a_shown_value(name, reading, answers) -> None:
    """Every sequence of 1 and 2, and of 0 and 2 (no preference in place of every 1: the
    same-choice stop never comes, so these are the longest walks); mixed ones by hypothesis."""
    s = spec(name, reading)
    walks = all_walks(s, answers)
    assert walks
    for state in walks:
        assert state.comparisons <= s.max_comparisons
        shown = [v for c in state.history for v in (c.option_1, c.option_2)]
        assert all(s.minimum <= v <= s.maximum for v in shown)
        assert state.result in shown
        assert state.stop_reason in ("converged", "same_choice")
        assert algorithm.replay(s, state.choices) == state


@st.composite
def specs(draw: st.DrawFn) -> algorithm.Spec:
    step = D(draw(st.sampled_from(["0.025", "0.075", "0.1", "1", "2", "5"])))
    steps = draw(st.integers(min_value=2, max_value=12))
    extra = D(draw(st.sampled_from(["0", "0.3", "0.5"]))) * step
    lo = D(draw(st.integers(min_value=-20, max_value=20))) * step
    reading = draw(st.sampled_from(algorithm.READINGS))
    limit = draw(st.integers(min_value=2, max_value=6))
    return algorithm.Spec(lo, step, lo + steps * step + extra, reading, limit)


CHOICES = st.sampled_from([0, 1, 2])


@settings(max_examples=300, deadline=None)
@given(specs(), st.data())
def test_random_walks_terminate_in_range_and_replay(s: algorithm.Spec, data: st.DataObject) -> None:
    """Up to 200 random choices, each drawn when the walk asks for it (a walk ends long before
    200: drawing all 200 first was most of the test's time)."""
    state = algorithm.start(s)
    used = []
    for _ in range(200):
        if state.done:
            break
        choice = data.draw(CHOICES)
        o1, o2 = state.pair
        assert s.minimum <= o1 <= s.maximum
        assert s.minimum <= o2 <= s.maximum
        state = state.choose(choice)
        used.append(choice)
    assert state.done, "200 choices always end a walk on these ranges"
    assert state.comparisons <= s.max_comparisons
    assert state.result in {v for c in state.history for v in (c.option_1, c.option_2)}
    assert algorithm.replay(s, used) == state


def test_spec_rejects_nonsense() -> None:
    with pytest.raises(ValueError):
        algorithm.Spec(D(1), D("0.1"), D(1))
    with pytest.raises(ValueError):
        algorithm.Spec(D(0), D(0), D(1))
    with pytest.raises(ValueError):
        algorithm.Spec(D(0), D("0.1"), D(1), "bogus")
