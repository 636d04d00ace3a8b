"""The browser inspector: one scene and its prediction in viser, with per-brick, per-view, DAG, metrics,
dataset and playback panels (docs/inspector.md).

    from viewers.inspector import Inspector
    from viewers.loading import open_path
    inspector = Inspector(open_path("sample_scenes/data/clevr"), host="127.0.0.1", port=8080)
    inspector.serve_forever()          # Ctrl+C stops it

Everything the inspector shows that is computed (triangulated positions, assembly order, correctness,
metrics) comes from ``core_model.predict.repose`` and ``core_model.metrics`` through
:mod:`viewers.scoring`: the viewer never re-derives it. The package, one concern per module:

- :mod:`.server`: :class:`Inspector`, the viser server, its state and the wiring of the widgets;
- :mod:`.state`: :class:`~.state.Current`, what is on screen for one scene (reposed prediction, score, nodes),
  and which prediction: the network alone or + synthesis (the "Prediction" toggle, docs/inspector.md);
- :mod:`.layers`: the 3D scene nodes (frustums, rays, bricks, marks, labels, error lines; names listed there);
- :mod:`.panels`: the panels' markdown and images as pure functions of core_model objects;
- :mod:`.browser`: the Dataset tab (sort, filter, Previous / Next).

The Playback tab is :mod:`viewers.playback_tab`; the viser helpers shared with the annotation UI are
:mod:`viewers.viser_helpers`.
"""

from .server import Inspector

__all__ = ["Inspector"]
