"""Reading and parsing the YAML and JSON files users give us, with one set of error messages.

Train specs, fleet files, map_server YAML, GeoJSON layouts and plan files
all come through here, so every one of them reports an unreadable file, bad
UTF-8, a syntax error (with line and column), an over-long integer or absurd
nesting in the same words, as the caller's own error class.

YAML aliases (``*name``) share a node instead of copying it, so a file of a
few hundred bytes can stand for a tree of billions of leaves ("billion
laughs"). Loading it is cheap, but anything that walks the result (a message
showing a value, a comparison, JSON encoding) expands it: one such ``mode:``
in a map YAML held a worker for over a minute and 4 GB. So a document may use
aliases (``yaml.dump`` writes them for shared lists) only while it stands for
at most :data:`MAX_YAML_VALUES` values with every alias copied out; the count
costs each shared node once, so it is as cheap as the load.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any, Literal

from trailerplan.errors import InvalidInputError, yaml_problem

__all__ = ["parse_text", "read_bytes"]


def read_bytes(path: str | Path, error: type[InvalidInputError]) -> bytes:
    """The bytes of a file, or ``error("cannot read file (...)", source=path)``."""
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise error(f"cannot read file ({exc.strerror})", source=str(path)) from None


def parse_text(
    raw: bytes | str,
    fmt: Literal["json", "yaml"],
    error: type[InvalidInputError],
    *,
    source: str | None,
    field: str | None = None,
    label: str | None = None,
) -> Any:
    """Parse JSON or YAML (a superset of JSON) text.

    Args:
        raw: The text, or its UTF-8 bytes.
        fmt: ``json`` or ``yaml``.
        error: The error class to raise (``InvalidMapError``, ``InvalidTrainError``, ...).
        source: File or request part named in the message.
        field: Field named in the message, if any.
        label: How the format is named in the message (default ``JSON``/``YAML``).

    >>> from trailerplan.errors import InvalidRequestError
    >>> parse_text(b"a: [1, 2", "yaml", InvalidRequestError, source="f.yaml")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
      ...
    trailerplan.errors.InvalidRequestError: f.yaml: is not valid YAML (line 1, column 9: expected ',' ...)
    """
    name = label or fmt.upper()
    try:
        text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
    except UnicodeDecodeError:
        raise error("is not UTF-8 text", source=source, field=field) from None
    if fmt == "json":
        try:
            return json.loads(text)
        except (ValueError, RecursionError) as exc:  # JSONDecodeError, over-long integers, deep nesting
            raise error(f"is not valid {name} ({yaml_problem(exc)})", source=source, field=field) from None
    import yaml

    try:
        return yaml.load(text, Loader=_loader())
    except _TooLarge:
        raise error(
            f"its YAML aliases (*name) expand it to over {MAX_YAML_VALUES} values",
            source=source,
            field=field,
        ) from None
    except (yaml.YAMLError, ValueError, RecursionError) as exc:
        raise error(f"is not valid {name} ({yaml_problem(exc)})", source=source, field=field) from None


# Most values a YAML document may stand for once its aliases are expanded: far more than any
# train, fleet or map file of ours holds, far less than a "billion laughs" expands to.
MAX_YAML_VALUES = 200_000


class _TooLarge(Exception):
    """A document whose aliases expand past :data:`MAX_YAML_VALUES` values."""


@functools.cache
def _loader() -> type:
    """PyYAML's safe loader, refusing a document whose aliases expand it past a budget.

    Built on first use, like the ``import yaml`` above, so that importing this module does not
    import PyYAML.
    """
    import yaml
    from yaml.nodes import MappingNode, Node, SequenceNode

    class Loader(yaml.SafeLoader):
        def get_single_node(self) -> Node | None:
            node = super().get_single_node()
            if node is not None and _expanded(node, MappingNode, SequenceNode) > MAX_YAML_VALUES:
                raise _TooLarge
            return node

    return Loader


def _expanded(root: Any, mapping: type, sequence: type) -> int:
    """How many values a node graph stands for with every alias copied out (a shared node costed once)."""
    size: dict[int, int] = {}
    stack: list[tuple[Any, bool]] = [(root, False)]
    node: Any
    while stack:
        node, done = stack.pop()
        if id(node) in size:
            continue
        value: Any = node.value  # every node has one: a scalar's text, or its children
        if isinstance(node, mapping):
            children = [c for pair in value for c in pair]
        elif isinstance(node, sequence):
            children = list(value)
        else:
            size[id(node)] = 1
            continue
        if done:
            size[id(node)] = min(1 + sum(size[id(c)] for c in children), MAX_YAML_VALUES + 1)
        elif any(id(c) not in size for c in children):
            stack.append((node, True))
            stack.extend((c, False) for c in children if id(c) not in size)
        else:
            size[id(node)] = min(1 + sum(size[id(c)] for c in children), MAX_YAML_VALUES + 1)
    return size[id(root)]
