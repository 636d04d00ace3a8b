"""The refinement record: what the search changed, brick by brick, and what it cost (docs/format.md).

Stored as the top-level ``"refinement"`` object of the refined ``prediction.json``; plain JSON values only
(numbers rounded to 6 decimals), so :func:`core_model.prediction.load_prediction` reads it back as is.
"""

from __future__ import annotations

import math

import numpy as np

import dataclasses

from core_model.geometry import yaw_error
from core_model.library import BrickLibrary
from core_model.prediction import PredictedBrick, Prediction
from core_model.scene import Scene

from .hypothesis import HypBrick
from .physics import support_and_order

REFINEMENT_VERSION = 1
#: A position (world units) or yaw (degrees) change below this is not reported as a change.
POSITION_EPS, YAW_EPS_DEG = 1e-3, 0.5


def _pose(shape: str, texture: str, position, yaw: float) -> dict:
    return {"shape": shape, "texture": texture, "position": [round(float(x), 6) for x in position],
            "yaw": round(float(yaw), 6)}


def brick_record(b: HypBrick, before: PredictedBrick | None, gain: float, tried: dict) -> dict:
    """One refined brick: its network ``source`` (index into prediction_network.json's bricks, -1 for an
    added brick), ``changed`` (the fields that differ), ``before`` (null for an added brick) and ``after``
    poses, ``gain`` (how much the brick lowers the pixel cost: background cost minus brick cost of the
    pixels it covers, >= 0 when it explains them), ``moves_tried`` per kind."""
    after = _pose(b.shape, b.texture, b.position, b.yaw)
    changed = []
    if before is None:
        changed = ["added"]
        prev = None
    else:
        prev = _pose(before.shape, before.texture, before.position, before.yaw)
        if before.shape != b.shape:
            changed.append("shape")
        if before.texture != b.texture:
            changed.append("texture")
        if np.linalg.norm(np.asarray(before.position) - b.position) > POSITION_EPS:
            changed.append("position")
        if math.degrees(yaw_error(b.yaw, before.yaw, 1)) > YAW_EPS_DEG:
            changed.append("yaw")
    return {"source": int(b.source) if b.source >= 0 else -1, "changed": changed, "before": prev, "after": after,
            "gain": round(-float(gain), 6), "moves_tried": {k: int(v) for k, v in sorted(tried.items())}}


def refinement_record(score_before: float, score_after: float, seconds: float, renders: int, bricks: list[dict],
                      removed: list[HypBrick], network: Prediction, settled) -> dict:
    """The scene's record: costs before/after (lower is better), seconds, renders, bricks added and removed,
    the per-brick records, and the step player's verdict on the result (``stands``, ``fell``: refined brick
    indices that fell at their step)."""
    return {
        "version": REFINEMENT_VERSION,
        "score_before": round(float(score_before), 6),
        "score_after": round(float(score_after), 6),
        "seconds": round(float(seconds), 6),
        "renders": int(renders),
        "added": [k for k, r in enumerate(bricks) if r["source"] < 0],
        "removed": [
            {"source": int(b.source), "before": _pose(network.bricks[b.source].shape, network.bricks[b.source].texture,
                                                      network.bricks[b.source].position, network.bricks[b.source].yaw)}
            for b in removed if b.source >= 0],
        "bricks": bricks,
        "stands": None if settled is None else bool(settled.stands),
        "fell": [] if settled is None else [k for k, f in enumerate(settled.fell) if f],
    }


def hypothesis_prediction(pred: Prediction, scene: Scene, library: BrickLibrary, bricks: list[HypBrick],
                          net_of, renderer) -> Prediction:
    """A hypothesis as a :class:`Prediction`: each brick keeps its network brick's probabilities,
    confidences and query (``net_of(brick)``), with the hypothesis' shape, texture and pose; ``pixel_coords``
    the projections of the centres, ``views_used`` the views that see the brick; support and order from
    :func:`.physics.support_and_order`; masks rendered at the photos' resolution by ``renderer``."""
    n = len(bricks)
    net_ep = np.zeros((n, n))
    for a, ba in enumerate(bricks):
        for b, bb in enumerate(bricks):
            if a != b and ba.source >= 0 and bb.source >= 0:
                net_ep[a, b] = pred.edge_probs[ba.source, bb.source]
    probs, edges, order = support_and_order(bricks, library, net_ep)
    full = renderer.render(scene.cameras, bricks).masks if n else [
        np.zeros((c.height, c.width), np.int32) for c in scene.cameras]
    out = []
    for k, b in enumerate(bricks):
        net = net_of(b)
        kps = np.stack([cam.project(b.position)[0, :2] for cam in scene.cameras])
        seen = [v for v, m in enumerate(full) if np.any(m == k + 1)]
        out.append(dataclasses.replace(
            net, shape=b.shape, texture=b.texture, position=np.asarray(b.position, float).copy(), yaw=float(b.yaw),
            quaternion=b.quaternion, keypoints=kps, views_used=seen, residual=0.0,
            fallback=net.fallback if b.source >= 0 else "synthesis_added"))
    return dataclasses.replace(pred, bricks=out, edge_probs=probs, edges=edges, order=order,
                               masks=[np.asarray(m, np.int32) for m in full], path=None)
