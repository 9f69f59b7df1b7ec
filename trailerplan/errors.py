"""The project's one error tree, and the one place it maps to HTTP and exit codes.

Every layer raises these (``kinematics`` included: this module imports
nothing of ours). The service turns them into HTTP answers through
:func:`http_status`, the CLI into exit codes through :func:`exit_code`.

::

    PlanningError                      base of everything we raise on purpose
    ├── InvalidInputError (ValueError) a request that can never succeed as given    422 / exit 2
    │   ├── InvalidMapError            a map file or layout that cannot be used
    │   ├── InvalidTrainError          a train spec that is malformed or impossible
    │   ├── InvalidRequestError        poses, options, references, fleet files, output paths
    │   ├── StartInCollision           the start pose touches the map or itself
    │   └── GoalInCollision            the goal pose touches the map or lies off it
    └── NoPathFound                    the search ended without a solution          200 no_path / exit 1
        └── PlanningTimeout (TimeoutError)   ... because its time ran out

Every ``InvalidInputError`` carries ``field`` (a dotted path such as
``trailers[1].link_length``) and ``source`` (a file name, or ``None``) so the
message names what is wrong and where:

>>> err = InvalidTrainError("must be positive, got -1.0", field="trailers[0].link_length", source="t.yaml")
>>> str(err)
't.yaml: trailers[0].link_length: must be positive, got -1.0'
>>> exit_code(err), http_status(err)
(2, 422)

A ``NoPathFound`` says why the search stopped, how much it tried and how
close it came:

>>> NoPathFound("no path within the time limit of 5 s", cause="time_limit", motions=120, closest_m=3.2).cause
'time_limit'
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

__all__ = [
    "MAX_LABEL",
    "ErrorInfo",
    "GoalInCollision",
    "InvalidInputError",
    "InvalidMapError",
    "InvalidRequestError",
    "InvalidTrainError",
    "NoPathFound",
    "PlanningError",
    "PlanningTimeout",
    "StartInCollision",
    "check_label",
    "closest",
    "error_info",
    "exit_code",
    "http_status",
    "shown",
    "suggest",
    "unknown",
    "yaml_problem",
]


class PlanningError(Exception):
    """Base class of every error trailerplan raises on purpose."""


class InvalidInputError(PlanningError, ValueError):
    """An input that can never succeed as given.

    Args:
        problem: What is wrong, in words a user understands.
        field: Dotted path of the offending field, if there is one.
        source: The file (or request part) the field came from.
    """

    def __init__(self, problem: str, *, field: str | None = None, source: str | None = None):
        self.problem = problem
        self.field = field
        self.source = source
        super().__init__(self._compose())

    def _compose(self) -> str:
        where = ": ".join(p for p in (self.source, self.field) if p)
        return f"{where}: {self.problem}" if where else self.problem


class InvalidMapError(InvalidInputError):
    """A map file or layout that cannot be loaded or is too large."""


class InvalidTrainError(InvalidInputError):
    """A train spec that is malformed or physically impossible."""


class InvalidRequestError(InvalidInputError):
    """A pose, option, reference path, fleet file or output path that is malformed."""


class StartInCollision(InvalidInputError):
    """The start pose puts a vehicle into an obstacle, off the map or into another vehicle."""

    def __init__(self, problem: str, *, vehicle: int | None = None, field: str | None = "start"):
        self.vehicle = vehicle
        super().__init__(problem, field=field)


class GoalInCollision(InvalidInputError):
    """The goal pose puts the tractor into an obstacle or off the map."""

    def __init__(self, problem: str, *, vehicle: int | None = None, field: str | None = "goal"):
        self.vehicle = vehicle
        super().__init__(problem, field=field)


class NoPathFound(PlanningError):
    """The search ended without reaching the goal.

    Attributes:
        cause: ``time_limit``, ``cancelled``, ``search_failed`` or ``unreachable`` (no way to
            the goal on the eroded map: answered before any search).
        motions: Motions the search tried, if known.
        closest_m: Closest approach of any reached tractor pose to the goal (m), if known.
    """

    def __init__(
        self,
        problem: str,
        *,
        cause: str = "search_failed",
        motions: int | None = None,
        closest_m: float | None = None,
    ):
        self.problem = problem
        self.cause = cause
        self.motions = motions
        self.closest_m = closest_m
        super().__init__(problem)


class PlanningTimeout(NoPathFound, TimeoutError):
    """The search used its whole time limit without reaching the goal."""


def exit_code(exc: BaseException) -> int:
    """The CLI's exit code for an error: 2 invalid input, 1 no path, 3 anything else."""
    if isinstance(exc, InvalidInputError):
        return 2
    if isinstance(exc, PlanningError):
        return 1
    return 3


