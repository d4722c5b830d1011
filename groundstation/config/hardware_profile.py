"""Hardware profiles: a lab's drone link, motion capture and rigid bodies as versioned TOML.

A hardware profile is what ``groundstation mission --hardware PROFILE.toml`` flies with
(``docs/hardware.md``, "Flying real hardware", is the reference of every key). It is read as
a mission file is (:mod:`groundstation.config.toml_tables`: UTF-8 TOML, every fault at once, each
with its line and key, unknown keys refused with a hint), and checked by the dataclasses
below when they are built::

    format_version = 1
    name = "lab"

    [link]                      # one of crazyflie and mavlink (the command line may give it)
    crazyflie = "radio://0/80/2M/E7E7E7E7E7"

    [natnet]
    server = "192.168.1.10"     # the Motive machine (or --natnet HOST)
    up_axis = "y"               # required: Motive streams Y up unless set to Z up

    [bodies]                    # streaming names, or streaming ids (integers)
    drone = "cf7"

A refusal is a :class:`HardwareProfileError` (a
:class:`~groundstation.config.mission_checks.MissionError`, so a
:class:`~groundstation.errors.ConfigError`) listing every fault, e.g.::

    lab.toml: line 7: natnet.up_axis: unknown value 'Y-up'; valid values: "z", "y"

Profiles shipped with the package are in ``groundstation/scenarios/hardware`` (by name:
:func:`shipped_profiles`).
"""

import ipaddress
import logging
import os
import re
from dataclasses import dataclass, field, replace
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import ClassVar

from drivers.errors import InputError
from drivers.mavlink.address import parse_mavlink_url
from drivers.protocol.natnet import DEFAULT_COMMAND_PORT, DEFAULT_MULTICAST_GROUP
from groundstation.config.mission_checks import (
    Checks,
    Fault,
    MissionError,
    choice,
    describe,
    fault,
    integer,
    string,
)
from groundstation.config.mocap_axes import BodySelector, UpAxis
from groundstation.config.toml_tables import DocumentSchema, Warn, read_text
from groundstation.errors import ConfigError

