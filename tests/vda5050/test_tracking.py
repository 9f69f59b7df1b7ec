"""An order's life from state messages, and the messages read defensively.

The states here are the ones the third-party virtual AGV (vda-5050-lib 1.4.0) sends, trimmed to
the fields VDA 5050 2.0.0 requires; the service tests drive the real one.
"""

from __future__ import annotations

import json

import jsonschema
import pytest

from trailerplan.vda5050.orders import load_schema
from trailerplan.vda5050.state import MalformedMessage, parse_connection, parse_state
from trailerplan.vda5050.tracking import TrackedOrder, advance, cancel_requested, expire

NODES = ("o-1-n0", "o-1-n1", "o-1-n2")


def state(
    order_id="o-1",
    last="o-1-n0",
    nodes=NODES,
    edges=("o-1-e0", "o-1-e1"),
    driving=False,
    errors=(),
    actions=(),
) -> dict:
    return {
        "headerId": 1,
        "timestamp": "2026-01-01T00:00:00.00Z",
        "version": "2.0.0",
        "manufacturer": "acme",
        "serialNumber": "tug-7",
        "orderId": order_id,
        "orderUpdateId": 0,
        "lastNodeId": last,
        "lastNodeSequenceId": 0,
        "nodeStates": [{"nodeId": n, "sequenceId": 2 * i, "released": True} for i, n in enumerate(nodes)],
        "edgeStates": [{"edgeId": e, "sequenceId": 2 * i + 1, "released": True} for i, e in enumerate(edges)],
        "driving": driving,
        "actionStates": [{"actionId": a, "actionStatus": s} for a, s in actions],
        "batteryState": {"batteryCharge": 100, "charging": False},
        "operatingMode": "AUTOMATIC",
        "errors": list(errors),
        "safetyState": {"eStop": "NONE", "fieldViolation": False},
        "agvPosition": {"x": 6.0, "y": 4.0, "theta": 0.0, "mapId": "demo", "positionInitialized": True},
    }


def parsed(**kw) -> object:
    return parse_state(json.dumps(state(**kw)).encode())


def sent() -> TrackedOrder:
    return TrackedOrder.sent("o-1", "acme", "tug-7", "2.0.0", "plan-1", NODES, 100.0)


def test_the_test_states_are_valid_200_states():
    jsonschema.validate(state(), load_schema("2.0.0", "state"))


def test_an_order_goes_sent_accepted_running_finished():
    o = sent()
    # The vehicle takes it and passes the first node, where it stands.
    o = advance(o, parsed(nodes=NODES[1:]), 101.0)
    assert (o.status, o.nodes_done) == ("accepted", 1)
    o = advance(o, parsed(nodes=NODES[1:], driving=True), 102.0)
    assert (o.status, o.nodes_done) == ("running", 1)
    # Stopped at the middle node, between two edges: still running.
    o = advance(o, parsed(last="o-1-n1", nodes=NODES[2:], edges=("o-1-e1",)), 103.0)
    assert (o.status, o.nodes_done) == ("running", 2)
    same = advance(o, parsed(last="o-1-n1", nodes=NODES[2:], edges=("o-1-e1",)), 103.5)
    assert same is o  # nothing new: nothing to store
    o = advance(o, parsed(last="o-1-n2", nodes=(), edges=()), 104.0)
    assert (o.status, o.nodes_done, o.nodes_total) == ("finished", 3, 3)
    assert [s for s, _ in o.history] == ["sent", "accepted", "running", "finished"]
    assert [t for _, t in o.history] == [100.0, 101.0, 102.0, 104.0]
    assert advance(o, parsed(order_id="o-2"), 105.0) is o  # final


def test_a_rejection_keeps_the_vehicles_words():
    err = {
        "errorType": "noRouteError",
        "errorLevel": "WARNING",
        "errorDescription": "first node of new order not within deviation range",
        "errorReferences": [
            {"referenceKey": "topic", "referenceValue": "order"},
            {"referenceKey": "orderId", "referenceValue": "o-1"},
        ],
    }
    # The vehicle stays on its old order and lists the error: rejected, verbatim.
    o = advance(sent(), parsed(order_id="old", nodes=(), edges=(), errors=[err]), 101.0)
    assert o.status == "rejected"
    assert o.error.as_dict() == err
    # An error about another order changes nothing.
    other = {**err, "errorReferences": [{"referenceKey": "orderId", "referenceValue": "o-9"}]}
    assert advance(sent(), parsed(order_id="old", nodes=(), edges=(), errors=[other]), 101.0).status == "sent"