def http_status(exc: BaseException) -> int:
    """The HTTP status for an error raised while handling a request."""
    if isinstance(exc, InvalidInputError):
        return 422
    return 500


@dataclass(frozen=True, slots=True)
class ErrorInfo:
    """An input error as data: what workers send back instead of the exception.

    Attributes:
        type: The error's class name (``GoalInCollision``, ...).
        message: The whole message, with source and field.
        field: The dotted field at fault, if any.
        problem: The message without source and field.
        vehicle: The vehicle at fault (0 the tractor), if any.
    """

    type: str
    message: str
    field: str | None
    problem: str
    vehicle: int | None

    def as_dict(self) -> dict[str, Any]:
        """The fields as JSON-ready data (a batch's record, an answer's ``detail``)."""
        return asdict(self)


def error_info(exc: InvalidInputError) -> ErrorInfo:
    """An input error as data; the service builds its answer from it.

    >>> error_info(InvalidRequestError("must be positive", field="options.seed")).field
    'options.seed'
    """
    return ErrorInfo(type(exc).__name__, str(exc), exc.field, exc.problem, getattr(exc, "vehicle", None))


def closest(value: object, choices: Iterable[str]) -> str | None:
    """The choice closest to ``value`` (difflib), if any is close.

    >>> closest("of_axle", ["off_axle", "on_axle"])
    'off_axle'
    """
    close = _close_matches(value, [str(c) for c in choices], 1)
    return close[0] if close else None


# difflib's ratio is 2 M / (len(a) + len(b)) with M <= the shorter length, so a value
# more than (2 / cutoff - 1) times as long as every choice can match none of them.
_CUTOFF = 0.6
_MAX_STRETCH = 2 / _CUTOFF - 1


def _close_matches(value: object, options: list[str], n: int) -> list[str]:
    """The close matches (difflib) of a string; none for anything else (never ``str()`` of a structure)."""
    if not isinstance(value, str) or len(value) > _MAX_STRETCH * max(map(len, options), default=0):
        return []
    return difflib.get_close_matches(value, options, n=n, cutoff=_CUTOFF)


def suggest(value: object, choices: Iterable[str]) -> str:
    """``'; did you mean X? valid: A, B, C'`` with the closest match first (difflib).

    >>> suggest("tuger3", ["tugger3", "onaxle6"])
    "; did you mean 'tugger3'? valid: tugger3, onaxle6"
    >>> suggest("zzz", ["b", "a"])
    '; valid: a, b'
    """
    options = sorted({str(c) for c in choices})
    close = _close_matches(value, options, 3)
    ordered = close + [c for c in options if c not in close]
    hint = f"; did you mean {close[0]!r}?" if close else ";"
    return f"{hint} valid: {', '.join(ordered)}"


# Longest syntax problem a message carries (PyYAML's own texts are shorter).
_MAX_PROBLEM = 120


def yaml_problem(exc: Exception) -> str:
    r"""A YAML/JSON syntax error as ``line L, column C: problem`` (1-based), for messages.

    >>> import yaml
    >>> try:
    ...     yaml.safe_load("a: [1, 2\nb: 3")
    ... except yaml.YAMLError as exc:
    ...     print(yaml_problem(exc))
    line 2, column 2: expected ',' or ']', but got ':'
    """
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    if type(exc) is ValueError and "digits" in str(exc):
        return "a number has too many digits"
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or getattr(exc, "msg", None) or type(exc).__name__
    # Some problems quote the input (an unknown tag, an unknown escape): never at length.
    problem = str(problem)
    if len(problem) > _MAX_PROBLEM:
        problem = problem[: _MAX_PROBLEM - 3] + "..."
    if mark is not None:
        return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"
    lineno, colno = getattr(exc, "lineno", None), getattr(exc, "colno", None)
    if lineno is not None:
        return f"line {lineno}, column {colno}: {problem}"
    return str(problem)


