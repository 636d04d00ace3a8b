"""LEGO moves of the search, on the stud grid (:mod:`core_model.studs`): every brick sits on studs of the
bricks below or on the ground grid.

* :func:`shape_move`: the shape, its quarter turn and its seat together (a 1x4 read as a 2x3 lies half a stud
  off), among the network's top shapes;
* :func:`seat_move`: every stud seat within a radius, at every level the brick can rest on;
* :func:`merge_bricks`: two bricks side by side become one library brick that covers both (two 1x1 plates
  read where a 1x2 lies, two 1x2 plates where a 2x3 lies);
* :func:`absorb_bricks`: a brick of any shape at a brick's bottom takes the place of the bricks it would pass
  through, of any colour (a brick read as a stack of plates, or as a plate and a brick of another colour);
* :func:`swap_heights`: two stacked bricks trade heights (a brick under a plate read as a plate under a
  brick);
* :func:`repartition`: a straight column of bricks, its bottom and top kept, split again into bricks and
  plates of the same footprints (a brick read as plates of two colours);
* :func:`split_bricks`: a brick split into two of its height and colour in a row, over its cells grown by a
  stud (a 2x4 read where a 2x2 and a 2x3 lie);
* :func:`recut_pairs`: two bricks of two colours side by side cut again across the rectangle they make (the
  boundary between the colours misread).

Each move is judged by the search's one cost (:class:`.search._Search`) and committed only if it lowers it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import itertools

import numpy as np

from core_model import studs

from . import moves
from .fill import filler_prediction
from .hypothesis import HypBrick, interpenetration, on_top, resting_on, support_levels, supports

if TYPE_CHECKING:
    from .search import _Search

#: Studs: the shape move's seats lie within this distance of the brick's centre.
SHAPE_RADIUS = 1.0
#: Studs: :func:`split_bricks` grows a brick by up to this many on one side (2: the same 100 LEGO val scenes
#: right, the mean of their Per-step 81.6 -> 81.7; 40 perturbed 14 -> 15 right, 79.1 -> 79.4; twice the
#: split's renders: 2282 -> 2420 a scene on the bundled LEGO samples, 2152 without the split).
SPLIT_REACH = 1


def shape_move(s: "_Search", i: int, k: int, count) -> None:
    """Brick i as each of the network's top ``max(k, lego_shape_topk)`` shapes, at both quarter turns, on the
    seats within ``lego_shape_radius`` studs; the best, if it lowers the cost."""
    b = s.cur[i]
    tops = moves.top_shapes(s.net(b).shape_probs, s.library, max(k, s.p.lego_shape_topk), 0.0)
    alts = shape_candidates(s, b, tops, s.p.lego_shape_radius)
    count("shape", len(alts))
    s.try_replace(i, alts)


def shape_candidates(s: "_Search", b: HypBrick, shapes: list[str], radius: float) -> list[HypBrick]:
    """:func:`.moves.lego_shape_candidates`, kept per search by the brick's value (a brick's shape moves meet
    it again and again, unmoved: the same candidates)."""
    key = (b.value_key, tuple(shapes), radius)
    out = s.shape_candidates.get(key)
    if out is None:
        if len(s.shape_candidates) > 4096:
            s.shape_candidates.clear()
        out = s.shape_candidates[key] = moves.lego_shape_candidates(b, shapes, s.library, radius)
    return out


def seat_move(s: "_Search", i: int, count) -> None:
    """Every stud seat of brick i within ``lego_radius`` of it, at every level it can rest on (its tower
    excluded); the best, if it lowers the cost."""
    lib = s.library
    alts = [c.moved(position=[*c.position[:2], z])
            for c in moves.lego_position_candidates(s.cur[i], lib, s.p.lego_radius)
            for z in support_levels(s.cur, lib, i, c, resting_on(s.cur, lib, i))]
    count("position", len(alts))
    s.try_replace(i, alts)


def _cells(b: HypBrick, s: "_Search") -> tuple[int, int, int, int]:
    """(i0, j0, nx, ny): the stud cells [i0, i0 + nx) x [j0, j0 + ny) a LEGO brick covers."""
    nx, ny = studs.turned_footprint(s.library.shapes[b.shape], b.yaw)
    return round(b.position[0] - nx / 2), round(b.position[1] - ny / 2), nx, ny


def _shared(ca: tuple[int, int, int, int], cb: tuple[int, int, int, int]) -> int:
    """How many stud cells the two :func:`_cells` ranges have in common."""
    (i0, j0, na, ma), (i1, j1, nb, mb) = ca, cb
    return max(0, min(i0 + na, i1 + nb) - max(i0, i1)) * max(0, min(j0 + ma, j1 + mb) - max(j0, j1))


def _side_by_side(a: HypBrick, b: HypBrick, s: "_Search") -> tuple[tuple, tuple] | None:
    """The :func:`_cells` of ``a`` and ``b`` if they are of one height at one level and share no cell, else None."""
    lib = s.library
    if abs(lib.shapes[a.shape].height - lib.shapes[b.shape].height) > 1e-6 or abs(a.position[2] - b.position[2]) > 1e-3:
        return None
    ca, cb = _cells(a, s), _cells(b, s)
    return None if _shared(ca, cb) else (ca, cb)


def _merged(a: HypBrick, b: HypBrick, s: "_Search") -> list[HypBrick]:
    """The library bricks of the same height whose footprint, on some seat, covers the cells of both ``a`` and
    ``b`` (side by side, same bottom, not overlapping), in either brick's texture and source."""
    lib = s.library
    pair = _side_by_side(a, b, s)
    if pair is None:
        return []
    ha = lib.shapes[a.shape].height
    (i0, j0, na, ma), (i1, j1, nb, mb) = pair
    lo_i, lo_j, hi_i, hi_j = min(i0, i1), min(j0, j1), max(i0 + na, i1 + nb), max(j0 + ma, j1 + mb)
    out = []
    for name, shape in lib.shapes.items():
        if abs(shape.height - ha) > 1e-6:
            continue
        for turn in moves.distinct_yaws([0.0, studs.QUARTER_TURN], shape.symmetry):
            nx, ny = studs.turned_footprint(shape, turn)
            for x0 in range(hi_i - nx, lo_i + 1):  # every seat whose cells contain both bricks'
                for y0 in range(hi_j - ny, lo_j + 1):
                    centre = [x0 + nx / 2, y0 + ny / 2, a.position[2]]
                    out += [x.moved(shape=name, yaw=turn, position=centre) for x in (a, b)]
    return out


