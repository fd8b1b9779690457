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
    first = h.groupby(block_id, sort=True).first()
    totals = clipped_duration.groupby(block_id).agg(["sum", "size"])
    sums, sizes = totals["sum"].tolist(), totals["size"].tolist()
    block = np.asarray(act["_block"].to_numpy(dtype=np.int64))
    offset_at = act["_offset"].to_numpy(dtype=float)
    start = np.asarray(act["start"].clip(lower=0.0).to_numpy(dtype=float)) + offset_at
    end = np.minimum(act["end"].to_numpy(dtype=float), act["_duration"].to_numpy(dtype=float))
    # clipped to the block's [0, task time], as `metrics` clips
    task_at = np.asarray(totals["sum"].to_numpy(dtype=float))[block]
    start, end = np.maximum(start, 0.0), np.minimum(end + offset_at, task_at)
    is_robot = np.asarray(act["agent"].to_numpy() == "robot")
    robot = _union(block[is_robot], start[is_robot], end[is_robot])
    person = _union(block[~is_robot], start[~is_robot], end[~is_robot])
    # the union of both agents' merged intervals: the same intervals as of all of them
    both = _union(*(np.concatenate(parts) for parts in zip(robot, person, strict=True)))
    n = len(totals)
    robot_time = _lengths(robot, n)
    person_time = _lengths(person, n)
    together = _lengths(_intersection(robot, person), n)
    delays = _lengths(_handoff_gaps(robot, person, both), n)
    firsts = {col: first[col].tolist() for col in by}
    rows: list[dict[str, object]] = []
    for b in range(n):
        task_time = float(sums[b])
        if task_time <= 0:
            continue
        row: dict[str, object] = {col: firsts[col][b] for col in by}
        row.update(
            handovers=int(sizes[b]),
            task_time=task_time,
            r_idle=(task_time - robot_time[b]) / task_time,
            h_idle=(task_time - person_time[b]) / task_time,
            c_act=together[b] / task_time,
            f_del=delays[b] / task_time,
        )
        rows.append(row)
    columns = [*by, "handovers", "task_time", *METRICS]
    return pd.DataFrame(rows, columns=columns)


Blocked = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Intervals of many blocks at once: (block, start, end), sorted by block, then start."""


def _union(block: np.ndarray, start: np.ndarray, end: np.ndarray) -> Blocked:
    """`union` of each block's intervals, all blocks at once (sorted by start: the order of
    intervals that start together changes neither where a merged one starts nor its reach)."""
    keep = end > start
    block, start, end = block[keep], start[keep], end[keep]
    order = np.lexsort((start, block))
    block, start, end = block[order], start[order], end[order]
    reach = pd.Series(end).groupby(block).cummax().to_numpy(dtype=float)
    new = np.ones(len(block), dtype=bool)
    new[1:] = (block[1:] != block[:-1]) | (start[1:] > reach[:-1])
    first = np.flatnonzero(new)
    last = np.r_[first[1:] - 1, len(block) - 1] if len(block) else first
    return block[first], start[first], reach[last]


def _key(block: np.ndarray, at: np.ndarray) -> np.ndarray:
    """(block, time) as one sortable number: numpy orders complex numbers by their real part,
    then their imaginary part (exactly: both are the original floats)."""
    key: np.ndarray = block.astype(float) + 1j * at
    return key


def _intersection(a: Blocked, b: Blocked) -> Blocked:
    """`intersection` of each block's two interval sets, all blocks at once: each interval of
    `a` meets the intervals of `b` (same block) that end after it starts and start before it
    ends, in order."""
    a_block, a_start, a_end = a
    b_block, b_start, b_end = b
    lo = np.searchsorted(_key(b_block, b_end), _key(a_block, a_start), side="right")
    hi = np.searchsorted(_key(b_block, b_start), _key(a_block, a_end), side="left")
    counts = np.maximum(hi - lo, 0)
    i = np.repeat(np.arange(len(a_block)), counts)
    j = np.repeat(lo - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
    return a_block[i], np.maximum(a_start[i], b_start[j]), np.minimum(a_end[i], b_end[j])


def _handoff_gaps(robot: Blocked, person: Blocked, both: Blocked) -> Blocked:
    """`handoff_gaps` of every block: the gaps between consecutive intervals of `both` (the
    union of the two agents' merged intervals) that one agent's interval ends and the other's
    starts."""
    block, start, end = both
    same = block[1:] == block[:-1]
    gap_block, gap_start, gap_end = block[1:][same], end[:-1][same], start[1:][same]
    begins, ends = _key(gap_block, gap_start), _key(gap_block, gap_end)

    def at(intervals: Blocked, edge: int, where: np.ndarray) -> np.ndarray:
        return np.isin(where, _key(intervals[0], intervals[edge]))

    handoff = (at(robot, 2, begins) & at(person, 1, ends)) | (
        at(person, 2, begins) & at(robot, 1, ends)
    )
    return gap_block[handoff], gap_start[handoff], gap_end[handoff]


def _lengths(intervals: Blocked, blocks: int) -> list[float]:
    """`length` of each block's intervals (summed in order, as `length` sums them)."""
    block, start, end = intervals
    widths = (end - start).tolist()
    bounds = np.searchsorted(block, np.arange(blocks + 1)).tolist()
    return [float(sum(widths[lo:hi])) for lo, hi in itertools.pairwise(bounds)]
