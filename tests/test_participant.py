"""The simulated participant: who they are, how they answer, how they take a handover."""

from __future__ import annotations

import dataclasses
import math
import random
import statistics
from dataclasses import replace
from decimal import Decimal
from decimal import Decimal as D
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opto_cli.protocol import Protocol, ProtocolError, load_protocol
from opto_cli.simulation import participant as P  # noqa: N812

ROOT = Path(__file__).resolve().parent.parent
NAMES = ("v_max", "x", "y", "z", "f_min")


def person(protocol: Protocol, seed: int = 7, noise: float | None = None) -> P.SimulatedParticipant:
    pop = protocol.population
    if noise is not None:
        # the probit part alone: no threshold, no lapse
        pop = dataclasses.replace(
            pop, noise={k: noise for k in pop.noise}, threshold=None, lapse=0.0
        )
    return P.draw(protocol, seed, pop)


def grid_value(protocol: Protocol, name: str, k: int) -> D:
    grid = protocol.parameters[name].grid()
    return grid[k % len(grid)]


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    name=st.sampled_from(NAMES),
    i=st.integers(0, 20),
    j=st.integers(0, 20),
    question=st.text(min_size=1, max_size=8),
)
def test_zero_noise_always_picks_the_nearer_option(protocol, seed, name, i, j, question) -> None:
    p = person(protocol, seed, noise=0.0)
    o1, o2 = grid_value(protocol, name, i), grid_value(protocol, name, j)
    d1, d2 = abs(float(o1) - p.ideal[name]), abs(float(o2) - p.ideal[name])
    choice = p.choose(name, o1, o2, question)
    assert choice == (1 if d1 <= d2 else 2)
    other = "f_min" if name != "f_min" else "v_max"  # the same in both options
    same = protocol.parameters[other].practice
    assert p.choose_many({name: o1, other: same}, {name: o2, other: same}, question) == choice


def test_answers_depend_only_on_seed_and_question(protocol) -> None:
    a, b = person(protocol, 11), person(protocol, 11)
    pairs = [(D("0.3"), D("0.6")), (D("0.5"), D("0.4")), (D("0.1"), D("0.8"))]
    keys = [f"tuning/v_max/{k}" for k in range(1, 40)]
    first = [a.choose("v_max", *pairs[k % 3], key) for k, key in enumerate(keys)]
    # asked in another order, by another copy of the same person: the same answers
    second = {
        key: b.choose("v_max", *pairs[k % 3], key) for k, key in reversed(list(enumerate(keys)))
    }
    assert first == [second[key] for key in keys]
    assert len(set(first)) == 2  # calibrated noise: not every answer is the nearer one


def test_the_chance_of_the_nearer_option_grows_with_the_difference(protocol) -> None:
    p = person(protocol, 3, noise=2.0)
    p = dataclasses.replace(p, ideal={**p.ideal, "x": 0.9})
    # distances 0 vs 1, 0 vs 2, 0 vs 4 steps
    chances = [p.p_nearer("x", D("0.9"), D("0.9") + k * D("0.025")) for k in (1, 2, 4)]
    assert 0.5 < chances[0] < chances[1] < chances[2] < 1
    seen = [
        statistics.mean(
            p.choose("x", D("0.9"), D("0.9") + k * D("0.025"), f"q{k}/{n}") == 1
            for n in range(3000)
        )
        for k in (1, 2, 4)
    ]
    for chance, share in zip(chances, seen, strict=True):
        assert share == pytest.approx(chance, abs=0.03)


def test_choosing_among_several_parameters_weighs_each_by_its_noise(protocol) -> None:
    p = replace(
        person(protocol, 5), noise={**person(protocol, 5).noise, "v_max": 1.6, "f_min": 3.42}
    )
    ideal = {n: D(str(round(p.ideal[n], 3))) for n in ("v_max", "f_min")}
    # option 2 is one step off in speed (sensitive) and in force (noisy): option 1 is at the ideal
    near = dict(ideal)
    off = {"v_max": ideal["v_max"] + D("0.1"), "f_min": ideal["f_min"] + D(2)}
    share = statistics.mean(p.choose_many(near, off, f"m/{k}") == 1 for k in range(3000))
    assert 0.6 < share < 0.95


