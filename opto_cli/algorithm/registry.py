"""Which module holds each reading: the one list of the readings' names.

A reading's module is imported the first time a spec names it, so loading a protocol builds only
the reading it uses (`opto protocol …` stays quick). Adding a reading is a module that has
`start` and `check` (`opto_cli.algorithm.spec.ParameterReading`) and one line here.
"""

from __future__ import annotations

from collections.abc import Mapping

MODULES: Mapping[str, str] = {
    "printed": "opto_cli.algorithm.algorithm_1",
    "inclusive": "opto_cli.algorithm.algorithm_1",
    "study-code": "opto_cli.algorithm.study_code",
    "study-code-float": "opto_cli.algorithm.study_code",
    "bayes": "opto_cli.algorithm.bayes",
}
"""The protocol's readings (`oa.reading`), each tuning one parameter at a time."""

GROUP_MODULES: Mapping[str, str] = {
    "stochastic": "opto_cli.algorithm.stochastic",
}
"""The readings that tune a group of parameters at once (the algorithm study runs them)."""

READINGS: tuple[str, ...] = tuple(MODULES)
GROUP_READINGS: tuple[str, ...] = tuple(GROUP_MODULES)
