"""Reading a session's `.rrd` back, as a person would get it: rows per entity and the text log.

For the fault suite and the soak: a recording "reads back whole" when rerun's
own reader (`rerun.chunk.RrdReader`, imported only here and only when asked)
opens it, every tick the loop observed is there, and the faults are in the
text log. A file cut short raises in the reader; that is reported, not raised.

Ticks are counted from `/loop/tick`, the tick's index: a recording keeps one
row per `record_every_ticks` (its `dwd` property), so the ticks are all there
when the indices (of a row's last tick) run in steps of at most that to the
last one.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

TICK_ENTITY = "/loop/tick"  # the index of each tick recorded
LOG_ENTITY = "/log"


@dataclass
class Readback:
    rows: dict[str, int] = field(default_factory=dict)  # temporal rows per entity
    log: list[str] = field(default_factory=list)  # the text log, in file order
    error: str | None = None  # the reader failed: the file is damaged or cut short
    tick_index: list[float] = field(default_factory=list)  # /loop/tick's values
    every: int = 1  # the recording's record_every_ticks

    @property
    def ticks(self) -> int:
        """Ticks the file holds whole: up to the first gap wider than `every` (0, 1, … n−1)."""
        idx = sorted(self.tick_index)
        if not idx or idx[0] >= self.every:  # a row of k ticks holds the last one's index
            return 0
        for a, b in itertools.pairwise(idx):
            if b - a > self.every:
                return int(a) + 1
        return int(idx[-1]) + 1

    def logged(self, text: str) -> bool:
        return any(text in line for line in self.log)


def read_back(path: Path) -> Readback:
    out = Readback()
    try:
        from rerun.chunk import RrdReader

        rows: dict[str, int] = defaultdict(int)
        for chunk in RrdReader(path).stream().to_chunks():
            if chunk.entity_path.startswith("/__properties/dwd"):  # static
                batch = chunk.to_record_batch()
                if "record_every_ticks" in batch.schema.names:
                    v = batch.column("record_every_ticks").to_pylist()[-1]
                    out.every = int(v[0] if isinstance(v, list) else v)
            if chunk.is_static:
                continue
            rows[chunk.entity_path] += chunk.num_rows
            if chunk.entity_path == TICK_ENTITY:
                batch = chunk.to_record_batch()
                column = batch.column(batch.schema.names.index("Scalars:scalars"))
                out.tick_index += [v[0] for v in column.to_pylist()]
            if chunk.entity_path == LOG_ENTITY:
                batch = chunk.to_record_batch()
                column = batch.column(batch.schema.names.index("TextLog:text"))
                out.log += [v[0] if isinstance(v, list) else str(v) for v in column.to_pylist()]
        out.rows = dict(rows)
    except Exception as exc:  # any reader failure is the finding, not a crash of the bench
        out.error = f"{type(exc).__name__}: {exc}"
    return out
