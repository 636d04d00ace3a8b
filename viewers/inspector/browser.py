"""The inspector's Dataset tab: every entry with its score, sorted and filtered, Previous / Next.

Sorting and filtering are plain functions of the entries and their scores (:func:`order_entries`); the
:class:`DatasetBrowser` holds the widgets, caches each entry's score at its stored threshold, and asks
its host to show an entry (``show(index)``). Indices are positions in the entry list. Each entry is scored
on the prediction its host shows for it (``prediction(entry)``: the network alone or + synthesis).
"""

from __future__ import annotations

from typing import Callable, Sequence

import viser

from core_model.library import load_library
from core_model.prediction import Prediction

from ..loading import SceneEntry
from ..scoring import SceneScore, score_scene
from .panels import dataset_table

SORTS = ("name", "worst first")


def is_failure(entry: SceneEntry, score: SceneScore | None) -> bool:
    """A broken entry, or a scored one that is not fully right (no ground truth is no failure)."""
    return not entry.ok or (score is not None and not score.scene_correct)


def badness(entry: SceneEntry, score: SceneScore | None) -> float:
    """Sort key for "worst first": -1 for a broken entry, then the fraction of correct bricks (0..1);
    2 for an entry without ground truth (last)."""
    if not entry.ok:
        return -1.0
    return 2.0 if score is None else score.fraction_correct


def order_entries(entries: Sequence[SceneEntry], score_of: Callable[[int], SceneScore | None], *,
                  sort: str = "name", failures_only: bool = False) -> list[int]:
    """Entry indices in the browser's order: all or only :func:`is_failure` ones, in list order ("name")
    or "worst first" (:func:`badness`, ties by name). ``score_of(i)`` gives entry i's score."""
    if sort not in SORTS:
        raise ValueError(f"sort: {sort!r} is not one of {SORTS}")
    idx = list(range(len(entries)))
    if failures_only:
        idx = [i for i in idx if is_failure(entries[i], score_of(i))]
    if sort == "worst first":
        idx.sort(key=lambda i: (badness(entries[i], score_of(i)), entries[i].name))
    return idx


class DatasetBrowser:
    """The Dataset tab's widgets (built in the current GUI container) and the score cache.

    Args:
        gui: ``server.gui``.
        entries: the inspector's entries.
        show: ``show(index)`` puts entry ``index`` on screen (the host then calls :meth:`update`).
        current: returns the index on screen.
        prediction: the prediction to score for an entry (default ``entry.prediction``).
    """

    def __init__(self, gui, entries: list[SceneEntry], *, show: Callable[[int], None], current: Callable[[], int],
                 prediction: Callable[[SceneEntry], Prediction] | None = None):
        self.entries = entries
        self._show = show
        self._current = current
        self._prediction = prediction or (lambda e: e.prediction)
        self._scores: dict[tuple[int, int], SceneScore | None] = {}  # (index, id(prediction)) -> score
        self.gui_sort = gui.add_dropdown("Sort", list(SORTS), initial_value="name")
        self.gui_failures = gui.add_checkbox("Failures only", False)
        self.gui_scene = gui.add_dropdown("Scene", [e.name for e in entries], initial_value=entries[0].name)
        prev_btn = gui.add_button("Previous", icon=viser.Icon.ARROW_LEFT)
        next_btn = gui.add_button("Next", icon=viser.Icon.ARROW_RIGHT)
        self.gui_table = gui.add_markdown("")
        self.gui_sort.on_update(lambda _: self.update())
        self.gui_failures.on_update(lambda _: self.update())
        self.gui_scene.on_update(lambda _: self._on_scene_dropdown())
        prev_btn.on_click(lambda _: self.step(-1))
        next_btn.on_click(lambda _: self.step(+1))

    def entry_score(self, index: int) -> SceneScore | None:
        """The score of entry ``index``'s prediction shown, at its stored threshold (cached per prediction;
        None when broken or without truth)."""
        e = self.entries[index]
        pred = self._prediction(e) if e.ok else None
        key = (index, id(pred))
        if key not in self._scores:
            s = None
            if e.ok and e.scene.has_ground_truth:
                s = score_scene(pred, e.scene, load_library(e.scene.library))
            self._scores[key] = s
        return self._scores[key]

    def listed(self) -> list[int]:
        """Entry indices in the current order and filter."""
        return order_entries(self.entries, self.entry_score, sort=self.gui_sort.value,
                             failures_only=bool(self.gui_failures.value))

    def step(self, delta: int) -> None:
        """Show the next (+1) / previous (-1) entry in the listed order (all entries when none is listed)."""
        order = self.listed() or list(range(len(self.entries)))
        index = self._current()
        pos = order.index(index) if index in order else -1
        target = order[(pos + delta) % len(order)]
        if target != index:
            self._show(target)

    def _on_scene_dropdown(self) -> None:
        index = [e.name for e in self.entries].index(self.gui_scene.value)
        if index != self._current():
            self._show(index)

    def update(self) -> None:
        """Refresh the dropdown (the listed names, the entry on screen always among them) and the table."""
        idx = self.listed()
        cur = self.entries[self._current()]
        names = [self.entries[i].name for i in idx] or [cur.name]
        if cur.name not in names:
            names = [cur.name] + names
        if list(self.gui_scene.options) != names:
            self.gui_scene.options = names
        if self.gui_scene.value != cur.name:
            self.gui_scene.value = cur.name
        self.gui_table.content = dataset_table([(self.entries[i], self.entry_score(i)) for i in idx], cur)