def merge_bricks(s: "_Search") -> int:
    """LEGO: replace two bricks side by side by one library brick that covers both while that lowers the
    cost; commits each; returns how many merges were made."""
    if not s.lego:
        return 0
    done = 0
    while True:
        n, trials = len(s.cur), []
        for i in range(n):
            for j in range(i + 1, n):
                rest = [k for k in range(n) if k not in (i, j)]
                trials += [([s.cur[k] for k in rest] + [m], rest + [-1]) for m in _merged(s.cur[i], s.cur[j], s)]
        if not s.commit_best(trials):
            return done
        done += 1


def _absorbed(s: "_Search", c: HypBrick, i: int, any_colour: bool = True) -> list[int]:
    """Indices of the bricks (not i) that ``c`` would take the place of: those whose volume it overlaps (height
    ranges by more than half a plate, footprints by at least :data:`core_model.graph.MIN_OVERLAP`), of any
    texture; none unless at least half of each one's stud cells lie in its own (a brick clipped at a corner
    stays, and ``c`` would pass through it). ``any_colour`` False: only those of ``c``'s texture, whatever
    lies inside (the rule before the eleventh session)."""
    lib = s.library
    lo, hi = c.position[2] - lib.shapes[c.shape].height / 2, c.position[2] + lib.shapes[c.shape].height / 2
    own = _cells(c, s)
    out = []
    for j, o in enumerate(s.cur):
        if j == i or not (any_colour or o.texture == c.texture):
            continue
        h = lib.shapes[o.shape].height / 2
        if min(hi, o.position[2] + h) - max(lo, o.position[2] - h) > 0.2 and supports(c, o, lib):
            if any_colour:
                cells = _cells(o, s)
                if 2 * _shared(own, cells) < cells[2] * cells[3]:
                    return []
            out.append(j)
    return out


