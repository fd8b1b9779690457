"""The stochastic reading: several parameters moved together, the better one kept."""

from __future__ import annotations

from decimal import Decimal as D
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opto_cli.algorithm import stochastic as S  # noqa: N812
from opto_cli.algorithm.stochastic_settings import DEFAULT_MAX_REJECTIONS, Settings
from opto_cli.protocol import ProtocolError, load_protocol

ROOT = Path(__file__).resolve().parents[2]


def spec(protocol, seed="1", **kw) -> S.Spec:
    base = protocol.stochastic
    return protocol.stochastic_spec(
        seed,
        Settings(
            group=kw.get("group", base.group),
            max_comparisons=kw.get("max_comparisons", base.max_comparisons),
            max_rejections=kw.get("max_rejections", base.max_rejections),
            scale=kw.get("scale", base.scale),
        ),
    )


@settings(max_examples=200, deadline=None)
@given(
    seed=st.text(min_size=1, max_size=6),
    limit=st.integers(1, 30),
    rejections=st.integers(1, 8),
    scale=st.sampled_from([0.3, 1.0, 3.0, 20.0]),
    choices=st.lists(st.sampled_from([0, 1, 2]), min_size=40, max_size=40),
)
def test_any_answers_stay_in_range_and_stop_within_the_limit(
    protocol, seed, limit, rejections, scale, choices
) -> None:
    s = spec(protocol, seed, max_comparisons=limit, max_rejections=rejections, scale=scale)
    state = S.start(s)
    used = []
    for choice in choices:
        if state.done:
            break
        ref, new = state.pair
        assert ref != new, "every new option moves at least one parameter"
        for d in s.dimensions:
            assert d.minimum <= new[d.name] <= d.maximum
            assert (new[d.name] - ref[d.name]) % d.step == 0 or new[d.name] in (
                d.minimum,
                d.maximum,
            )
        state = state.choose(choice)
        used.append(choice)
    assert state.done
    assert state.comparisons <= limit
    run = 0
    for c in reversed(state.choices):
        if c != 1:
            break
        run += 1
    assert state.stop_reason == ("rejections" if run >= rejections else "limit")
    assert S.replay(s, used) == state
    assert state.result == dict(zip(s.names, state.reference, strict=True))


def test_rejections_in_a_row_stop_it(protocol) -> None:
    s = spec(protocol, max_comparisons=50, max_rejections=3)
    state = S.replay(s, [2, 1, 1, 2, 1, 1, 1])
    assert state.done and state.stop_reason == "rejections" and state.comparisons == 7
    # the result is the option taken last (the 4th comparison's new option)
    assert state.result == dict(zip(s.names, state.history[3].option_2, strict=True))


def test_no_preference_keeps_the_reference_and_ends_the_run_of_rejections(protocol) -> None:
    s = spec(protocol, max_comparisons=50, max_rejections=3)
    kept = S.replay(s, [2, 1, 1, 0])
    assert not kept.done and kept.rejections == 0
    assert kept.reference == S.replay(s, [2, 1, 1]).reference  # the reference stays
    assert kept.history[-1].choice == 0
    assert S.replay(s, [2, 1, 1, 0, 1, 1, 1]).stop_reason == "rejections"
    assert not S.replay(s, [2, 1, 1, 0, 1, 1]).done
    only_zeros = S.replay(spec(protocol, max_comparisons=6, max_rejections=3), [0] * 6)
    assert only_zeros.stop_reason == "limit"  # a walk of 0s runs to the limit
    with pytest.raises(ValueError, match="1, 2 or 0"):
        S.start(s).choose(3)


def test_starts_at_the_practice_values(protocol) -> None:
    ref, _ = S.start(spec(protocol)).pair
    assert ref == {n: protocol.parameters[n].practice for n in ("x", "y", "z")}


def test_moves_are_heavy_tailed(protocol) -> None:
    """Mostly a step or so, now and then a jump across much of the range."""
    s = spec(protocol, scale=1.0)
    start = tuple(d.start for d in s.dimensions)
    moves = []
    for k in range(2000):
        new = S.propose(s, start, k)
        moves += [abs(n - o) / d.step for n, o, d in zip(new, start, s.dimensions, strict=True)]
    small = sum(m <= 1 for m in moves) / len(moves)
    large = sum(m >= 3 for m in moves) / len(moves)
    assert small > 0.5
    assert 0.05 < large < 0.3


def test_a_consistent_participant_never_moves_away(protocol) -> None:
    ideal = {"x": D("0.95"), "y": D("0.1"), "z": D("0.2")}
    s = spec(protocol, "7", max_comparisons=40, max_rejections=40)
    state = S.walk_ideal(s, ideal)

    def dist(values) -> D:
        return sum(((values[i] - ideal[d.name]) / d.step) ** 2 for i, d in enumerate(s.dimensions))

    distances = [dist(c.option_1 if c.choice == 1 else c.option_2) for c in state.history]
    assert distances == sorted(distances, reverse=True)
    assert dist(state.reference) <= dist(tuple(d.start for d in s.dimensions))


def test_the_protocol_can_set_the_group(tmp_path) -> None:
    text = (ROOT / "protocols" / "handover.toml").read_text()
    path = tmp_path / "p.toml"
    path.write_text(
        text + '\n[oa.stochastic]\ngroup = ["v_max", "f_min"]\nmax_comparisons = 9\nscale = 2\n'
    )
    got = load_protocol(path).stochastic
    assert got == Settings(("v_max", "f_min"), 9, DEFAULT_MAX_REJECTIONS, 2.0)
    assert got.label == "v_max+f_min"


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ('group = ["x", "w"]', "oa.stochastic.group"),
        ('group = ["x", "x"]', "oa.stochastic.group"),
        ("max_comparisons = 0", "oa.stochastic.max_comparisons"),
        ("max_rejections = true", "oa.stochastic.max_rejections"),
        ("scale = -1", "oa.stochastic.scale"),
        ("steps = 3", "oa.stochastic.steps"),
    ],
)
def test_a_bad_stochastic_table_names_the_key(tmp_path, table, key) -> None:
    text = (ROOT / "protocols" / "handover.toml").read_text()
    path = tmp_path / "p.toml"
    path.write_text(text + f"\n[oa.stochastic]\n{table}\n")
    with pytest.raises(ProtocolError) as err:
        load_protocol(path)
    assert err.value.key == key