def test_a_handover_near_the_ideal_is_taken_sooner_and_pulled_faster(protocol) -> None:
    p = person(protocol, 9)
    at_ideal = {n: D(str(round(p.ideal[n], 4))) for n in NAMES}
    far = {n: protocol.parameters[n].minimum for n in NAMES}
    far["v_max"] = protocol.parameters["v_max"].maximum
    near_t, far_t = p.person_timing(at_ideal, "h1"), p.person_timing(far, "h1")
    assert near_t.reaction_time < far_t.reaction_time
    assert near_t.pull_rate > far_t.pull_rate
    assert p.person_timing(at_ideal, "h1") == near_t  # the same handover: the same timing


def test_people_differ_in_timing(protocol) -> None:
    reactions = {round(P.draw(protocol, s).timing.reaction_time, 6) for s in range(20)}
    assert len(reactions) == 20


def test_population_follows_the_papers_tendencies(protocol) -> None:
    """Faster than mid speed, closer than mid x, mostly centred y (else the dominant side),
    lower than mid z, low force (V-B)."""
    people = [P.draw(protocol, P.seed_for(4, i)) for i in range(2000)]
    mean = {n: statistics.mean(p.ideal[n] for p in people) for n in NAMES}
    mid = {n: float(protocol.parameters[n].midpoint) for n in NAMES}
    assert mean["v_max"] > mid["v_max"]
    assert mean["x"] > mid["x"]
    assert mean["z"] < mid["z"]
    assert mean["f_min"] < mid["f_min"]
    centred = [p for p in people if p.ideal["y"] == 0.0]
    assert len(centred) / len(people) == pytest.approx(
        protocol.population.ideal["y"].p_centre, abs=0.03
    )
    right = [p for p in people if p.ideal["y"] > 0]
    assert len(right) / (len(people) - len(centred)) == pytest.approx(0.9, abs=0.04)
    assert all((p.ideal["y"] > 0) == (p.dominant == "right") for p in people if p.ideal["y"])
    for p in people[:200]:
        for n in NAMES:
            param = protocol.parameters[n]
            assert float(param.minimum) <= p.ideal[n] <= float(param.maximum)


def test_noise_and_uniform_population_helpers(protocol) -> None:
    pop = protocol.population
    assert pop.with_noise(0).noise == {n: 0.0 for n in NAMES}
    assert pop.with_noise(2).noise["x"] == 2 * pop.noise["x"]
    uniform = pop.with_uniform_ideals()
    assert {d.kind for d in uniform.ideal.values()} == {"uniform"}
    ys = [P.draw(protocol, s, uniform).ideal["y"] for s in range(300)]
    assert min(ys) < -0.15 and max(ys) > 0.15


def test_seed_for_gives_distinct_reproducible_seeds() -> None:
    seeds = [P.seed_for(1, i) for i in range(1000)]
    assert len(set(seeds)) == 1000
    assert seeds == [P.seed_for(1, i) for i in range(1000)]
    assert P.seed_for(2, 0) != P.seed_for(1, 0)


def test_an_answers_draws_are_its_streams_first_whether_remembered_or_not() -> None:
    """`draws` remembers streams; what it hands back is `random.Random(stream)`'s first three
    draws, the first time and every time after (the answers stay those of the seeded stream)."""
    streams = [f"{seed}/choice/tuning/x/{k}" for seed in (1, 77) for k in range(1, 4)]
    for stream in [*streams, *streams]:
        rng = random.Random(stream)
        assert P.draws(stream) == (rng.random(), rng.random(), rng.random())


@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("discomfort_pull = -1", "participant.timing.discomfort_pull"),
        ("grip = 3", "participant.timing.grip"),
    ],
)
def test_bad_timing_keys_are_named(tmp_path, line, key) -> None:
    lines = (ROOT / "protocols" / "handover.toml").read_text().splitlines()
    lines = [ln for ln in lines if not ln.startswith("discomfort_pull")]
    text = "\n".join(lines).replace("[participant.timing]", f"[participant.timing]\n{line}")
    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(ProtocolError) as err:
        load_protocol(path)
    assert err.value.key == key


# --- the answer model's parts ---------------------------------------------------------------


