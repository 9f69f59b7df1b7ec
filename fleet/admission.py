"""What a front end admits: one set of limits for ``POST /plan``, ``/jobs``, ``/batches`` and fleet files.

A server builds one :class:`Admission` from its settings; the CLI uses the
defaults (the domain's own ranges). Every request's time limit and train pass
through it, whether they come in a plan request or as a batch's missions, so
no way in skips a limit.

>>> server = Admission(max_time_limit=60, default_time_limit=5, max_trailers=16, max_missions=500)
>>> server.time_limit(None), server.time_limit(70.0 / 2)
(5.0, 35.0)
>>> server.time_limit(3600)
Traceback (most recent call last):
  ...
trailerplan.errors.InvalidRequestError: options.time_limit: must be at most 60 s (this server's maximum)
>>> _, options = server.options({"time_limit": 12, "seed": 4})
>>> options.time_limit, options.seed
(12, 4)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.train import MAX_TRAILERS, Train, train_from_mapping
from trailerplan.planner.problem import MAX_TIME_LIMIT, PlanOptions, split_settings

__all__ = ["Admission"]

_DEFAULT_TIME_LIMIT: float = PlanOptions().time_limit


@dataclass(frozen=True, slots=True)
class Admission:
    """The limits every planning request is admitted under.

    Attributes:
        max_time_limit: Longest ``time_limit`` a request may ask for (s).
        default_time_limit: A request's time limit when it gives none (s; capped
            by ``max_time_limit``).
        max_trailers: Most trailers a train may have.
        max_missions: Most missions (and trains) one fleet may hold; ``None`` for
            no limit beyond the domain's.
    """

    max_time_limit: float = MAX_TIME_LIMIT
    default_time_limit: float = _DEFAULT_TIME_LIMIT
    max_trailers: int = MAX_TRAILERS
    max_missions: int | None = None

    def __post_init__(self) -> None:
        if not 0 < self.max_time_limit <= MAX_TIME_LIMIT or self.default_time_limit <= 0:
            raise ValueError(f"time limits must lie in (0, {MAX_TIME_LIMIT:g}] s")
        if not 0 <= self.max_trailers <= MAX_TRAILERS:
            raise ValueError(f"max_trailers must lie in [0, {MAX_TRAILERS}]")

    def time_limit(self, given: Any = None) -> Any:
        """The time limit a request gets: its own (at most the maximum), or the default.

        A value that is no number at all is passed on unchanged, for
        :class:`PlanOptions` to refuse with its own message.

        Raises:
            InvalidRequestError: over the maximum (``options.time_limit``).
        """
        if given is None:
            # The server's default never exceeds its maximum.
            return float(min(self.default_time_limit, self.max_time_limit))
        number = isinstance(given, int | float) and not isinstance(given, bool)
        if number and math.isfinite(given) and given > self.max_time_limit:
            raise InvalidRequestError(
                f"must be at most {self.max_time_limit:g} s (this server's maximum)",
                field="options.time_limit",
            )
        return given

    def options(self, values: Mapping[str, Any]) -> tuple[dict[str, Any], PlanOptions]:
        """Settings by name (:data:`~trailerplan.planner.problem.SETTINGS`) into goal keywords and options.

        The time limit resolved as :meth:`time_limit` does.

        Raises:
            InvalidRequestError: an unknown key, or a value out of range (naming ``options.KEY``).
        """
        resolved = {**values, "time_limit": self.time_limit(values.get("time_limit"))}
        return split_settings(resolved, field="options")

    def train(self, spec: Any, source: str | None = None) -> Train:
        """A train spec, validated, of at most :attr:`max_trailers` trailers.

        Raises:
            InvalidTrainError: naming the field.
        """
        return train_from_mapping(spec, source=source, max_trailers=self.max_trailers)
