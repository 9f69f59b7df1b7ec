"""The project's one error tree.

It lives at the bottom of the dependency graph (``kinematics``) so that every
layer can raise it; ``planner.errors`` re-exports it for callers. The service
maps these classes to HTTP codes in one place (``service.errors``) and the CLI
maps them to exit codes.

::

    PlanningError                      base of everything we raise on purpose
    ├── InvalidInputError (ValueError) a request that can never succeed as given
    │   ├── InvalidMapError            a map file or layout that cannot be used
    │   ├── InvalidTrainError          a train spec that is malformed or impossible
    │   ├── InvalidRequestError        poses, options, references, fleet files
    │   ├── StartInCollision           the start pose touches the map or itself
    │   └── GoalInCollision            the goal pose touches the map or lies off it
    └── NoPathFound                    the search ended without a solution
        └── PlanningTimeout (TimeoutError)   ... because its time ran out

Every ``InvalidInputError`` carries ``field`` (a dotted path such as
``trailers[1].link_length``) and ``source`` (a file name, or ``None``) so the
message names what is wrong and where.
"""

from __future__ import annotations

__all__ = [
    "GoalInCollision",
    "InvalidInputError",
    "InvalidMapError",
    "InvalidRequestError",
    "InvalidTrainError",
    "NoPathFound",
    "PlanningError",
    "PlanningTimeout",
    "StartInCollision",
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
    """A pose, option, reference path or fleet file that is malformed."""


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
    """The search ended without reaching the goal."""


class PlanningTimeout(NoPathFound, TimeoutError):
    """The search used its whole time limit without reaching the goal."""
