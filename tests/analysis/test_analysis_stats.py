"""Every reported figure of the fixture study against a value computed here, independently:
the fixture's CSV files read with the csv module, arithmetic by hand, scipy called directly."""

from __future__ import annotations

import csv
import math
import statistics
import tomllib
from collections import defaultdict
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from opto_cli.analysis.results import Results

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
STUDY = FIXTURES / "study"
STUDY_PROTOCOL = FIXTURES / "protocol.toml"
USED = [(f"P{n:02d}", "S1") for n in range(1, 9)] + [("P03", "S2")]
"""The sessions `opto analyze` uses: P09's aborted session is left out."""
Stats = dict[str, Any]
"""stats.json as read (the `fixture_stats` fixture)."""


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


def table(name: str, sessions: list[tuple[str, str]] = USED) -> list[dict[str, str]]:
    """Rows of one table from the used sessions, with `participant` and `session` added."""
    out = []
    for participant, session in sessions:
        for row in read_csv(STUDY / participant / session / name):
            out.append({"participant": participant, "session": session, **row})
    return out


def protocol_table() -> dict[str, Any]:
    return tomllib.loads(STUDY_PROTOCOL.read_text(encoding="utf-8"))


ORDER = ["v_max", "x", "y", "z", "f_min"]


def by_participant(rows: list[dict[str, str]]) -> dict[str, list[dict[str, str]]]:
    out: dict[str, list[dict[str, str]]] = defaultdict(list)
    for row in rows:
        out[row["participant"]].append(row)
    return dict(sorted(out.items()))


def check_summary(got: dict, values: list[float]) -> None:
    assert got["n"] == len(values)
    assert got["mean"] == pytest.approx(statistics.mean(values))
    assert got["sd"] == pytest.approx(statistics.stdev(values))
    assert got["min"] == pytest.approx(min(values))
    assert got["max"] == pytest.approx(max(values))


def test_the_aborted_session_is_left_out(fixture_stats: Stats) -> None:
    data = fixture_stats["data"]
    assert data["left_out"] == ["P09/S1 (aborted: --include-incomplete analyses it)"]
    assert data["participants"] == 8
    assert sorted(data["sessions"]) == sorted(f"{p}/{s}" for p, s in USED)


def test_success_rate_per_participant_over_all_phases(fixture_stats: Stats) -> None:
    rates, counts = [], []
    for rows in by_participant(table("handovers.csv")).values():
        failed = sum(r["success"] == "false" for r in rows)
        rates.append(1 - failed / len(rows))
        counts.append(len(rows))
    sr = fixture_stats["success_rate"]
    check_summary(sr, rates)
    assert sr["handovers"] == sum(counts)
    failed = [r for r in table("handovers.csv") if r["success"] == "false"]
    assert sr["failed"] == len(failed)
    by_reason: dict[tuple[str, str], int] = defaultdict(int)
    for r in failed:
        by_reason[(r["failure"], r["phase"])] += 1
    assert {(f["failure"], f["phase"]): f["count"] for f in sr["failures"]} == by_reason
    assert min(rates) < 1  # the fixture has failures, so the range means something
    check_summary(fixture_stats["handovers"]["per_participant"], counts)


