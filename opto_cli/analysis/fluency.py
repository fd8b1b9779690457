"""Hoffman's objective fluency metrics (IEEE THMS 49(3), 2019) from activity timelines.

Each agent's timeline is a list of activity intervals on one clock. An agent is *active* inside
any interval whose activity is not ``wait`` and *idle* otherwise (``wait`` intervals and time no
interval covers). With T the task time and R, P the robot's and the person's active time (each
agent's intervals merged, so overlapping or touching intervals count once):

- R-IDLE = (T - |R|) / T, the share of task time the robot is idle;
- H-IDLE = (T - |P|) / T, the same for the person;
- C-ACT = |R ∩ P| / T, the share of task time both are active;
- F-DEL = D / T, where D sums the *hand-off gaps*: the stretches in which both agents are idle
  that begin when one agent ends an activity and end when the *other* agent starts its next.
  An agent pausing between two of its own activities while the other stays idle is not a
  functional delay, nor is the idle time before the first activity or after the last. When the
  other agent starts before the first one ends (overlap), there is no gap: it counts as zero.

A block of handovers (a practice block) is one timeline: its handovers are concatenated in
order, each shifted by the durations of those before it, so T is the sum of their durations.
Intervals are clipped to their handover's [0, duration]. Functions here are pure.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

Interval = tuple[float, float]
IDLE_ACTIVITY = "wait"
METRICS = ("r_idle", "h_idle", "c_act", "f_del")
"""Column names of the four metrics, in the paper's order."""
LABELS = {"r_idle": "R-IDLE", "h_idle": "H-IDLE", "c_act": "C-ACT", "f_del": "F-DEL"}


@dataclass(frozen=True)
class Fluency:
    """The four metrics of one timeline, each a share of `task_time` (seconds)."""

    task_time: float
    r_idle: float
    h_idle: float
    c_act: float
    f_del: float


def union(intervals: Iterable[Interval]) -> list[Interval]:
    """Merge intervals into sorted, disjoint ones; touching intervals join, empty ones vanish."""
    merged: list[Interval] = []
    for start, end in sorted(i for i in intervals if i[1] > i[0]):
        if merged and start <= merged[-1][1]:
            if end > merged[-1][1]:
                merged[-1] = (merged[-1][0], end)
        else:
            merged.append((start, end))
    return merged


def length(intervals: Iterable[Interval]) -> float:
    """Total length of intervals that are already disjoint (as `union` returns them)."""
    return float(sum(end - start for start, end in intervals))


def intersection(a: Sequence[Interval], b: Sequence[Interval]) -> list[Interval]:
    """Where two sets of disjoint sorted intervals overlap (a positive length only)."""
    out: list[Interval] = []
    i = j = 0
    while i < len(a) and j < len(b):
        start = max(a[i][0], b[j][0])
        end = min(a[i][1], b[j][1])
        if end > start:
            out.append((start, end))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


def handoff_gaps(robot: Sequence[Interval], person: Sequence[Interval]) -> list[Interval]:
    """The both-idle gaps that run from one agent's activity end to the other's next start.

    `robot` and `person` are each agent's merged active intervals (see `union`).
    """
    ends: dict[float, set[str]] = {}
    starts: dict[float, set[str]] = {}
    for agent, intervals in (("robot", robot), ("person", person)):
        for start, end in intervals:
            starts.setdefault(start, set()).add(agent)
            ends.setdefault(end, set()).add(agent)
    both = union([*robot, *person])
    gaps: list[Interval] = []
    for (_, gap_start), (gap_end, _) in itertools.pairwise(both):
        enders = ends.get(gap_start, set())
        starters = starts.get(gap_end, set())
        if any(a != b for a in enders for b in starters):
            gaps.append((gap_start, gap_end))
    return gaps