def _person(protocol, **changes):
    return replace(P.draw(protocol, 7), **changes)


def test_below_the_threshold_two_near_values_keep_the_previous_winner(protocol) -> None:
    """Indifference rule: a pair that feels the same keeps option 1 (the OA's previous
    winner), so repeated it meets the four-in-a-row stop; above the threshold it is judged."""
    p = _person(
        protocol,
        ideal={**P.draw(protocol, 7).ideal, "v_max": 0.5},
        threshold={n: 1.0 for n in NAMES},
        lapse=0.0,
    )
    near = [p.choose("v_max", Decimal("0.4"), Decimal("0.55"), f"q{i}") for i in range(200)]
    assert set(near) == {1}  # |1.0 - 0.5| steps < threshold
    far = [p.choose("v_max", Decimal("0.1"), Decimal("0.5"), f"q{i}") for i in range(200)]
    assert far.count(2) > 190


def test_with_the_switch_on_a_pair_that_feels_the_same_gets_no_preference(protocol) -> None:
    """`[participant.choice] no_preference = true`: 0 where the pair feels the same, as before
    elsewhere (the same draws); lapses and the evaluation stay 1 or 2."""
    base = _person(
        protocol,
        ideal={**P.draw(protocol, 7).ideal, "v_max": 0.5},
        threshold={n: 1.0 for n in NAMES},
        lapse=0.0,
    )
    p = replace(base, no_preference=True)
    near = [p.choose("v_max", Decimal("0.4"), Decimal("0.55"), f"q{i}") for i in range(200)]
    assert set(near) == {0}
    far = [p.choose("v_max", Decimal("0.1"), Decimal("0.5"), f"q{i}") for i in range(200)]
    assert far == [
        base.choose("v_max", Decimal("0.1"), Decimal("0.5"), f"q{i}") for i in range(200)
    ]
    lapsing = replace(p, lapse=1.0)
    assert {
        lapsing.choose("v_max", Decimal("0.4"), Decimal("0.55"), f"q{i}") for i in range(50)
    } == {1, 2}
    own = {p.identify("v_max", Decimal("0.5"), Decimal("0.55"), 1, f"t{i}") for i in range(50)}
    assert own == {1, 2}  # the evaluation: one who feels no difference guesses


def test_the_no_preference_switch_is_off_unless_the_protocol_says_so(protocol, tmp_path) -> None:
    assert protocol.population.no_preference is False  # handover.toml: absent, as in the paper
    assert P.draw(protocol, 3).no_preference is False
    text = (ROOT / "protocols" / "handover.toml").read_text()
    on = text.replace("[participant.choice]\n", "[participant.choice]\nno_preference = true\n")
    path = tmp_path / "on.toml"
    path.write_text(on)
    loaded = load_protocol(path)
    assert loaded.population.no_preference is True
    assert P.draw(loaded, 3).no_preference is True
    path.write_text(
        text.replace("[participant.choice]\n", '[participant.choice]\nno_preference = "yes"\n')
    )
    with pytest.raises(ProtocolError) as err:
        load_protocol(path)
    assert err.value.key == "participant.choice.no_preference"
    path.write_text(text.replace("[participant.choice]\n", "[participant.choice]\nno_pref = 1\n"))
    with pytest.raises(ProtocolError, match="lapse, p_right, no_preference"):
        load_protocol(path)


def test_below_the_threshold_recognition_is_a_coin_flip(protocol) -> None:
    p = _person(protocol, threshold={n: 1.0 for n in NAMES}, lapse=0.0)
    tuned = Decimal(str(round(p.ideal["v_max"], 1)))
    moved = tuned + Decimal("0.05")
    hits = sum(
        p.identify("v_max", tuned, moved, 1 + i % 2, f"t{i}") == 1 + i % 2 for i in range(10_000)
    )
    assert 0.48 < hits / 10_000 < 0.52


def test_lapses_answer_at_random_at_their_rate(protocol) -> None:
    p = _person(
        protocol, lapse=0.2, threshold={n: 0.0 for n in NAMES}, noise=dict.fromkeys(NAMES, 0.0)
    )
    lapses = [p.lapses(f"choice/q{i}") for i in range(10_000)]
    share = sum(x is not None for x in lapses) / 10_000
    assert abs(share - 0.2) < 3 * math.sqrt(0.2 * 0.8 / 10_000)


