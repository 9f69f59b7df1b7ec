"""Orders to vehicles and what the vehicles say back: the link, the orders' lives, the store.

The :class:`Dispatcher` owns the server's one :class:`~trailerplan.vda5050.link.VehicleLink`
and listens to it. Each state a vehicle sends moves that vehicle's open
orders on (:func:`trailerplan.vda5050.tracking.advance`); every change of an
order is stored at once, a vehicle's last state at most every
``vehicle_persist_s``, so both survive a restart. A timer thread marks
orders no state mentioned in time ``unacknowledged`` and writes the states
still waiting. The link's callbacks run on its network thread, the routes'
calls in the thread pool, the timer on its own: one lock guards the open
orders, and an order is written to the store under it, in the same step as
it changes, so that two threads' writes never land in the wrong order (a
route's "sent" after the vehicle's "rejected" would hide the rejection).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import threading
import time
import uuid
from dataclasses import dataclass
from typing import Any, Literal

from trailerplan.service.errors import Conflict
from trailerplan.service.settings import Settings
from trailerplan.service.storage import NotFound, Store
from trailerplan.vda5050.actions import cancel_order
from trailerplan.vda5050.link import LinkStats, VehicleId, VehicleLink, VehicleSeen
from trailerplan.vda5050.mqtt import BrokerUnreachable, order_topic, parse_broker, vehicle_topic
from trailerplan.vda5050.orders import VERSIONS, node_samples, now_stamp, order_from_plan, progress_sample
from trailerplan.vda5050.state import Connection, MalformedMessage, VehicleState, parse_state
from trailerplan.vda5050.tracking import FINAL, TrackedOrder, advance, cancel_requested, expire, next_release

__all__ = ["Dispatcher", "VehicleStart", "VersionSource"]

log = logging.getLogger("trailerplan.service.dispatch")

VersionSource = Literal["request", "settings", "factsheet", "state", "default"]
# How often the timer looks for silent orders and unwritten states (s).
TICK_S = 0.25
# How long a dispatch to a vehicle seen for the first time waits for its retained messages (s).
FIRST_WORD_S = 0.5
# A vehicle further than this from the executing plan is not where the plan says (m).
OFF_PLAN_M = 1.0


@dataclass(frozen=True, slots=True)
class VehicleStart:
    """Where a re-plan starts: the vehicle's pose, and where its trailers' headings came from.

    Attributes:
        trailer_yaws: From the executing plan at the vehicle's progress, or None (straight).
        trailer_yaws_from: ``plan`` or ``straight``.
        order_id: The order the vehicle is on (or last was), if it is one of ours.
        plan_id: That order's plan.
        progress_s: How far along that plan the vehicle is (m of tractor path).
        off_plan_m: How far the vehicle is from that plan's path there.
        reason: Why the train is taken as straight, when it is.
    """

    x: float
    y: float
    yaw: float
    map_id: str
    trailer_yaws: tuple[float, ...] | None
    trailer_yaws_from: Literal["plan", "straight"]
    order_id: str | None
    plan_id: str | None
    progress_s: float | None
    off_plan_m: float | None
    reason: str


def _seen_to_doc(vehicle: VehicleId, seen: VehicleSeen) -> dict[str, Any]:
    conn = seen.connection
    return {
        "manufacturer": vehicle.manufacturer,
        "serial": vehicle.serial,
        "state_json": seen.state_json,
        "state_at": seen.state_at,
        "connection": (
            {"state": conn.state, "timestamp": conn.timestamp, "version": conn.version} if conn else None
        ),
        "connection_at": seen.connection_at,
        "factsheet_version": seen.factsheet_version,
        "state_version": seen.state_version,
    }


def _seen_from_doc(doc: dict[str, Any]) -> VehicleSeen:
    state: VehicleState | None = None
    if doc.get("state_json"):
        try:
            state = parse_state(doc["state_json"].encode())
        except MalformedMessage:
            state = None
    conn = doc.get("connection")
    return VehicleSeen(
        state=state,
        state_json=doc.get("state_json") if state is not None else None,
        state_at=doc.get("state_at"),
        connection=Connection(conn["state"], conn["timestamp"], conn["version"]) if conn else None,
        connection_at=doc.get("connection_at"),
        factsheet_version=doc.get("factsheet_version"),
        state_version=doc.get("state_version"),
    )


class Dispatcher:
    """The vehicles' side of the service (built by the runtime when a broker is configured)."""

    def __init__(self, settings: Settings, store: Store):
        assert settings.mqtt_url is not None  # the runtime builds none without a broker
        self.settings = settings
        self.store = store
        self._lock = threading.Lock()
        self._dispatching = threading.Lock()
        self._open: dict[str, TrackedOrder] = {}
        # The plans of open orders still being released, kept so updates need not read them again.
        self._plans: dict[str, dict[str, Any]] = {}
        self._configured: dict[VehicleId, str | None] = {}
        self._stored_at: dict[VehicleId, float] = {}
        self._dirty: dict[VehicleId, VehicleSeen] = {}
        self._stop = threading.Event()
        self.link = VehicleLink(
            parse_broker(settings.mqtt_url),
            settings.mqtt_interface,
            self,
            max_message_bytes=settings.mqtt_max_message_bytes,
            reconnect_max_s=settings.mqtt_reconnect_max_s,
        )
        stored = [(VehicleId(d["manufacturer"], d["serial"]), _seen_from_doc(d)) for _, d in store.vehicles()]
        self.link.restore(stored)
        for doc in store.open_orders(FINAL):
            order = TrackedOrder.from_dict(doc)
            self._open[order.order_id] = order
        for manufacturer, serial, version in settings.followed_vehicles():
            self._configured[VehicleId(manufacturer, serial)] = version
        # Followed: the vehicles settings name, and every vehicle with an open order.
        for vehicle in {
            *self._configured,
            *(VehicleId(o.manufacturer, o.serial) for o in self._open.values()),
        }:
            self.link.follow(vehicle)
        self.link.start()
        self._timer = threading.Thread(target=self._tick, name="vehicle-timer", daemon=True)
        self._timer.start()

    def close(self) -> None:
        """Stop the timer and the link; write the states still waiting."""
        self._stop.set()
        self._timer.join(timeout=5)
        self.link.stop()
        self._flush(force=True)

    # -- the link's listener (its network thread) ----------------------------------
    def on_state(self, vehicle: VehicleId, state: VehicleState, seen: VehicleSeen) -> None:
        """Move the vehicle's open orders on; store the state (at most every ``vehicle_persist_s``)."""
        now = time.time()
        with self._lock:
            changed = False
            for order in list(self._open.values()):
                if order.manufacturer != vehicle.manufacturer or order.serial != vehicle.serial:
                    continue
                new = advance(order, state, now)
                if new is not order:
                    changed = True
                    self._keep(new)
            self._dirty[vehicle] = seen
            # A state that moved an order is worth keeping at once; the others every so often.
            if changed or now - self._stored_at.get(vehicle, 0.0) >= self.settings.vehicle_persist_s:
                self._flush_one(vehicle)

    def on_connection(self, vehicle: VehicleId, connection: Connection, seen: VehicleSeen) -> None:
        """Keep the connection (stored at once: it changes seldom, and says a lot)."""
        log.info("vehicle %s is %s", vehicle, connection.state)
        with self._lock:
            self._dirty[vehicle] = seen
            self._flush_one(vehicle)

    def on_factsheet(self, vehicle: VehicleId, version: str, seen: VehicleSeen) -> None:
        """Keep the factsheet's version."""
        with self._lock:
            self._dirty[vehicle] = seen
            self._flush_one(vehicle)

    def _keep(self, order: TrackedOrder) -> None:
        # Under self._lock: the order as it now stands, in memory and in the store alike.
        if order.final:
            self._open.pop(order.order_id, None)
        else:
            self._open[order.order_id] = order
        self.store.save_order(order.as_dict())

    def _flush_one(self, vehicle: VehicleId) -> None:
        # Under self._lock.
        seen = self._dirty.pop(vehicle, None)
        if seen is not None:
            self._stored_at[vehicle] = time.time()
            self.store.save_vehicle(str(vehicle), _seen_to_doc(vehicle, seen))

    def _flush(self, force: bool = False) -> None:
        now = time.time()
        with self._lock:
            for vehicle in list(self._dirty):
                if force or now - self._stored_at.get(vehicle, 0.0) >= self.settings.vehicle_persist_s:
                    self._flush_one(vehicle)

    def _tick(self) -> None:
        while not self._stop.wait(TICK_S):
            try:
                now = time.time()
                with self._lock:
                    for order in list(self._open.values()):
                        new = expire(order, now, self.settings.order_ack_timeout_s)
                        if new is not order:
                            self._keep(new)
                    due = [(o, n) for o in self._open.values() if (n := next_release(o)) is not None]
                for order, released in due:
                    try:
                        self._release(order, released)
                    except BrokerUnreachable:
                        break  # the link is reconnecting: the next tick tries again
                self._flush()
            except Exception:  # the timer outlives a bad moment of the database
                log.exception("the vehicle timer failed; it goes on")

    def _release(self, order: TrackedOrder, released: int) -> None:
        """Send the order update that extends the base to ``released`` nodes (timer thread)."""
        plan = self._plans.get(order.order_id)
        if plan is None:
            try:
                plan = self.store.plan(order.plan_id)
            except NotFound:
                # Deleted under a running order: what is released stays, nothing more is.
                log.warning(
                    "plan %s of order %s is gone: no more of it is released", order.plan_id, order.order_id
                )
                with self._lock:
                    live = self._open.get(order.order_id)
                    if live is not None:
                        self._keep(dataclasses.replace(live, release_ahead=None))
                return
            with self._lock:
                self._plans[order.order_id] = plan
        vehicle = VehicleId(order.manufacturer, order.serial)
        header = self.store.next_header_id(str(vehicle))
        update = order.order_update_id + 1
        message = order_from_plan(
            plan,
            order.version,
            order.manufacturer,
            order.serial,
            order.order_id,
            now_stamp(),
            header,
            released,
            # It starts at the last node of the base the vehicle has: that is where it stitches.
            first_node=order.released - 1,
            order_update_id=update,
        )
        self.link.publish(order.topic, json.dumps(message).encode())
        with self._lock:
            live = self._open.get(order.order_id)
            if live is not None:
                self._keep(dataclasses.replace(live, released=released, order_update_id=update))
            if live is None or released >= order.nodes_total:
                self._plans.pop(order.order_id, None)

    # -- what the routes ask -------------------------------------------------------
    def stats(self) -> LinkStats:
        """The link's counters."""
        return self.link.stats()

    def version_for(self, vehicle: VehicleId, requested: str | None) -> tuple[str, VersionSource]:
        """The VDA 5050 version to speak to a vehicle, and who said so.

        The dispatch request, then ``TRAILERPLAN_VEHICLES``, then the vehicle's factsheet,
        then the version its state or connection messages carry, then ``vda_version``.
        """
        if requested is not None:
            return requested, "request"
        configured = self._configured.get(vehicle)
        if configured is not None:
            return configured, "settings"
        seen = self.link.seen(vehicle)
        if seen is not None and seen.factsheet_version in VERSIONS:
            assert seen.factsheet_version is not None
            return seen.factsheet_version, "factsheet"
        if seen is not None and seen.state_version in VERSIONS:
            assert seen.state_version is not None
            return seen.state_version, "state"
        return self.settings.vda_version, "default"

    def _follow(self, vehicle: VehicleId) -> None:
        new = not self.link.is_followed(vehicle)
        self.link.follow(vehicle, wait_s=2.0)
        if new and vehicle not in self._configured:
            # Retained connection and factsheet messages arrive right after the subscription.
            deadline = time.monotonic() + FIRST_WORD_S
            while time.monotonic() < deadline and self.link.seen(vehicle) is None:
                time.sleep(0.02)

    def dispatch(
        self,
        plan: dict[str, Any],
        vehicle: VehicleId,
        version: str | None,
        force: bool,
        release_ahead: int | None = None,
    ) -> tuple[TrackedOrder, bool]:
        """Send a plan's order to a vehicle, or give back the same plan's order sent within the window.

        With ``release_ahead``, only the first node and that many after it are released; the timer
        releases more by order updates as the vehicle passes nodes. Returns ``(order, created)``.

        Raises:
            BrokerUnreachable: the link is not connected, or the broker did not take it.
            InvalidRequestError: the plan has no path.
        """
        plan_id = str(plan["id"])
        self._follow(vehicle)
        with self._dispatching:
            window = self.settings.dispatch_window_s
            if not force and window > 0:
                recent = self.store.recent_order(str(vehicle), plan_id, time.time() - window)
                if recent is not None:
                    return self.order(recent["order_id"]), False
            chosen, _ = self.version_for(vehicle, version)
            header = self.store.next_header_id(str(vehicle))
            stamp = now_stamp()
            # Unique across vehicles (header ids count per vehicle), and across restarts.
            order_id = uuid.uuid4().hex
            total = len(node_samples(plan)) if plan.get("status") == "solved" and plan.get("poses") else 0
            released = None if release_ahead is None else min(total, 1 + release_ahead)
            message = order_from_plan(
                plan, chosen, vehicle.manufacturer, vehicle.serial, order_id, stamp, header, released
            )
            topic = order_topic(self.settings.mqtt_interface, chosen, vehicle.manufacturer, vehicle.serial)
            tracked = TrackedOrder.sent(
                order_id,
                vehicle.manufacturer,
                vehicle.serial,
                chosen,
                plan_id,
                tuple(n["nodeId"] for n in message["nodes"]),
                time.time(),
                topic=topic,
                header_id=header,
                timestamp=stamp,
                released=released if released is not None else len(message["nodes"]),
                release_ahead=release_ahead,
            )
            # Kept before it is out: the vehicle's answer can come back within a millisecond.
            with self._lock:
                self._keep(tracked)
                if release_ahead is not None:
                    self._plans[order_id] = plan
            try:
                self.link.publish(topic, json.dumps(message).encode())
            except BaseException:
                with self._lock:
                    self._open.pop(order_id, None)
                    self.store.delete_order(order_id)  # it never went out
                raise
            return self.order(order_id), True

    def order(self, order_id: str) -> TrackedOrder:
        """An order as it stands now.

        Raises:
            NotFound: no such order.
        """
        with self._lock:
            live = self._open.get(order_id)
        return live if live is not None else TrackedOrder.from_dict(self.store.order(order_id))

    def orders(self, vehicle: VehicleId | None, limit: int, offset: int) -> tuple[int, list[TrackedOrder]]:
        """A page of orders, newest first; open ones as they stand now."""
        total, docs = self.store.list_orders(str(vehicle) if vehicle else None, limit, offset)
        with self._lock:
            out = [self._open.get(d["order_id"]) or TrackedOrder.from_dict(d) for d in docs]
        return total, out

    def cancel(self, order_id: str) -> TrackedOrder:
        """Send ``cancelOrder`` for an open order; it is ``cancelled`` once the vehicle confirms.

        Raises:
            NotFound: no such order.
            Conflict: the order has ended already.
            BrokerUnreachable: the cancel could not be sent.
        """
        order = self.order(order_id)
        if order.final:
            raise Conflict(f"order {order_id!r} is {order.status} already: there is nothing to cancel")
        vehicle = VehicleId(order.manufacturer, order.serial)
        action_id = f"cancel-{uuid.uuid4().hex[:16]}"
        header = self.store.next_header_id(f"{vehicle}#instantActions")
        message = cancel_order(order.version, order.manufacturer, order.serial, action_id, header)
        topic = vehicle_topic(
            self.settings.mqtt_interface, order.version, order.manufacturer, order.serial, "instantActions"
        )
        with self._lock:
            live = self._open.get(order_id)
            if live is None:  # it ended a moment ago
                raise Conflict(f"order {order_id!r} has ended already: there is nothing to cancel")
            self._keep(cancel_requested(live, action_id, time.time()))
        try:
            self.link.publish(topic, json.dumps(message).encode())
        except BaseException:
            with self._lock:
                current = self._open.get(order_id)
                if current is not None and current.cancel_action_id == action_id:
                    self._keep(dataclasses.replace(current, cancel_action_id=live.cancel_action_id))
            raise
        return self.order(order_id)

    def vehicles(self) -> list[tuple[VehicleId, VehicleSeen]]:
        """Every vehicle followed or heard from."""
        return self.link.vehicles()

    def vehicle(self, vehicle: VehicleId) -> VehicleSeen:
        """What is known of a vehicle.

        Raises:
            NotFound: a vehicle never followed nor heard from.
        """
        seen = self.link.seen(vehicle)
        if seen is None:
            if self.link.is_followed(vehicle):
                return VehicleSeen()
            raise NotFound("vehicle", str(vehicle))
        return seen

    def current_order(self, vehicle: VehicleId, seen: VehicleSeen) -> TrackedOrder | None:
        """The order of ours the vehicle's last state is on (or was last on), if any."""
        if seen.state is None or not seen.state.order_id:
            return None
        try:
            order = self.order(seen.state.order_id)
        except NotFound:
            return None
        if order.manufacturer != vehicle.manufacturer or order.serial != vehicle.serial:
            return None
        return order

    def start_from(self, vehicle: VehicleId, trailers: int) -> VehicleStart:
        """Where a re-plan of a vehicle starts: its reported ``agvPosition``, trailers from its plan.

        Raises:
            NotFound: an unknown vehicle.
            Conflict: the vehicle has reported no initialized position.
        """
        seen = self.vehicle(vehicle)
        state = seen.state
        if state is None or state.position is None:
            raise Conflict(f"vehicle {vehicle} has reported no position (agvPosition) yet")
        pos = state.position
        if not pos.initialized:
            raise Conflict(f"vehicle {vehicle} reports its position as not initialized")

        def straight(reason: str, order: TrackedOrder | None = None, k: int | None = None) -> VehicleStart:
            progress = float(plan["s"][k]) if k is not None else None
            return VehicleStart(
                pos.x,
                pos.y,
                pos.theta,
                pos.map_id,
                None,
                "straight",
                order.order_id if order is not None else None,
                order.plan_id if order is not None else None,
                progress,
                off if k is not None else None,
                reason,
            )

        plan: dict[str, Any] = {}
        off = 0.0
        order = self.current_order(vehicle, seen)
        if order is None:
            return straight("the vehicle is on no order of this server's: the train is taken as straight")
        try:
            plan = self.store.plan(order.plan_id)
        except NotFound:
            return straight("the order's plan was deleted", order)
        vehicles = len(plan["poses"][0])
        if vehicles - 1 != trailers:
            return straight(
                f"the executing plan's train has {vehicles - 1} trailers, this one {trailers}", order
            )
        last = order.node_ids.index(state.last_node_id) if state.last_node_id in order.node_ids else 0
        k, off = progress_sample(plan, last, pos.x, pos.y)
        if off > OFF_PLAN_M:
            return straight(
                f"the vehicle is {off:.2f} m off the executing plan's path (over {OFF_PLAN_M} m)", order, k
            )
        # Headings as the planner takes them: wrapped to [-pi, pi).
        yaws = tuple(math.remainder(float(p[2]), math.tau) for p in plan["poses"][k][1:])
        return VehicleStart(
            pos.x,
            pos.y,
            pos.theta,
            pos.map_id,
            yaws,
            "plan",
            order.order_id,
            order.plan_id,
            float(plan["s"][k]),
            off,
            "",
        )
