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
import reprlib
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
    # Cut first: difflib indexes the whole word, and a 5 MB value would cost seconds.
    close = difflib.get_close_matches(str(value)[:200], [str(c) for c in choices], n=1, cutoff=0.6)
    return close[0] if close else None


def suggest(value: object, choices: Iterable[str]) -> str:
    """``'; did you mean X? valid: A, B, C'`` with the closest match first (difflib).

    >>> suggest("tuger3", ["tugger3", "onaxle6"])
    "; did you mean 'tugger3'? valid: tugger3, onaxle6"
    >>> suggest("zzz", ["b", "a"])
    '; valid: a, b'
    """
    options = sorted({str(c) for c in choices})
    close = difflib.get_close_matches(str(value)[:200], options, n=3, cutoff=0.6)
    ordered = close + [c for c in options if c not in close]
    hint = f"; did you mean {close[0]!r}?" if close else ";"
    return f"{hint} valid: {', '.join(ordered)}"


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
    if mark is not None:
        return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"
    lineno, colno = getattr(exc, "lineno", None), getattr(exc, "colno", None)
    if lineno is not None:
        return f"line {lineno}, column {colno}: {problem}"
    return str(problem)


# Longest id or name a user may give (missions, trains, maps): short enough for any message.
MAX_LABEL = 64


def shown(value: object, limit: int = 40) -> str:
    r"""A user's value as a message may show it: its type and a repr cut to about ``limit`` characters.

    About ``limit + 20`` characters at most (60 for the default), whatever the value (a 5 MB
    string, a deep list, a lone surrogate), and its cost is bounded too: nothing is rendered
    in full.

    >>> shown(-3)
    'int -3'
    >>> shown("x" * 5_000_000)
    "str 'xxxxxxxxxxxxxxxxx...xxxxxxxxxxxxxxxxxx' (5000000 chars)"
    >>> shown([1.5, [2, [3, [4]]], "a"])
    "list [1.5, [2, [...]], 'a']"
    >>> shown("\ud800")
    "str '\\ud800'"
    >>> shown(None)
    'None'
    """
    if value is None:
        return "None"
    r = reprlib.Repr()
    r.maxlevel, r.maxlist, r.maxtuple, r.maxdict, r.maxset = 2, 4, 4, 4, 4
    r.maxstring = r.maxother = r.maxlong = limit
    try:
        text = r.repr(value)
    except Exception:  # an int of too many digits, a broken __repr__
        text = "(cannot be shown)"
    if len(text) > limit + 10:
        text = text[: limit + 7] + "..."
    out = f"{type(value).__name__} {text}"
    if isinstance(value, str) and len(value) > limit:
        out += f" ({len(value)} chars)"
    return out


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
    trailerplan.errors.InvalidRequestError: missions[0].id: must be 1 to 64 printable ... got str 'a\x00b'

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
    "unknown key str 'kkkkkkkkkkkkkkkkk...kkkkkkkkkkkkkkkkkk' (1000 chars); valid: a"
    """
    text = str(key)
    name = repr(text) if len(text) <= 40 and text.isprintable() else shown(key)
    return f"unknown {what} {name}{suggest(text, choices)}"
