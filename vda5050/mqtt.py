"""VDA 5050 over MQTT: the broker URL and the vehicles' topics.

The connection itself is the long-lived :class:`~trailerplan.vda5050.link.VehicleLink`.
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import unquote, urlsplit

from trailerplan.errors import InvalidRequestError

__all__ = ["Broker", "BrokerUnreachable", "order_topic", "parse_broker", "vehicle_topic"]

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


def vehicle_topic(interface: str, version: str, manufacturer: str, serial: str, subtopic: str) -> str:
    """A vehicle's topic: ``{interfaceName}/{majorVersion}/{manufacturer}/{serialNumber}/{subtopic}``.

    Examples:
        >>> vehicle_topic("uagv", "2.0.0", "acme", "tug-7", "instantActions")
        'uagv/v2/acme/tug-7/instantActions'
    """
    return f"{interface}/v{version.split('.')[0]}/{manufacturer}/{serial}/{subtopic}"


def order_topic(interface: str, version: str, manufacturer: str, serial: str) -> str:
    """The VDA 5050 order topic.

    Examples:
        >>> order_topic("uagv", "2.1.0", "acme", "tug-7")
        'uagv/v2/acme/tug-7/order'
    """
    return vehicle_topic(interface, version, manufacturer, serial, "order")
