"""What vehicles say: VDA 5050 ``state``, ``connection`` and ``factsheet`` messages, read defensively.

A message is a vehicle's word, not ours: it is size-capped before it is
parsed, every field the master control relies on is type-checked, and a
message that fails is a :class:`MalformedMessage` (the link drops and counts
it). Fields the service does not interpret are not checked, so a vehicle's
extras never cost a message. 2.x and 3.0 are both read (3.0 renamed
``agvPosition`` to ``mobileRobotPosition`` and moved instant actions to
``instantActionStates``).

>>> s = parse_state(b'{"headerId": 3, "timestamp": "2026-01-01T00:00:00.00Z", "version": "2.0.0",'
...     b' "orderId": "o-1", "orderUpdateId": 0, "lastNodeId": "o-1-n2", "lastNodeSequenceId": 4,'
...     b' "nodeStates": [{"nodeId": "o-1-n3", "sequenceId": 6, "released": true}], "edgeStates": [],'
...     b' "driving": true, "actionStates": [], "errors": [],'
...     b' "agvPosition": {"x": 1.5, "y": 2.0, "theta": 0.1, "mapId": "demo", "positionInitialized": true}}')
>>> s.order_id, s.node_ids, s.driving, s.position.x, s.version
('o-1', ('o-1-n3',), True, 1.5, '2.0.0')
>>> try:
...     parse_state(b'[1, 2]')
... except MalformedMessage as exc:
...     print(exc)
a state must be a JSON object
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any, Literal

__all__ = [
    "ActionStatus",
    "Connection",
    "MalformedMessage",
    "Position",
    "VehicleError",
    "VehicleState",
    "parse_connection",
    "parse_factsheet_version",
    "parse_state",
    "parse_topic",
]

_VERSION = re.compile(r"^\d{1,3}\.\d{1,3}\.\d{1,3}$")
# The error levels at which a vehicle cannot go on with its order (2.x: FATAL; 3.0: CRITICAL, FATAL).
STOPPING_LEVELS = frozenset({"FATAL", "CRITICAL"})
ConnectionState = Literal["ONLINE", "OFFLINE", "CONNECTIONBROKEN", "HIBERNATING"]


class MalformedMessage(ValueError):
    """A vehicle's message that is not what VDA 5050 says it must be."""


@dataclass(frozen=True, slots=True)
class VehicleError:
    """One entry of a state's ``errors``, verbatim.

    Attributes:
        error_type: ``errorType``, e.g. ``noRouteError``.
        level: ``errorLevel``: ``WARNING`` or ``FATAL`` (3.0 adds ``URGENT`` and ``CRITICAL``).
        description: ``errorDescription`` ("" when absent).
        references: ``errorReferences`` as (referenceKey, referenceValue) pairs.
    """

    error_type: str
    level: str
    description: str
    references: tuple[tuple[str, str], ...]

    def refers_to(self, key: str, value: str) -> bool:
        """Whether one of the references is ``key`` = ``value``."""
        return any(k == key and v == value for k, v in self.references)

    def as_dict(self) -> dict[str, Any]:
        """The error in VDA 5050's own field names."""
        return {
            "errorType": self.error_type,
            "errorLevel": self.level,
            "errorDescription": self.description,
            "errorReferences": [{"referenceKey": k, "referenceValue": v} for k, v in self.references],
        }


@dataclass(frozen=True, slots=True)
class Position:
    """A vehicle's reported pose (``agvPosition``; metres, radians, map frame)."""

    x: float
    y: float
    theta: float
    map_id: str
    initialized: bool


