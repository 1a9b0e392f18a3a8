"""Ticks held back in the writer until a whole window of the timeline is in (writer side).

A viewer loads a file in chunks, and a chunk costs about a kilobyte of its own
whatever it holds: the 0.1 s blocks the loop hands over made ~30-row chunks,
more overhead than data. So the writer cuts the timeline into windows of
`window_s` (1 s) and sends each entity's rows of one window as one column
(one `send_columns`, one chunk). The cut is on the timeline, not on the wall
clock, so a lock-step run writes the same chunks, and the same bytes, every
time. A column layout change (a module attached or detached) and the end of
the stream send what is held.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np


class WindowBuffer:
    """Rows of one column layout (`entities` columns, one per entity), cut into windows."""

    def __init__(self, entities: int, window_s: float = 1.0) -> None:
        if window_s <= 0:
            raise ValueError("window_s must be > 0")
        self.entities = entities
        self._window_ns = round(window_s * 1e9)
        self._ns: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []

    @property
    def rows(self) -> int:
        return sum(len(n) for n in self._ns)

    def add(self, ns: np.ndarray, columns: np.ndarray) -> None:
        """`ns`: times (int64 ns) of n rows; `columns`: entities × n (kept, not copied)."""
        if columns.shape != (self.entities, len(ns)):
            raise ValueError(f"columns {columns.shape}, expected {(self.entities, len(ns))}")
        if len(ns):
            self._ns.append(ns)
            self._cols.append(columns)

    def complete(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(times, entities × rows) of every window that a later row has closed; the rows of
        the last window stay held."""
        return self._take(everything=False)

    def drain(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Every held row, window by window (a layout change or the end of the stream)."""
        return self._take(everything=True)

    def _take(self, everything: bool) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        if not self._ns:
            return iter(())
        ns = np.concatenate(self._ns) if len(self._ns) > 1 else self._ns[0]
        cols = np.concatenate(self._cols, axis=1) if len(self._cols) > 1 else self._cols[0]
        window = ns // self._window_ns
        if everything:
            cut = len(ns)
        else:  # the rows from the last change of window on are the open window's
            changes = np.flatnonzero(window != window[-1])
            cut = int(changes[-1]) + 1 if changes.size else 0
        self._ns = [ns[cut:]] if cut < len(ns) else []
        self._cols = [cols[:, cut:]] if cut < len(ns) else []
        if cut == 0:
            return iter(())
        bounds = [0, *(np.flatnonzero(np.diff(window[:cut])) + 1).tolist(), cut]
        return ((ns[a:b], cols[:, a:b]) for a, b in itertools.pairwise(bounds))


def thin(values: np.ndarray) -> np.ndarray:
    """Which rows of one entity's window to keep: the first and last of every run of equal
    values (NaN equal to NaN), so holding each kept value gives back every row."""
    n = len(values)
    keep = np.ones(n, dtype=bool)
    if n > 2:
        same = (values[1:] == values[:-1]) | (np.isnan(values[1:]) & np.isnan(values[:-1]))
        keep[1:-1] = ~(same[:-1] & same[1:])
    return keep


def held(times_s: np.ndarray, values: np.ndarray, at_s: np.ndarray) -> np.ndarray:
    """The value each kept row holds at the times `at_s` (NaN before the first): the reader's
    inverse of `thin`."""
    order = np.argsort(times_s, kind="stable")
    t, v = np.asarray(times_s)[order], np.asarray(values)[order]
    i = np.searchsorted(t, at_s, side="right") - 1
    out = np.where(i >= 0, v[np.clip(i, 0, None)], np.nan)
    return out


SAMPLE, MAX, MIN = 0, 1, 2

#: what one row of `every` ticks keeps of a column, by its leaf: the last tick's value
#: (SAMPLE), or the worst over the ticks it stands for (the loop's slowest tick, the most
#: estimator iterations, a QP that failed once)
REDUCE = {"tick_us": MAX, "period_us": MAX, "iterations": MAX, "tau_unmet": MAX, "tick": MAX,
          "converged": MIN, "qp_ok": MIN}


class Extremes:
    """The control side's reduction of `every` ticks to one row (`Recorder.end_tick`).

    Only the tick that ends a group of `every` is recorded, so the loop computes a whole row
    once per group; the few MAX/MIN columns are folded in on every tick (NaN ignored).
    """

    def __init__(self, every: int) -> None:
        self.every = max(1, int(every))
        self.phase = 0  # ticks of the current group before this one
        self._version = -1
        self._max_cols = self._min_cols = np.zeros(0, dtype=np.intp)
        self._max = self._min = np.zeros(0)

    @property
    def records_next(self) -> bool:
        return self.phase == self.every - 1

    @property
    def open_group(self) -> bool:
        """Ticks folded that no row holds yet (the stream ends mid-group: `Recorder.close`)."""
        return self.phase > 0

    def take(self, row: np.ndarray, version: int, schema: Callable[[], Any],
             last: bool = False) -> bool:
        """Fold this tick's complete `row` in; True on the tick that is recorded (its row then
        holds the group's extremes; `last`: the stream ends, so this one is). `version`/
        `schema`: the column layout (a new one starts the fold afresh)."""
        if self.every == 1:
            return True
        if version != self._version:
            self._version = version
            how = [(c, REDUCE.get(p.rsplit("/", 1)[-1], SAMPLE)) for c, p in schema()]
            self._max_cols = np.array([c for c, h in how if h == MAX], dtype=np.intp)
            self._min_cols = np.array([c for c, h in how if h == MIN], dtype=np.intp)
            self._max = np.full(len(self._max_cols), np.nan)
            self._min = np.full(len(self._min_cols), np.nan)
        mx, mn = self._max_cols, self._min_cols
        if self.phase < self.every - 1 and not last:
            self.phase += 1
            np.fmax(self._max, row[mx], out=self._max)
            np.fmin(self._min, row[mn], out=self._min)
            return False
        self.phase = 0
        row[mx] = np.fmax(self._max, row[mx])
        row[mn] = np.fmin(self._min, row[mn])
        self._max.fill(np.nan)
        self._min.fill(np.nan)
        return True