__all__ = [
    "BodiesSpec",
    "HardwareProfile",
    "HardwareProfileError",
    "LinkSpec",
    "NatNetSpec",
    "UpAxis",
    "load_profile",
    "parse_profile",
    "profile_source",
    "shipped_profiles",
]

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1
SUPPORTED_FORMAT_VERSIONS = (1,)
CRAZYFLIE_SCHEMES = ("radio://", "udp://")
"""How a Crazyflie URI starts: the Crazyradio, or UDP (the fake, a simulator)."""
_HOST = re.compile(r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?")
MAX_STREAMING_ID = 2**31 - 1
"""NatNet's streaming ids are int32."""


class HardwareProfileError(MissionError):
    """A hardware profile that cannot be flown with; every fault, one per line."""


# ---------------------------------------------------------------------------------------
# Value checks of the profile's own kinds of values.
# ---------------------------------------------------------------------------------------


def _optional(check):
    """``check`` for a value that may be None (a key left out)."""

    def checked(path: str, value: object, *args):
        return None if value is None else check(path, value, *args)

    return checked


def _boolean(path: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise fault(path, f"wrong type: expected true or false, got {describe(value)}")
    return value


def _crazyflie_uri(path: str, value: object) -> str:
    uri = string(path, value)
    if not uri.startswith(CRAZYFLIE_SCHEMES) or uri in CRAZYFLIE_SCHEMES:
        raise fault(
            path,
            f"unknown form {uri!r}; expected radio://DONGLE/CHANNEL/RATE/ADDRESS "
            "(e.g. radio://0/80/2M/E7E7E7E7E7) or udp://HOST:PORT",
        )
    return uri


def _mavlink_url(path: str, value: object) -> str:
    try:
        return parse_mavlink_url(string(path, value)).uri
    except InputError as error:
        raise fault(path, f"malformed: {error}") from None


def _host(path: str, value: object) -> str:
    host = string(path, value)
    if _HOST.fullmatch(host) is None:
        raise fault(path, f"malformed: {host!r} is not a host name or IPv4 address")
    return host


def _ipv4(path: str, value: object, multicast: bool = False) -> str:
    text = string(path, value)
    try:
        address = ipaddress.IPv4Address(text)
    except ValueError:
        raise fault(path, f"malformed: {text!r} is not a dotted IPv4 address") from None
    if multicast and not address.is_multicast:
        raise fault(path, f"out of range: {text} is not a multicast address (224.0.0.0/4)")
    return text


def _body(path: str, value: object) -> BodySelector:
    if isinstance(value, str):
        if not value.strip() or "\0" in value:
            raise fault(path, "out of range: a rigid-body name must not be empty")
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return integer(path, value, 0, MAX_STREAMING_ID)
    raise fault(
        path,
        f"wrong type: expected a rigid body's streaming name (a string) or its streaming id "
        f"(an integer), got {describe(value)}",
    )


# ---------------------------------------------------------------------------------------
# The tables.
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinkSpec:
    """The drone's radio: table ``[link]``, one of ``crazyflie`` and ``mavlink`` (or none,
    for the command line to give)."""

    SECTION: ClassVar[str] = "link"

    crazyflie: str | None = None
    """Crazyflie URI: ``radio://0/80/2M/E7E7E7E7E7`` (Crazyradio: dongle, channel, data
    rate, address) or ``udp://HOST:PORT``."""
    mavlink: str | None = None
    """A MAVLink vehicle, in any spelling of :mod:`drivers.mavlink.address`; kept as the
    station's URI (``udp:0.0.0.0:14550`` is kept as ``udpin://0.0.0.0:14550``)."""
    signing_key: str | None = None
    """MAVLink 2 signing key file (32 raw bytes or 64 hex digits); relative to the profile."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("crazyflie", _optional(_crazyflie_uri))
            check("mavlink", _optional(_mavlink_url))
            check("signing_key", _optional(string))
        with Checks(self) as check:
            if self.crazyflie is not None and self.mavlink is not None:
                check.fault("link.mavlink", "give crazyflie or mavlink, not both")
            if self.signing_key is not None and self.mavlink is None:
                check.fault("link.signing_key", "only used with mavlink")


@dataclass(frozen=True)
class NatNetSpec:
    """Where Motive streams and how: table ``[natnet]``."""

    SECTION: ClassVar[str] = "natnet"

    up_axis: UpAxis
    """``"z"`` or ``"y"``: Motive's streaming up axis (its default is Y up). Y-up poses are
    turned into the station's z-up world (:mod:`groundstation.config.mocap_axes`)."""
    server: str | None = None
    """The Motive machine's host name or IPv4 address (``--natnet HOST`` overrides it; one
    of the two is required)."""
    local: str | None = None
    """This machine's IPv4 address on the mocap network (default: 127.0.0.1 for a Motive
    on this machine, else every interface, 0.0.0.0)."""
    multicast: bool = False
    """Join Motive's multicast group (its default transmission type) instead of unicast."""
    multicast_group: str = DEFAULT_MULTICAST_GROUP
    """Motive's multicast interface [IPv4]."""
    command_port: int = DEFAULT_COMMAND_PORT
    """Motive's command port [UDP]."""
    data_port: int | None = None
    """Motive's data port [UDP]; default 1511 with multicast; unicast frames then go to an
    OS-chosen port or come on the command socket (as the NatNet SDK's sample reads them)."""
    stream_port: int | None = None
    """The port Motive sends its frames from [UDP] (its Data Port, 1511 unless changed):
    frames from any other port of the server are dropped. Unset: the port of the first
    frame after the handshake (:class:`~drivers.natnet.guard.SourceGuard`)."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("up_axis", choice, UpAxis)
            check("server", _optional(_host))
            check("local", _optional(_ipv4))
            check("multicast", _boolean)
            check("multicast_group", _ipv4, True)
            check("command_port", integer, 1, 65535)
            check("data_port", _optional(integer), 0, 65535)
            check("stream_port", _optional(integer), 1, 65535)
        with Checks(self) as check:
            if self.multicast and self.data_port == 0:
                check.fault("natnet.data_port", "out of range: multicast needs Motive's data port")


@dataclass(frozen=True)
class BodiesSpec:
    """Which of Motive's rigid bodies is which: table ``[bodies]``, each a streaming name
    (string) or a streaming id (integer); the defaults are the simulated world's names."""

    SECTION: ClassVar[str] = "bodies"

    drone: BodySelector = "drone"
    """The drone; its pivot is the rod's joint (``docs/hardware.md``)."""
    rod: BodySelector = "rod"
    """The hook's rod; its z axis points from the hook to the joint."""
    ugv: BodySelector = "ugv"
    """The car (the UGV's chassis)."""
    trailer: BodySelector = "trailer"
    payload: BodySelector = "payload"
    """The payload; its loop's centre lies ``ring_centre_height`` up its z axis."""
    dolly: BodySelector | None = None
    """The trailer's dolly, if tracked (estimated from car and trailer otherwise)."""

    def __post_init__(self) -> None:
        roles = ("drone", "rod", "ugv", "trailer", "payload", "dolly")
        with Checks(self) as check:
            for role in roles:
                check(role, _optional(_body))
        with Checks(self) as check:
            given = {}
            for role in roles:
                selector = getattr(self, role)
                if selector is not None and selector in given:
                    message = f"the same body as bodies.{given[selector]} ({selector!r})"
                    check.fault(f"bodies.{role}", message)
                given.setdefault(selector, role)


@dataclass(frozen=True)
class HardwareProfile:
    """One lab's hardware: the drone's link, the mocap and its rigid bodies."""

    name: str
    """Short name of the lab or set-up."""
    natnet: NatNetSpec
    description: str = ""
    link: LinkSpec = field(default_factory=LinkSpec)
    bodies: BodiesSpec = field(default_factory=BodiesSpec)

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("name", string)
            check("description", string, allow_empty=True)


SCHEMA = DocumentSchema(
    HardwareProfile, FORMAT_VERSION, SUPPORTED_FORMAT_VERSIONS, HardwareProfileError
)
"""The tables and keys of a hardware profile."""


# ---------------------------------------------------------------------------------------
# Reading.
# ---------------------------------------------------------------------------------------


def parse_profile(text: str, source: str = "<string>", warn: Warn | None = None) -> HardwareProfile:
    """Parse and check the text of a hardware profile.

    Raises
    ------
    HardwareProfileError
        Listing every fault, each with its line; never another exception for a ``str``.
    """
    return SCHEMA.parse(text, source, _build, warn, logger)


def load_profile(path: str | os.PathLike[str] | Traversable) -> HardwareProfile:
    """Read and check a hardware profile; its ``signing_key`` is taken relative to its
    directory.

    Raises
    ------
    ConfigError
        If the file is missing or unreadable; :class:`HardwareProfileError` if it is no
        valid profile.
    """
    text, source = read_text(path, "hardware profile")
    profile = parse_profile(text, source)
    key = profile.link.signing_key
    if key is not None and isinstance(path, str | os.PathLike):
        resolved = Path(path).parent / Path(key).expanduser()
        profile = replace(profile, link=replace(profile.link, signing_key=str(resolved)))
    logger.debug("loaded hardware profile %r from %s", profile.name, source)
    return profile


def _build(document: dict) -> tuple[HardwareProfile, list[Fault]]:
    faults = SCHEMA.top_level_faults(document)
    values = {key: document[key] for key in ("name", "description") if key in document}
    for name in SCHEMA.sections:
        if name in document:
            try:
                values[name] = SCHEMA.section(name, document[name])
            except MissionError as error:
                faults += error.faults
    if not faults:
        try:
            return HardwareProfile(**values), []
        except MissionError as error:
            faults += error.faults
    raise MissionError(faults)


def _shipped() -> Traversable:
    return resources.files("groundstation").joinpath("scenarios", "hardware")


def shipped_profiles() -> dict[str, Traversable]:
    """The profiles shipped in ``groundstation/scenarios/hardware``, by the file's stem."""
    entries = sorted(_shipped().iterdir(), key=lambda entry: entry.name)
    return {
        entry.name.removesuffix(".toml"): entry
        for entry in entries
        if entry.name.endswith(".toml") and entry.is_file()
    }


def profile_source(name: str) -> Path | Traversable:
    """The file a ``--hardware`` argument names: a shipped profile by name, else a path (as
    for missions: in the repository's root ``sim_bridge`` is also a directory).

    Raises
    ------
    ConfigError
        If it is neither, listing the shipped profiles.
    """
    shipped = shipped_profiles()
    if name in shipped:
        return shipped[name]
    path = Path(name)
    if path.exists():
        return path
    raise ConfigError(
        f"{name}: no such hardware profile, nor a shipped one ({', '.join(shipped)} in "
        "groundstation/scenarios/hardware)"
    )