def absorb_bricks(s: "_Search") -> int:
    """LEGO: replace a brick by any library shape at its bottom (both quarter turns, the seats within a stud)
    that takes the place of the bricks it would pass through, whatever their colour, if at least half of each
    lies inside it (:func:`_absorbed`), while that lowers the cost; commits each; returns how many were made.
    ``RefineParams.absorb_any`` False: a taller shape only, taking the place of the bricks of its own colour
    it covers (before the eleventh session; its figures there)."""
    if not s.lego:
        return 0
    lib, done, any_colour = s.library, 0, s.p.absorb_any
    while True:
        n, trials = len(s.cur), []
        for i, b in enumerate(s.cur):
            h = lib.shapes[b.shape].height
            shapes = [name for name, sh in lib.shapes.items() if any_colour or sh.height > h + 1e-6]
            for c in shape_candidates(s, b, shapes, SHAPE_RADIUS):
                c = c.moved(position=[*c.position[:2], b.position[2] - h / 2 + lib.shapes[c.shape].height / 2])
                gone = _absorbed(s, c, i, any_colour)
                if gone:
                    keep = [k for k in range(n) if k not in gone]
                    trials.append(([c if k == i else s.cur[k] for k in keep], keep))
        if not s.commit_best(trials):
            return done
        done += 1


def _of_footprint(s: "_Search", b: HypBrick) -> dict[float, str]:
    """{height (rounded to 1e-6): name} of the library shapes of ``b``'s footprint and kind (LEGO: its brick
    and its plate)."""
    out = s.same_footprint.get(b.shape)
    if out is None:
        sh, out = s.library.shapes[b.shape], {}
        for name, other in s.library.shapes.items():
            if other.kind == sh.kind and np.allclose(other.size[:2], sh.size[:2]):
                out.setdefault(round(other.height, 6), name)
        s.same_footprint[b.shape] = out
    return out


def swap_heights(s: "_Search") -> int:
    """LEGO: two stacked bricks of different heights trade them, each keeping its footprint, the pair's top
    where it was (a brick under a plate read as a plate under a brick: the tower's height is right, so no
    other move sees the error), with and without the bricks the grown one would pass through (the supports
    added under the thin one); the best while that lowers the cost; commits each; returns how many."""
    if not s.lego:
        return 0
    done, seen = 0, {}
    while s.commit_best(swap_trials(s, seen)):
        done += 1
    return done


def swap_trials(s: "_Search", seen: dict) -> list[tuple[list[HypBrick], list[int]]]:
    """The (bricks, mapping) trials of :func:`swap_heights` for the stacked pairs not in ``seen`` (by ids;
    added to it, each with its bricks: no new brick takes a kept id)."""
    lib, n, trials = s.library, len(s.cur), []
    for i, a in enumerate(s.cur):
        ha = lib.shapes[a.shape].height
        for j in on_top(s.cur, lib, i):
            b = s.cur[j]
            hb = lib.shapes[b.shape].height
            if abs(ha - hb) < 1e-6 or (id(a), id(b)) in seen:
                continue
            sa, sb = _of_footprint(s, a).get(round(hb, 6)), _of_footprint(s, b).get(round(ha, 6))
            if sa is None or sb is None:
                continue
            seen[(id(a), id(b))] = (a, b)
            bottom = a.position[2] - ha / 2
            a2 = a.moved(shape=sa, position=[*a.position[:2], bottom + hb / 2])
            b2 = b.moved(shape=sb, position=[*b.position[:2], bottom + hb + ha / 2])
            swapped = [a2 if k == i else b2 if k == j else x for k, x in enumerate(s.cur)]
            trials.append((swapped, list(range(n))))
            through = set(k for k in range(n) if k not in (i, j)
                          and interpenetration([b2, swapped[k]], lib) > 0.0)
            if through:
                keep = [k for k in range(n) if k not in through]
                trials.append(([swapped[k] for k in keep], keep))
    return trials


