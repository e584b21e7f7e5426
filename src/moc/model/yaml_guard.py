"""Load one YAML document safely: bounded before any Python object is built.

yaml.safe_load refuses unsafe tags but not expensive documents: 435 bytes of nested aliases
(the "billion laughs") expand to 10^7 nodes for whoever walks the result, deep nesting or a
self-referencing alias (`a: &x [*x]`) ends in RecursionError, and some scalars the grammar
allows make the constructor raise ValueError (month 13, a 5000-digit integer). So one pass
over the parser's events first counts nodes with aliases expanded (from each anchor's
finished size, never by expanding), aliases, depth and documents, and stops as soon as a
bound of the ModelLimits is crossed; only then is the document built.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import yaml

from moc.errors import ModelFormatError
from moc.model.limits import ModelLimits

# libyaml's parser when PyYAML has it (same documents, ~10x faster: a server validates every
# upload's YAML); the pure-Python one otherwise.
_SafeLoader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

_OPEN = frozenset([yaml.SequenceStartEvent, yaml.MappingStartEvent])
_CLOSE = frozenset([yaml.SequenceEndEvent, yaml.MappingEndEvent])
_NODES = "document has more than {} nodes (aliases expanded)"


class NodeBudget:
    """YAML nodes a whole model may have (each document is charged before it is built)."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.used = 0

    def charge(self, file: str, nodes: int) -> None:
        """Count a document's nodes; refuse the file that takes the model over the limit."""
        self.used += nodes
        if self.used > self.limit:
            raise ModelFormatError(
                f"{file}: its {nodes} YAML nodes take the model's YAML to {self.used} nodes, "
                f"over the {self.limit}-node limit of a model"
            )


def load_document(
    file: str, data: bytes, limits: ModelLimits, budget: NodeBudget | None = None
) -> object:
    """The single YAML document in data as plain Python objects, checked against limits first
    (and charged to a model's budget when one is given)."""
    if len(data) > limits.max_yaml_bytes:
        raise ModelFormatError(
            f"{file}: YAML file is {len(data)} bytes, over the {limits.max_yaml_bytes}-byte limit"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ModelFormatError(
            f"{file}: not UTF-8 text ({error.reason} at byte {error.start})"
        ) from None
    nodes = check_events(file, text, limits)
    if budget is not None:
        budget.charge(file, nodes)
    try:
        return yaml.load(text, Loader=_SafeLoader)
    except yaml.YAMLError as error:
        raise _invalid(file, error) from None
    except (ValueError, OverflowError) as error:
        # A scalar the grammar allows but int()/datetime() refuse, e.g. 2025-13-45.
        problem = str(error).split(";")[0]
        raise ModelFormatError(
            f"{file}: invalid YAML: a value cannot be read ({problem})"
        ) from None


def check_events(file: str, text: str, limits: ModelLimits) -> int:
    """Refuse text if its document is too large, deep or aliased, or there is more than one;
    its node count (aliases expanded)."""
    max_nodes = limits.max_yaml_nodes
    # Expanded node count of each open collection, outermost first, above a bottom entry for
    # the stream itself (so there is always a parent to add a finished node to).
    open_sizes = [0]
    open_anchors: list[str | None] = [None]
    finished: dict[str, int] = {}  # anchor -> expanded node count of its finished node
    nodes = aliases = documents = 0
    # Dispatch on the exact event class: this loop runs once per event of every YAML read.
    scalar, alias, opening, closing = yaml.ScalarEvent, yaml.AliasEvent, _OPEN, _CLOSE
    events: Iterator[Any] = yaml.parse(text, Loader=_SafeLoader)
    try:
        for event in events:
            kind = type(event)
            if kind is scalar:
                nodes += 1
                open_sizes[-1] += 1
                if event.anchor is not None:
                    finished[event.anchor] = 1
                if nodes > max_nodes:
                    raise _over(file, event, _NODES, max_nodes, "node")
            elif kind in opening:
                nodes += 1
                if nodes > max_nodes:
                    raise _over(file, event, _NODES, max_nodes, "node")
                if len(open_sizes) > limits.max_yaml_depth:
                    raise _over(
                        file,
                        event,
                        "nesting is deeper than {} levels",
                        limits.max_yaml_depth,
                        "level",
                    )
                open_sizes.append(1)
                open_anchors.append(event.anchor)
            elif kind in closing:
                size = open_sizes.pop()
                anchor = open_anchors.pop()
                open_sizes[-1] += size  # its nodes were counted in nodes as they came
                if anchor is not None:
                    finished[anchor] = size
            elif kind is alias:
                aliases += 1
                if aliases > limits.max_yaml_aliases:
                    raise _over(
                        file,
                        event,
                        "document has more than {} aliases",
                        limits.max_yaml_aliases,
                        "alias",
                    )
                size = finished.get(event.anchor or "", 0)
                if not size:
                    # An alias inside its own anchor's node is a cycle (RecursionError later).
                    raise ModelFormatError(
                        f"{file}: YAML alias *{event.anchor}{_at(event)} refers to an anchor "
                        "that is not defined or not finished (a self-referencing alias)"
                    )
                nodes += size
                open_sizes[-1] += size
                if nodes > max_nodes:
                    raise _over(file, event, _NODES, max_nodes, "node")
            elif kind is yaml.DocumentStartEvent:
                documents += 1
                if documents > 1:
                    raise ModelFormatError(f"{file}: YAML holds more than one document{_at(event)}")
    except yaml.YAMLError as error:
        raise _invalid(file, error) from None
    return nodes


def _at(event: yaml.Event) -> str:
    mark = event.start_mark
    return "" if mark is None else f" at line {mark.line + 1}, column {mark.column + 1}"


def _over(file: str, event: yaml.Event, what: str, limit: int, unit: str) -> ModelFormatError:
    return ModelFormatError(
        f"{file}: YAML {what.format(limit)}{_at(event)}, over the {limit}-{unit} limit"
    )


def _invalid(file: str, error: yaml.YAMLError) -> ModelFormatError:
    where = ""
    mark = getattr(error, "problem_mark", None)
    if mark is not None:
        where = f" at line {mark.line + 1}, column {mark.column + 1}"
    problem = getattr(error, "problem", None) or str(error).splitlines()[0]
    return ModelFormatError(f"{file}: invalid YAML{where}: {problem}")