def shown(value: object, limit: int = 40) -> str:
    r"""A value from the input as an error message may show it: at most ``limit`` characters.

    Strings appear quoted and cut, numbers as written; a container or any other
    object appears by its type and size alone. Nothing is walked: a parsed
    document can be huge, or (through YAML aliases) a tree of billions of leaves
    sharing a few nodes, and ``repr`` of it would build all of them.

    >>> shown("trinry")
    "'trinry'"
    >>> shown("x" * 1000)
    "'xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx...'"
    >>> shown(0.5), shown(None), shown(True), shown(-12)
    ('0.5', 'None', 'True', '-12')
    >>> shown(10**300)
    'an integer of 301 digits'
    >>> shown([["lol"] * 9] * 9), shown({"a": 1}), shown(b"\x89PNG")
    ('a list of 9 items', 'a mapping of 1 key', '4 bytes')
    """
    if isinstance(value, str):
        text = repr(value[: limit + 1])  # the quotes take two: longer means it was cut
        return text if len(text) <= limit else text[: limit - 4] + "..." + text[0]
    if value is None or isinstance(value, bool | float):
        return repr(value)  # at most 24 characters
    if isinstance(value, int):
        if value.bit_length() <= 64:
            return repr(value)
        # Counted without str(), which is quadratic in the digits and refused past 4300 of them.
        digits = int(value.bit_length() * math.log10(2)) + 1
        if abs(value) < 10 ** (digits - 1):
            digits -= 1
        return f"an integer of {digits} digits"
    if isinstance(value, bytes | bytearray):
        return f"{len(value)} bytes"
    if isinstance(value, dict):
        return f"a mapping of {_count(len(value), 'key')}"
    if isinstance(value, list | tuple):
        return f"a list of {_count(len(value), 'item')}"
    if isinstance(value, set | frozenset):
        return f"a set of {_count(len(value), 'item')}"
    name = type(value).__name__
    return f"{'an' if name[:1] in 'aeiou' else 'a'} {name}"


def _count(n: int, unit: str) -> str:
    return f"{n} {unit}{'' if n == 1 else 's'}"


# Longest id or name a user may give (missions, trains, maps): short enough for any message.
MAX_LABEL = 64


def check_label(
    value: object,
    field: str,
    *,
    error: type[InvalidInputError] = InvalidRequestError,
    source: str | None = None,
) -> str:
    r"""An id or name a user gives (a mission, train or map): 1 to :data:`MAX_LABEL` printable characters.

    Printable excludes control characters (NUL, newlines), lone surrogates (which
    neither SQLite nor a JSON answer can carry) and other invisible code points.
    The one check of every such label, at every edge.

    >>> check_label("dock-run 7", "missions[0].id")
    'dock-run 7'
    >>> check_label("a\x00b", "missions[0].id")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
      ...
    trailerplan.errors.InvalidRequestError: missions[0].id: must be 1 to 64 printable ... got 'a\x00b'

    Raises:
        InvalidInputError: ``error``, naming ``field``.
    """
    if isinstance(value, str) and 0 < len(value) <= MAX_LABEL and value.isprintable():
        return value
    raise error(
        f"must be 1 to {MAX_LABEL} printable characters (no control characters), got {shown(value)}",
        field=field,
        source=source,
    )


def unknown(what: str, key: object, choices: Iterable[str]) -> str:
    """``unknown key 'x'; did you mean ...`` for a key not among ``choices``, the key shown bounded.

    >>> unknown("option", "sed", ["seed", "planner"])
    "unknown option 'sed'; did you mean 'seed'? valid: seed, planner"
    >>> unknown("key", "k" * 1000, ["a"])
    "unknown key 'kkkkkkkkkkkkkkkkkkkkkkkkkkkkkkkkkkk...'; valid: a"
    """
    text = str(key)
    name = repr(text) if len(text) <= 40 and text.isprintable() else shown(key)
    return f"unknown {what} {name}{suggest(text, choices)}"
