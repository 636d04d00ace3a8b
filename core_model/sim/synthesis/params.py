"""The settings of inference by synthesis (:func:`.search.refine_prediction`), one frozen dataclass: each
field says its unit and what validation scenes said of it (docs/synthesis.md)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace


#: The labellers a search can draw its hypotheses with (:func:`.labels.labeller`).
LABELS = ("raster", "tiny")


@dataclass(frozen=True)
class RefineParams:
    """Settings of the search (world units, radians, cost units = pixels at the working resolution). The
    validation figures quoted below: "80 CLEVR val scenes" are scenes 40:120 of the ``data/clevr3k`` val split,
    "40 perturbed" its 40:80 through ``perturb --seed 21`` (docs/synthesis.md, Figures)."""

    scale: float = 0.5
    """Working resolution as a fraction of the photos'."""
    labels: str = "raster"
    """What draws the hypotheses during the search (:mod:`.labels`): ``"raster"``, the numpy renderer with a
    layer per brick cached (LEGO: bricks without studs, :func:`.labels.box_proxy`), or ``"tiny"``,
    TinyRenderer (the result's renderer, a frame per crop)."""
    rounds: int = 1
    """Passes of per-brick moves per phase (a second pass gained nothing on validation scenes)."""
    shape_topk: int = 3
    shape_min_prob: float = 0.05
    steps: tuple[float, ...] = (0.2, 0.1)
    """CLEVR position steps, coarse to fine."""
    fuse_tol: float = 0.3
    """CLEVR: a brick and the one on it may become one brick whose height is within this of theirs together
    (:mod:`.stacks`; 0: never). Validation (80 CLEVR val scenes): Per-scene 37.5 -> 40.0, Count 73.8 -> 77.5."""
    trade: bool = True
    """CLEVR: a brick and the one on it may trade shapes (:func:`.stacks.trade_shapes`: a slab under a cube read
    as a cube under a slab). 80 CLEVR val scenes, with the last pass (shape moves only): 42 -> 43 right, none lost."""
    join: bool = True
    """CLEVR: two bricks of one height side by side may become one brick whose footprint is as large as theirs
    together (:func:`.stacks.join_sides`: a plate read as two slabs)."""
    joint: float = 0.15
    """CLEVR: before the position steps, the joint move (:func:`.brick_moves.joint_move`): x, y offsets
    within this many world units, ``joint_step`` apart, at yaws ``joint_yaw`` degrees apart over the shape's
    symmetry period, all together (0: none). 80 CLEVR val scenes, with the fuse move: 32 -> 34 right."""
    joint_step: float = 0.15
    joint_yaw: float = 45.0
    """Degrees (see ``joint``): 45 gave the same 36 of 80 val scenes as 30, Per-step 86.2 -> 86.8, Count 61 -> 63
    scenes right, in 10 % fewer renders (40 perturbed val scenes: 10 -> 11 right, Per-step 81.0 -> 80.4)."""
    polish: tuple[float, ...] = (0.1, 0.05)
    """CLEVR, at the end of the gravity phase: every brick walked by these x, y steps (world units) and the
    finest yaw step while they help, before the last texture fit (:func:`.brick_moves.polish`; () none).
    80 CLEVR val scenes: 34 -> 35 right, Per-step 83.6 -> 85.2."""
    pattern_bias: float = 0.2
    """CLEVR: cost per visible pixel (working resolution) of a patterned texture in the texture fit: plain faces
    show some pattern energy too (a face misregistered by a few pixels, noise, JPEG), and the fit took 17 plain
    bricks for patterned against 1 the other way on 80 CLEVR val scenes. Validation (80 clean, 40 perturbed):
    Per-scene 35 -> 36 and 9 -> 10, Per-step 85.2 -> 86.2 and 78.4 -> 81.0."""
    shape_yaws: bool = True
    """CLEVR: a shape move also tries the other shape at the views' yaw readings and the ``yaw_sweep``."""
    yaw_sweep: float = 30.0
    """CLEVR: the yaw candidates sweep the shape's symmetry period in steps of this many degrees."""
    offer_yaw_deg: float = 30.0
    """Yaw step (degrees) of the new bricks offered by :mod:`.fill` and :mod:`.unexplained`."""
    reshape: bool = True
    """The shape moves again after the position moves (CLEVR: only if these moved the brick by more than
    ``reshape_after`` world units; the same accuracy on validation scenes at 0.15 as at 0, in less time)."""
    reshape_after: float = 0.15
    """World units (see ``reshape``)."""
    last_pass: bool = True
    """At the very end (after the scene moves, the added bricks and the polish): every brick's moves once more,
    bottom-up, on the final hypothesis (:func:`.brick_moves.last_pass`; LEGO: the shape move; CLEVR: all its
    per-brick moves), then the removals and the moves of two bricks at once if it changed anything: a brick
    refined early was judged beside bricks that later moved, merged, went or came. Validation, the shape
    moves alone: 100 LEGO val scenes 19 -> 26 right, the mean of the scenes' Per-step 65.2 -> 72.8; 80 CLEVR
    val scenes 37 -> 42 right, 40 perturbed 11 -> 13; none lost. The scene moves after it: LEGO 26 -> 31,
    Count 43 -> 50 scenes; CLEVR no change. CLEVR's other per-brick moves in it: 80 val 43 -> 48 right (one
    lost), 40 perturbed 14 -> 18. Time, with the trade (``bench predict --refine``, medians, against the
    search before them back to back): LEGO samples 1.60 -> 1.85 s, 8-brick CLEVR val scenes 1.34 -> 1.62 s."""
    yaw_steps: tuple[float, ...] = (10.0, 5.0, 2.5)
    """CLEVR: after the yaw candidates (the views' readings and the sweep), turns of these many degrees
    while they help; the first one again after the position moves."""
    lego_radius: float = 1.5
    """LEGO: stud seats within this many studs of the brick's current centre are tried."""
    lego_shape_radius: float = 1.0
    """LEGO: the shape moves try the seats within this many studs of the brick. 1.5 on the 100 LEGO val
    scenes, before the last pass: 19 -> 23 right, Count 43 -> 48 scenes, the mean of the scenes' Per-step
    65.2 -> 67.4, in 50 % more time; with the last pass it is worse: 31 -> 27 right, Per-step 74.9 -> 73.0,
    in 50 % more time."""
    lego_shape_topk: int = 12
    """LEGO: shape moves try this many shapes, each at both quarter turns on the seats within a stud."""
    absorb_any: bool = True
    """LEGO: the absorption (:func:`.lego.absorb_bricks`) by any shape, at a brick's bottom, of the bricks of any
    colour it would pass through, each at least half inside it; False: a taller shape only, taking the place
    of the bricks of its own colour it covers (the rule before the eleventh session). 100 LEGO val scenes
    (with the removals after the last texture fit): 38 -> 44 right, Count right in 57 -> 66 scenes, too many
    bricks in 29 -> 19 (without the half-inside rule: 43 right, 26 % more renders); 40 perturbed: 14 -> 14
    right, Per-step 76.4 -> 77.4. 11 % more renders and about 1.2x the time on the bundled LEGO samples."""
    recut: bool = True
    """LEGO, at the very end (after the last texture fit, before ``split``): two bricks of one height and two
    colours side by side, whose cells make a rectangle, cut again across it, each keeping its colour and
    network say (:func:`.lego.recut_pairs`: the boundary between the colours misread), then the removals and
    the texture fit again if it did. 100 LEGO val scenes (with the split): 46 -> 47 right, none lost, the
    mean of the scenes' Per-step 81.6 -> 81.9; 40 perturbed: identical. Pairs of one colour too: one scene won
    and one lost (the photos cannot tell where the cut lies, so the priors chose)."""
    split: bool = True
    """LEGO, at the very end (after the last texture fit): a brick split into two of its colour side by side,
    its cells grown by a stud on one side (:func:`.lego.split_bricks`), then the removals and the last texture
    fit again if it did. 100 LEGO val scenes: 44 -> 46 right, none lost, the mean of the scenes' Per-step
    80.4 -> 81.6, Count right in 66 -> 67 scenes; 40 perturbed: 14 -> 14 right, Per-step 77.4 -> 79.1, Count
    27 -> 25 (a brick more in three scenes, one fewer in one). 6 % more renders on the bundled LEGO samples.
    In the gravity phase's pair moves instead it lost 2 of the first 30 val scenes (a greedy split there
    leads elsewhere); with its own cells cut too (no stud grown) it took a brick the network saw for two that
    look the same, one of them without a network prior but the brick cost."""
    kicks: int = 6
    """LEGO, after the last texture fit: kicks tried at most (:mod:`.kicks`: a height swap, a column split
    again or a brick as the other height of its footprint that does not pay alone, committed provisionally,
    then the per-brick moves of the bricks it changed and of those on and under them, the texture fit and
    the removals; kept only if the end costs less; 0: none). 100 LEGO val scenes, swaps and columns: 47 ->
    47 right, the mean of the scenes' Per-step 81.9 -> 83.5 (9 scenes better, 2 worse); 40 perturbed: 14 ->
    15 right, 79.1 -> 81.6; the other heights too: 47 -> 50 right, 83.5 -> 84.4, none worse, 9 % more
    renders. 16 did the same as 6 on the 100 (swaps and columns); the absorptions' and the merges' trials as
    kicks too: the same right, no better Per-step, 9 % more renders."""
    kick_splits: int = 3
    """CLEVR, after the last texture fit: kicks tried at most, from a brick as two stacked ones
    (:func:`.stacks.split_trials`; 0: none). 80 CLEVR val scenes: 50 -> 53 right, Per-step 90.8 -> 91.5,
    Count 68 -> 70, none lost; 6 gave the same, 1: 52; renders 1556 -> 1654 a scene. Without the descent's
    screen (the full per-brick moves and pruning after every split): 53 right, Per-step 92.0, Count 72, in
    1.7x the time."""
    kick_footprints: bool = True
    """LEGO: kicks from a brick as the nearest footprint of its height one row longer or shorter too
    (:func:`.lego.footprint_trials`: a 1x1 where a half-hidden 1x2 lies). 100 LEGO val scenes: 50 -> 55 right
    (6 won, 1 lost), the mean of the scenes' Per-step 84.4 -> 85.1, Pos 84.6 -> 85.1; 40 perturbed: 15 -> 16
    right, 82.4 -> 82.2; 15 % more renders, about 1.25x the time. With it, ``kicks=3``: 53 right, 84.3."""
    kick_margin: float = 1500.0
    """How much more than the current cost a kick may cost before the moves after it (cost units). 3000 on the
    100 LEGO val scenes: one scene won, one lost, 14 % more renders; with the footprint kicks, 1000: 55 -> 55
    right, the mean of the scenes' Per-step 85.1 -> 84.9, 4 % fewer renders."""
    w_shape: float = 30.0
    """Cost of -log(network shape probability)."""
    w_texture: float = 15.0
    """Cost of -log(network texture probability)."""
    w_keypoint: float = 4.0
    """Cost per confident view of a centre one ``keypoint_sigma`` away from the network's keypoint."""
    keypoint_sigma: float = 8.0
    """Pixels (the photos' resolution)."""
    brick_cost: float = 25.0
    """Cost of each brick of a hypothesis: a brick must explain more than this to stay."""
    w_exist: float = 5.0
    """Cost of log((1 - exist) / exist): a brick the network is sure of costs less to keep."""
    w_penetration: float = 300.0
    """Cost per world unit of footprint overlap between bricks that share a height range."""
    snap: float = 0.35
    """First phase: a brick snaps onto a support (or the ground) within this distance of its bottom and
    otherwise keeps the network's height (floating, at ``w_float`` per unit of gap); the second phase
    rests every brick on what lies under it (gravity)."""
    w_float: float = 60.0
    max_added: int = 3
    candidates: int = 4
    """Queries the network did not keep, offered as bricks to add (``predict --refine`` builds them)."""
    ray_pairs: bool = True
    """First phase: try the point each pair of the network's views triangulates (one wrong keypoint)."""
    fill: bool = True
    """Before gravity: fill the gap under a floating brick where that lowers the cost (:mod:`.fill`)."""
    sags: bool = True
    """CLEVR, gravity phase: under a brick that rests lower than the network saw it, offer the brick it may
    stand on that the network missed (:func:`.fill.fill_sags`: a slab in the middle of a tower). 80 CLEVR val
    scenes: 48 -> 49 right; 40 perturbed: 18 -> 19; none lost. LEGO (100 val scenes): none won, none lost,
    Per-step 74.9 -> 74.4, so not there."""
    explain: bool = True
    """Gravity phase: add bricks where foreground agrees across views and no brick covers it (:mod:`.unexplained`)."""
    explain_colour: float = 1.0
    """LEGO: a pixel a brick of the hypothesis covers is unexplained too where the best texture costs this much
    less than the brick's own (cost units per pixel; 0: background pixels only): a plate missed on top of a
    brick shows its colour where the hypothesis draws the brick under it. 100 LEGO val scenes: 31 -> 36 right,
    the mean of the scenes' Per-step 74.9 -> 77.5 (7 won, 2 lost); 2.0 did no better. CLEVR (80
    val scenes, 1.0 and 2.5): one scene lost or none won, in 15 to 20 % more time, so not there."""
    explain_tries: int = 8
    """Proposals of unexplained foreground tried at most (:func:`.unexplained.explain`): on 30 LEGO val
    scenes with ``explain_colour`` the ninth and later found 2 of 24 additions, and on 100 the same scenes
    came right with 8 as with all, in 7 % less time; CLEVR (80 val scenes) the same results."""
    physics: bool = True
    """Play the result with the step player (whether it stands, what fell)."""

    def __post_init__(self) -> None:
        if self.labels not in LABELS:
            raise ValueError(f"labels: expected one of {', '.join(LABELS)}, got {self.labels!r}")
        if not self.scale > 0:
            raise ValueError(f"scale: expected a fraction above 0, got {self.scale!r}")


def with_settings(params: RefineParams, settings: list[str]) -> RefineParams:
    """``params`` with ``NAME=VALUE`` settings applied (``--refine-set``): each value read as the field's type
    (a tuple as comma-separated numbers, a bool as true/false). Raises ValueError naming the setting."""
    known = {f.name: f for f in fields(RefineParams)}
    changes = {}
    for item in settings:
        name, eq, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not eq or name not in known:
            raise ValueError(f"--refine-set {item!r}: expected NAME=VALUE with NAME one of {', '.join(sorted(known))}")
        current = getattr(params, name)
        try:
            if isinstance(current, bool):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                value = text.lower() in ("true", "1")
            elif isinstance(current, tuple):
                value = tuple(float(x) for x in text.split(",") if x.strip())
            else:
                value = type(current)(text)
        except ValueError:
            raise ValueError(f"--refine-set {item!r}: {name} takes a {type(current).__name__} "
                             f"(now {current!r}), got {text!r}") from None
        if isinstance(value, float) and value != value:
            raise ValueError(f"--refine-set {item!r}: {name} is NaN")
        changes[name] = value
    try:
        return replace(params, **changes)
    except ValueError as e:
        raise ValueError(f"--refine-set: {e}") from None