@dataclass(frozen=True, slots=True)
class ActionStatus:
    """One entry of ``actionStates`` (or 3.0's ``instantActionStates``)."""

    action_id: str
    action_type: str
    status: str
    result: str


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The fields of a ``state`` message that the master control follows orders by."""

    version: str
    header_id: int
    timestamp: str
    order_id: str
    order_update_id: int
    last_node_id: str
    last_node_sequence_id: int
    node_ids: tuple[str, ...]
    edge_ids: tuple[str, ...]
    driving: bool
    paused: bool
    operating_mode: str
    position: Position | None
    errors: tuple[VehicleError, ...]
    action_states: tuple[ActionStatus, ...]

    def action(self, action_id: str) -> ActionStatus | None:
        """The state of one action, if the vehicle lists it."""
        return next((a for a in self.action_states if a.action_id == action_id), None)

    def error_for_order(self, order_id: str) -> VehicleError | None:
        """The first error that references an order (``orderId`` = ``order_id``)."""
        return next((e for e in self.errors if e.refers_to("orderId", order_id)), None)


@dataclass(frozen=True, slots=True)
class Connection:
    """A ``connection`` message: ``ONLINE``, ``OFFLINE`` or ``CONNECTIONBROKEN`` (the last will)."""

    state: ConnectionState
    timestamp: str
    version: str


def parse_topic(topic: str) -> tuple[str, str, str, str] | None:
    """``(major, manufacturer, serial, subtopic)`` of ``{interface}/{major}/{manufacturer}/{serial}/{sub}``.

    >>> parse_topic("uagv/v2/acme/tug-7/state")
    ('v2', 'acme', 'tug-7', 'state')
    >>> parse_topic("uagv/v2/acme/state") is None
    True
    """
    parts = topic.split("/")
    if len(parts) != 5 or not all(parts[1:]):
        return None
    return parts[1], parts[2], parts[3], parts[4]


def _load(payload: bytes, what: str) -> dict[str, Any]:
    try:
        doc = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        # RecursionError: a deeply nested document, which json gives up on.
        raise MalformedMessage(f"a {what} must be JSON") from None
    if not isinstance(doc, dict):
        raise MalformedMessage(f"a {what} must be a JSON object")
    return doc


def _str(doc: dict[str, Any], key: str, default: str | None = None) -> str:
    value = doc.get(key, default)
    if not isinstance(value, str):
        raise MalformedMessage(f"{key} must be a string")
    return value


def _int(doc: dict[str, Any], key: str, default: int | None = None) -> int:
    value = doc.get(key, default)
    if not isinstance(value, int) or isinstance(value, bool):
        raise MalformedMessage(f"{key} must be an integer")
    return value


def _bool(doc: dict[str, Any], key: str, default: bool | None = None) -> bool:
    value = doc.get(key, default)
    if not isinstance(value, bool):
        raise MalformedMessage(f"{key} must be true or false")
    return value


def _num(doc: dict[str, Any], key: str) -> float:
    value = doc.get(key)
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        raise MalformedMessage(f"{key} must be a finite number")
    return float(value)


def _objects(doc: dict[str, Any], key: str, required: bool = True) -> list[dict[str, Any]]:
    value = doc.get(key, None if required else [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise MalformedMessage(f"{key} must be a list of objects")
    return value


def _version(doc: dict[str, Any]) -> str:
    version = _str(doc, "version")
    if not _VERSION.match(version):
        raise MalformedMessage("version must be MAJOR.MINOR.PATCH")
    return version


def _error(e: dict[str, Any]) -> VehicleError:
    refs = []
    for r in _objects(e, "errorReferences", required=False):
        key, value = r.get("referenceKey"), r.get("referenceValue")
        if not isinstance(key, str) or not isinstance(value, str | int | float | bool):
            raise MalformedMessage("errorReferences must hold referenceKey and referenceValue")
        refs.append((key, value if isinstance(value, str) else json.dumps(value)))
    return VehicleError(
        _str(e, "errorType"), _str(e, "errorLevel"), _str(e, "errorDescription", ""), tuple(refs)
    )


def _position(doc: dict[str, Any]) -> Position | None:
    raw = doc.get("agvPosition", doc.get("mobileRobotPosition"))
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise MalformedMessage("agvPosition must be an object")
    initialized = raw.get("positionInitialized", raw.get("localized"))
    if not isinstance(initialized, bool):
        raise MalformedMessage("agvPosition.positionInitialized must be true or false")
    return Position(_num(raw, "x"), _num(raw, "y"), _num(raw, "theta"), _str(raw, "mapId"), initialized)


def parse_state(payload: bytes) -> VehicleState:
    """A ``state`` message (the caller caps its size first).

    Raises:
        MalformedMessage: not JSON, not an object, or a field of the wrong type.
    """
    doc = _load(payload, "state")
    actions = [*_objects(doc, "actionStates"), *_objects(doc, "instantActionStates", required=False)]
    return VehicleState(
        version=_version(doc),
        header_id=_int(doc, "headerId", 0),
        timestamp=_str(doc, "timestamp", ""),
        order_id=_str(doc, "orderId"),
        order_update_id=_int(doc, "orderUpdateId", 0),
        last_node_id=_str(doc, "lastNodeId"),
        last_node_sequence_id=_int(doc, "lastNodeSequenceId", 0),
        node_ids=tuple(_str(n, "nodeId") for n in _objects(doc, "nodeStates")),
        edge_ids=tuple(_str(e, "edgeId") for e in _objects(doc, "edgeStates")),
        driving=_bool(doc, "driving"),
        paused=_bool(doc, "paused", False),
        operating_mode=_str(doc, "operatingMode", ""),
        position=_position(doc),
        errors=tuple(_error(e) for e in _objects(doc, "errors")),
        action_states=tuple(
            ActionStatus(
                _str(a, "actionId"),
                _str(a, "actionType", ""),
                _str(a, "actionStatus"),
                _str(a, "resultDescription", _str(a, "actionResult", "")),
            )
            for a in actions
        ),
    )


def parse_connection(payload: bytes) -> Connection:
    """A ``connection`` message (3.0's ``CONNECTION_BROKEN`` reads as ``CONNECTIONBROKEN``).

    >>> parse_connection(b'{"version": "2.0.0", "connectionState": "CONNECTIONBROKEN"}').state
    'CONNECTIONBROKEN'

    Raises:
        MalformedMessage: not JSON, or an unknown ``connectionState``.
    """
    doc = _load(payload, "connection")
    raw = _str(doc, "connectionState").replace("_", "")
    if raw not in ("ONLINE", "OFFLINE", "CONNECTIONBROKEN", "HIBERNATING"):
        raise MalformedMessage("connectionState must be ONLINE, OFFLINE or CONNECTIONBROKEN")
    state: ConnectionState = raw  # type: ignore[assignment]  # checked just above
    return Connection(state, _str(doc, "timestamp", ""), _version(doc))


def parse_factsheet_version(payload: bytes) -> str:
    """The protocol version a vehicle's ``factsheet`` is written in (its header's ``version``).

    Raises:
        MalformedMessage: not JSON, or no ``MAJOR.MINOR.PATCH`` version.
    """
    return _version(_load(payload, "factsheet"))
