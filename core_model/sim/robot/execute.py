"""One step of the robot cell: find the brick, plan, pick, carry, place, release, settle, judge.

:class:`StepRunner` is what :meth:`core_model.sim.robot.cell.Cell.forward` runs (the cell's module
docstring tells the sequence, :mod:`.verdict` the causes of failure). Distances in units, angles in radians
unless named ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from core_model.geometry import quat_from_yaw, quat_to_matrix, yaw_from_quat

from ..player import Item, invalid_pose
from .motion import (GraspOption, Path, Waypoint, boxes_overlap, body_height, grasp_heights, grasp_options,
                     placed_hand_boxes, plan_path)
from .panda import FINGER_JOINTS, FINGERTIP_BELOW_M, down_quaternion
from .verdict import StepVerdict, judge

if TYPE_CHECKING:
    from .cell import Cell, FrameCallback


@dataclass
class _PlacePath(Path):
    """A carry-and-place path (:meth:`StepRunner._plan_place`): ticks ``[0, n_carry)`` carry the brick to
    above its place at the safe height, ``[n_carry, n_guard)`` lower it to the pose, the rest is the guarded
    move on below it. A failed plan keeps the failure (``ok`` False) and no split."""

    n_carry: int = 0
    n_guard: int = 0

    @classmethod
    def of(cls, path: Path) -> "_PlacePath":
        return cls(**{f.name: getattr(path, f.name) for f in fields(Path)})


def _aabb(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return vertices.min(axis=0), vertices.max(axis=0)


def _near(angle: float, reference: float, period: float) -> float:
    """``angle`` plus the multiple of ``period`` that brings it nearest ``reference``."""
    return angle + period * round((reference - angle) / period)


class StepRunner:
    """Executes and judges step ``s`` (instruction ``item``) in ``cell``; :attr:`constraints` lists the stud
    constraints it created (the cell removes them when it goes back)."""

    def __init__(self, cell: "Cell", s: int, item: Item, on_frame: "FrameCallback | None"):
        self.cell, self.s, self.item, self.on_frame = cell, s, item, on_frame
        self.constraints: list[int] = []
        self.touched: dict[int, dict] = {}  # brick handle -> {links, phases, force_n}
        self.seated = False
        self.links: list[int] = []  # steps the released brick was plugged onto (-1: the ground)
        self.handle = -1
        self.verdict: StepVerdict | None = None  # set by prepare (the check and the plan), then run
        self._prepared: dict | None = None  # the plan prepare found (None: the step cannot be attempted)

    # -------------------------------------------------------------- checks before moving

    def _instruction_problem(self, v: StepVerdict) -> bool:
        lib, item, p = self.cell.library, self.item, self.cell.params.playback
        if item.shape not in lib.shapes:
            v.fail("no_brick", f"shape {item.shape!r} is not in the {lib.name} library")
        elif item.texture not in lib.textures:
            v.fail("no_brick", f"texture {item.texture!r} is not in the {lib.name} library")
        elif bad := invalid_pose(item, p.max_coordinate):
            v.fail("bad_pose", bad)
        return bool(v.cause)

    def _obstacles(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The built bricks and the other bricks left in the tray as (size, centre, wxyz) boxes for the twin's
        collision check."""
        w, c = self.cell.world, self.cell
        out = []
        for h in c.built + [h for k, (_, _, h) in enumerate(c.tray) if k not in c.used and h != self.handle]:
            pos, quat = self.cell.brick_pose(h)
            out.append((np.asarray(w.shape_of(w.index(h)).size, float), pos, quat))
        return out

    def _built_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        w = self.cell.world
        return [_aabb(w.world_vertices(w.index(h))) for h in self.cell.built]

    def _safe_z(self, shape, gz: float, target_top: float) -> float:
        """Grasp-frame height at which the held brick clears everything in the cell by ``clearance``."""
        w = self.cell.world
        tops = [target_top] + [float(w.world_vertices(w.index(h))[:, 2].max())
                               for h in self.cell.built + [t[2] for t in self.cell.tray]]
        return max(tops) + self.cell.params.clearance + gz + body_height(shape) / 2

    def _choices(self, shape, brick_pos: np.ndarray, brick_yaw: float, place_yaw: float, target_pos: np.ndarray,
                 options: list[GraspOption]):
        """(overlap, option, rotation, grasp height) candidates, best first: the grasps whose hand sweeps the
        least of the built structure at the place pose and of the other tray bricks at the pick
        (:func:`~.motion.placed_hand_boxes`: a flat brick's hand can knock over a pillar beside it in the
        tray), then the lowest grasp, then the smallest turn of the brick in the hand (any yaw equivalent
        under the shape's symmetry)."""
        sym = shape.symmetry
        period = 2 * math.pi / sym if sym else math.pi / 2
        base = math.remainder(place_yaw - brick_yaw, 2 * math.pi) if sym else 0.0
        built = self._built_boxes()
        w = self.cell.world
        tray = [_aabb(w.world_vertices(w.index(h))) for k, (_, _, h) in enumerate(self.cell.tray)
                if k not in self.cell.used and h != self.handle]
        tip = FINGERTIP_BELOW_M / self.cell.params.scale
        margin = self.cell.params.margin
        pick = {(opt, gz): boxes_overlap(placed_hand_boxes(brick_pos, brick_yaw, opt, gz, margin, tip), tray)
                for opt in options for gz in grasp_heights(shape)}
        out = []
        for k in range(-2, 3):
            rot = base + k * period
            if abs(rot) > math.pi + 1e-9:
                continue
            for opt in options:
                for gz in grasp_heights(shape):
                    boxes = placed_hand_boxes(target_pos, brick_yaw + rot, opt, gz, margin, tip)
                    out.append((round(boxes_overlap(boxes, built) + pick[opt, gz], 3), abs(opt.offset), gz, abs(rot),
                                opt.width, opt, rot))
        out.sort(key=lambda c: c[:5])
        return [(c[0], c[5], c[6], c[2]) for c in out]

    # -------------------------------------------------------------- running

    def _follow(self, path, phase: str, squeeze: bool = False, watch: bool = True, until=None) -> None:
        """Follow ``path`` tick by tick, noting arm contacts with the structure; stop early (and hold the
        joints reached) once ``until()`` is true."""
        c = self.cell
        built = set(c.built) - {self.handle}
        for q, opening in zip(path.joints, path.openings):
            if until is not None and until():
                held = c.arm.joints()
                held[7:] = c.target_joints[7:]
                c.tick(held, None, phase, self.on_frame, squeeze)
                return
            c.tick(q, opening, phase, self.on_frame, squeeze)
            if watch and built:
                self._note(c.arm_contacts(built), phase)
            if phase in ("release", "retreat"):
                self._seat()

    def _hold(self, ticks: int, opening: float, phase: str, squeeze: bool = False) -> None:
        c = self.cell
        q = c.target_joints
        built = set(c.built) - {self.handle}
        for _ in range(ticks):
            c.tick(q, opening, phase, self.on_frame, squeeze)
            if built:
                self._note(c.arm_contacts(built), phase)
            if phase == "release":
                self._seat()

    def _note(self, contacts, phase: str) -> None:
        for handle, link, force in contacts:
            t = self.touched.setdefault(handle, {"links": set(), "phases": set(), "force_n": 0.0})
            t["links"].add(link)
            t["phases"].add(phase)
            t["force_n"] = max(t["force_n"], force)

    def _seat(self) -> None:
        if not self.seated and self.handle >= 0:
            links = self.cell.seat(self.handle)
            if links:
                self.seated = True
                self.constraints.extend(l.constraint for l in links)
                self.links = [-1 if l.parent < 0 else self._step_of_index(l.parent) for l in links]

    def _step_of_index(self, i: int) -> int:
        """The step that built brick index ``i`` (-2: a brick that is not part of the structure)."""
        h = self.cell.world.handles[i]
        return self.cell.built_steps[self.cell.built.index(h)] if h in self.cell.built else -2

    def _hand_now(self) -> tuple[np.ndarray, float]:
        p, q = self.cell.arm.grasp_pose()
        return p, yaw_from_quat(q)

    def _brick_in_hand(self) -> tuple[np.ndarray, float]:
        """(brick centre in the grasp frame (3,), brick yaw minus hand yaw)."""
        hp, hq = self.cell.arm.grasp_pose()
        bp, bq = self.cell.brick_pose(self.handle)
        return quat_to_matrix(hq).T @ (bp - hp), yaw_from_quat(bq) - yaw_from_quat(hq)

    def prepare(self) -> bool:
        """Check the instruction and plan the whole step without moving anything (the twin only). True when
        a plan was found whose path keeps the arm, its hand included, clear of the structure in the twin
        (then :meth:`run` executes it). The fingers do not count: they pass within the twin's clearance of
        the brick a new one sits on at every stacked place. A step that cannot be attempted gets its cause
        now."""
        item = self.item
        self.verdict = v = StepVerdict(step=self.s, source=item.source, shape=item.shape, texture=item.texture)
        self._prepared = self._prepare(v)
        return self._prepared is not None and not any(link not in FINGER_JOINTS
                                                      for link, _ in self._prepared["plan"]["collisions"])

    def run(self) -> StepVerdict:
        c = self.cell
        if self.verdict is None:
            self.prepare()
        v = self.verdict
        t0, n0 = c.sim_time_s, c.physics_steps
        try:
            if self._prepared is not None:
                self._execute(v, **self._prepared)
        finally:
            v.physics_steps, v.sim_time_s = c.physics_steps - n0, c.sim_time_s - t0
        return v

    def _prepare(self, v: StepVerdict) -> dict | None:
        c, item, p = self.cell, self.item, self.cell.params
        if self._instruction_problem(v):
            return None
        slot = c.take_slot(item.shape, item.texture)
        if slot is None:
            have = sum(1 for s, t, _ in c.tray if s == item.shape and t == item.texture)
            v.fail("no_brick", f"no {item.shape} {item.texture} left in the Brick Library ({have} held, "
                               f"{have} used)" if have else f"the Brick Library holds no {item.shape} {item.texture}")
            return None
        v.tray_slot = slot
        self.handle = h = c.tray[slot][2]
        shape = c.library.shapes[item.shape]
        q_target = np.asarray(item.quaternion, float) / np.linalg.norm(item.quaternion)
        target_pos = np.asarray(item.position, float) + c.assembly
        place_yaw = yaw_from_quat(q_target)
        options = grasp_options(shape, c.arm.max_opening, p.margin)
        if not options:
            v.fail("unreachable", f"{item.shape} is wider than the hand opens ({c.arm.max_opening:.2f} units)")
            return None
        b_pos, b_quat = c.brick_pose(h)
        b_yaw = yaw_from_quat(b_quat)
        h_body = body_height(shape)
        c.arm.set_obstacles(self._obstacles())
        plan = fallback = None
        why = ""
        for tried, (overlap, opt, rot, gz) in enumerate(self._choices(shape, b_pos, b_yaw, place_yaw, target_pos, options)):
            if tried >= p.max_plans:
                break
            safe = self._safe_z(shape, gz, target_pos[2] + h_body / 2)
            cand = self._plan(opt, rot, b_pos, b_yaw, target_pos, gz, safe)
            if cand["ok"] and not cand["collisions"] and cand["wrist_margin"] >= p.wrist_margin:
                plan = cand
                break
            if cand["ok"] and fallback is None:
                fallback = cand
            why = why or cand["why"]
        plan = plan or fallback
        if plan is None:
            v.fail("unreachable", why)
            return None
        return {"slot": slot, "plan": plan, "target_pos": target_pos, "q_target": q_target, "b_pos": b_pos}

    def _execute(self, v: StepVerdict, slot: int, plan: dict, target_pos: np.ndarray, q_target: np.ndarray,
                 b_pos: np.ndarray) -> None:
        c, p, h = self.cell, self.cell.params, self.handle
        shape = c.library.shapes[self.item.shape]
        safe = plan["safe"]
        opt = plan["option"]
        v.grasp_axis, v.grasp_width, v.let_go_above = opt.axis, opt.width, p.release_gap + plan["drop"]
        before = {hh: c.brick_pose(hh) for hh in c.built}
        c.used.append(slot)
        # pick
        self._follow(plan["pick"], "approach")
        self._hold(p.grip_ticks, opt.width - p.squeeze, "grasp", squeeze=True)
        self._follow(plan["lift"], "lift", squeeze=True)
        rise = c.brick_pose(h)[0][2] - b_pos[2]
        if rise < p.pick_rise or len(c.finger_contacts(h)) < 2:
            v.fail("not_picked", f"the brick rose {rise:.2f} with the hand (fingers touching: {len(c.finger_contacts(h))})")
            self._hold(p.release_ticks, plan["open"], "release")
            return
        v.picked = True
        # carry, with the place corrected for where the brick sits in the hand
        offset, rel_yaw = self._brick_in_hand()
        carry = self._plan_place(plan, offset, rel_yaw, target_pos, safe, check=False)
        if not carry.ok:
            v.fail("unreachable", f"the place pose, corrected for the grasp, is out of reach at "
                                  f"{np.round(carry.unreachable - c.assembly, 2).tolist()}")
            self._hold(p.release_ticks, plan["open"], "release")
            return
        plan.setdefault("release_open", plan["open"])
        n_carry, n_guard = carry.n_carry, carry.n_guard
        self._follow(Path(carry.joints[:n_carry], carry.openings[:n_carry]), "carry", squeeze=True)
        offset2, rel2 = self._brick_in_hand()
        v.slip = float(np.linalg.norm(offset2 - offset))
        if v.slip > p.slip_tol or len(c.finger_contacts(h)) < 2:
            v.fail("slipped", f"the brick moved {v.slip:.2f} in the hand while carried")
        else:
            v.carried = True
            # the carry's turn and accelerations move the brick in the hand a little (an end grasp of a 2x4
            # turned it 1.4 degrees, which put its far end 0.04 units sideways, into a flush neighbour's
            # 0.025 of play): the descent is aimed again, from the safe height, at where it sits now
            again = self._plan_place(plan, offset2, rel2, target_pos, safe, check=False)
            if again.ok:
                carry, n_carry, n_guard = again, 0, again.n_guard
            resting = lambda: c.touches_world(h)  # noqa: E731
            self._follow(Path(carry.joints[n_carry:n_guard], carry.openings[n_carry:n_guard]), "place",
                         squeeze=True, until=resting)
            if not resting():  # hover just above the pose until the arm has caught up, then the guarded move
                self._hold(p.hover_ticks, plan["closed"], "place", squeeze=True)
                self._follow(Path(carry.joints[n_guard:], carry.openings[n_guard:]), "place", squeeze=True,
                             until=resting)
        self._hold(p.release_ticks, plan["release_open"], "release")
        c.roles[h] = "built" if v.carried else "dropped"
        if v.carried:
            c.built.append(h)
            c.built_steps.append(self.s)
        hp, hyaw = self._hand_now()
        up = plan_path(c.arm, c.arm.joints(), (hp, hyaw),
                       [Waypoint(np.array([hp[0], hp[1], safe]), hyaw, p.approach_speed,
                                 plan.get("release_open", plan["open"]))],
                       p.control_every * p.time_step)
        self._follow(up, "retreat")
        taken, _ = c.world.step_until_settled(p.settle_steps, p.playback.lin_tol, p.playback.ang_tol,
                                              check_every=p.control_every, calm_checks=p.playback.calm_checks,
                                              on_check=lambda _n: self._settle_tick())
        c.physics_steps += taken
        c.sim_time_s += taken * p.time_step
        if not v.carried:
            return
        judge(c, v, h, self.touched, self.links, before, target_pos, q_target, shape)

    def _settle_tick(self) -> None:
        self._seat()
        self.cell.phase = "settle"
        if self.on_frame is not None:
            self.on_frame(self.cell, "settle")

    # -------------------------------------------------------------- planning

    def _plan(self, opt: GraspOption, rot: float, b_pos, b_yaw: float, target_pos, gz: float, safe: float) -> dict:
        """The nominal pick and place (brick centred in the hand): joint paths, or why not. The hand's yaw is
        the one of the two equivalent ones (the parallel gripper turned half a turn swaps its fingers) nearer
        the direction from the base to the brick, or the other when that path is out of reach or brings the
        wrist's last joint (+-170 degrees) within ``CellParams.wrist_margin`` of its limit and the other keeps
        it further: a hand left near that limit by the previous step could not turn on the way to the tray
        (LEGO 7511 scene_000007, 7701 scene_000011), and a place planned at the limit was out of reach once
        corrected for where the brick sat in the hand (LEGO lego2k5 scene_000038)."""
        first = _near(opt.hand_yaw(b_yaw), math.atan2(b_pos[1], b_pos[0]), math.pi)
        out = self._plan_yaw(opt, rot, b_pos, b_yaw, target_pos, gz, safe, first)
        if not out["ok"] or out["wrist_margin"] < self.cell.params.wrist_margin:
            other = self._plan_yaw(opt, rot, b_pos, b_yaw, target_pos, gz, safe, first + math.pi)
            if other["ok"] and (not out["ok"] or other["wrist_margin"] > out["wrist_margin"]):
                out = other
        return out

    def _plan_yaw(self, opt: GraspOption, rot: float, b_pos, b_yaw: float, target_pos, gz: float, safe: float,
                  pick_yaw: float) -> dict:
        """:meth:`_plan` with the hand at ``pick_yaw`` (radians) over the tray brick."""
        c, p = self.cell, self.cell.params
        tick = p.control_every * p.time_step
        open_w = opt.width + 2 * p.margin
        closed = opt.width - p.squeeze
        pick_pt = b_pos + quat_to_matrix(quat_from_yaw(b_yaw)) @ opt.point(gz)
        hp, hyaw = self._hand_now()
        pick = plan_path(c.arm, c.arm.joints(), (hp, hyaw), [
            Waypoint(np.array([pick_pt[0], pick_pt[1], safe]), pick_yaw, p.transit_speed, open_w),
            Waypoint(pick_pt + [0, 0, p.final_approach], pick_yaw, p.approach_speed, open_w),
            Waypoint(pick_pt, pick_yaw, p.final_speed, open_w)], tick, check=True)
        out = {"ok": False, "why": "", "collisions": [], "option": opt, "grasp_z": gz, "open": open_w, "closed": closed, "brick_yaw": b_yaw,
               "rotation": rot, "pick_yaw": pick_yaw, "safe": safe, "drop": self._drop(opt, b_yaw + rot, target_pos, gz)}
        if not pick.ok:
            out["why"] = f"the brick in the Brick Library is out of reach at {np.round(pick.unreachable, 2).tolist()}"
            return out
        lift = plan_path(c.arm, pick.joints[-1], (pick_pt, pick_yaw), [
            Waypoint(np.array([pick_pt[0], pick_pt[1], safe]), pick_yaw, p.approach_speed, closed)], tick, check=True)
        if not lift.ok:
            out["why"] = f"the lift is out of reach at {np.round(lift.unreachable, 2).tolist()}"
            return out
        out.update(pick=pick, lift=lift)
        top = (lift.joints[-1], (np.array([pick_pt[0], pick_pt[1], safe]), pick_yaw))
        in_hand = quat_to_matrix(down_quaternion(pick_yaw)).T @ (b_pos - pick_pt)  # brick centre, grasp frame
        nominal = self._plan_place(out, in_hand, b_yaw - pick_yaw, target_pos, safe, start=top)
        if not nominal.ok:
            where = np.round(nominal.unreachable - c.assembly, 2).tolist()
            out["why"] = f"the place pose is out of reach: waypoint {where} (Assembly Area coordinates)"
            return out
        out["ok"] = True
        out["collisions"] = sorted(set(pick.collisions) | set(lift.collisions) | set(nominal.collisions))
        wrist = np.concatenate([pick.joints[:, 6], lift.joints[:, 6], nominal.joints[:, 6]])
        out["wrist_margin"] = float(min(wrist.min() - c.arm.lower[6], c.arm.upper[6] - wrist.max()))
        return out

    def _drop(self, opt: GraspOption, yaw: float, target_pos: np.ndarray, gz: float) -> float:
        """Units above its pose to let go of the brick so that the open hand clears the built bricks it would
        overlap there (:func:`~.motion.placed_hand_boxes`): a neighbour flush on the finger axis and no lower
        than the new brick (LEGO plates side by side); 0 when nothing overlaps or when more than
        ``max_drop`` would be needed."""
        p = self.cell.params
        hand = placed_hand_boxes(target_pos, yaw, opt, gz, p.margin, FINGERTIP_BELOW_M / p.scale)
        bodies = []  # the built bricks' collision bodies (LEGO studs are visual only)
        for size, centre, quat in self._obstacles()[:len(self.cell.built)]:
            corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size / 2
            bodies.append(_aabb(corners @ quat_to_matrix(quat).T + centre))
        need = [bhi[2] - lo[2] for lo, hi in hand for blo, bhi in bodies
                if (np.minimum(hi, bhi) - np.maximum(lo, blo) > 1e-3).all()]
        drop = max(need, default=0.0) + p.drop_clearance if need else 0.0
        return drop if drop <= p.max_drop else 0.0

    def _plan_place(self, plan: dict, offset: np.ndarray, rel_yaw: float, target_pos: np.ndarray, safe: float,
                    start=None, check: bool = True):
        """Carry and place path from ``start`` ((9,) joints, (grasp position, yaw); default: now): the grasp
        frame such that the brick, sitting at ``offset`` (grasp frame) and turned ``rel_yaw`` from the hand,
        lands ``release_gap`` above ``target_pos`` turned by the planned rotation from its tray yaw."""
        c, p = self.cell, self.cell.params
        tick = p.control_every * p.time_step
        if start is None:
            hp, hyaw = self._hand_now()
            start = (c.arm.joints(), (hp, hyaw))
        nominal = plan["pick_yaw"] + plan["rotation"]
        hand_yaw = plan["brick_yaw"] + plan["rotation"] - rel_yaw
        hand_yaw = nominal + math.remainder(hand_yaw - nominal, 2 * math.pi)
        R = quat_to_matrix(down_quaternion(hand_yaw))
        hand_pos = target_pos + np.array([0, 0, p.release_gap + plan["drop"]]) - R @ offset
        closed = plan["closed"]
        above = np.array([hand_pos[0], hand_pos[1], safe])
        carry = [Waypoint(above, hand_yaw, p.transit_speed, closed)]
        place = [Waypoint(hand_pos + [0, 0, p.final_approach], hand_yaw, p.approach_speed, closed),
                 Waypoint(hand_pos, hand_yaw, p.final_speed, closed)]
        a = plan_path(c.arm, start[0], start[1], carry, tick, check=check)
        if not a.ok:
            return _PlacePath.of(a)
        b = plan_path(c.arm, a.joints[-1], (above, hand_yaw), place, tick, check=check)
        if not b.ok:
            return _PlacePath.of(b)
        hits = set(a.collisions) | set(b.collisions)
        if check:  # the widest release opening (of three) that keeps the fingers off the structure
            q = b.joints[-1].copy()
            width = plan["option"].width
            for extra in (2 * p.margin, p.margin, 0.4 * p.margin):
                q[7:] = (width + extra) / 2
                found = c.arm.collisions(q)
                plan["release_open"] = width + extra
                if not found:
                    break
            hits |= set(found)
        # guarded: on below the pose until the brick touches something (the structure may sit lower); a
        # brick let go from higher up (``drop``) is not lowered further
        g = plan_path(c.arm, b.joints[-1], (hand_pos, hand_yaw),
                      [Waypoint(hand_pos - [0, 0, p.guard_depth], hand_yaw, p.guard_speed, closed)], tick)
        parts = [a, b] + ([g] if g.ok and not plan["drop"] else [])
        return _PlacePath(np.concatenate([x.joints for x in parts]), np.concatenate([x.openings for x in parts]),
                          collisions=sorted(hits), n_carry=len(a), n_guard=len(a) + len(b))
