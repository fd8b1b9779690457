"""The pair question: a choice is one choices.csv row, `u` takes back the standing one, `r` asks
for the pair again, `p` pauses, and what the screen is told of each."""

from __future__ import annotations

from opto_cli.session.pair import PairQuestion
from opto_cli.session.plan import AskPair, RunHandover
from tests.session.conftest import Listed, Opened


def ask(opened: Opened, *answers: str) -> tuple[AskPair, list[str | None]]:
    """The session's first pair, asked once per answer (its handovers run first)."""
    step = opened.until(AskPair)
    assert isinstance(step, AskPair)
    question = PairQuestion(
        opened.protocol, opened.log, opened.screen, Listed(list(answers)), opened.pace
    )
    return step, [question(step) for _ in answers]


def test_a_choice_is_one_row_with_the_pair_and_the_value_chosen(opened: Opened) -> None:
    step, ends = ask(opened, "2")
    assert ends == [None]
    (row,) = opened.log.records.choices
    assert (row.parameter, row.comparison, row.action, row.choice) == (
        step.parameter,
        1,
        "choose",
        2,
    )
    assert (row.option_1, row.option_2, row.chosen) == (step.option_1, step.option_2, step.option_2)
    assert row.shown == 1 and row.response_time == 1.5
    assert opened.screen.choices[-1].startswith("2 (")


def test_no_preference_is_its_own_answer_with_nothing_chosen(opened: Opened) -> None:
    ask(opened, "0")
    (row,) = opened.log.records.choices
    assert (row.choice, row.chosen) == (0, None)


def test_undo_takes_back_the_standing_choice_and_logs_it(opened: Opened) -> None:
    step, _ = ask(opened, "1", "u")
    choose, undo = opened.log.records.choices
    assert (undo.action, undo.comparison, undo.choice) == ("undo", 1, choose.choice)
    (event,) = [e for e in opened.log.records.events if e.event == "undo"]
    assert (event.phase, event.parameter, event.comparison, event.answer) == (
        "tuning",
        step.parameter,
        1,
        "",
    )
    assert "Undid choice 1 on comparison 1" in opened.screen.notes[-1]


def test_undo_with_nothing_standing_changes_nothing_but_is_on_record(opened: Opened) -> None:
    ask(opened, "u")
    assert opened.log.records.choices == []
    (event,) = opened.log.records.events
    assert (event.event, event.answer, event.detail) == ("ignored", "u", "nothing to undo")


def test_r_asks_for_the_pair_again_and_p_pauses(opened: Opened) -> None:
    _, ends = ask(opened, "r", "p")
    assert ends == [None, "paused at the prompt"]
    repeat, pause = opened.log.records.events
    assert (repeat.event, repeat.comparison, repeat.answer) == ("repeat", 1, "r")
    assert (pause.event, pause.answer) == ("pause", "p")
    assert opened.screen.notes == ["Showing the pair again."]
    again = opened.step()
    assert isinstance(again, RunHandover) and again.key.comparison == 1  # shown once more
