"""Reading a session's `.rrd` back, as a person would get it: rows per entity and the text log.

For the fault suite and the soak: a recording "reads back whole" when rerun's
own reader (`rerun.chunk.RrdReader`, imported only here and only when asked)
opens it, every tick the loop observed has its row, and the faults are in the
text log. A file cut short raises in the reader; that is reported, not raised.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

TICK_ENTITY = "/loop/tick_us"  # one row per tick the session recorder observed
LOG_ENTITY = "/log"


@dataclass
class Readback:
    rows: dict[str, int] = field(default_factory=dict)  # temporal rows per entity
    log: list[str] = field(default_factory=list)  # the text log, in file order
    error: str | None = None  # the reader failed: the file is damaged or cut short

    @property
    def ticks(self) -> int:
        return self.rows.get(TICK_ENTITY, 0)

    def logged(self, text: str) -> bool:
        return any(text in line for line in self.log)


def read_back(path: Path) -> Readback:
    out = Readback()
    try:
        from rerun.chunk import RrdReader

        rows: dict[str, int] = defaultdict(int)
        for chunk in RrdReader(path).stream().to_chunks():
            if chunk.is_static:
                continue
            rows[chunk.entity_path] += chunk.num_rows
            if chunk.entity_path == LOG_ENTITY:
                batch = chunk.to_record_batch()
                column = batch.column(batch.schema.names.index("TextLog:text"))
                out.log += [v[0] if isinstance(v, list) else str(v) for v in column.to_pylist()]
        out.rows = dict(rows)
    except Exception as exc:  # any reader failure is the finding, not a crash of the bench
        out.error = f"{type(exc).__name__}: {exc}"
    return out
