"""Reading a recording back with `rerun.chunk.RrdReader`: rows, values, blueprint views."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pyarrow as pa
from rerun.chunk import RrdReader

#: (view class, name, origin) the default blueprint must hold for tests/recording_session.py
EXPECTED_VIEWS = {
    ("TimeSeries", "shoulder", "/rigid_arm/joints/shoulder"),
    ("TimeSeries", "elbow", "/rigid_arm/joints/elbow"),
    ("TimeSeries", "close", "/parallel_gripper/joints/close"),
    ("TimeSeries", "w_b tension", "/rigid_arm/wires/w_b"),
    ("TimeSeries", "w_close length", "/parallel_gripper/wires/w_close"),
    ("TimeSeries", "m4 torque", "/motors/m4"),
    ("TimeSeries", "m2 temperature", "/motors/m2"),
    ("TimeSeries", "estimator", "/rigid_arm/estimator"),
    ("TimeSeries", "tension QP", "/parallel_gripper/qp"),
    ("StateTimeline", "rigid_arm state", "/rigid_arm/state"),
    ("StateTimeline", "parallel_gripper state", "/parallel_gripper/state"),
    ("3D", "3D", "/world"),
    ("TimeSeries", "loop timing", "/loop"),
    ("TextLog", "log", "/log"),
}


def read_rows(path: Path) -> dict[str, int]:
    """Temporal rows per entity of the file's recording (static rows left out)."""
    rows: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    return dict(rows)


def read_scalars(path: Path, entity: str, timeline: str = "sim_time") -> dict[float, float]:
    """time (s) -> value of one scalar entity."""
    out = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "Scalars:scalars" not in names:
            continue
        times = batch.column(names.index(timeline)).cast(pa.int64()).to_numpy()
        values = batch.column(names.index("Scalars:scalars")).to_pylist()
        out.update({t / 1e9: v[0] for t, v in zip(times, values, strict=True)})
    return out


def blueprint_views(path: Path) -> set[tuple[str, str, str]]:
    """(class, name, origin) of every view in the file's fullest blueprint.

    A session sends a new blueprint as modules come, each covering every module so far: the
    last one sent (the viewer's active one) is the one with the most views.
    """
    reader = RrdReader(path)
    return max((_views(reader, store) for store in reader.blueprints()), key=len)


def _views(reader: RrdReader, store: object) -> set[tuple[str, str, str]]:
    views: dict[str, dict[str, str]] = defaultdict(dict)
    for chunk in reader.stream(store=store).to_chunks():
        if not chunk.entity_path.startswith("/view/") or chunk.entity_path.count("/") != 2:
            continue
        batch = chunk.to_record_batch()
        for key in ("ViewBlueprint:class_identifier", "ViewBlueprint:display_name",
                    "ViewBlueprint:space_origin"):
            if key in batch.schema.names:
                views[chunk.entity_path][key] = batch.column(key).to_pylist()[-1][0]
    return {(v["ViewBlueprint:class_identifier"], v.get("ViewBlueprint:display_name", ""),
             v["ViewBlueprint:space_origin"]) for v in views.values()}
