"""What a recording holds besides the per-tick columns: the low-rate items (control side).

Log lines, state changes, phases, 3D drawings, clears, documents and the
recording's properties are queued as small tuples and handed to the writer
with the next block (`Recorder._item`); the writer logs each in order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from runtime.recording.paths import LOG, PHASES, entity
from runtime.recording.paths import state as state_path

LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")


class ItemsMixin:
    """The item methods of `Recorder` (which provides `_item` and `_strips_sent`)."""

    _strips_sent: dict[str, object]

    def _item(self, item: tuple) -> None:  # pragma: no cover - the Recorder's
        raise NotImplementedError

    def event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """A line of the text log (/log): operator commands, refusals, engagement, faults."""
        if level not in LEVELS:
            raise ValueError(f"log level {level!r}: use one of {LEVELS}")
        self._item(("log", t_s, LOG, str(text), level))

    def state(self, t_s: float, module: str, state: str) -> None:
        """The module entered `state` (FREE, ATTACH, CALIBRATE, CONTROL): its state timeline."""
        self._item(("state", t_s, state_path(module), str(state)))

    def points3d(self, t_s: float, path: str, points_3xn: np.ndarray,
                 strips: Sequence[tuple[str, Sequence[int]]] | None = None) -> None:
        """A 3D drawing (~30 Hz): points (3×N, copied) and line strips as (name, column indices).

        `strips` is remembered per path; pass the same object again (or None) to reuse it.
        """
        p = np.array(points_3xn, dtype=np.float32)
        if p.ndim != 2 or p.shape[0] != 3:
            raise ValueError(f"points3d {path}: points must be 3×N, got shape {p.shape}")
        path = entity(path)
        send = None
        if strips is not None and self._strips_sent.get(path) is not strips:
            self._strips_sent[path] = strips
            send = tuple((str(name), tuple(int(i) for i in idx)) for name, idx in strips)
        self._item(("points", t_s, path, p, send))

    def clear(self, t_s: float, path: str, recursive: bool = True) -> None:
        """From `t_s` on, `path` (and, recursive, everything under it) shows nothing."""
        self._item(("clear", t_s, entity(path), bool(recursive)))

    def phase(self, t_s: float, title: str) -> None:
        """A phase of the session began: the /phases timeline."""
        self._item(("phase", t_s, PHASES, str(title)))

    def document(self, t_s: float, path: str, markdown: str) -> None:
        """A text document (markdown) at `path`, e.g. a graded table."""
        self._item(("document", t_s, entity(path), str(markdown)))

    def properties(self, name: str, values: Mapping[str, Any]) -> None:
        """A recording property (the viewer's recording panel): plain str, int, float, bool
        values or lists of them; sending `name` again replaces it."""
        self._item(("property", 0.0, str(name), dict(values)))

