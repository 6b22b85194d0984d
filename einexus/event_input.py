"""How a student reads events: one object for distillation (``train.lfd``) and the evaluations (``features``).

A student E_E sees the events of the half-open window ``[t - Δt, t)`` that ends at a frame's time ``t``, as
its representation's ``num_bins`` bins spanning exactly ``(t - Δt, t)``; its loss (distillation) and its
detection (evaluation) are restricted to the pixels that saw an event in that window (with ``mask_quirk``,
the authors' uint8-scaled mask, ``events.event_mask``). Why one object: a student evaluated on other tensors
than it was trained on measures nothing, and a second copy of this reading is where the two would drift apart.

Here, below both ``einexus.train`` and ``einexus.evaluate``, so that neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from einexus.data.sequence import EventWindow, Sequence
from einexus.events import event_mask, represent


def event_window(t_end: float, dt_ms: int) -> tuple[float, float]:
    """``(t_end - Δt, t_end)`` in seconds: the window of ``dt_ms`` ending at ``t_end``, a frame's time."""
    t1 = float(t_end)
    return t1 - dt_ms / 1000.0, t1


@dataclass(frozen=True)
class EventInput:
    """A student's input: its representation and channels, the window length, and the event mask's kind."""

    representation: str  # events.REPRESENTATIONS key
    num_bins: int
    dt_ms: int
    mask_quirk: bool = False

    def window(self, t_end: float) -> tuple[float, float]:
        """The window this input reads before ``t_end`` (``event_window``)."""
        return event_window(t_end, self.dt_ms)

    def tensor(self, events: EventWindow, window: tuple[float, float], height: int, width: int) -> np.ndarray:
        """The ``(C, H, W)`` representation of ``events``, its bins spanning ``window``."""
        return represent(
            self.representation, events.x, events.y, events.t, events.p, self.num_bins, height, width,
            t_range=window,
        )  # fmt: skip

    def mask(self, events: EventWindow, height: int, width: int) -> np.ndarray:
        """The ``(H, W)`` pixels that saw an event of ``events``: where the student's keypoints may be."""
        return event_mask(events.x, events.y, height, width, authors_quirk=self.mask_quirk)

    def tensor_and_mask(self, seq: Sequence, t_end: float) -> tuple[np.ndarray, np.ndarray]:
        """Full-frame ``(C, H, W)`` tensor and ``(H, W)`` event mask of ``seq``'s window before ``t_end``."""
        window = self.window(t_end)
        events = seq.events_between(*window)
        return self.tensor(events, window, seq.height, seq.width), self.mask(events, seq.height, seq.width)
