"""An order's life, read off the vehicle's ``state`` messages (VDA 5050 §6.10).

``sent`` (published) -> ``accepted`` (the state carries the order's id) ->
``running`` (driving, or a node passed) -> ``finished`` (no node or edge
states left, not driving, ``lastNodeId`` the order's last node). Off that
road: ``rejected`` (an error that references the order before the vehicle
took it), ``cancelled`` (a ``cancelOrder`` the vehicle confirmed),
``failed`` (an error referencing the order, or one that stops the vehicle,
after it took it; or the vehicle dropped it or moved on to another order)
and ``unacknowledged`` (no state mentioned it within the timeout; a late
state still moves it on).

Every function here is pure: a :class:`TrackedOrder` and a state in, the
next :class:`TrackedOrder` out (the same object when nothing changed).

>>> o = TrackedOrder.sent("o-1", "acme", "tug-7", "2.0.0", "plan-1", ("o-1-n0", "o-1-n1"), 100.0)
>>> o.status, o.nodes_total
('sent', 2)
>>> expire(o, 111.0, timeout_s=10.0).status
'unacknowledged'
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from trailerplan.vda5050.state import STOPPING_LEVELS, VehicleError, VehicleState

__all__ = ["FINAL", "OrderStatus", "TrackedOrder", "advance", "cancel_requested", "expire", "next_release"]

OrderStatus = Literal[
    "sent", "accepted", "rejected", "running", "finished", "cancelled", "failed", "unacknowledged"
]
# Nothing the vehicle says afterwards changes these.
FINAL: frozenset[str] = frozenset({"rejected", "finished", "cancelled", "failed"})
_WAITING = frozenset({"sent", "unacknowledged"})


@dataclass(frozen=True, slots=True)
class TrackedOrder:
    """One order sent to one vehicle, as far as its states tell.

    Attributes:
        order_id: The order's ``orderId``.
        manufacturer: The vehicle's manufacturer.
        serial: The vehicle's serial number.
        version: The VDA 5050 version the order was written in.
        plan_id: The plan it came from.
        node_ids: The order's node ids, in order.
        sent_at: When it was published (Unix s).
        status: Where it stands.
        nodes_done: Nodes the vehicle has passed (the first counts once it is taken).
        last_node_id: The vehicle's ``lastNodeId`` while on this order.
        error: The vehicle's error that rejected or failed it, verbatim.
        reason: A sentence for ``failed`` without an error of the vehicle's.
        cancel_action_id: The ``cancelOrder`` action's id, once a cancel was sent.
        history: ``(status, when)`` for every status it went through.
        updated: When it last changed.
        topic: The topic it went out on.
        header_id: Its ``headerId``.
        timestamp: Its ``timestamp``.
        released: How many of its nodes are released (the base); the rest is the horizon.
        release_ahead: With order release, how many nodes ahead of the vehicle are kept released.
        order_update_id: The ``orderUpdateId`` last sent.
    """

    order_id: str
    manufacturer: str
    serial: str
    version: str
    plan_id: str
    node_ids: tuple[str, ...]
    sent_at: float
    status: OrderStatus = "sent"
    nodes_done: int = 0
    last_node_id: str = ""
    error: VehicleError | None = None
    reason: str = ""
    cancel_action_id: str | None = None
    history: tuple[tuple[str, float], ...] = ()
    updated: float = 0.0
    topic: str = ""
    header_id: int = 0
    timestamp: str = ""
    released: int = 0
    release_ahead: int | None = None
    order_update_id: int = 0

    @classmethod
    def sent(
        cls,
        order_id: str,
        manufacturer: str,
        serial: str,
        version: str,
        plan_id: str,
        node_ids: tuple[str, ...],
        now: float,
        **extra: Any,
    ) -> TrackedOrder:
        """A freshly published order."""
        return cls(
            order_id,
            manufacturer,
            serial,
            version,
            plan_id,
            tuple(node_ids),
            now,
            history=(("sent", now),),
            updated=now,
            **extra,
        )

    @property
    def nodes_total(self) -> int:
        """How many nodes the order has."""
        return len(self.node_ids)

    @property
    def final(self) -> bool:
        """Whether nothing can change it any more."""
        return self.status in FINAL

    def to(self, status: OrderStatus, now: float, **changes: Any) -> TrackedOrder:
        """The order moved on to ``status`` (recorded in the history when it is new)."""
        history = self.history if status == self.status else (*self.history, (status, now))
        return dataclasses.replace(self, status=status, history=history, updated=now, **changes)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready record (what the store keeps, and the API shows)."""
        out = dataclasses.asdict(self)
        out["node_ids"] = list(self.node_ids)
        out["history"] = [{"status": s, "at": t} for s, t in self.history]
        out["error"] = self.error.as_dict() if self.error is not None else None
        return out

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> TrackedOrder:
        """The order back from :meth:`as_dict`."""
        err = doc.get("error")
        error = (
            VehicleError(
                err["errorType"],
                err["errorLevel"],
                err["errorDescription"],
                tuple((r["referenceKey"], r["referenceValue"]) for r in err["errorReferences"]),
            )
            if err
            else None
        )
        fields = {f.name for f in dataclasses.fields(cls)}
        plain = {k: v for k, v in doc.items() if k in fields and k not in ("node_ids", "history", "error")}
        return cls(
            **plain,
            node_ids=tuple(doc["node_ids"]),
            history=tuple((h["status"], h["at"]) for h in doc["history"]),
            error=error,
        )


