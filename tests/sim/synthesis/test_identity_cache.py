"""The search's cache keyed by the very objects (core_model/sim/synthesis/identity_cache.py)."""

from __future__ import annotations

from core_model.sim.synthesis.identity_cache import ByIdentity


class Thing:
    def __eq__(self, other):  # every Thing equals every other: only identity may tell them apart
        return True

    __hash__ = object.__hash__


def test_values_are_found_again_for_the_same_objects_only_and_the_oldest_go():
    cache = ByIdentity(2)
    a, b = Thing(), Thing()
    made = []

    def make():
        made.append(1)
        return len(made)

    assert cache.get((a, b), make) == 1 and cache.get((a, b), make) == 1  # the same objects: kept
    assert cache.get((b, a), make) == 2  # other order, other key
    assert cache.get((a, b), make, tag="x") == 3  # another tag
    assert cache.get((b, a), make) == 2  # still kept (the last two)
    assert cache.get((a, b), make) == 4  # dropped as the oldest: made again
    c = Thing()
    assert cache.get((a, c), make) == 5 and cache.get((a, Thing()), make) == 6  # equal is not the same
