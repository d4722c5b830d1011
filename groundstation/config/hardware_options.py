"""``groundstation mission`` on hardware: the station's options from a hardware profile and the
command line.

Each field comes from its flag if given, else from the profile (``--hardware``,
:mod:`groundstation.config.hardware_profile`), else from the default below; :func:`hardware_options`
says in one line where each came from (:attr:`HardwareChoice.summary`):

=====================  ===============================  ====================================
field                  flag                             without flag and profile
=====================  ===============================  ====================================
drone link             ``--crazyflie URI`` or           refused
                       ``--mavlink URL``
MAVLink signing key    ``--signing-key FILE``           none
NatNet server          ``--natnet HOST``                refused (no silent 127.0.0.1)
local interface        ``--natnet-local IP``            127.0.0.1 for a server on this
                                                        machine, else 0.0.0.0
multicast              ``--natnet-multicast``,          unicast
                       ``--no-natnet-multicast``
up axis                ``--natnet-up-axis z|y``         z, said so in the summary
=====================  ===============================  ====================================

The profile alone gives the rigid bodies, the NatNet ports and the multicast group. A link
flag replaces the profile's link whatever its kind (``--mavlink`` over a profile's
``crazyflie``, and the other way round). MAVLink URLs are read by
:func:`drivers.mavlink.address.parse_mavlink_url`.
"""

import ipaddress
import socket
from dataclasses import dataclass

from drivers.errors import InputError
from drivers.mavlink.address import parse_mavlink_url
from drivers.protocol.natnet import DEFAULT_DATA_PORT
from groundstation.config.hardware_profile import (
    CRAZYFLIE_SCHEMES,
    HardwareProfile,
    NatNetSpec,
    load_profile,
    profile_source,
)
from groundstation.config.mocap_axes import BodyNames, UpAxis, describe
from groundstation.errors import ConfigError


@dataclass(frozen=True)
class HardwareChoice:
    """The hardware a run flies with, and where each part came from."""

    drone_uri: str
    link_options: dict
    natnet: NatNetSpec
    """The NatNet fields after the flags (server, local interface and data port filled)."""
    bodies: BodyNames
    news: tuple[str, int] | None
    """The terrain news server to subscribe to (``--news``), None for none."""
    summary: str
    """One line for people: link, mocap, up axis, bodies and the source of each."""


def load_hardware(args) -> HardwareProfile | None:
    """The profile ``--hardware`` names (a file, or a shipped profile's name), or None."""
    name = getattr(args, "hardware", None)
    return None if name is None else load_profile(profile_source(str(name)))


def choose_hardware(args, profile: HardwareProfile | None) -> HardwareChoice:
    """The link, mocap and bodies of ``args`` over ``profile`` (module docstring).

    Raises
    ------
    ConfigError
        If no link or no NatNet server is given, or a flag's value is malformed.
    """
    where = f"profile {profile.name}" if profile is not None else ""
    uri, link_from = _link(args, profile)
    key = getattr(args, "signing_key", None)
    key_from = "--signing-key"
    if key is None and profile is not None and not _is_crazyflie(uri):
        key, key_from = profile.link.signing_key, where
    if key is not None and _is_crazyflie(uri):
        raise ConfigError(f"{key_from}: a signing key is for MAVLink, the link is {uri}")
    spec = profile.natnet if profile is not None else NatNetSpec(up_axis=UpAxis.Z)
    server = args.natnet or spec.server
    if server is None:
        raise ConfigError(
            "give the mocap: --natnet HOST (the Motive machine; 127.0.0.1 if it is this one), "
            "or a hardware profile whose [natnet] names its server"
        )
    multicast = args.natnet_multicast if args.natnet_multicast is not None else spec.multicast
    up = UpAxis(args.natnet_up_axis) if args.natnet_up_axis else None
    up_from = "--natnet-up-axis" if up is not None else where or "assumed: no profile, no flag"
    up = up or spec.up_axis
    local = args.natnet_local or spec.local or ("127.0.0.1" if _loopback(server) else "0.0.0.0")
    data_port = spec.data_port
    if data_port is None:
        data_port = DEFAULT_DATA_PORT if multicast else 0
    natnet = NatNetSpec(
        up_axis=up, server=server, local=local, multicast=multicast,
        multicast_group=spec.multicast_group, command_port=spec.command_port,
        data_port=data_port, stream_port=spec.stream_port,
    )  # fmt: skip
    bodies = _bodies(profile)
    news = news_address(getattr(args, "news", None))
    names = ", ".join(
        f"{role} {describe(getattr(bodies, role))}"
        for role in BodyNames.ROLES
        if getattr(bodies, role) is not None
    )
    summary = (
        f"link {uri} ({link_from}); NatNet {server}:{natnet.command_port} "
        f"{'multicast ' + natnet.multicast_group if multicast else 'unicast'} on {local}, "
        f"{up.value.upper()} up ({up_from}); bodies {names} ({where or 'the defaults'}); "
        + ("no terrain news" if news is None else f"terrain news {news[0]}:{news[1]}")
    )
    options = {} if key is None else {"signing_key": key}
    return HardwareChoice(uri, options, natnet, bodies, news, summary)


def news_address(text: str | None) -> tuple[str, int] | None:
    """``--news HOST:PORT`` as (host, port), None without it.

    Raises
    ------
    ConfigError
        If it is not HOST:PORT with a port in 1 … 65535.
    """
    if text is None:
        return None
    host, colon, port = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]  # an IPv6 address in brackets
    elif ":" in host:
        host = ""  # an IPv6 address needs its brackets
    if not (colon and host and port.isascii() and port.isdigit() and 0 < int(port) < 65536):
        raise ConfigError(
            f"--news {text!r}: expected HOST:PORT, e.g. 127.0.0.1:19870 ([ADDRESS]:PORT for IPv6)"
        )
    return host, int(port)


def _link(args, profile: HardwareProfile | None) -> tuple[str, str]:
    """The drone URI and where it came from."""
    if args.crazyflie and args.mavlink:
        raise ConfigError("give --crazyflie URI or --mavlink URL, not both")
    if args.crazyflie:
        if not _is_crazyflie(args.crazyflie):
            raise ConfigError(
                f"--crazyflie {args.crazyflie!r}: expected radio://DONGLE/CHANNEL/RATE/ADDRESS "
                "or udp://HOST:PORT (for MAVLink, --mavlink URL)"
            )
        return args.crazyflie, "--crazyflie"
    if args.mavlink:
        try:
            return parse_mavlink_url(args.mavlink).uri, "--mavlink"
        except InputError as error:
            raise ConfigError(f"--mavlink: {error}") from None
    if profile is not None and (profile.link.crazyflie or profile.link.mavlink):
        return profile.link.crazyflie or profile.link.mavlink, f"profile {profile.name}"
    raise ConfigError(
        "give --sim, or a drone with --crazyflie URI or --mavlink URL (or a hardware "
        "profile whose [link] names one)"
    )


def _bodies(profile: HardwareProfile | None) -> BodyNames:
    if profile is None:
        return BodyNames()
    return BodyNames(**{role: getattr(profile.bodies, role) for role in BodyNames.ROLES})


def _is_crazyflie(uri: str) -> bool:
    return uri.startswith(CRAZYFLIE_SCHEMES) and uri not in CRAZYFLIE_SCHEMES


def _loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False