def next_release(order: TrackedOrder) -> int | None:
    """How many nodes to release now (an order update), or None: nothing to release yet.

    The base is kept ``release_ahead`` nodes ahead of the last node the vehicle passed.

    >>> o = TrackedOrder.sent("o", "m", "s", "2.0.0", "p", ("a", "b", "c", "d", "e"), 0.0, released=3,
    ...                       release_ahead=2)
    >>> next_release(o), next_release(dataclasses.replace(o, status="running", nodes_done=2))
    (None, 4)
    """
    if order.release_ahead is None or order.final or order.cancel_action_id is not None:
        return None
    if order.status not in ("accepted", "running") or order.released >= order.nodes_total:
        return None
    want = min(order.nodes_total, order.nodes_done + order.release_ahead)
    return want if want > order.released else None


def cancel_requested(order: TrackedOrder, action_id: str, now: float) -> TrackedOrder:
    """The order with a ``cancelOrder`` sent for it (its status waits for the vehicle)."""
    return dataclasses.replace(order, cancel_action_id=action_id, updated=now)


def expire(order: TrackedOrder, now: float, timeout_s: float) -> TrackedOrder:
    """``sent`` for longer than ``timeout_s`` with no word from the vehicle: ``unacknowledged``."""
    if order.status == "sent" and now - order.sent_at > timeout_s:
        return order.to("unacknowledged", now)
    return order


def _accepted(order: TrackedOrder, now: float) -> TrackedOrder:
    # A state carrying the order's id is its acceptance, even when it also shows progress.
    return order.to("accepted", now) if order.status in _WAITING else order


def advance(order: TrackedOrder, state: VehicleState, now: float) -> TrackedOrder:
    """The order after one of its vehicle's states."""
    if order.final:
        return order
    ours = state.order_id == order.order_id
    error = state.error_for_order(order.order_id)
    if error is not None:
        if order.status in _WAITING and not ours:
            return order.to("rejected", now, error=error)
        return _accepted(order, now).to("failed", now, error=error)
    if not ours:
        if order.status in _WAITING:
            return order  # not yet taken; the timeout sees to silence
        if order.cancel_action_id is not None:
            return order.to("cancelled", now)
        return order.to("failed", now, reason=f"the vehicle moved on to order {state.order_id!r}")
    order = _accepted(order, now)
    # Passed: up to the vehicle's lastNodeId; before it passes one of ours, those not left to do.
    if state.last_node_id in order.node_ids:
        done = order.node_ids.index(state.last_node_id) + 1
    else:
        ids = set(order.node_ids)
        done = order.nodes_total - sum(1 for n in state.node_ids if n in ids)
    changes: dict[str, Any] = {"nodes_done": done, "last_node_id": state.last_node_id}
    stopping = next((e for e in state.errors if e.level in STOPPING_LEVELS), None)
    if stopping is not None:
        return order.to("failed", now, error=stopping, **changes)
    empty = not state.node_ids and not state.edge_ids and not state.driving
    if order.cancel_action_id is not None:
        action = state.action(order.cancel_action_id)
        if (action is not None and action.status == "FINISHED") or (
            empty and state.last_node_id != order.node_ids[-1]
        ):
            return order.to("cancelled", now, **changes)
    if empty:
        if state.last_node_id == order.node_ids[-1]:
            return order.to("finished", now, **{**changes, "nodes_done": order.nodes_total})
        return order.to(
            "failed", now, reason=f"the vehicle dropped the order at node {state.last_node_id!r}", **changes
        )
    # The first node is where the vehicle stands: passing it is part of taking the order,
    # driving off (or passing a second node) is running it. A stop at a node mid-way stays running.
    status: OrderStatus = "running" if order.status == "running" or state.driving or done >= 2 else "accepted"
    if status == order.status and done == order.nodes_done and state.last_node_id == order.last_node_id:
        return order
    return order.to(status, now, **changes)
