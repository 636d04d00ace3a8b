"""A small cache keyed by the very objects given (by identity), the last few kept: what the search and its
labeller keep per hypothesis (a dict keyed by ``id`` alone could hand a new object the value kept for a dead
one whose id it reuses; the objects are kept and compared with ``is``)."""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable, Hashable, TypeVar

V = TypeVar("V")


class ByIdentity:
    """The values of the last ``size`` keys, a key being a hashable ``tag`` and a tuple of objects."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict[tuple, tuple[tuple, object]] = OrderedDict()

    def get(self, objects: tuple, make: Callable[[], V], tag: Hashable = None) -> V:
        """The value kept for ``tag`` and these very ``objects``, else ``make()`` (kept, the oldest key
        dropped past ``size``)."""
        key = (tag, *map(id, objects))
        hit = self._items.get(key)
        if hit is None or any(a is not b for a, b in zip(hit[0], objects)):
            hit = self._items[key] = (objects, make())
            if len(self._items) > self.size:
                self._items.popitem(last=False)
        self._items.move_to_end(key)
        return hit[1]
