"""How the search prices a move's trials (core_model/sim/synthesis/search.py, _Search.costs_of): together,
each costs what it costs priced alone; and a trial priced before around the same other bricks is not drawn
again."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core_model.sim.synthesis import moves
from core_model.sim.synthesis.hypothesis import resting_on
from tests.sim.synthesis.test_lego_moves import as_prediction, open_world, search_of
from tests.sim.synthesis.test_search import network_brick

SAMPLES = Path(__file__).resolve().parents[3] / "sample_scenes" / "data"


@pytest.fixture(scope="module", params=["clevr/scene_000001", "lego/scene_000003"])
def world(request):
    yield from open_world(SAMPLES / request.param)


def _search(world):
    scene, lib, labels = world
    pred = as_prediction(scene, [network_brick(scene, lib, j) for j in range(len(scene.bricks))])
    return search_of(pred, scene, lib, labels)


def _candidates(s, i):
    b = s.cur[i]
    if s.lego:
        return moves.lego_shape_candidates(b, list(s.library.shapes), s.library, 1.0)
    return [b.moved(position=b.position + [dx, dy, 0.0], shape=name) for name in s.library.shapes
            for dx, dy in ((0.3, 0.0), (0.0, -0.4), (0.0, 0.0))]


def test_trials_priced_together_cost_what_each_costs_alone(world):
    """Every brick's candidates, the tower on it moved along or not: the costs of the trials priced together
    equal those of each priced alone (its own boxes, its own draw) to float rounding, and the cheapest is
    the same trial."""
    s = _search(world)
    for i in range(len(s.cur)):
        cands = _candidates(s, i)
        for carry in ([], resting_on(s.cur, s.library, i)):
            trials, together = s.costs_of(i, cands, carry)
            alone = [s.trial_cost(t, list(range(len(t)))) for t in trials]
            assert len(trials) == len(cands) > 10
            assert np.allclose(together, alone, rtol=0, atol=0.05)
            assert int(np.argmin(together)) == int(np.argmin(alone))
            assert len({round(c, 3) for c in together}) > len(cands) // 2  # the candidates differ


def test_trials_priced_around_the_same_other_bricks_are_not_drawn_again(world):
    s = _search(world)
    i = len(s.cur) - 1  # the top brick: nothing rests on it
    cands = _candidates(s, i)
    _, first = s.costs_of(i, cands)
    drawn = s.renders
    _, again = s.costs_of(i, cands)
    assert s.renders == drawn and again == first  # the same trials: nothing drawn
    trials, _ = s.costs_of(i, cands[:1])
    s.commit(trials[0])  # brick i changed, the others not: its trials are the same hypotheses
    drawn = s.renders  # (the commit draws the new hypothesis)
    _, after = s.costs_of(i, cands)
    assert s.renders == drawn and np.allclose(after, first, rtol=0, atol=0.05)
    j = 0 if i else 1  # another brick moved: every trial is a new hypothesis
    moved = list(s.cur)
    moved[j] = moved[j].moved(position=moved[j].position + [2.0, 0.0, 0.0])
    s.commit(s.restack(moved))
    drawn = s.renders
    s.costs_of(i, cands)
    assert s.renders - drawn == sum(c is not s.cur[i] for c in cands)  # (brick i is the first candidate now)


class _Composites:
    """The raster labeller without ``over_base``: the search then prices every group of trials from the
    composites over the box around them all (``crops_many``)."""

    def __init__(self, labeller):
        self._labeller = labeller

    def __getattr__(self, name):
        if name == "over_base":
            raise AttributeError(name)
        return getattr(self._labeller, name)


def test_trials_over_the_others_cost_what_their_composites_cost(world):
    """Trials are priced over the others' composite, each over its own window (``Pricing._change_over_base``):
    the same costs, to float64 rounding, as from the composites of them all over the box around them (the
    tower on the brick moved along or not; one brick changed or more)."""
    s = _search(world)
    plain = _search(world)
    plain.labeller = _Composites(plain.labeller)
    calls = []
    over_base = s.labeller.over_base
    s.labeller.over_base = lambda *a: calls.append(a[3]) or over_base(*a)
    singles = several = 0
    for i in range(len(s.cur)):
        cands = _candidates(s, i)
        for carry in ([], resting_on(s.cur, s.library, i)):
            trials, costs = s.costs_of(i, cands, carry)
            _, reference = plain.costs_of(i, cands, carry)
            changed = [sum(b is not c for b, c in zip(t, s.cur)) for t in trials]
            singles, several = singles + changed.count(1), several + sum(n > 1 for n in changed)
            assert np.allclose(costs, reference, rtol=0, atol=1e-6)
    assert singles > 20 and several > 5 and len(calls) > len(s.cur)


def test_trials_that_remove_replace_and_add_bricks_priced_together_cost_what_each_costs_alone(world):
    """The scene moves' trials (``Pricing.mapped_costs``: removals, a brick in place of two, an added one)
    cost what each costs priced alone (``trial_cost``), to the float32 rounding of its box sums; a trial
    that does not keep the bricks' order is priced alone."""
    s = _search(world)
    cur, n, lib = s.cur, len(s.cur), s.library
    items = [(s.restack(cur[:i] + cur[i + 1:]), [j if j < i else j + 1 for j in range(n - 1)]) for i in range(n)]
    extra = cur[0].moved(position=cur[0].position + [0.9, -0.6, 0.0])
    items.append((s.restack(cur + [extra]), list(range(n)) + [-1]))  # one added
    keep = list(range(2, n))
    items.append((s.restack([cur[k] for k in keep] + [cur[0].moved(shape=cur[1].shape)]), keep + [-1]))  # two for one
    items.append((s.restack([cur[1], cur[0], *cur[2:]]), [1, 0, *range(2, n)]))  # out of order: alone
    calls = []
    over_base = s.labeller.over_base
    s.labeller.over_base = lambda *a: calls.append(a[3]) or over_base(*a)
    together = s.mapped_costs(items)
    alone = [s.trial_cost(t, m) for t, m in items]
    assert len(calls) >= 3 and any(max(c) >= n for c in calls)  # grouped: removals, the added brick's
    assert np.allclose(together, alone, rtol=0, atol=0.05)
    assert len({round(c, 2) for c in together}) > len(items) // 2


def test_mapped_trials_priced_over_the_same_hypothesis_are_not_drawn_again(world):
    """``mapped_costs`` keeps what it priced over the current hypothesis: the same trials again (new objects
    of the same values) cost the same and draw nothing; after a commit they are priced anew."""
    s = _search(world)
    cur, n = s.cur, len(s.cur)

    def removals():
        return [(s.restack(s.cur[:i] + s.cur[i + 1:]), [j if j < i else j + 1 for j in range(n - 1)]) for i in range(n)]

    first = s.mapped_costs(removals())
    drawn = s.renders
    assert s.mapped_costs(removals()) == first and s.renders == drawn
    moved = list(cur)
    moved[0] = moved[0].moved(position=moved[0].position + [2.0, 0.0, 0.0])
    s.commit(s.restack(moved))
    drawn = s.renders
    after = s.mapped_costs(removals())
    assert s.renders - drawn == n and after != first
    s.commit(cur)  # the first hypothesis again, the very objects: its trials are known
    drawn = s.renders
    assert s.mapped_costs([(s.restack(cur[1:]), list(range(1, n)))]) == first[:1] and s.renders == drawn

