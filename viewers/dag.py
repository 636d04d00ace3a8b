"""The assembly DAG and per-view confidence as plotly figures (shown in viser's GUI by the inspector).

The graph itself (edges, order) comes from ``core_model.predict``; this module only lays it out::

    fig = dag_figure(pred, correct=[True, False, ...], true_steps=[0, 2, ...], first_wrong=1,
                     edge_threshold=0.5, highlight=None)
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import plotly.graph_objects as go

from core_model.prediction import Prediction

CORRECT = "#2ca02c"
WRONG = "#d62728"
UNKNOWN = "#7f7f7f"
HIGHLIGHT = "#ffd400"


def levels(n: int, edges: list[tuple[int, int]]) -> list[int]:
    """(n,) level of each node: 0 for bricks on the ground, else 1 + the highest level below it.

    ``edges`` are (i, j) = "j rests on i" and must be acyclic (the predicted graph is).
    """
    g = nx.DiGraph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    lv = [0] * n
    for u in nx.topological_sort(g):
        for v in g.successors(u):
            lv[v] = max(lv[v], lv[u] + 1)
    return lv


def layout(n: int, edges: list[tuple[int, int]], order: list[int]) -> np.ndarray:
    """(n, 2) node positions: y = level, x spread within a level in assembly order."""
    lv = levels(n, edges)
    step = {b: s for s, b in enumerate(order)}
    pos = np.zeros((n, 2))
    for level in set(lv):
        members = sorted((b for b in range(n) if lv[b] == level), key=lambda b: step.get(b, b))
        for x, b in enumerate(members):
            pos[b] = (x - (len(members) - 1) / 2, level)
    return pos


def dag_figure(
    pred: Prediction,
    *,
    correct: list[bool | None] | None = None,
    true_steps: list[int | None] | None = None,
    first_wrong: int | None = None,
    edge_threshold: float = 0.5,
    highlight: int | None = None,
    labels: list[str] | None = None,
) -> go.Figure:
    """The predicted support graph laid out by level.

    Args:
        pred: the prediction; ``pred.edges`` are drawn solid, other pairs with
            ``edge_probs >= edge_threshold`` dotted; line width and opacity follow the probability.
        correct: (B,) per predicted brick, True/False under the metrics' thresholds, None = unknown.
        true_steps: (B,) step of the matched true brick in the true order (None = unmatched/unknown).
        first_wrong: the first predicted step (0-based) where the assembly goes wrong; drawn as a ring.
        edge_threshold: show candidate edges whose probability is at least this.
        highlight: a predicted brick index to draw highlighted.
        labels: (B,) hover text per brick.
    Returns:
        a plotly Figure (nodes are one scatter trace named "bricks", text "i: predicted step/true step";
        edges one trace each).
    """
    n = pred.num_bricks
    pos = layout(n, list(pred.edges), list(pred.order)) if n else np.zeros((0, 2))
    step = {b: s for s, b in enumerate(pred.order)}
    fig = go.Figure()
    chosen = {tuple(e) for e in pred.edges}
    ep = np.asarray(pred.edge_probs).reshape(n, n) if n else np.zeros((0, 0))
    for i in range(n):
        for j in range(n):
            p = float(ep[i, j])
            if i == j or ((i, j) not in chosen and p < edge_threshold):
                continue
            fig.add_trace(go.Scatter(
                x=[pos[i, 0], pos[j, 0]], y=[pos[i, 1], pos[j, 1]], mode="lines", hoverinfo="text",
                text=f"{i} -> {j}: p = {p:.2f}", showlegend=False,
                line=dict(width=1 + 4 * p, color=f"rgba(60,60,160,{0.25 + 0.75 * p:.2f})",
                          dash="solid" if (i, j) in chosen else "dot"),
            ))
    colours, text, ring = [], [], []
    for b in range(n):
        c = None if correct is None else correct[b]
        colours.append(HIGHLIGHT if b == highlight else (UNKNOWN if c is None else (CORRECT if c else WRONG)))
        t = None if true_steps is None else true_steps[b]
        text.append(f"{b}: {step.get(b, -1) + 1}" + ("" if true_steps is None else f"/{t + 1 if t is not None else '-'}"))
        ring.append(WRONG if first_wrong is not None and step.get(b) == first_wrong else "#222")
    fig.add_trace(go.Scatter(
        x=pos[:, 0].tolist(), y=pos[:, 1].tolist(), mode="markers+text", name="bricks", text=text,
        textposition="bottom center", textfont=dict(size=9), hovertext=labels or text, hoverinfo="text",
        showlegend=False,
        marker=dict(size=22, color=colours, line=dict(width=[4 if r == WRONG else 1 for r in ring], color=ring)),
    ))
    if n == 0:
        title = "no bricks predicted"
    elif first_wrong is None:
        title = "order: " + " ".join(map(str, pred.order))
    else:
        title = f"order goes wrong at step {first_wrong + 1}"
    fig.update_layout(
        title=dict(text=title, font=dict(size=12)), margin=dict(l=5, r=5, t=30, b=25), height=320,
        xaxis=dict(visible=False), yaxis=dict(title="level", dtick=1, zeroline=False),
        plot_bgcolor="white",
    )
    return fig


def confidence_figure(
    confidence: np.ndarray,
    *,
    threshold: float,
    view: int,
    highlight: int | None = None,
    colors: np.ndarray | None = None,
) -> go.Figure:
    """Bar chart of (B,) per-brick confidence in one view, with the threshold as a dashed line."""
    conf = np.asarray(confidence, dtype=np.float64).reshape(-1)
    b = len(conf)
    bar_col = [
        HIGHLIGHT if i == highlight else (f"rgb{tuple(int(x) for x in colors[i])}" if colors is not None else "#1f77b4")
        for i in range(b)
    ]
    fig = go.Figure(go.Bar(x=[str(i) for i in range(b)], y=conf.tolist(), marker_color=bar_col,
                           marker_line=dict(width=[0 if c >= threshold else 2 for c in conf], color=WRONG),
                           name="confidence"))
    fig.add_hline(y=threshold, line_dash="dash", line_color=WRONG)
    fig.update_layout(title=dict(text=f"confidence in view {view}", font=dict(size=12)), height=220,
                      margin=dict(l=5, r=5, t=30, b=5), yaxis=dict(range=[0, 1]), xaxis=dict(title="brick"))
    return fig