def height_trials(s: "_Search", seen: dict) -> list[tuple[list[HypBrick], list[int]]]:
    """(bricks, mapping) trials: each brick as the other heights of its footprint (a brick as the plate, a plate
    as the brick), its bottom kept, for the (brick, shape) pairs not in ``seen`` (by ids; added to it, each
    with its brick)."""
    n, trials = len(s.cur), []
    for i, b in enumerate(s.cur):
        bottom = b.position[2] - s.library.shapes[b.shape].height / 2
        for h, name in _of_footprint(s, b).items():
            if name != b.shape and (id(b), name) not in seen:
                seen[(id(b), name)] = b
                c = b.moved(shape=name, position=[*b.position[:2], bottom + h / 2])
                trials.append(([c if k == i else x for k, x in enumerate(s.cur)], list(range(n))))
    return trials


def footprint_trials(s: "_Search", seen: dict) -> list[tuple[list[HypBrick], list[int]]]:
    """(bricks, mapping) trials: each brick as the nearest library footprints of its height one row longer or
    shorter along x or along y (a 1x1 where a half-hidden 1x2 lies, a 2x3 where a 2x2 does), on every seat
    whose cells hold its own or lie in them, its bottom and colour kept, for the (brick, shape, seat) not in
    ``seen`` (by ids; added to it, each with its brick)."""
    n, trials = len(s.cur), []
    for i, b in enumerate(s.cur):
        fits = _footprints(s, s.library.shapes[b.shape].height)
        i0, j0, nx, ny = _cells(b, s)
        for fx, fy in _next_sizes(fits, nx, ny):
            name, turn = fits[(fx, fy)]
            for x0 in range(min(i0, i0 + nx - fx), max(i0, i0 + nx - fx) + 1):
                for y0 in range(min(j0, j0 + ny - fy), max(j0, j0 + ny - fy) + 1):
                    if (id(b), name, turn, x0, y0) in seen:
                        continue
                    seen[(id(b), name, turn, x0, y0)] = b
                    c = b.moved(shape=name, yaw=turn, position=[x0 + fx / 2, y0 + fy / 2, b.position[2]])
                    trials.append(([c if k == i else x for k, x in enumerate(s.cur)], list(range(n))))
    return trials


def _next_sizes(fits: dict, nx: int, ny: int) -> list[tuple[int, int]]:
    """The footprints of ``fits`` (:func:`_footprints`) next to (nx, ny): the same along one axis, the nearest
    longer and the nearest shorter along the other."""
    out = []
    for axis in (0, 1):
        same, own = (ny, nx) if axis == 0 else (nx, ny)
        sizes = sorted(f[axis] for f in fits if f[1 - axis] == same)
        for pick in ([z for z in sizes if z > own][:1], [z for z in sizes if z < own][-1:]):
            out += [(z, ny) if axis == 0 else (nx, z) for z in pick]
    return out


def _chains(s: "_Search", length: int) -> list[list[int]]:
    """Bottom-up chains of ``length`` bricks of the current hypothesis, each resting straight on the one
    before (its bottom at that one's top, footprints overlapping)."""
    chains = [[i] for i in range(len(s.cur))]
    for _ in range(length - 1):
        chains = [c + [j] for c in chains for j in on_top(s.cur, s.library, c[-1])]
    return chains


