"""`study-code-float` against an independent transcription of the study's final code
(`tune_parameters.py`, as issue 22 quotes it), on every answer path of the paper's five
parameters: the same pairs (the protocol's decimals where the code held doubles), the same
number of comparisons and the same result."""

from __future__ import annotations

import itertools
from collections import Counter
from decimal import Decimal as D

import pytest

from opto_cli import algorithm
from opto_cli.algorithm import study_code
from tests.algorithm.test_spec import TABLE_I, all_walks, spec


class StudyCode:
    """The study's tuner for one parameter, written as its code runs: Python floats throughout.

    `mid = (low + high)/2`; after the midpoint's i-th win it plays the far boundary moved in by
    `i*step_size` (`high = self.high - i*step_size`); otherwise the loser steps toward the winner
    (`option_2 = option_2 - dirc*step_size`, or the winner becomes option 1 and the old option 1
    steps on); it stops when `abs(option_1 - option_2) < self.break_th` (the step) or once the
    midpoint has won four times as option 1 in a row of its own wins.
    """

    def __init__(self, low: str, step: str, high: str) -> None:
        self.low, self.step_size, self.high = float(low), float(step), float(high)
        self.break_th = self.step_size
        self.mid = (self.low + self.high) / 2
        self.option_1, self.option_2 = self.low, self.high
        self.first = True
        self.came_from_low = True
        self.i = 0
        self.mid_run = 0
        self.pairs: list[tuple[float, float]] = []
        self.finished = False

    def answer(self, choice: int) -> None:
        self.pairs.append((self.option_1, self.option_2))
        if self.first:
            self.first = False
            self.came_from_low = choice == 1
            self.option_1 = self.option_1 if choice == 1 else self.option_2
            self.option_2 = self.mid
        else:
            winner = self.option_1 if choice == 1 else self.option_2
            dirc = 1 if self.option_1 < self.option_2 else -1
            if winner == self.mid:
                self.i += 1
                self.mid_run = self.mid_run + 1 if choice == 1 else 0
                self.option_1 = self.mid
                if self.came_from_low:
                    self.option_2 = self.high - self.i * self.step_size
                else:
                    self.option_2 = self.low + self.i * self.step_size
                self.came_from_low = not self.came_from_low
            elif choice == 1:
                self.option_2 = self.option_2 - dirc * self.step_size
            else:
                self.option_1, self.option_2 = (
                    self.option_2,
                    self.option_1 + dirc * self.step_size,
                )
        if self.mid_run >= 4 or abs(self.option_1 - self.option_2) < self.break_th:
            self.finished = True


def code_walks(name: str) -> list[tuple[tuple[int, ...], StudyCode]]:
    """Every answer path of the transcription to its end."""
    done: list[tuple[tuple[int, ...], StudyCode]] = []
    frontier: list[tuple[int, ...]] = [()]
    while frontier:
        path = frontier.pop()
        tuner = StudyCode(*TABLE_I[name])
        for c in path:
            tuner.answer(c)
        if tuner.finished:
            done.append((path, tuner))
        else:
            frontier += [(*path, 1), (*path, 2)]
    return done


def same(decimal: D, double: float) -> bool:
    """A recorded decimal is the value the code held, up to the double's rounding."""
    return abs(float(decimal) - double) < 1e-9


@pytest.mark.parametrize("name", list(TABLE_I))
def test_every_answer_path_matches_the_study_code(name: str) -> None:
    paths = code_walks(name)
    s = spec(name, "study-code-float")
    mine = {state.choices: state for state in all_walks(s)}
    assert set(mine) == {path for path, _ in paths}  # the same paths end, at the same answer
    for path, tuner in paths:
        state = mine[path]
        assert state.comparisons == len(tuner.pairs)
        for c, (d1, d2) in zip(state.history, tuner.pairs, strict=True):
            assert same(c.option_1, d1) and same(c.option_2, d2), (path, c, d1, d2)
            # shown and recorded as the protocol's decimals, on its grid or the midpoint
            assert c.option_1 == c.option_1.quantize(D("0.0001"))
        assert same(state.result, tuner.option_1)


def test_x_answered_1_four_times_stops_on_the_float_gap() -> None:
    floats = algorithm.replay(spec("x", "study-code-float"), [1, 1, 1, 1])
    exact = algorithm.replay(spec("x", "study-code"), [1, 1, 1, 1])
    assert floats.done and floats.result == D("0.8") and floats.comparisons == 4
    assert [str(c.option_2) for c in floats.history] == ["1.0", "0.9", "0.875", "0.850"]
    assert not exact.done and exact.pair == (D("0.8"), D("0.825"))


def test_counts_per_parameter_differ_from_exact_only_on_x_and_z() -> None:
    counts = {}
    for name in TABLE_I:
        for reading in study_code.READINGS:
            counts[name, reading] = Counter(st.comparisons for st in all_walks(spec(name, reading)))
    for name in ("v_max", "y", "f_min"):
        assert counts[name, "study-code-float"] == counts[name, "study-code"]
        assert len(counts[name, "study-code-float"]) == 1
    for name in ("x", "z"):
        assert set(counts[name, "study-code"]) == {5}
        assert set(counts[name, "study-code-float"]) == {4, 5}


def test_the_float_reading_replays_and_undoes() -> None:
    s = spec("z", "study-code-float")
    for choices in itertools.product((1, 2), repeat=3):
        state = algorithm.replay(s, choices)
        assert algorithm.undo(state) == algorithm.replay(s, choices[:-1])
