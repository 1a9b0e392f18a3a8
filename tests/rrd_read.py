"""Reading a recording back with `rerun.chunk.RrdReader`: series, values, blueprint views.

The writer stores the recorder's columns that share a plot as the instances
of one entity (`paths.series`), and of a run of equal values only its first
and last row (`batches.thin`). These helpers undo both, from what the file
says: each entity's static `dwd_columns` names its instances.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from runtime.recording.batches import held

#: (view class, name, origin) the default blueprint must hold for tests/recording_session.py
EXPECTED_VIEWS = {
    ("TimeSeries", "shoulder (rad)", "/rigid_arm/joints/shoulder"),
    ("TimeSeries", "elbow error (rad)", "/rigid_arm/joints/elbow"),
    ("TimeSeries", "close (m)", "/parallel_gripper/joints/close"),
    ("TimeSeries", "w_b tension (N)", "/rigid_arm/wires/w_b"),
    ("TimeSeries", "w_close length (m)", "/parallel_gripper/wires/w_close"),
    ("TimeSeries", "w_a residual (m)", "/rigid_arm/wires/w_a"),
    ("TimeSeries", "m4 torque (N·m)", "/motors/m4"),
    ("TimeSeries", "m2 temperature (°C)", "/motors/m2"),
    ("TimeSeries", "m1 velocity (rad/s)", "/motors/m1"),
    ("TimeSeries", "estimator residual (m)", "/rigid_arm/estimator"),
    ("TimeSeries", "estimator iterations", "/rigid_arm/estimator"),
    ("TimeSeries", "unmet torque (N·m)", "/parallel_gripper/qp"),
    ("StateTimeline", "phases and states", "/"),
    ("3D", "3D (m)", "/world"),
    ("TimeSeries", "loop timing (µs)", "/loop"),
    ("TextLog", "log", "/log"),
}


def _columns(reader: RrdReader) -> dict[str, list[str]]:
    """entity -> the recorder columns its instances are, from its static `dwd_columns`."""
    out = {}
    for chunk in reader.stream().to_chunks():
        if not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        key = next((n for n in batch.schema.names if n.endswith("dwd_columns")), None)
        if key is not None:
            names = batch.column(key).to_pylist()[-1]
            out[chunk.entity_path] = [f"{chunk.entity_path.rsplit('/', 1)[0]}/{n}"
                                      if not chunk.entity_path.endswith("/units")
                                      else f"{chunk.entity_path}/{n}" for n in names]
    return out


def read_series(path: Path, timeline: str = "sim_time") -> dict[str, tuple[np.ndarray,
                                                                            np.ndarray]]:
    """recorder column -> (times s, values) of the rows the file keeps, in time order."""
    reader = RrdReader(path)
    columns = _columns(reader)
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    for chunk in reader.stream().to_chunks():
        if chunk.is_static or chunk.entity_path not in columns:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "Scalars:scalars" not in names:
            continue
        times = batch.column(names.index(timeline)).cast(pa.int64()).to_numpy() / 1e9
        values = np.array(batch.column(names.index("Scalars:scalars")).to_pylist(), float)
        for k, col in enumerate(columns[chunk.entity_path]):
            parts[col].append((times, values[:, k]))
    out = {}
    for col, got in parts.items():
        t = np.concatenate([a for a, _ in got])
        v = np.concatenate([b for _, b in got])
        order = np.argsort(t, kind="stable")
        out[col] = (t[order], v[order])
    return out


def read_scalars(path: Path, column: str, timeline: str = "sim_time") -> dict[float, float]:
    """time (s) -> value of the kept rows of one recorder column."""
    t, v = read_series(path, timeline).get(column, (np.zeros(0), np.zeros(0)))
    return dict(zip(t.tolist(), v.tolist(), strict=True))


def values_at(series: tuple[np.ndarray, np.ndarray], times_s: np.ndarray) -> np.ndarray:
    """The column's value at every given tick (each kept row held until the next; a tick's
    time is read back from whole nanoseconds, hence the 1 ns of slack)."""
    return held(series[0], series[1], np.asarray(times_s, float) + 1e-9)


def read_rows(path: Path) -> dict[str, int]:
    """Temporal rows per entity in the file (static rows left out)."""
    rows: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    return dict(rows)


def read_components(path: Path, entity: str, component: str) -> list[tuple[float | None,
                                                                           object]]:
    """(time s or None for static, value) of one component of one entity, in file order."""
    out = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        values = batch.column(component).to_pylist()
        if chunk.is_static or "sim_time" not in batch.schema.names:
            out += [(None, v) for v in values]
        else:
            times = batch.column("sim_time").cast(pa.int64()).to_numpy() / 1e9
            out += list(zip(times.tolist(), values, strict=True))
    return out


def blueprint_views(path: Path) -> set[tuple[str, str, str]]:
    """(class, name, origin) of every view in the file's fullest blueprint (a finished
    recording has one; a .rbl is one)."""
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


def view_contents(path: Path, name: str) -> list[str]:
    """The content queries of the view called `name` in the file's fullest blueprint."""
    reader = RrdReader(path)
    best: list[str] = []
    for store in reader.blueprints():
        ids, queries = set(), {}
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            if "ViewBlueprint:display_name" in batch.schema.names and \
                    batch.column("ViewBlueprint:display_name").to_pylist()[-1] == [name]:
                ids.add(chunk.entity_path)
            if chunk.entity_path.endswith("/ViewContents"):
                queries[chunk.entity_path.removesuffix("/ViewContents")] = \
                    batch.column("ViewContents:query").to_pylist()[-1]
        found = [q for i in ids for q in queries.get(i, [])]
        best = found if len(found) > len(best) else best
    return best


def read_properties(path: Path) -> dict[str, dict[str, object]]:
    """The recording's properties: name -> {key: value} (the last sent of each)."""
    out: dict[str, dict[str, object]] = defaultdict(dict)
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.entity_path.startswith("/__properties/"):
            continue
        name = chunk.entity_path.removeprefix("/__properties/")
        batch = chunk.to_record_batch()
        for key in batch.schema.names:
            if key.startswith("rerun.") or key.startswith("RecordingInfo"):
                continue
            value = batch.column(key).to_pylist()[-1]
            out[name][key] = value[0] if isinstance(value, list) and len(value) == 1 else value
    return dict(out)