def repartition(s: "_Search", longest: int = 5) -> int:
    """LEGO: a column of two to ``longest`` bricks stacked straight, its bottom and top kept, split again: each
    brick of the column as the brick or the plate of its footprint, or gone, wherever the heights add up
    to the column's (a brick read as two plates, one of them another colour and pushed up by a plate under
    it that is not there: no move of one or two bricks mends it); the best while that lowers the cost;
    commits each; returns how many."""
    if not s.lego:
        return 0
    done, seen = 0, {}
    while s.commit_best(column_trials(s, seen, longest)):
        done += 1
    return done


def column_trials(s: "_Search", seen: dict, longest: int = 5) -> list[tuple[list[HypBrick], list[int]]]:
    """The (bricks, mapping) trials of :func:`repartition` for the columns not in ``seen`` (by ids; added to
    it, each with its bricks)."""
    lib, n, trials = s.library, len(s.cur), []
    for length in range(2, longest + 1):
        for chain in _chains(s, length):
            key = tuple(id(s.cur[i]) for i in chain)
            if key in seen:
                continue
            seen[key] = [s.cur[i] for i in chain]
            heights = [lib.shapes[s.cur[i].shape].height for i in chain]
            total, bottom = sum(heights), s.cur[chain[0]].position[2] - heights[0] / 2
            options = []  # per brick of the chain: (shape or None for gone, height)
            for i in chain:
                options.append([(name, h) for h, name in _of_footprint(s, s.cur[i]).items()] + [(None, 0.0)])
            for combo in itertools.product(*options):
                if abs(sum(h for _, h in combo) - total) > 1e-6 or all(name is None for name, _ in combo) \
                        or all(name == s.cur[i].shape for i, (name, _) in zip(chain, combo)):
                    continue
                new, z = {}, bottom
                for i, (name, h) in zip(chain, combo):
                    if name is not None:
                        new[i] = s.cur[i].moved(shape=name, position=[*s.cur[i].position[:2], z + h / 2])
                        z += h
                keep = [k for k in range(n) if k not in chain or k in new]
                trials.append(([new.get(k, s.cur[k]) for k in keep], keep))
    return trials


def tidy(s: "_Search", remove) -> list[HypBrick]:
    """Merges, absorptions and height swaps, each followed by ``remove(s)`` (the removals they may make worth
    it), while any changes the hypothesis; returns the removed bricks."""
    removed: list[HypBrick] = []
    while merge_bricks(s) + absorb_bricks(s) + swap_heights(s) + repartition(s):
        removed += remove(s)
    return removed


def _footprints(s: "_Search", height: float) -> dict[tuple[int, int], tuple[str, float]]:
    """{(nx, ny): (shape, yaw)}: the library's LEGO shapes of ``height`` by the stud cells they cover along x
    and y at a quarter turn."""
    out: dict[tuple[int, int], tuple[str, float]] = {}
    for name, sh in s.library.shapes.items():
        if sh.kind == "lego" and abs(sh.height - height) < 1e-6:
            for turn in moves.distinct_yaws([0.0, studs.QUARTER_TURN], sh.symmetry):
                out.setdefault(studs.turned_footprint(sh, turn), (name, turn))
    return out


def _cuts(fits: dict, region: tuple[int, int, int, int]) -> list[tuple[tuple, tuple]]:
    """The ways to cut the stud cells ``region`` (i0, j0, nx, ny) across, along x then y, into two of the
    footprints ``fits`` (:func:`_footprints`): per way the two pieces, each (shape, yaw, centre x, centre y)."""
    ri, rj, rn, rm = region
    halves = [((ri, rj, c, rm), (ri + c, rj, rn - c, rm)) for c in range(1, rn)]
    halves += [((ri, rj, rn, c), (ri, rj + c, rn, rm - c)) for c in range(1, rm)]
    return [tuple((*fits[(cn, cm)], ci + cn / 2, cj + cm / 2) for ci, cj, cn, cm in (pa, pb))
            for pa, pb in halves if pa[2:] in fits and pb[2:] in fits]