def metrics(robot: Iterable[Interval], person: Iterable[Interval], task_time: float) -> Fluency:
    """The four metrics of one timeline from each agent's *active* intervals (waits left out).

    Intervals outside [0, task_time] are clipped to it; `task_time` must be positive.
    """
    if not task_time > 0:
        raise ValueError(f"task time must be positive, got {task_time}")
    r = union(_clip(robot, task_time))
    p = union(_clip(person, task_time))
    return Fluency(
        task_time=task_time,
        r_idle=(task_time - length(r)) / task_time,
        h_idle=(task_time - length(p)) / task_time,
        c_act=length(intersection(r, p)) / task_time,
        f_del=length(handoff_gaps(r, p)) / task_time,
    )


def _clip(intervals: Iterable[Interval], task_time: float) -> list[Interval]:
    return [(max(s, 0.0), min(e, task_time)) for s, e in intervals]


def block_fluency(
    handovers: pd.DataFrame, activities: pd.DataFrame, by: Sequence[str]
) -> pd.DataFrame:
    """The metrics of each block of handovers, a block being one value of the `by` columns.

    `handovers` has the `by` columns, `handover` (its order in the block) and `duration`;
    `activities` has the `by` columns, `handover`, `agent` (robot|person), `activity`, `start`
    and `end` (seconds from that handover's start). Returns one row per block: the `by`
    columns, `handovers`, `task_time` and the four metrics. Blocks with no task time are left out.
    """
    keys = [*by, "handover"]
    h = handovers.loc[:, [*keys, "duration"]].sort_values(keys, kind="stable")
    h = h.reset_index(drop=True)
    clipped_duration = h["duration"].clip(lower=0.0)
    block_id = h.groupby(list(by), sort=False).ngroup()
    offset = clipped_duration.groupby(block_id).cumsum() - clipped_duration
    lookup = h.loc[:, keys].assign(_block=block_id, _offset=offset, _duration=clipped_duration)

    act = activities.loc[activities["activity"] != IDLE_ACTIVITY, [*keys, "agent", "start", "end"]]
    act = act.merge(lookup, on=keys, how="inner")
    start = act["start"].clip(lower=0.0)
    end = np.minimum(act["end"].to_numpy(dtype=float), act["_duration"].to_numpy(dtype=float))
    act = act.assign(
        _s=start.to_numpy(dtype=float) + act["_offset"].to_numpy(dtype=float),
        _e=end + act["_offset"].to_numpy(dtype=float),
    ).sort_values(["_block", "_s"], kind="stable")

    blocks = np.asarray(act["_block"].to_numpy(dtype=np.int64))
    is_robot = np.asarray(act["agent"].to_numpy() == "robot")
    s_all = np.asarray(act["_s"].to_numpy(dtype=float))
    e_all = np.asarray(act["_e"].to_numpy(dtype=float))
    first = h.groupby(block_id, sort=True).first()
    totals = clipped_duration.groupby(block_id).agg(["sum", "size"])
    bounds = np.searchsorted(blocks, np.arange(len(totals) + 1)).tolist()
    # plain lists, read once: a pandas lookup per block and column cost seconds on a study
    firsts = {col: first[col].tolist() for col in by}
    sums, sizes = totals["sum"].tolist(), totals["size"].tolist()
    robots, starts, ends = is_robot.tolist(), s_all.tolist(), e_all.tolist()
    rows: list[dict[str, object]] = []
    for block in range(len(totals)):
        task_time = float(sums[block])
        if task_time <= 0:
            continue
        lo, hi = bounds[block], bounds[block + 1]
        pairs = list(zip(starts[lo:hi], ends[lo:hi], strict=True))
        robot_mask = robots[lo:hi]
        robot = [iv for iv, r in zip(pairs, robot_mask, strict=True) if r]
        person = [iv for iv, r in zip(pairs, robot_mask, strict=True) if not r]
        f = metrics(robot, person, task_time)
        row: dict[str, object] = {col: firsts[col][block] for col in by}
        row.update(
            handovers=int(sizes[block]),
            task_time=task_time,
            r_idle=f.r_idle,
            h_idle=f.h_idle,
            c_act=f.c_act,
            f_del=f.f_del,
        )
        rows.append(row)
    columns = [*by, "handovers", "task_time", *METRICS]
    return pd.DataFrame(rows, columns=columns)