def standing(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """choices.csv rows left once each undo removes the latest choose of its parameter."""
    kept: dict[str, list[dict[str, str]]] = defaultdict(list)
    for row in rows:
        if row["action"] == "choose":
            kept[row["parameter"]].append(row)
        else:
            kept[row["parameter"]].pop()
    return [r for rs in kept.values() for r in rs]


def test_comparisons_per_parameter_and_in_total(fixture_stats: Stats) -> None:
    full = [(p, s) for p, s in USED if s == "S1"]
    per: dict[str, list[float]] = defaultdict(list)
    totals = []
    undone = 0
    for participant, session in full:
        log = read_csv(STUDY / participant / session / "choices.csv")
        undone += sum(r["action"] == "undo" for r in log)
        kept = standing(log)
        for name in ORDER:
            per[name].append(sum(r["parameter"] == name for r in kept))
        totals.append(len(kept))
    assert undone > 0  # the fixture exercises undo
    comp = fixture_stats["comparisons"]
    for name in ORDER:
        check_summary(comp["per_parameter"][name]["comparisons"], per[name])
    check_summary(comp["total"]["comparisons"], totals)


def test_seconds_per_parameter(fixture_stats: Stats) -> None:
    tuned = table("tuned.csv")
    comp = fixture_stats["comparisons"]
    for name in ORDER:
        seconds = [float(r["seconds"]) for r in tuned if r["parameter"] == name]
        check_summary(comp["per_parameter"][name]["seconds"], seconds)
    per = by_participant(tuned)
    check_summary(
        comp["total"]["seconds"], [sum(float(r["seconds"]) for r in rs) for rs in per.values()]
    )


def hand_z(d: np.ndarray) -> float:
    """Signed normal-approximation z of the Wilcoxon signed-rank statistic, zeros dropped."""
    d = d[d != 0]
    n = len(d)
    ranks = stats.rankdata(np.abs(d))
    w_plus = ranks[d > 0].sum()
    _, ties = np.unique(np.abs(d), return_counts=True)
    var = (n * (n + 1) * (2 * n + 1) - (ties**3 - ties).sum() / 2) / 24
    return float((w_plus - n * (n + 1) / 4) / math.sqrt(var))


def test_tuned_values_against_the_midpoint(fixture_stats: Stats) -> None:
    params = protocol_table()["parameters"]
    tuned = table("tuned.csv")
    for name in ORDER:
        texts = [r["value"] for r in tuned if r["parameter"] == name]
        mid = (Decimal(params[name]["min"]) + Decimal(params[name]["max"])) / 2
        offsets = np.array([float(Decimal(t) - mid) for t in texts])
        got = fixture_stats["tuned"][name]
        check_summary(got, [float(t) for t in texts])
        assert got["midpoint"] == float(mid)
        assert got["at_midpoint"]["count"] == sum(Decimal(t) == mid for t in texts)
        test = got["test"]
        assert test["n"] == len(texts)
        assert test["n_used"] == int(np.count_nonzero(offsets))
        if np.count_nonzero(offsets) < 6:  # too few for p to fall below 0.05
            assert test["p"] is None and test["statistic"] is None
            assert test["too_few"] == (np.count_nonzero(offsets) > 0)
            continue
        expected = stats.wilcoxon(offsets)  # scipy's defaults: two-sided, zeros dropped
        assert test["statistic"] == pytest.approx(expected.statistic)
        assert test["p"] == pytest.approx(expected.pvalue)
        assert test["z"] == pytest.approx(hand_z(offsets))
        assert test["r"] == pytest.approx(hand_z(offsets) / math.sqrt(test["n_used"]))


def test_share_who_kept_the_side_at_the_centre(fixture_stats: Stats) -> None:
    ys = [Decimal(r["value"]) for r in table("tuned.csv") if r["parameter"] == "y"]
    at = fixture_stats["tuned"]["y"]["at_midpoint"]
    assert at["count"] == sum(y == 0 for y in ys)
    assert at["share"] == pytest.approx(sum(y == 0 for y in ys) / len(ys))


def test_evaluation_per_moved_parameter_and_per_participant(fixture_stats: Stats) -> None:
    rows = table("evaluation.csv")  # P03's `opto evaluate` session counts with the others
    ev = fixture_stats["evaluation"]
    for name in {r["parameter"] for r in rows}:
        mine = [r for r in rows if r["parameter"] == name]
        correct = sum(r["correct"] == "true" for r in mine)
        got = ev["per_parameter"][name]
        assert (got["trials"], got["correct"]) == (len(mine), correct)
        assert got["share"] == pytest.approx(correct / len(mine))
    per = by_participant(rows)
    check_summary(ev["score"], [sum(r["correct"] == "true" for r in rs) for rs in per.values()])
    check_summary(
        ev["score"]["share"],
        [sum(r["correct"] == "true" for r in rs) / len(rs) for rs in per.values()],
    )
    assert len(per["P03"]) == 10 and ev["score"]["trials"]["max"] == 10


def grid_fluency(participant: str, phase: str, step: float = 0.0005) -> dict[str, float]:
    """The four metrics of one practice block by sampling its timeline every `step` seconds."""
    handovers = [
        r for r in read_csv(STUDY / participant / "S1" / "handovers.csv") if r["phase"] == phase
    ]
    acts = read_csv(STUDY / participant / "S1" / "activities.csv")
    offset, robot, person = 0.0, [], []
    for h in sorted(handovers, key=lambda r: int(r["handover"])):
        for a in acts:
            if a["handover"] == h["handover"] and a["activity"] != "wait":
                iv = (offset + float(a["start"]), offset + float(a["end"]))
                (robot if a["agent"] == "robot" else person).append(iv)
        offset += float(h["duration"])
    t = np.arange(step / 2, offset, step)
    r = np.zeros(len(t), dtype=bool)
    p = np.zeros(len(t), dtype=bool)
    for s, e in robot:
        r |= (t >= s) & (t < e)
    for s, e in person:
        p |= (t >= s) & (t < e)
    idle = ~r & ~p
    delay = 0
    i = 0
    while i < len(t):
        if not idle[i]:
            i += 1
            continue
        j = i
        while j < len(t) and idle[j]:
            j += 1
        if i > 0 and j < len(t):
            before = (
                {"robot"}
                if r[i - 1] and not p[i - 1]
                else {"person"}
                if p[i - 1] and not r[i - 1]
                else {"robot", "person"}
            )
            after = (
                {"robot"}
                if r[j] and not p[j]
                else {"person"}
                if p[j] and not r[j]
                else {"robot", "person"}
            )
            if any(a != b for a in before for b in after):
                delay += j - i
        i = j
    n = len(t)
    return {
        "r_idle": 1 - r.sum() / n,
        "h_idle": 1 - p.sum() / n,
        "c_act": (r & p).sum() / n,
        "f_del": delay / n,
    }


def test_fluency_before_and_after_tuning(fixture_results: Results) -> None:
    flu = fixture_results.fluency.set_index("participant")
    participants = [p for p, s in USED if s == "S1"]
    for participant in participants[:3]:  # the sampled timelines are slow; three suffice
        for phase, block in (("practice_before", "before"), ("practice_after", "after")):
            expected = grid_fluency(participant, phase)
            for metric, value in expected.items():
                assert flu.loc[participant, f"{metric}_{block}"] == pytest.approx(value, abs=2e-3)
    # R-IDLE and H-IDLE exactly, from the handovers' own activity totals (no overlaps here).
    for participant in participants:
        rows = read_csv(STUDY / participant / "S1" / "handovers.csv")
        for phase, block in (("practice_before", "before"), ("practice_after", "after")):
            block_rows = [r for r in rows if r["phase"] == phase]
            total = sum(float(r["duration"]) for r in block_rows)
            robot = sum(float(r["robot_active"]) for r in block_rows)
            person = sum(float(r["person_active"]) for r in block_rows)
            assert flu.loc[participant, f"r_idle_{block}"] == pytest.approx(
                1 - robot / total, abs=1e-5
            )
            assert flu.loc[participant, f"h_idle_{block}"] == pytest.approx(
                1 - person / total, abs=1e-5
            )


def test_fluency_tests_are_paired_wilcoxon(fixture_results: Results, fixture_stats: Stats) -> None:
    flu = fixture_results.fluency
    for metric, got in fixture_stats["fluency"].items():
        before = flu[f"{metric}_before"].to_numpy()
        after = flu[f"{metric}_after"].to_numpy()
        check_summary(got["before"], list(before))
        check_summary(got["after"], list(after))
        expected = stats.wilcoxon(after, before)
        test = got["test"]
        assert test["n"] == len(before)
        assert test["statistic"] == pytest.approx(expected.statistic)
        assert test["p"] == pytest.approx(expected.pvalue)
        assert test["z"] == pytest.approx(hand_z(after - before))
        assert test["r"] == pytest.approx(hand_z(after - before) / math.sqrt(test["n_used"]))


def hand_scales() -> dict[str, dict[str, float]]:
    """Each participant's scale scores, from questionnaires.csv and the instruments' TOML."""
    import tomllib
    from pathlib import Path

    defs = tomllib.loads(
        (Path(__file__).resolve().parents[2] / "protocols" / "questionnaires.toml").read_text()
    )["instruments"]
    out: dict[str, dict[str, float]] = {}
    for folder in sorted(STUDY.iterdir()):
        path = folder / "questionnaires.csv"
        if not path.exists():
            continue
        latest = {(r["instrument"], r["item"]): float(r["score"]) for r in read_csv(path)}
        scores: dict[str, float] = {}
        for name, inst in defs.items():
            flip = inst["min"] + inst["max"]
            scored = {
                i["id"]: flip - latest[(name, i["id"])]
                if i.get("reverse")
                else latest[(name, i["id"])]
                for i in inst["items"]
                if (name, i["id"]) in latest
            }
            groups: dict[str, list[str]] = defaultdict(list)
            for i in inst["items"]:
                if inst["total"]:
                    groups[name].append(i["id"])
                if i.get("subscale"):
                    groups[f"{name}.{i['subscale']}"].append(i["id"])
            for scale, ids in groups.items():
                if all(i in scored for i in ids):
                    scores[scale] = sum(scored[i] for i in ids) / len(ids)
        out[folder.name] = scores
    return out


def test_questionnaire_scales_and_agreement(fixture_stats: Stats) -> None:
    hand = hand_scales()
    assert sorted(hand) == [f"P0{n}" for n in range(1, 8)]
    assert "tam.usefulness" not in hand["P02"]  # one item left unanswered: not scored
    scales = {s["scale"]: s for s in fixture_stats["questionnaires"]["scales"]}
    for scale, got in scales.items():
        values = [s[scale] for s in hand.values() if scale in s]
        check_summary(got, values)
        threshold = 4 if scale.startswith("godspeed") else 5
        assert got["agree_at"] == threshold
        assert got["agree"] == sum(v >= threshold for v in values)
    assert scales["tam.usefulness"]["n"] == 6
    assert any("P02 tam.usefulness" in n for n in fixture_stats["data"]["notes"])


def test_correlations_the_paper_reports(fixture_results: Results, fixture_stats: Stats) -> None:
    hand = hand_scales()
    success = {
        p: 1 - sum(r["success"] == "false" for r in rs) / len(rs)
        for p, rs in by_participant(table("handovers.csv")).items()
    }
    corr = fixture_stats["correlations"]
    for key, scale in (("success_trust", "mdmt"), ("success_safety", "godspeed_safety")):
        who = [p for p in success if scale in hand.get(p, {})]
        expected = stats.pearsonr([success[p] for p in who], [hand[p][scale] for p in who])
        assert corr[key]["n"] == len(who)
        assert corr[key]["r"] == pytest.approx(expected.statistic)
        assert corr[key]["p"] == pytest.approx(expected.pvalue)
    flu = fixture_results.fluency.set_index("participant")
    for metric in ("r_idle", "h_idle", "c_act", "f_del"):
        who = [p for p in flu.index if "fluency.fluency" in hand.get(p, {})]
        change = [flu.loc[p, f"{metric}_after"] - flu.loc[p, f"{metric}_before"] for p in who]
        expected = stats.pearsonr(change, [hand[p]["fluency.fluency"] for p in who])
        got = corr[f"{metric}_change_perceived_fluency"]
        assert got["n"] == len(who)
        assert got["r"] == pytest.approx(expected.statistic)
        assert got["p"] == pytest.approx(expected.pvalue)
