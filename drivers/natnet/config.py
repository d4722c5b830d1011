"""Configuration of the NatNet client: server address, ports, mode, timeouts, limits."""

import ipaddress
import math
from dataclasses import dataclass

from drivers.errors import InputError
from drivers.protocol.natnet import (
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    NatNetVersion,
)

_REQUESTED_VERSION = NatNetVersion(4, 1)


@dataclass(frozen=True)
class NatNetConfig:
    """Where the NatNet server is and how to listen to it.

    Attributes
    ----------
    server_address
        The server's host name or IPv4 address (from the mission file, never hard-coded).
    local_address
        Local interface to bind and to join the multicast group on [IPv4].
    command_port
        The server's command port [UDP].
    data_port
        Local port frames arrive on [UDP]; 0 lets the OS choose (unicast only).
    stream_port
        The server's port frames are sent from [UDP] (Motive: its data port, 1511 unless
        changed); frames from any other port are dropped. None: learnt from the first frame
        after the handshake (:class:`~drivers.natnet.guard.SourceGuard`), which a stranger
        on the server's address sending frames all along may win.
    multicast
        True to join :attr:`multicast_group` for frames; False for unicast.
    multicast_group
        The server's multicast group [IPv4].
    requested_version
        Bitstream version asked for in CONNECT.
    required_bodies
        Rigid bodies that must be in the model definitions, else connecting fails: names,
        or streaming ids (ints).
    reply_timeout
        Wait for each reply on the command port [s].
    reply_attempts
        Requests sent before giving up.
    keepalive_interval
        Period of KEEPALIVE in unicast mode [s].
    frame_timeout
        A frame iterator raises :class:`LinkError` after this long without a frame [s].
    queue_size
        Frames buffered per iterator; when full the oldest is discarded (``overflow``).
    clock_window
        Frames over which the clock offset and the latency statistics are taken.
    """

    server_address: str
    local_address: str = "0.0.0.0"
    command_port: int = DEFAULT_COMMAND_PORT
    data_port: int = DEFAULT_DATA_PORT
    stream_port: int | None = None
    multicast: bool = True
    multicast_group: str = DEFAULT_MULTICAST_GROUP
    requested_version: NatNetVersion = _REQUESTED_VERSION
    required_bodies: tuple[str | int, ...] = ()
    reply_timeout: float = 0.5
    reply_attempts: int = 3
    keepalive_interval: float = 1.0
    frame_timeout: float = 1.0
    queue_size: int = 8
    clock_window: int = 240

    def __post_init__(self) -> None:
        if not isinstance(self.server_address, str) or not self.server_address:
            raise InputError(f"server_address: expected a host name, got {self.server_address!r}")
        _ipv4(self.local_address, "local_address")
        if not _ipv4(self.multicast_group, "multicast_group").is_multicast:
            raise InputError(f"multicast_group: {self.multicast_group} is not multicast")
        ports = [("command_port", 1), ("data_port", 0)]
        if self.stream_port is not None:
            ports.append(("stream_port", 1))
        for name, low in ports:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 65535:
                raise InputError(f"{name}: expected a UDP port {low}…65535, got {value!r}")
        if self.multicast and self.data_port == 0:
            raise InputError("data_port: multicast needs the server's data port, not 0")
        for name in ("reply_timeout", "keepalive_interval", "frame_timeout"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0 < value < math.inf:
                raise InputError(f"{name}: expected a positive number of seconds, got {value!r}")
        for name in ("reply_attempts", "queue_size", "clock_window"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{name}: expected a positive integer, got {value!r}")
        if not all(_body(n) for n in self.required_bodies):
            raise InputError(
                f"required_bodies: expected names or streaming ids, got {self.required_bodies!r}"
            )


def _body(selector: object) -> bool:
    """Whether ``selector`` names a rigid body (a non-empty name) or is a streaming id."""
    if isinstance(selector, str):
        return bool(selector)
    return isinstance(selector, int) and not isinstance(selector, bool) and selector >= 0


def _ipv4(text: str, name: str) -> ipaddress.IPv4Address:
    try:
        return ipaddress.IPv4Address(text)
    except (ipaddress.AddressValueError, ValueError, TypeError):
        raise InputError(f"{name}: expected a dotted IPv4 address, got {text!r}") from None
