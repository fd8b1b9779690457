"""The readings by name: the one list of them, and the module that implements each.

A reading's module is imported the first time it is asked for, hence the imports inside the
loaders: a protocol's loading asks for its own reading only, and `opto protocol …` starts in the
few milliseconds that leaves (README, "Start-up"; making a module's dataclasses is most of an
import's cost). Each loader's return type is the interface its module must have, so mypy checks
every module against it. Adding a reading is a module with `start` (and, for one parameter,
`check`) and one line here.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from opto_cli.algorithm.spec import ParameterReading
    from opto_cli.algorithm.stochastic import GroupReading


def _algorithm_1() -> ParameterReading:
    from opto_cli.algorithm import algorithm_1

    return algorithm_1


def _study_code() -> ParameterReading:
    from opto_cli.algorithm import study_code

    return study_code


def _bayes() -> ParameterReading:
    from opto_cli.algorithm import bayes

    return bayes


def _stochastic() -> GroupReading:
    from opto_cli.algorithm import stochastic

    return stochastic


PARAMETER: Mapping[str, Callable[[], ParameterReading]] = {
    "printed": _algorithm_1,
    "inclusive": _algorithm_1,
    "study-code": _study_code,
    "study-code-float": _study_code,
    "bayes": _bayes,
}
"""The protocol's readings (`oa.reading`), each tuning one parameter at a time."""

GROUP: Mapping[str, Callable[[], GroupReading]] = {"stochastic": _stochastic}
"""The readings that tune a group of parameters at once (the algorithm study runs them)."""

READINGS: tuple[str, ...] = tuple(PARAMETER)
GROUP_READINGS: tuple[str, ...] = tuple(GROUP)


@functools.cache
def parameter_reading(name: str) -> ParameterReading:
    """The module of the one-parameter reading `name`; KeyError for any other name."""
    return PARAMETER[name]()


@functools.cache
def group_reading(name: str) -> GroupReading:
    """The module of the group reading `name`; KeyError for any other name."""
    return GROUP[name]()