def test_silence_is_unacknowledged_and_a_late_word_still_counts():
    o = sent()
    assert expire(o, 109.0, 10.0) is o
    late = expire(o, 110.5, 10.0)
    assert late.status == "unacknowledged"
    assert advance(late, parsed(nodes=NODES[1:], driving=True), 112.0).status == "running"


def test_a_cancel_counts_once_the_vehicle_confirms_it():
    o = advance(sent(), parsed(nodes=NODES[1:], driving=True), 101.0)
    o = cancel_requested(o, "cancel-1", 102.0)
    # Sent, not yet done: still running.
    o = advance(o, parsed(nodes=NODES[1:], driving=True, actions=[("cancel-1", "RUNNING")]), 102.5)
    assert o.status == "running" and o.cancel_action_id == "cancel-1"
    o = advance(o, parsed(nodes=(), edges=(), actions=[("cancel-1", "FINISHED")]), 103.0)
    assert o.status == "cancelled" and o.nodes_done == 1  # it stopped after the first node


def test_dropped_orders_and_stopping_errors_fail():
    running = advance(sent(), parsed(nodes=NODES[1:], driving=True), 101.0)
    moved = advance(running, parsed(order_id="o-2"), 102.0)
    assert moved.status == "failed" and "o-2" in moved.reason
    dropped = advance(running, parsed(last="o-1-n1", nodes=(), edges=()), 102.0)
    assert dropped.status == "failed" and "o-1-n1" in dropped.reason
    fatal = {"errorType": "batteryLowError", "errorLevel": "FATAL", "errorReferences": []}
    stopped = advance(running, parsed(nodes=NODES[1:], errors=[fatal]), 102.0)
    assert stopped.status == "failed" and stopped.error.error_type == "batteryLowError"


def test_a_tracked_order_survives_the_store():
    o = advance(
        sent(),
        parsed(
            order_id="old",
            errors=[
                {
                    "errorType": "x",
                    "errorLevel": "WARNING",
                    "errorReferences": [{"referenceKey": "orderId", "referenceValue": "o-1"}],
                }
            ],
        ),
        1.0,
    )
    back = TrackedOrder.from_dict(json.loads(json.dumps(o.as_dict())))
    assert back == o


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"not json",
        b"\xff\xfe{}",
        b"[" * 100_000,
        b"[]",
        b'"state"',
        json.dumps({**state(), "orderId": 7}).encode(),
        json.dumps({**state(), "driving": "yes"}).encode(),
        json.dumps({**state(), "nodeStates": [{"nodeId": None}]}).encode(),
        json.dumps({**state(), "errors": [{"errorType": "x"}]}).encode(),
        json.dumps({**state(), "version": "two"}).encode(),
        json.dumps({k: v for k, v in state().items() if k != "lastNodeId"}).encode(),
        json.dumps({**state(), "agvPosition": {"x": "1", "y": 0, "theta": 0, "mapId": "m"}}).encode(),
        json.dumps({**state(), "agvPosition": {"x": 1e400, "y": 0, "theta": 0, "mapId": "m"}}).encode(),
    ],
)
def test_malformed_states_are_refused_not_crashed_on(payload):
    with pytest.raises(MalformedMessage):
        parse_state(payload)


def test_connection_messages_of_20_and_30():
    assert parse_connection(b'{"version": "2.0.0", "connectionState": "ONLINE"}').state == "ONLINE"
    assert parse_connection(b'{"version": "3.0.0", "connectionState": "CONNECTION_BROKEN"}').state == (
        "CONNECTIONBROKEN"
    )
    with pytest.raises(MalformedMessage):
        parse_connection(b'{"version": "2.0.0", "connectionState": "MAYBE"}')
