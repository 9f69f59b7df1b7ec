"""Reading and parsing the YAML and JSON files users give us, with one set of error messages.

Train specs, fleet files, map_server YAML, GeoJSON layouts and plan files
all come through here, so every one of them reports an unreadable file, bad
UTF-8, a syntax error (with line and column), an over-long integer or absurd
nesting in the same words, as the caller's own error class.
"""

from __future__ import annotations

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
        return yaml.safe_load(text)
    except (yaml.YAMLError, ValueError, RecursionError) as exc:
        raise error(f"is not valid {name} ({yaml_problem(exc)})", source=source, field=field) from None