def _placed(b: HypBrick, piece: tuple) -> HypBrick:
    """``b`` as a piece of :func:`_cuts` (its shape, yaw and x, y; ``b``'s height, texture and source)."""
    name, turn, x, y = piece
    return b.moved(shape=name, yaw=turn, position=[x, y, b.position[2]])


def split_bricks(s: "_Search", reach: int = SPLIT_REACH) -> int:
    """LEGO: a brick split into two of its height and colour side by side, whose cells together are its own
    grown by up to ``reach`` studs on one side (a 2x4 read where a 2x2 and a 2x3 of one colour lie in a row:
    neither the shape move nor an addition beside it mends that alone); the new one registered as a brick
    the network never proposed, either of the two keeping the brick's network say; the best while that lowers
    the cost; commits each; returns how many."""
    if not s.lego:
        return 0
    lib, done, seen = s.library, 0, {}  # the bricks tried, by id (kept: no other brick takes the id)
    filler = None
    while True:
        n, trials = len(s.cur), []
        for i, b in enumerate(s.cur):
            if id(b) in seen:
                continue
            seen[id(b)] = b
            fits = _footprints(s, lib.shapes[b.shape].height)
            i0, j0, nx, ny = _cells(b, s)
            regions = [r for e in range(1, reach + 1)  # (i0, j0, nx, ny) grown by e studs on each side in turn
                       for r in ((i0 - e, j0, nx + e, ny), (i0, j0, nx + e, ny), (i0, j0 - e, nx, ny + e), (i0, j0, nx, ny + e))]
            for region in regions:
                for cut in _cuts(fits, region):
                    if filler is None:
                        filler = s.add_filler(filler_prediction(lib, len(s.scene.cameras), b.position, b.yaw,
                                                                list(lib.shapes)))
                    for mine, other in (cut, cut[::-1]):  # either piece keeps the brick's network say
                        new = _placed(b, other).moved(source=filler)
                        trials.append(([_placed(b, mine) if k == i else s.cur[k] for k in range(n)] + [new],
                                       list(range(n)) + [-1]))
        if not s.commit_best(trials):
            return done
        done += 1
        filler = None


def recut_pairs(s: "_Search") -> int:
    """LEGO: two bricks of one height side by side, whose cells together make a rectangle, cut again into two
    library footprints across it, each keeping one brick's colour and network say (a 2x4 and a 1x2 read
    where a 2x2 and a 2x3 lie: the boundary between the colours is elsewhere); the best while that lowers
    the cost; commits each; returns how many."""
    if not s.lego:
        return 0
    lib, done, seen = s.library, 0, {}  # the pairs tried, by ids (kept: no other brick takes an id)
    while True:
        n, trials = len(s.cur), []
        for i in range(n):
            for j in range(i + 1, n):
                a, b = s.cur[i], s.cur[j]
                if (id(a), id(b)) in seen:
                    continue
                seen[(id(a), id(b))] = (a, b)
                pair = None if a.texture == b.texture else _side_by_side(a, b, s)  # of one colour the photos
                if pair is None:  # cannot tell where the cut lies
                    continue
                (i0, j0, na, ma), (i1, j1, nb, mb) = pair
                ri, rj = min(i0, i1), min(j0, j1)
                rn, rm = max(i0 + na, i1 + nb) - ri, max(j0 + ma, j1 + mb) - rj
                if rn * rm != na * ma + nb * mb:
                    continue  # not a rectangle of the two
                for cut in _cuts(_footprints(s, lib.shapes[a.shape].height), (ri, rj, rn, rm)):
                    for x, y in ((a, b), (b, a)):
                        new = {id(x): _placed(x, cut[0]), id(y): _placed(y, cut[1])}
                        if all(_cells(new[id(o)], s) == _cells(o, s) and new[id(o)].shape == o.shape for o in (a, b)):
                            continue
                        trials.append(([new.get(id(o), o) for o in s.cur], list(range(n))))
        if not s.commit_best(trials):
            return done
        done += 1
