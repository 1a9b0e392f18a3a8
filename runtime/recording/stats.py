"""What a recording counts over its life: a dropped tick or event is never silent."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(slots=True)
class RecorderStats:
    """Counters over a recording's life; `dropped_*` should stay 0."""

    ticks: int = 0  # end_tick calls
    handed_ticks: int = 0  # ticks handed to the writer
    blocks: int = 0
    dropped_ticks: int = 0  # no free slot (writer behind) or writer gone
    dropped_items: int = 0  # events, states or drawings that did not fit
    writer_died: bool = False
