"""The master control's long-lived MQTT link to its vehicles (VDA 5050 §6.5, §6.10).

One paho-mqtt client for the whole server. It runs on paho's own network
thread (``loop_start``), so the server's event loop never waits on the
broker; it reconnects by itself with a growing delay (1 s, 2 s, 4 s, ... up
to ``reconnect_max_s``) and subscribes again on every connect. For every
followed vehicle it subscribes to
``{interface}/+/{manufacturer}/{serial}/state``, ``/connection`` and
``/factsheet`` (the ``+`` takes every major version), keeps the vehicle's
last state, connection and factsheet version, and hands each to a
:class:`Listener`.

A vehicle's message is never trusted to be well-formed: one over
``max_message_bytes`` is dropped before it is parsed, one that does not
parse is dropped, and both are counted (:class:`LinkStats`); an exception
in the listener is caught and counted too. Nothing a vehicle sends stops
the network thread.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

from trailerplan.vda5050.mqtt import Broker, BrokerUnreachable
from trailerplan.vda5050.state import (
    Connection,
    MalformedMessage,
    VehicleState,
    parse_connection,
    parse_factsheet_version,
    parse_state,
    parse_topic,
)

__all__ = ["LinkStats", "Listener", "VehicleId", "VehicleLink", "VehicleSeen"]

log = logging.getLogger("trailerplan.vda5050.link")

DEFAULT_MAX_MESSAGE_BYTES = 256 * 1024
_SUBTOPICS = ("state", "connection", "factsheet")


@dataclass(frozen=True, slots=True, order=True)
class VehicleId:
    """A vehicle as VDA 5050 names it: manufacturer and serial number.

    >>> str(VehicleId("acme", "tug-7"))
    'acme/tug-7'
    """

    manufacturer: str
    serial: str

    def __str__(self) -> str:
        return f"{self.manufacturer}/{self.serial}"


@dataclass(frozen=True, slots=True)
class VehicleSeen:
    """What the link last heard from one vehicle (times are the server's clock, Unix s).

    Attributes:
        state: The last well-formed state, parsed.
        state_json: That state as the vehicle sent it.
        state_at: When it arrived.
        connection: The last connection message.
        connection_at: When it arrived.
        factsheet_version: The protocol version of its last factsheet, if it published one.
        state_version: The ``version`` header of its last state or connection message.
        messages: Well-formed messages from it since the server started.
    """

    state: VehicleState | None = None
    state_json: str | None = None
    state_at: float | None = None
    connection: Connection | None = None
    connection_at: float | None = None
    factsheet_version: str | None = None
    state_version: str | None = None
    messages: int = 0


@dataclass(frozen=True, slots=True)
class LinkStats:
    """The link's counters since the server started."""

    connected: bool
    connects: int
    disconnects: int
    received: int
    dropped_oversized: int
    dropped_malformed: int
    dropped_foreign: int
    listener_errors: int
    followed: int

    @property
    def dropped(self) -> int:
        """Every message dropped, for whatever reason."""
        return self.dropped_oversized + self.dropped_malformed + self.dropped_foreign


class Listener(Protocol):
    """Who the link tells (called on the link's network thread: keep it short)."""

    def on_state(self, vehicle: VehicleId, state: VehicleState, seen: VehicleSeen) -> None:
        """A well-formed state arrived."""

    def on_connection(self, vehicle: VehicleId, connection: Connection, seen: VehicleSeen) -> None:
        """A connection message arrived (or the retained one, on subscribing)."""

    def on_factsheet(self, vehicle: VehicleId, version: str, seen: VehicleSeen) -> None:
        """A factsheet arrived."""


class VehicleLink:
    """One long-lived MQTT client following vehicles' ``state`` and ``connection`` topics."""

    def __init__(
        self,
        broker: Broker,
        interface: str,
        listener: Listener,
        *,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        reconnect_max_s: int = 10,
        keepalive_s: int = 15,
    ):
        import paho.mqtt.client as mqtt

        self.broker = broker
        self.interface = interface
        self.max_message_bytes = max_message_bytes
        self._listener = listener
        self._lock = threading.Lock()
        self._followed: set[VehicleId] = set()
        self._seen: dict[VehicleId, VehicleSeen] = {}
        self._pending_subs: dict[int, threading.Event] = {}
        self._acked: set[int] = set()
        self._connected = threading.Event()
        self._counts = dict.fromkeys(
            (
                "connects",
                "disconnects",
                "received",
                "dropped_oversized",
                "dropped_malformed",
                "dropped_foreign",
                "listener_errors",
            ),
            0,
        )
        self._keepalive = keepalive_s
        self._client = mqtt.Client(
            mqtt.CallbackAPIVersion.VERSION2,
            client_id=f"trailerplan-{uuid.uuid4().hex[:12]}",
            protocol=mqtt.MQTTv311,
        )
        if broker.username is not None:
            self._client.username_pw_set(broker.username, broker.password)
        if broker.tls:
            self._client.tls_set()
        self._client.reconnect_delay_set(1, max(1, reconnect_max_s))
        self._client.on_connect = self._on_connect
        self._client.on_disconnect = self._on_disconnect
        self._client.on_message = self._on_message
        self._client.on_subscribe = self._on_subscribe
        self._started = False
        self._stopping = False

    # -- life -------------------------------------------------------------------
    def start(self) -> None:
        """Connect in the background; a broker that is down now is retried until it is up."""
        self._client.connect_async(self.broker.host, self.broker.port, keepalive=self._keepalive)
        self._client.loop_start()
        self._started = True

    def stop(self) -> None:
        """Disconnect and stop the network thread."""
        if self._started:
            self._stopping = True
            self._client.disconnect()
            self._client.loop_stop()
            self._started = False

    @property
    def connected(self) -> bool:
        """Whether the link is connected to the broker now."""
        return self._connected.is_set()

    def wait_connected(self, timeout_s: float) -> bool:
        """Wait until connected (or the time is up)."""
        return self._connected.wait(timeout_s)

    def stats(self) -> LinkStats:
        """The counters."""
        with self._lock:
            return LinkStats(connected=self.connected, followed=len(self._followed), **self._counts)

    # -- vehicles ---------------------------------------------------------------
    def restore(self, seen: Iterable[tuple[VehicleId, VehicleSeen]]) -> None:
        """Start from what was heard before a restart (the stored last states)."""
        with self._lock:
            for vehicle, record in seen:
                self._seen.setdefault(vehicle, record)

    def seen(self, vehicle: VehicleId) -> VehicleSeen | None:
        """What was last heard from a vehicle, if anything."""
        with self._lock:
            return self._seen.get(vehicle)

    def vehicles(self) -> list[tuple[VehicleId, VehicleSeen]]:
        """Every vehicle followed or heard from, sorted."""
        with self._lock:
            known = set(self._seen) | self._followed
            return [(v, self._seen.get(v, VehicleSeen())) for v in sorted(known)]

    def is_followed(self, vehicle: VehicleId) -> bool:
        """Whether the link subscribes to a vehicle's topics."""
        with self._lock:
            return vehicle in self._followed

    def follow(self, vehicle: VehicleId, wait_s: float = 0.0) -> bool:
        """Subscribe to a vehicle's topics (now, and on every reconnect).

        With ``wait_s``, waits for the broker to confirm a new subscription, so that a
        message the vehicle sends right after is not missed. Returns whether the
        subscription is in place (always true for a vehicle already followed).
        """
        with self._lock:
            if vehicle in self._followed:
                return True
            self._followed.add(vehicle)
        if not self.connected:
            return False  # subscribed on connect
        done = self._subscribe([vehicle])
        return done.wait(wait_s) if wait_s > 0 else False

    def topics(self, vehicle: VehicleId) -> list[tuple[str, int]]:
        """The topic filters and QoS the link subscribes to for a vehicle."""
        base = f"{self.interface}/+/{vehicle.manufacturer}/{vehicle.serial}"
        # connection at QoS 1: VDA 5050 sends it so, and it carries the last will.
        return [(f"{base}/{sub}", 1 if sub == "connection" else 0) for sub in _SUBTOPICS]

    def _subscribe(self, vehicles: Iterable[VehicleId]) -> threading.Event:
        done = threading.Event()
        filters = [t for v in vehicles for t in self.topics(v)]
        if not filters:
            done.set()
            return done
        result, mid = self._client.subscribe(filters)
        if result != 0 or mid is None:
            return done  # not connected: on_connect subscribes again
        with self._lock:
            # The broker may have answered before we got here.
            if mid in self._acked:
                self._acked.discard(mid)
                done.set()
            else:
                self._pending_subs[mid] = done
        return done

    # -- sending ----------------------------------------------------------------
    def publish(self, topic: str, payload: bytes, qos: int = 0, timeout_s: float = 5.0) -> None:
        """Publish one message on the long-lived connection.

        Raises:
            BrokerUnreachable: not connected, or the message not handed over within ``timeout_s``.
        """
        where = f"{self.broker.host}:{self.broker.port}"
        if not self.connected:
            raise BrokerUnreachable(f"not connected to the MQTT broker at {where} (reconnecting)")
        info = self._client.publish(topic, payload, qos=qos)
        try:
            info.wait_for_publish(timeout=timeout_s)
        except (RuntimeError, ValueError) as exc:
            raise BrokerUnreachable(f"the MQTT broker at {where} did not take the message ({exc})") from None
        if not info.is_published():
            raise BrokerUnreachable(f"the MQTT broker at {where} did not take the message in time")

    # -- paho's callbacks (its network thread) ------------------------------------
    def _on_connect(self, client: Any, userdata: Any, flags: Any, reason: Any, properties: Any) -> None:
        if getattr(reason, "is_failure", False):
            log.warning(
                "the MQTT broker at %s:%s refused the link: %s", self.broker.host, self.broker.port, reason
            )
            return
        with self._lock:
            self._counts["connects"] += 1
            followed = sorted(self._followed)
        self._connected.set()
        log.info(
            "vehicle link connected to %s:%s, following %d", self.broker.host, self.broker.port, len(followed)
        )
        self._subscribe(followed)

    def _on_disconnect(self, client: Any, userdata: Any, flags: Any, reason: Any, properties: Any) -> None:
        was = self._connected.is_set()
        self._connected.clear()
        if was and not self._stopping:
            with self._lock:
                self._counts["disconnects"] += 1
            log.warning("vehicle link lost the MQTT broker (%s); reconnecting", reason)

    def _on_subscribe(self, client: Any, userdata: Any, mid: int, reasons: Any, properties: Any) -> None:
        with self._lock:
            done = self._pending_subs.pop(mid, None)
            if done is None:
                self._acked.add(mid)
        if done is not None:
            done.set()

    def _count(self, key: str) -> int:
        with self._lock:
            self._counts[key] += 1
            return self._counts[key]

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        try:
            self._handle(msg.topic, msg.payload)
        except Exception:  # a listener's bug must not end the network thread
            if self._count("listener_errors") == 1:
                log.exception("the vehicle listener failed on a message from %s", msg.topic)
        # Hand the GIL over after every message: under a flood this thread would otherwise keep
        # it for whole switch intervals (5 ms) at a time, and the server's event loop, which
        # needs it a dozen times per request, would wait that long each time.
        time.sleep(0)

    def _drop(self, key: str, topic: str, why: str) -> None:
        n = self._count(key)
        # The first drop of each kind is logged, then every 1000th: a flood must not flood the log.
        if n == 1 or n % 1000 == 0:
            log.warning("dropped a message on %s (%s); %d dropped so far for %s", topic, why, n, key)

    def _handle(self, topic: str, payload: bytes) -> None:
        self._count("received")
        if len(payload) > self.max_message_bytes:
            self._drop("dropped_oversized", topic, f"{len(payload)} bytes, over {self.max_message_bytes}")
            return
        parts = parse_topic(topic)
        if parts is None:
            self._drop("dropped_foreign", topic, "not a vehicle topic")
            return
        _, manufacturer, serial, sub = parts
        vehicle = VehicleId(manufacturer, serial)
        with self._lock:
            followed = vehicle in self._followed
        if not followed or sub not in _SUBTOPICS:
            self._drop("dropped_foreign", topic, "not a followed vehicle's topic")
            return
        if not payload and sub in ("connection", "factsheet"):
            return  # a retained message being cleared: nothing to learn
        now = time.time()
        try:
            if sub == "state":
                state = parse_state(payload)
                seen = self._update(
                    vehicle,
                    state=state,
                    state_json=payload.decode("utf-8"),
                    state_at=now,
                    state_version=state.version,
                )
                self._listener.on_state(vehicle, state, seen)
            elif sub == "connection":
                conn = parse_connection(payload)
                seen = self._update(vehicle, connection=conn, connection_at=now, state_version=conn.version)
                self._listener.on_connection(vehicle, conn, seen)
            else:
                version = parse_factsheet_version(payload)
                seen = self._update(vehicle, factsheet_version=version)
                self._listener.on_factsheet(vehicle, version, seen)
        except MalformedMessage as exc:
            self._drop("dropped_malformed", topic, str(exc))

    def _update(self, vehicle: VehicleId, **changes: Any) -> VehicleSeen:
        with self._lock:
            old = self._seen.get(vehicle, VehicleSeen())
            new = dataclasses.replace(old, messages=old.messages + 1, **changes)
            self._seen[vehicle] = new
            return new
