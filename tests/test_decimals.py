from decimal import Decimal

import pytest

from opto_cli.decimals import fmt, parse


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