def test_recognition_is_noisier_than_tuning(protocol) -> None:
    p = P.draw(protocol, 3)
    for name in NAMES:
        assert p.recognition[name] >= p.noise[name]


def test_the_side_goes_to_the_dominant_hand(protocol) -> None:
    people = [P.draw(protocol, P.seed_for(9, i)) for i in range(3000)]
    moved = [p for p in people if p.ideal["y"] != 0.0]
    assert moved and all((p.ideal["y"] > 0) == (p.dominant == "right") for p in moved)
    right = sum(p.dominant == "right" for p in people) / len(people)
    assert abs(right - protocol.population.p_right) < 3 * math.sqrt(0.09 / len(people))


@pytest.mark.parametrize("cause", ["weak_pull", "fumble", "robot_fault"])
def test_failure_rates_are_within_their_binomial_interval(protocol, cause: str) -> None:
    """10,000 draws of each modelled failure cause at its protocol rate."""
    from opto_cli.robot.types import HandoverResult

    p = _person(protocol, weak_pull=0.01, fumble=0.01, robot_fault=0.01)
    ok = HandoverResult(True, None, (0.9, 0.0, 0.25), (0.9, 0.0, 0.25), 0.4, 17.0, 12.0)
    values = protocol.practice_values()
    n, hits = 10_000, 0
    for i in range(n):
        key = f"h{i}"
        if cause == "weak_pull":
            hits += p.person_timing(values, key).max_pull < float(values["f_min"])
        else:
            failure = p.outcome(ok, key).failure
            hits += failure == ("drop" if cause == "fumble" else "no_trajectory")
    half = 3.3 * math.sqrt(0.01 * 0.99 / n)
    assert abs(hits / n - 0.01) < half


def test_a_handover_near_the_ideal_is_taken_sooner(protocol) -> None:
    p = P.draw(protocol, 5)
    ideal = {n: Decimal(str(round(v, 3))) for n, v in p.ideal.items()}
    far = protocol.practice_values()
    assert p.person_timing(ideal, "a").reaction_time < p.person_timing(far, "a").reaction_time


def test_an_awkward_handover_takes_longer_to_settle_after(protocol) -> None:
    """The settling part (timing.discomfort_rest): longer rest (active `restore`) far from the
    ideal, none extra at it."""
    p = P.draw(protocol, 5)
    assert p.discomfort_rest > 0
    ideal = {n: Decimal(str(round(v, 3))) for n, v in p.ideal.items()}
    far = {n: protocol.parameters[n].minimum for n in NAMES}
    near_rest = p.person_timing(ideal, "a").rest_time
    assert near_rest == pytest.approx(p.timing.rest_time, abs=0.01)
    assert p.person_timing(far, "a").rest_time > near_rest + 0.5


def test_settling_raises_the_persons_idle_share_near_the_ideal(protocol) -> None:
    """H-IDLE of one simulated handover is higher near the person's ideal than far from it when
    only the settling part differs (the reaction and pull parts off): V-E's direction."""
    from opto_cli.analysis import fluency
    from opto_cli.robot.sim import SimRobot

    p = replace(P.draw(protocol, 5), discomfort_delay=0.0, discomfort_pull=0.0)
    values = protocol.practice_values()
    ideal_at = replace(p, ideal={n: float(v) for n, v in values.items()})
    far_from = replace(p, ideal={**ideal_at.ideal, "x": ideal_at.ideal["x"] + 0.1})

    def h_idle(who: P.SimulatedParticipant, sim: SimRobot) -> float:
        result = sim.handover(protocol.controls(values), who.person_timing(values, "h"), 3)
        assert result.success
        robot = [
            (i.start, i.end) for i in result.timeline if i.agent == "robot" and i.activity != "wait"
        ]
        person = [
            (i.start, i.end)
            for i in result.timeline
            if i.agent == "person" and i.activity != "wait"
        ]
        return fluency.metrics(robot, person, result.duration).h_idle

    with SimRobot() as sim:
        assert h_idle(ideal_at, sim) > h_idle(far_from, sim) + 0.01
