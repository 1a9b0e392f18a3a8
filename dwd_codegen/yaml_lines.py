"""YAML loading that remembers the line of every key and list item, for error messages.

A problem found by key path (`wires[1].path[2].link`) is reported with the
line it stands on, so an editor can jump to it.
"""

from __future__ import annotations

import re
from typing import Any

import yaml


class LineDict(dict):
    """A mapping that knows the 1-based line of each of its keys."""

    lines: dict[Any, int]


class LineList(list):
    """A sequence that knows the 1-based line of each of its items."""

    lines: list[int]


class _Loader(yaml.SafeLoader):
    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> LineDict:
        data = LineDict(super().construct_mapping(node, deep=True))
        data.lines = {self.construct_object(k, deep=True): k.start_mark.line + 1
                      for k, _ in node.value}
        return data

    def construct_sequence(self, node: yaml.SequenceNode, deep: bool = False) -> LineList:
        data = LineList(super().construct_sequence(node, deep=True))
        data.lines = [item.start_mark.line + 1 for item in node.value]
        return data


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                        _Loader.construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG,
                        _Loader.construct_sequence)

_TOKEN = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def load(raw: bytes | str) -> Any:
    """yaml.safe_load, with line numbers kept on every mapping and sequence."""
    return yaml.load(raw, Loader=_Loader)  # a SafeLoader subclass: no arbitrary objects


def line_of(data: Any, path: str) -> int | None:
    """The line of the deepest part of `path` that exists in `data`."""
    line = None
    node = data
    for name, index in _TOKEN.findall(path):
        if index and isinstance(node, LineList) and int(index) < len(node):
            line, node = node.lines[int(index)], node[int(index)]
        elif name and isinstance(node, LineDict) and name in node:
            line, node = node.lines.get(name, line), node[name]
        else:
            break
    return line
