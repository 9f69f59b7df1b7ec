"""Vehicle link benchmark: ``/health`` while a flood of malformed vehicle states arrives.

A real ``trailerplan serve`` follows the stock virtual AGV (vda-5050-lib, ``npm ci`` in
tests/vda5050/agv first) over a Mosquitto broker on loopback. ``/health`` is timed on the idle
server (the baseline, in the same run), then again while another client publishes ``--messages``
malformed states (and one 300 KiB state every 200) on the vehicle's state topic as fast as it
can. Prints JSON: ``/health`` latency idle and under the flood, how long the flood took to
send, and the link's counters (every malformed message dropped and counted).

    python bench/vehicle_link.py [--messages 3000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
from common import emit, percentile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.service.server import Server, free_port
from tests.vehicles import Mosquitto, VirtualAgv

BAD = [b"{not json", b"[]", b'{"orderId": 7}', b"\xff" * 64, b"[" * 5000]


def _health(client: httpx.Client, until: threading.Event | None, at_least: int) -> list[float]:
    out: list[float] = []
    while (until is not None and not until.is_set()) or len(out) < at_least:
        t0 = time.perf_counter()
        client.get("/health")
        out.append(time.perf_counter() - t0)
        time.sleep(0.005)
    return out


def run(messages: int, rounds: int) -> dict:
    import paho.mqtt.client as mqtt

    idle: list[float] = []
    flooded: list[float] = []
    send_s: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        broker = Mosquitto(folder, free_port()).start()
        agv = VirtualAgv(broker.url, "acme", "tug-7", 6.0, 4.0, 0.0, "demo-warehouse").start()
        srv = Server(folder / "data", workers=1, mqtt_url=broker.url, vehicles="acme/tug-7@2.0.0").start()
        flood = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        flood.connect("127.0.0.1", broker.port)
        flood.loop_start()
        try:
            time.sleep(1.0)
            with httpx.Client(base_url=srv.url, timeout=30) as client:
                for _ in range(rounds):
                    idle += _health(client, None, 150)
                    done = threading.Event()

                    def send() -> None:
                        t0 = time.perf_counter()
                        for i in range(messages):
                            flood.publish("uagv/v2/acme/tug-7/state", BAD[i % len(BAD)], qos=1)
                            if i % 200 == 0:
                                flood.publish("uagv/v2/acme/tug-7/state", b" " * (300 * 1024), qos=1)
                        send_s.append(time.perf_counter() - t0)
                        done.set()  # noqa: B023 - each round's own event, joined below

                    sender = threading.Thread(target=send)
                    sender.start()
                    flooded += _health(client, done, 100)
                    sender.join()
                    time.sleep(2.0)
                link = client.get("/vehicles").json()["link"]
        finally:
            flood.loop_stop()
            srv.stop()
            agv.stop()
            broker.stop()

    def ms(values: list[float], q: float) -> float | None:
        p = percentile(values, q)
        return None if p is None else round(p * 1e3, 1)

    return {
        "benchmark": "vehicle_link",
        "messages_per_round": messages,
        "rounds": rounds,
        "flood_send_s": [round(s, 3) for s in send_s],
        "health_ms_idle": {"p50": ms(idle, 50), "p95": ms(idle, 95), "polls": len(idle)},
        "health_ms_flood": {"p50": ms(flooded, 50), "p95": ms(flooded, 95), "polls": len(flooded)},
        "link": link,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--messages", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    emit(run(args.messages, args.rounds))


if __name__ == "__main__":
    main()
