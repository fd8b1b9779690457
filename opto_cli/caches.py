"""A cache that keeps its most recently used entries: the planner's plans and IK twins, and the
fit's tuned people, none of which may grow without bound in a long run."""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import TypeVar

K = TypeVar("K")
V = TypeVar("V")


class BoundedCache(OrderedDict[K, V]):
    """A dict that keeps its `size` most recently used entries: a cache that cannot grow
    without bound however many distinct handovers a long-running server is asked for. What it
    holds depends only on its key, so an entry dropped and made again is the same."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.size = size
        self._lock = threading.RLock()  # planners in several threads share one

    def __getitem__(self, key: K) -> V:
        with self._lock:
            value = super().__getitem__(key)
            self.move_to_end(key)
            return value

    def lookup(self, key: K) -> V | None:
        """The entry (now the most recently used), or None."""
        with self._lock:
            if key not in self:
                return None
            return self[key]

    def __setitem__(self, key: K, value: V) -> None:
        with self._lock:
            super().__setitem__(key, value)
            self.move_to_end(key)
            while len(self) > self.size:
                self.popitem(last=False)
