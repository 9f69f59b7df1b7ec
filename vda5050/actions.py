"""VDA 5050 ``instantActions`` messages: cancelling a vehicle's order.

Each version gets the message its official schema describes. 2.0.0 needs
care: its released schema lists the actions under ``actions`` with an
``actionName``, its document under ``actions`` with an ``actionType``, and
2.0 vehicles built on the 1.1 layout (vda-5050-lib's ``AgvController``
among them) read ``instantActions`` with an ``actionType``. A 2.0.0 message
carries the one action under both lists, with both names, so that every
reading finds it; a vehicle that read both lists would cancel once and
report the second cancel as failed, which changes nothing.

>>> msg = cancel_order("2.1.0", "acme", "tug-7", "cancel-1", 4, "2026-01-01T00:00:00.000Z")
>>> msg["actions"][0]["actionType"], msg["actions"][0]["blockingType"], msg["headerId"]
('cancelOrder', 'NONE', 4)
>>> sorted(cancel_order("2.0.0", "acme", "tug-7", "c", 0)["instantActions"][0])
['actionId', 'actionName', 'actionParameters', 'actionType', 'blockingType']
"""

from __future__ import annotations

from typing import Any

from trailerplan.errors import InvalidRequestError
from trailerplan.vda5050.orders import VERSIONS, now_stamp

__all__ = ["cancel_order", "instant_actions"]


def instant_actions(
    version: str,
    manufacturer: str,
    serial: str,
    actions: list[dict[str, Any]],
    header_id: int,
    timestamp: str | None = None,
) -> dict[str, Any]:
    """An ``instantActions`` message of a version (each action with ``actionType``).

    Raises:
        InvalidRequestError: an unknown version.
    """
    if version not in VERSIONS:
        raise InvalidRequestError(f"must be one of {', '.join(VERSIONS)}, got {version!r}", field="version")
    msg: dict[str, Any] = {
        "headerId": header_id,
        "timestamp": timestamp or now_stamp(),
        "version": version,
        "manufacturer": manufacturer,
        "serialNumber": serial,
    }
    if version == "2.0.0":
        both = [{**a, "actionName": a["actionType"]} for a in actions]
        msg["actions"] = both
        msg["instantActions"] = both
    else:
        msg["actions"] = actions
    return msg


def cancel_order(
    version: str, manufacturer: str, serial: str, action_id: str, header_id: int, timestamp: str | None = None
) -> dict[str, Any]:
    """The ``cancelOrder`` instant action (VDA 5050 §6.6.2): stop and drop the current order.

    The vehicle confirms it in its state: the action ``FINISHED``, no node or edge states left.
    """
    action = {
        "actionId": action_id,
        "actionType": "cancelOrder",
        # An instant action runs beside everything else; 3.0 allows NONE only.
        "blockingType": "NONE",
        "actionParameters": [],
    }
    return instant_actions(version, manufacturer, serial, [action], header_id, timestamp)
