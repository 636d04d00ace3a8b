"""Going back and forth through a sequence of steps that are simulated forwards and restored backwards.

The one rule shared by the step player (:class:`core_model.sim.player.Player`) and the robot cell
(:class:`core_model.sim.robot.cell.Cell`): going forward simulates the next steps; going back restores the
state saved after the step asked for (never a reversed simulation).
"""

from __future__ import annotations


class Stepped:
    """Mixin: ``goto`` / ``back`` over ``items`` for a class with ``current`` (steps done), ``_states``
    (saved states, ``_states[s]`` after s steps), ``_restore(step)`` and ``forward(on_frame)``."""

    def goto(self, step: int, on_frame=None) -> None:
        """Show the world after ``step`` steps: back = restore that saved state, forward = simulate."""
        step = max(0, min(int(step), len(self.items)))
        if step <= self.current:
            if step < len(self._states) - 1:
                self._restore(step)
            self.current = step
            return
        while self.current < step:
            self.forward(on_frame)

    def back(self) -> None:
        self.goto(self.current - 1)
