"""Reading and parsing the YAML and JSON files users give us, with one set of error messages.

Train specs, fleet files, map_server YAML, GeoJSON layouts and plan files
all come through here, so every one of them reports an unreadable file, bad
UTF-8, a syntax error (with line and column), an over-long integer or absurd
nesting in the same words, as the caller's own error class.

YAML aliases (``*name``) are refused: an alias shares a node instead of
copying it, so a file of a few hundred bytes can stand for a tree of billions
of leaves ("billion laughs"). Loading it is cheap, but anything that walks
the result (a message showing a value, a comparison, JSON encoding) expands
it: one such ``mode:`` in a map YAML held a worker for over a minute and
4 GB. None of our formats needs anchors or aliases.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any, Literal

from trailerplan.errors import InvalidInputError, shown, yaml_problem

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
    except _AliasRefused as exc:
        where = exc.mark
        at = f" (line {where.line + 1}, column {where.column + 1})" if where is not None else ""
        raise error(
            f"YAML aliases (*{exc.anchor}) are not allowed{at}",
            source=source,
            field=_join(field, exc.path),
        ) from None
    except (yaml.YAMLError, ValueError, RecursionError) as exc:
        raise error(f"is not valid {name} ({yaml_problem(exc)})", source=source, field=field) from None


class _AliasRefused(Exception):
    """An alias met while composing: its anchor's name, where it stands, and the dotted path to it."""

    def __init__(self, anchor: str, mark: Any, path: str | None):
        # Anchor names are printable and unspaced, but of any length.
        self.anchor = anchor if len(anchor) <= 40 else anchor[:37] + "..."
        self.mark = mark
        self.path = path
        super().__init__(self.anchor)


def _join(*parts: str | None) -> str | None:
    out = ""
    for part in parts:
        if part:
            out += part if part.startswith("[") or not out else "." + part
    return out or None


@functools.cache
def _loader() -> type:
    """PyYAML's safe loader, refusing aliases and keeping the path to each node for the message.

    Built on first use, like the ``import yaml`` above, so that importing this module does not
    import PyYAML.
    """
    import yaml
    from yaml.nodes import Node, ScalarNode

    class Loader(yaml.SafeLoader):
        def __init__(self, stream: str) -> None:
            super().__init__(stream)
            self.path: list[str] = []

        def compose_node(self, parent: Node | None, index: Any) -> Node | None:
            # ``index`` is a sequence item's position, a mapping value's key node, or
            # None for a key itself and for the document.
            if isinstance(index, int):
                self.path.append(f"[{index}]")
            elif isinstance(index, ScalarNode):
                key = str(index.value)
                self.path.append(key if len(key) <= 40 and key.isprintable() else shown(key))
            else:
                self.path.append("?" if isinstance(index, Node) else "")
            try:
                if self.check_event(yaml.AliasEvent):
                    event = self.peek_event()
                    raise _AliasRefused(str(event.anchor), event.start_mark, _join(*self.path))
                return super().compose_node(parent, index)
            finally:
                self.path.pop()

    return Loader
