"""`fluency.block_fluency`, all blocks at once, against `fluency.metrics` block by block."""

from __future__ import annotations

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opto_cli.analysis.fluency import block_fluency, metrics


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 2),
            st.integers(1, 3),
            st.sampled_from(["robot", "person"]),
            st.sampled_from(["reach", "wait"]),
            st.sampled_from([-1.0, 0.0, 0.1, 0.25, 0.5, 1.0 / 3, 1.0, 1.5, 2.0, 7.0]),
            st.sampled_from([0.0, 0.2, 0.5, 0.7, 1.0, 2.0 / 3, 1.5, 2.0, 3.0, 9.0]),
        ),
        max_size=40,
    ),
    st.lists(st.sampled_from([0.0, 0.3, 1.0, 1.7, 2.0, 2.5]), min_size=9, max_size=9),
)
def test_block_fluency_is_metrics_of_each_block_exactly(
    rows: list[tuple[int, int, str, str, float, float]], durations: list[float]
) -> None:
    """The vectorised blocks give, bit for bit, what `metrics` gives for each block's timeline."""
    handovers = pd.DataFrame(
        [(b, n, durations[3 * b + n - 1]) for b in range(3) for n in (3, 1, 2)],
        columns=["block", "handover", "duration"],
    )
    activities = pd.DataFrame(
        rows, columns=["block", "handover", "agent", "activity", "start", "end"]
    )
    out = block_fluency(handovers, activities, ["block"]).set_index("block")
    expected = {}
    # each block's clock, as pandas sums: one group per block (its sums the group's alone)
    clocks = pd.Series(durations).groupby([b for b in range(3) for _ in range(3)]).cumsum()
    for b in range(3):
        lengths = [durations[3 * b + n - 1] for n in (1, 2, 3)]
        ends = clocks.tolist()[3 * b : 3 * b + 3]
        shift = [end - length for end, length in zip(ends, lengths, strict=True)]
        active = [r for r in rows if r[0] == b and r[3] != "wait"]

        def timeline(agent: str, active=active, lengths=lengths, shift=shift):
            return [
                (max(s, 0.0) + shift[n - 1], min(e, lengths[n - 1]) + shift[n - 1])
                for _, n, a, _, s, e in active
                if a == agent
            ]

        if ends[-1] > 0:
            task_time = out.loc[b, "task_time"]  # pandas' sum of the durations
            assert task_time == pytest.approx(ends[-1])
            expected[b] = metrics(timeline("robot"), timeline("person"), task_time)
    assert sorted(out.index) == sorted(expected)
    for b, f in expected.items():
        got = out.loc[b]
        assert (got["task_time"], got["r_idle"], got["h_idle"], got["c_act"], got["f_del"]) == (
            f.task_time,
            f.r_idle,
            f.h_idle,
            f.c_act,
            f.f_del,
        )
