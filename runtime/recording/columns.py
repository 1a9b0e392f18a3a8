"""The control side's column table: which entity each column of a tick's row records.

Every recorded scalar is one column of one row per tick. A `ScalarBlock` owns
a contiguous range of columns, and its `row` is a view of that range in the
recorder's current-row array, so a loop fills a whole block with one numpy
assignment (`block.row[:] = q_hat`). Ranges stay where they are while the
block lives (a handle's `row` never moves); a retired block's range is reused.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from runtime.recording.paths import entity


class ScalarBlock:
    """Columns the loop fills each tick: `row` (a float64 view, NaN until written) or `set()`."""

    __slots__ = ("_retire", "paths", "row", "start")

    def __init__(self, paths: tuple[str, ...], start: int, row: np.ndarray,
                 retire: Callable[[ScalarBlock], None]) -> None:
        self.paths, self.start, self.row, self._retire = paths, start, row, retire

    def set(self, values: Sequence[float] | np.ndarray) -> None:
        self.row[...] = values

    def retire(self) -> None:
        """Stop recording these columns (the module was detached); the handle is dead after."""
        self._retire(self)

    def __repr__(self) -> str:
        return f"ScalarBlock({len(self.paths)} columns from {self.paths[0]})"


class ColumnTable:
    """First-fit allocation of column ranges in a fixed-width current row."""

    def __init__(self, max_columns: int) -> None:
        self.current = np.full(max_columns, np.nan)
        self._ranges: dict[int, tuple[int, tuple[str, ...]]] = {}  # start -> (length, paths)
        self._paths: set[str] = set()
        self.version = 0

    @property
    def width(self) -> int:
        """Columns a block must copy: up to the end of the last live range."""
        return max((s + n for s, (n, _) in self._ranges.items()), default=0)

    def allocate(self, prefix: str, names: Sequence[str]) -> tuple[int, tuple[str, ...]]:
        if isinstance(names, str) or not names:
            raise ValueError(f"scalars({prefix!r}, …): give a non-empty list of names")
        paths = tuple(entity(prefix, n) for n in names)
        dupes = sorted({p for p in paths if paths.count(p) > 1 or p in self._paths})
        if dupes:
            raise ValueError(f"already recorded: {', '.join(dupes)}")
        n = len(paths)
        start = self._first_fit(n)
        if start + n > len(self.current):
            raise ValueError(
                f"recording {n} more columns exceeds the recorder's {len(self.current)}; "
                "open it with a larger max_columns")
        self._ranges[start] = (n, paths)
        self._paths.update(paths)
        self.current[start : start + n] = np.nan
        self.version += 1
        return start, paths

    def release(self, start: int) -> None:
        n, paths = self._ranges.pop(start)
        self._paths.difference_update(paths)
        self.current[start : start + n] = np.nan
        self.version += 1

    def owns(self, start: int, paths: tuple[str, ...]) -> bool:
        """Whether the live range at `start` is the one recording `paths`."""
        return start in self._ranges and self._ranges[start][1] == paths

    def schema(self) -> tuple[tuple[int, str], ...]:
        """(column, entity path) of every live column, in column order."""
        return tuple((s + i, p) for s, (_, paths) in sorted(self._ranges.items())
                     for i, p in enumerate(paths))

    def _first_fit(self, n: int) -> int:
        at = 0
        for s, (length, _) in sorted(self._ranges.items()):
            if s - at >= n:
                return at
            at = s + length
        return at


def flat_view(source: np.ndarray, n: int, prefix: str) -> np.ndarray:
    """`source` as a 1-D view of n values (never a copy: the recorder must see its updates)."""
    if not isinstance(source, np.ndarray) or source.size != n:
        raise ValueError(f"scalars({prefix!r}): source must be an array of {n} values, got "
                         f"{getattr(source, 'shape', type(source).__name__)}")
    flat = source.reshape(-1)
    if not np.shares_memory(flat, source):
        raise ValueError(f"scalars({prefix!r}): source must be contiguous (a copy would not "
                         "see the loop's updates)")
    return flat
