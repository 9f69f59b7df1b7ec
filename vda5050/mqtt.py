"""VDA 5050 orders to vehicles over MQTT: the broker URL, the topic, one publish at QoS 0.

paho-mqtt (a well-kept client) is imported inside :func:`publish`: only
dispatching pays for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import unquote, urlsplit

from trailerplan.errors import InvalidRequestError

__all__ = ["Broker", "BrokerUnreachable", "order_topic", "parse_broker", "publish"]

DEFAULT_PORT = 1883
DEFAULT_TLS_PORT = 8883


class BrokerUnreachable(ConnectionError):
    """The broker refused the connection, or did not take the message in time."""


@dataclass(frozen=True, slots=True)
class Broker:
    """Where orders go.

    Attributes:
        host: Broker host.
        port: Broker port.
        tls: ``mqtts://``: connect with TLS.
        username: Optional user name.
        password: Optional password.
    """

    host: str
    port: int = DEFAULT_PORT
    tls: bool = False
    username: str | None = None
    password: str | None = None


def parse_broker(url: str) -> Broker:
    """``mqtt://[USER[:PASSWORD]@]HOST[:PORT]`` (or ``mqtts://`` for TLS) as a :class:`Broker`.

    Examples:
        >>> parse_broker("mqtt://fleet:s3cret@10.0.0.5:1884")
        Broker(host='10.0.0.5', port=1884, tls=False, username='fleet', password='s3cret')

    Raises:
        InvalidRequestError: not an MQTT URL.
    """
    parts = urlsplit(url)
    if parts.scheme not in ("mqtt", "mqtts") or not parts.hostname:
        raise InvalidRequestError(
            "must be mqtt://[user:password@]host[:port] (or mqtts://)", field="mqtt_url"
        )
    try:
        port = parts.port
    except ValueError:
        raise InvalidRequestError("has a port that is not a number in 1..65535", field="mqtt_url") from None
    tls = parts.scheme == "mqtts"
    return Broker(
        parts.hostname,
        port or (DEFAULT_TLS_PORT if tls else DEFAULT_PORT),
        tls,
        unquote(parts.username) if parts.username else None,
        unquote(parts.password) if parts.password else None,
    )


def order_topic(interface: str, version: str, manufacturer: str, serial: str) -> str:
    """The VDA 5050 order topic: ``{interfaceName}/{majorVersion}/{manufacturer}/{serialNumber}/order``.

    Examples:
        >>> order_topic("uagv", "2.1.0", "acme", "tug-7")
        'uagv/v2/acme/tug-7/order'
    """
    return f"{interface}/v{version.split('.')[0]}/{manufacturer}/{serial}/order"


def publish(broker: Broker, topic: str, payload: bytes, timeout_s: float = 5.0) -> None:
    """Publish one message at QoS 0 (VDA 5050's choice for orders) and disconnect.

    Raises:
        BrokerUnreachable: no connection, or the message not sent within ``timeout_s``.
    """
    import paho.mqtt.client as mqtt

    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="", protocol=mqtt.MQTTv311)
    if broker.username is not None:
        client.username_pw_set(broker.username, broker.password)
    if broker.tls:
        client.tls_set()
    try:
        client.connect(broker.host, broker.port, keepalive=10)
    except (OSError, ValueError) as exc:
        raise BrokerUnreachable(
            f"cannot reach the MQTT broker at {broker.host}:{broker.port} ({exc})"
        ) from None
    client.loop_start()
    try:
        info = client.publish(topic, payload, qos=0)
        info.wait_for_publish(timeout=timeout_s)
        if not info.is_published():
            raise BrokerUnreachable(f"the MQTT broker at {broker.host}:{broker.port} did not take the order")
    finally:
        client.disconnect()
        client.loop_stop()
