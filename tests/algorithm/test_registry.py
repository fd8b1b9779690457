"""The registry: every reading's name reaches the module that implements it, and a protocol's
loading imports its own reading's module only (the start-up path, README "Start-up")."""

from __future__ import annotations

import json
import subprocess
import sys
from decimal import Decimal as D
from pathlib import Path

import pytest

from opto_cli import algorithm
from opto_cli.algorithm import algorithm_1, bayes, registry, stochastic, study_code

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("name", "module"),
    [
        ("printed", algorithm_1),
        ("inclusive", algorithm_1),
        ("study-code", study_code),
        ("study-code-float", study_code),
        ("bayes", bayes),
    ],
)
def test_each_parameter_reading_is_its_module(name, module) -> None:
    assert registry.parameter_reading(name) is module
    spec = algorithm.Spec(D(0), D(1), D(4), name)
    state = algorithm.start(spec)
    assert type(state) is module.State
    assert state.pair == (D(0), D(4))


def test_the_names() -> None:
    assert algorithm.READINGS == ("printed", "inclusive", "study-code", "study-code-float", "bayes")
    assert algorithm.GROUP_READINGS == ("stochastic",)
    assert registry.group_reading("stochastic") is stochastic
    with pytest.raises(KeyError):
        registry.parameter_reading("stochastic")  # it tunes a group: no one-parameter Spec
    with pytest.raises(ValueError, match="unknown OA reading 'stochastic'"):
        algorithm.Spec(D(0), D(1), D(4), "stochastic")


LOADED = """
import json, sys
from opto_cli.protocol import load_protocol
load_protocol(sys.argv[1])
print(json.dumps(sorted(m for m in sys.modules if m.startswith("opto_cli.algorithm."))))
"""


def test_loading_a_protocol_imports_its_reading_only() -> None:
    """`protocols/handover.toml` runs `study-code-float`: neither Algorithm 1, bayes nor the
    stochastic tuner is imported (its `[oa.stochastic]` settings are)."""
    done = subprocess.run(
        [sys.executable, "-c", LOADED, str(ROOT / "protocols" / "handover.toml")],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    assert json.loads(done.stdout) == [
        "opto_cli.algorithm.registry",
        "opto_cli.algorithm.spec",
        "opto_cli.algorithm.stochastic_settings",
        "opto_cli.algorithm.study_code",
        "opto_cli.algorithm.tuner",
    ]
