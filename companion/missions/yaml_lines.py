"""YAML with line numbers: parse a mission into plain data and the line of every key and item.

    data, lines = compose_with_lines(text)      # raises DuplicateKeyError, yaml.YAMLError
    lines[("tasks", 3, "thresholds")]           # 1-based line of that key
    line_of(lines, ("tasks", 3, "gain"))        # the nearest enclosing key's line when absent

Unlike ``yaml.safe_load`` a key given twice in one mapping is an error (PyYAML keeps the last
one silently); keys brought in by YAML merge keys (``<<: *anchor``) may be overridden, as in
PyYAML. Paths are tuples of mapping keys and list indices, printed ``tasks[3].thresholds``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import yaml

from companion.errors import CompanionError

__all__ = ["DataPath", "DuplicateKeyError", "compose_with_lines", "fmt_path", "line_of"]

DataPath = tuple[str | int, ...]


class DuplicateKeyError(CompanionError, ValueError):
    """A mapping gives ``key`` twice: at ``line`` and first at ``first`` (1-based lines)."""

    def __init__(self, key: str, line: int, first: int) -> None:
        self.key, self.line, self.first = key, line, first
        super().__init__(f"{key}: duplicate key at line {line} (first at line {first})")


def compose_with_lines(text: str) -> tuple[Any, dict[DataPath, int]]:
    """Parse YAML into plain Python data and the line (1-based) of every key and list item."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        lines: dict[DataPath, int] = {(): 1}

        def build(n: yaml.Node, path: DataPath) -> Any:
            if isinstance(n, yaml.MappingNode):
                explicit = {id(kn) for kn, _ in n.value if kn.tag != "tag:yaml.org,2002:merge"}
                loader.flatten_mapping(n)  # YAML merge keys (<<: *anchor), as safe_load does
                out: dict[Any, Any] = {}
                from_merge: set[Any] = set()
                for kn, vn in n.value:
                    key = loader.construct_object(kn, deep=True)
                    if not isinstance(key, str | int | float | bool) or key is None:
                        key = str(key)
                    if key in out and key not in from_merge:
                        # two explicit keys (merged ones come first and are overridden, as in PyYAML)
                        raise DuplicateKeyError(fmt_path(path + (key,)), kn.start_mark.line + 1, lines[path + (key,)])
                    from_merge.discard(key)
                    if id(kn) not in explicit:
                        from_merge.add(key)
                    lines[path + (key,)] = kn.start_mark.line + 1
                    out[key] = build(vn, path + (key,))
                return out
            if isinstance(n, yaml.SequenceNode):
                items = []
                for i, item in enumerate(n.value):
                    lines[path + (i,)] = item.start_mark.line + 1
                    items.append(build(item, path + (i,)))
                return items
            return loader.construct_object(n, deep=True)

        data = None if node is None else build(node, ())
        return data, lines
    finally:
        loader.dispose()


def fmt_path(path: Iterable[str | int]) -> str:
    """``("tasks", 3, "gain")`` -> ``"tasks[3].gain"``."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


def line_of(lines: dict[DataPath, int], path: DataPath) -> int:
    """The line of ``path``, or of its nearest ancestor that is in the file (1 at worst)."""
    for k in range(len(path), -1, -1):
        if path[:k] in lines:
            return lines[path[:k]]
    return 1
