"""Inference by synthesis (issue #12): the network's hypotheses searched by render-and-compare and physics.

* :mod:`.search` the search (:func:`~.search.refine_prediction`, :class:`~.search.RefineParams`);
* :mod:`.hypothesis` a hypothesis' bricks and the rule that rests them on what lies under them;
* :mod:`.moves` candidate moves of one brick (shapes, yaws, positions, LEGO stud seats);
* :mod:`.evidence` the per-pixel cost of a labelling against the photos and the network's masks;
* :mod:`.physics` support graph and order of a hypothesis, and the step player's verdict on it;
* :mod:`.report` the refinement record stored in ``prediction.json``;
* :mod:`.raster` the light renderer of the library's convex shapes; :mod:`.score` the camera-proof score.

docs/synthesis.md describes the search, its budget and its measured effect.
"""
