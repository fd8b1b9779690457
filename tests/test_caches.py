"""`caches.BoundedCache`: the planner's plans and twins and the fit's tuned people are kept for
the most recently used `size` keys, so a long run's memory stays bounded."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from opto_cli.caches import BoundedCache


def test_the_least_recently_used_entry_goes_first_and_a_lookup_uses_it() -> None:
    cache: BoundedCache[str, int] = BoundedCache(2)
    cache["a"], cache["b"] = 1, 2
    assert cache.lookup("a") == 1  # "a" now the most recently used
    cache["c"] = 3
    assert list(cache) == ["a", "c"]
    assert cache.lookup("b") is None
    cache["a"] = 4  # set again: the most recently used, not a new entry
    cache["d"] = 5
    assert dict(cache) == {"a": 4, "d": 5}


@given(st.integers(1, 5), st.lists(st.tuples(st.booleans(), st.integers(0, 9)), max_size=60))
def test_it_holds_the_last_size_keys_used_as_a_dict_would(
    size: int, uses: list[tuple[bool, int]]
) -> None:
    cache: BoundedCache[int, int] = BoundedCache(size)
    order: list[int] = []  # the keys by last use, the most recent last
    values: dict[int, int] = {}
    for n, (write, key) in enumerate(uses):
        if write:
            cache[key] = values[key] = n
        elif key not in order:
            assert cache.lookup(key) is None
            continue
        else:
            assert cache.lookup(key) == values[key]
        order = [k for k in order if k != key] + [key]
        order = order[-size:]
        assert list(cache) == order
