import functools
from collections.abc import Callable
from decimal import Decimal

import pytest

from opto_cli.decimals import WHOLE_DIGITS, fmt, parse, parse_whole


@pytest.mark.parametrize(
    ("text", "shown"),
    [
        ("0.45", "0.45"),
        ("18", "18"),
        ("-0.125", "-0.125"),
        ("0.0", "0"),
        ("-0.0", "0"),
        ("1E+1", "10"),
        ("0.30", "0.3"),
        ("1.0", "1"),
    ],
)
def test_values_print_as_plain_decimals(text: str, shown: str) -> None:
    assert fmt(parse(text)) == shown


def test_midpoints_are_exact() -> None:
    assert fmt((parse("0.1") + parse("0.8")) / 2) == "0.45"
    assert parse("0.3") - parse("0.1") - parse("0.1") == parse(
        "0.1"
    )  # 0.09999999999999998 in floats


@pytest.mark.parametrize("bad", [0.1, "abc", "nan", "inf", True, None, [1]])
def test_floats_and_junk_are_refused(bad: object) -> None:
    with pytest.raises(ValueError):
        parse(bad)  # type: ignore[arg-type]


def test_ints_are_accepted() -> None:
    assert parse(13) == Decimal(13)


@functools.cache
def other_digits() -> list[str]:
    """Every non-ASCII decimal digit, found on first use: a scan of every code point (0.5 CPU
    s, once in each xdist worker's collection while this was a module constant)."""
    return [chr(c) for c in range(0x80, 0x110000) if chr(c).isdecimal()]


@functools.cache
def not_ascii() -> list[str]:
    """Every spelling Python's own readers take for a number that is not one written with 0-9:
    digit separators, an explicit plus (for whole numbers), and every non-ASCII decimal digit.
    Read only."""
    return ["0_5", "1_000", "٥", "５", "۵", "५", "𝟓", "٥.٥", "0.５", *other_digits()]


def test_the_corpus_holds_every_unicode_decimal_digit() -> None:
    assert len(other_digits()) > 600  # every script's digits (Unicode category Nd), not 0-9
    assert all(int(d) in range(10) for d in other_digits())  # each one `int()` reads


def not_refused(read: Callable[[str], object], texts: list[str], match: str = "") -> list[str]:
    """The texts `read` does not refuse with a ValueError whose message holds `match`, each
    with what it gave instead. The corpus's ~660 texts are checked in one test each (as
    parametrized tests, pytest's per-test set-up was ~3 CPU s of microseconds of checks)."""
    wrong = []
    for text in texts:
        try:
            got = read(text)
        except ValueError as exc:
            if match not in str(exc):
                wrong.append(f"{text!r}: {exc}")
        else:
            wrong.append(f"{text!r} read as {got!r}")
    return wrong


def test_only_ascii_digits_are_a_decimal() -> None:
    assert not_refused(parse, not_ascii(), match="decimal number") == []


def test_only_ascii_digits_are_a_whole_number() -> None:
    texts = [*not_ascii(), "+5", "5.0", "1e3", "inf", "nan", "", "5 5", "--5"]
    assert not_refused(parse_whole, texts) == []


def test_whole_numbers_are_bounded_in_digits() -> None:
    assert parse_whole(" 45 ") == 45
    assert parse_whole("-3") == -3
    assert parse_whole("9" * WHOLE_DIGITS) == int("9" * WHOLE_DIGITS)
    with pytest.raises(ValueError, match="more than 9 digits"):
        parse_whole("1" + "0" * WHOLE_DIGITS)
