"""The vehicle link against a real Mosquitto: it waits for a broker that is not up yet, follows the
vehicles it is told of, and a vehicle's garbage or a listener's fault never stops it."""

from __future__ import annotations

import json
import threading
import time

import paho.mqtt.client as mqtt
import pytest

from tests.service.server import free_port
from tests.vda5050.test_tracking import state
from tests.vehicles import Mosquitto
from trailerplan.vda5050.link import VehicleId, VehicleLink
from trailerplan.vda5050.mqtt import parse_broker


class Heard:
    """A listener that keeps what it hears, and fails on the serial number ``boom``."""

    def __init__(self):
        self.states: list = []
        self.connections: list = []
        self.versions: list = []
        self.event = threading.Event()

    def on_state(self, vehicle, st, seen):
        if vehicle.serial == "boom":
            raise RuntimeError("a listener's bug")
        self.states.append((vehicle, st))
        self.event.set()

    def on_connection(self, vehicle, conn, seen):
        self.connections.append((vehicle, conn.state))
        self.event.set()

    def on_factsheet(self, vehicle, version, seen):
        self.versions.append((vehicle, version))
        self.event.set()


def _wait(what, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if what():
            return True
        time.sleep(0.05)
    return False


@pytest.fixture
def broker_later(tmp_path):
    port = free_port()
    broker = Mosquitto(tmp_path, port)
    yield broker
    broker.stop()


def test_the_link_waits_for_the_broker_and_keeps_going(broker_later):
    heard = Heard()
    link = VehicleLink(
        parse_broker(broker_later.url), "uagv", heard, max_message_bytes=4096, reconnect_max_s=1
    )
    tug, boom = VehicleId("acme", "tug-7"), VehicleId("acme", "boom")
    link.follow(tug)
    link.start()  # no broker yet: it keeps trying
    try:
        time.sleep(1.2)
        assert not link.connected and link.stats().connects == 0
        broker_later.start()
        assert link.wait_connected(10), "the link did not connect once the broker was up"
        assert link.follow(boom, wait_s=5)  # subscribed, confirmed by the broker
        pub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        pub.connect("127.0.0.1", broker_later.port)
        pub.loop_start()
        try:
            # Retained connection and factsheet, as vehicles publish them; v3 topics too.
            pub.publish(
                "uagv/v2/acme/tug-7/connection", b'{"version": "2.0.0", "connectionState": "ONLINE"}', 1, True
            ).wait_for_publish(5)
            pub.publish("uagv/v3/acme/tug-7/factsheet", b'{"version": "3.0.0"}', 1, True).wait_for_publish(5)
            pub.publish("uagv/v2/acme/tug-7/state", b"{garbage", 1).wait_for_publish(5)
            pub.publish("uagv/v2/acme/tug-7/state", b"x" * 5000, 1).wait_for_publish(5)
            pub.publish("uagv/v2/acme/boom/state", json.dumps(state()).encode(), 1).wait_for_publish(5)
            pub.publish("uagv/v2/acme/tug-7/state", json.dumps(state(driving=True)).encode(), 1)
            pub.publish("uagv/v2/acme/other/state", json.dumps(state()).encode(), 1)  # not followed
            assert _wait(lambda: heard.states and heard.connections and heard.versions)
        finally:
            pub.loop_stop()
        assert heard.connections == [(tug, "ONLINE")] and heard.versions == [(tug, "3.0.0")]
        ((vehicle, st),) = heard.states
        assert vehicle == tug and st.driving is True and st.order_id == "o-1"
        seen = link.seen(tug)
        assert seen.state == st and seen.connection.state == "ONLINE" and seen.factsheet_version == "3.0.0"
        assert json.loads(seen.state_json)["driving"] is True and seen.messages == 3
        stats = link.stats()
        assert (stats.dropped_malformed, stats.dropped_oversized, stats.listener_errors) == (1, 1, 1)
        assert stats.dropped_foreign == 0 and stats.followed == 2  # "other" was never subscribed to
        assert [v for v, _ in link.vehicles()] == [boom, tug]
    finally:
        link.stop()
